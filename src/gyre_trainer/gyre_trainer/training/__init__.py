"""Training loops: online (gyre train), offline from recordings (gyre train-offline),
and the collect-train-deploy loop of the ROS stack (gyre loop)."""
