# Jazzy container: the full ROS tool set (ros2 run / launch / bag / topic, MCAP storage) from
# the ros:jazzy image, and gyre's nodes on the same pinned Python stack as the project venv
# (requirements.in: PyPI rclpy wheels, numpy 2, torch CPU, rerun, rosbags) in /opt/gyre.
#
# Why a venv: the image's own rclpy and messages are built against numpy 1.26, gyre needs
# numpy 2 (rerun-sdk), and message modules use numpy's C API, so the two cannot share one
# interpreter path. gyre's executables therefore run `/opt/gyre/bin/python -E`, which ignores
# the PYTHONPATH that sourcing /opt/ros/jazzy sets for the ros2 CLI.
#
#   docker build -f docker/Dockerfile -t gyre:jazzy .          (from the repository root)
#   docker run --rm -it gyre:jazzy ros2 launch gyre_sim closed_loop.launch.py \
#       ckpt:=/ws/checkpoints/velhist.pt
FROM ros:jazzy

ENV DEBIAN_FRONTEND=noninteractive \
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
    RERUN_TELEMETRY_ENABLED=false \
    TELEMETRY_ENABLED=false

RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-venv ros-jazzy-rosbag2-storage-mcap \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /ws
COPY requirements.in /ws/requirements.in
# torch: the CPU build (an unpinned torch pulls CUDA); the rest exactly as requirements.in.
RUN python3 -m venv /opt/gyre \
    && /opt/gyre/bin/pip install --no-cache-dir --index-url https://download.pytorch.org/whl/cpu \
        torch==2.13.0 \
    && /opt/gyre/bin/pip install --no-cache-dir -r /ws/requirements.in

COPY src /ws/src
COPY checkpoints /ws/checkpoints
RUN mkdir -p /ws/ros_ws && ln -s ../src /ws/ros_ws/src \
    && /opt/gyre/bin/pip install --no-cache-dir --no-deps -e /ws/src/gyre_agent \
        -e /ws/src/gyre_sim -e /ws/src/gyre_trainer \
    && cd /ws/ros_ws && . /opt/ros/jazzy/setup.sh \
    && /opt/gyre/bin/colcon build \
    && sed -i '1s|^#!.*python.*$|#!/opt/gyre/bin/python -E|' install/*/lib/*/*_node

COPY docker/entrypoint.sh /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["bash"]
