# Closed loop in three services on one host network (localhost discovery):
#   docker compose -f docker/compose.yaml up
# The recorder service joins once recorder_node exists (issue: recordings); until then use
# `ros2 bag record` in a shell of the image.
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
    profiles: ["record"]
    volumes: ["./bags:/bags"]
    command: ["ros2", "bag", "record", "-s", "mcap", "-o", "/bags/run", "/clock", "/odom",
              "/goal_pose", "/flow/velocity", "/flow/vorticity", "/flow/params", "/episode",
              "/cmd_vel", "/cmd_vel/stamped", "/cmd_vel/applied"]
