"""Recordings: the recorder node (rosbag2 MCAP), the MCAP reader, datasets and replay."""
