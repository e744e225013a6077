#!/bin/bash
# ROS CLI tools from the image, gyre's workspace on top (its nodes run through gyre-env).
set -e
source /opt/ros/jazzy/setup.bash
source /ws/ros_ws/install/setup.bash
export PATH="$PATH:/opt/gyre/bin"   # gyre (train, eval, demo) after the ROS tools
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
exec "$@"
