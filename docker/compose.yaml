# Closed loop, recorder and live view as services on one host network (discovery on this
# machine unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise):
#   docker compose -f docker/compose.yaml up
# Bags land in docker/bags/run-<time>/ (a new folder per start), the rerun recording in
# docker/rrd/. `docker compose stop` sends SIGINT, so the recorder and viz close their files.
x-gyre: &gyre
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: gyre:jazzy
  network_mode: host
  ipc: host
  init: true
  stop_signal: SIGINT
  stop_grace_period: 30s
  environment:
    ROS_DOMAIN_ID: "${ROS_DOMAIN_ID:-42}"
    ROS_AUTOMATIC_DISCOVERY_RANGE: "${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
    RERUN_TELEMETRY_ENABLED: "false"
    TELEMETRY_ENABLED: "false"

services:
  sim:
    <<: *gyre
    command: ["ros2", "run", "gyre_sim", "sim_node", "--ros-args", "-p", "mode:=realtime",
              "-p", "episodes:=0", "-p", "wait_subscribers:=3"]
    depends_on: [policy, recorder, viz]
  policy:
    <<: *gyre
    command: ["ros2", "run", "gyre_agent", "policy_node", "--ros-args", "-p",
              "ckpt:=velhist.pt"]
  recorder:
    <<: *gyre
    volumes: ["./bags:/bags"]
    command: ["sh", "-c", "exec ros2 run gyre_trainer recorder_node --split-duration 600
              --out /bags/run-$$(date +%Y%m%d-%H%M%S)"]
  viz:  # rerun recording of the live run: docker/rrd/live-<time>.rrd (sink:=serve: a browser)
    <<: *gyre
    volumes: ["./rrd:/rrd"]
    command: ["sh", "-c", "exec ros2 run gyre_sim viz_node --ros-args -p sink:=save
              -p target:=/rrd/live-$$(date +%Y%m%d-%H%M%S).rrd"]
  ros2-bag:  # the same topics with the stock recorder: `docker compose --profile bag up`
    <<: *gyre
    profiles: ["bag"]
    volumes: ["./bags:/bags"]
    command: ["ros2", "bag", "record", "-s", "mcap", "-o", "/bags/ros2bag", "/clock", "/odom",
              "/goal_pose", "/flow/velocity", "/flow/vorticity", "/flow/params", "/episode",
              "/cmd_vel", "/cmd_vel/stamped", "/cmd_vel/applied", "/neighbours"]
