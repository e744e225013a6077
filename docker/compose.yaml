# Closed loop and recorder as services on one host network (localhost discovery):
#   docker compose -f docker/compose.yaml up
# Bags land in docker/bags/. The sim runs in real time here; use lockstep for data collection
# with `gyre loop` on the host, or `-p mode:=lockstep` in the sim command.
x-gyre: &gyre
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: gyre:jazzy
  network_mode: host
  ipc: host
  environment:
    ROS_DOMAIN_ID: "${ROS_DOMAIN_ID:-42}"
    ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST
    RERUN_TELEMETRY_ENABLED: "false"
    TELEMETRY_ENABLED: "false"

services:
  sim:
    <<: *gyre
    command: ["ros2", "run", "gyre_sim", "sim_node", "--ros-args", "-p", "mode:=realtime",
              "-p", "episodes:=0"]
  policy:
    <<: *gyre
    command: ["ros2", "run", "gyre_agent", "policy_node", "--ckpt",
              "/ws/checkpoints/velhist.pt"]
  recorder:
    <<: *gyre
    volumes: ["./bags:/bags"]
    command: ["ros2", "run", "gyre_trainer", "recorder_node", "--out", "/bags/run",
              "--split-duration", "600"]
  viz:  # rerun recording of the live run: docker/rrd/live.rrd (or sink:=serve for a browser)
    <<: *gyre
    volumes: ["./rrd:/rrd"]
    command: ["ros2", "run", "gyre_sim", "viz_node", "--ros-args", "-p", "sink:=save",
              "-p", "target:=/rrd/live.rrd"]
  ros2-bag:  # the same topics with the stock recorder: `docker compose --profile bag up`
    <<: *gyre
    profiles: ["bag"]
    volumes: ["./bags:/bags"]
    command: ["ros2", "bag", "record", "-s", "mcap", "-o", "/bags/ros2bag", "/clock", "/odom",
              "/goal_pose", "/flow/velocity", "/flow/vorticity", "/flow/params", "/episode",
              "/cmd_vel", "/cmd_vel/stamped", "/cmd_vel/applied"]
