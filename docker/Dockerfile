# Jazzy container: the full ROS tool set (ros2 run / launch / bag / topic, MCAP storage) from
# the ros:jazzy image, and gyre's nodes on the project's pinned Python stack
# (requirements.lock: PyPI rclpy wheels, numpy 2, torch CPU, rerun, rosbags) in /opt/gyre.
#
# Why a venv: the image's own rclpy and messages are built against numpy 1.26, gyre needs
# numpy 2 (rerun-sdk), and message modules use numpy's C API, so the two cannot share one
# interpreter path. gyre's executables therefore run /opt/gyre/bin/python -E (it ignores the
# PYTHONPATH that sourcing /opt/ros/jazzy sets for the ros2 CLI), with the venv's own ROS
# libraries first on LD_LIBRARY_PATH (the image's Fast DDS second, never by chance).
#
#   docker build -f docker/Dockerfile -t gyre:jazzy .          (from the repository root)
#   docker run --rm -it gyre:jazzy ros2 launch gyre_sim closed_loop.launch.py ckpt:=velhist.pt
FROM ros:jazzy

ENV DEBIAN_FRONTEND=noninteractive \
    RERUN_TELEMETRY_ENABLED=false \
    TELEMETRY_ENABLED=false

RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-venv ros-jazzy-rosbag2-storage-mcap g++ \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /ws
COPY requirements.lock /ws/requirements.lock
# torch: the CPU build first (PyPI's torch==2.13.0 is a CUDA build of several GB); the lock's
# torch==2.13.0 is then satisfied by 2.13.0+cpu, and everything else installs as pinned.
RUN python3 -m venv /opt/gyre \
    && /opt/gyre/bin/pip install --no-cache-dir --index-url https://download.pytorch.org/whl/cpu \
        torch==2.13.0 \
    && /opt/gyre/bin/pip install --no-cache-dir -r /ws/requirements.lock

COPY src /ws/src
COPY checkpoints /ws/checkpoints
COPY scripts/build_tf2_msgs.py /ws/scripts/build_tf2_msgs.py
COPY docker/gyre-env /usr/local/bin/gyre-env
RUN mkdir -p /ws/ros_ws && ln -s ../src /ws/ros_ws/src \
    && /opt/gyre/bin/pip install --no-cache-dir --no-deps -e /ws/src/gyre_agent \
        -e /ws/src/gyre_sim -e /ws/src/gyre_trainer \
    && /opt/gyre/bin/python /ws/scripts/build_tf2_msgs.py \
    && cd /ws/ros_ws && . /opt/ros/jazzy/setup.sh \
    && /opt/gyre/bin/colcon build \
    && sed -i '1s|^#!.*python.*$|#!/usr/local/bin/gyre-env|' install/*/lib/*/*_node

COPY docker/entrypoint.sh /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["bash"]
