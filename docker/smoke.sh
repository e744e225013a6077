#!/usr/bin/env bash
# The container end to end, for a machine with Docker (none runs on the project's own machines:
# no container engine there): build the image, then with the stock ROS 2 tools
#   1. ros2 run gyre_sim sim_node + ros2 run gyre_agent policy_node --ckpt velhist.pt,
#   2. ros2 launch of the closed loop with the recorder (zstd chunks),
#   3. ros2 bag info, and gyre's reader on that bag,
#   4. ros2 bag play of it into a late policy_node: the latched topics (episode, goal_pose,
#      flow/params) reach it because the bag records their transient-local QoS, and it answers,
#   5. ros2 launch of a fleet of 3 robots served by one policy_node.
#   bash docker/smoke.sh            (from the repository root)
set -euo pipefail
cd "$(dirname "$0")/.."
docker build -f docker/Dockerfile -t gyre:jazzy .
out=$(mktemp -d)
docker run --rm -v "$out:/out" -e ROS_DOMAIN_ID=77 -e ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
    gyre:jazzy bash -c '
  set -e
  # 1. ros2 run, two processes
  ros2 run gyre_agent policy_node --ckpt velhist.pt & policy=$!
  ros2 run gyre_sim sim_node --ros-args -p episodes:=1 -p horizon:=200 \
      -p summary_path:=/out/run.jsonl
  kill -INT $policy; wait $policy || true
  grep -q "\"steps\": 200" /out/run.jsonl && echo "smoke: ros2 run: 1 episode of 200 steps"
  # 2. ros2 launch with the recorder
  ros2 launch gyre_sim closed_loop.launch.py ckpt:=velhist.pt episodes:=1 record:=/out/bag
  ros2 bag info /out/bag
  grep -q "ros_distro: jazzy" /out/bag/metadata.yaml
  grep -q "durability: transient_local" /out/bag/metadata.yaml
  gyre viz /out/bag --out /out/run.rrd
  /opt/gyre/bin/python -E - <<PY
from gyre_agent.observations import ObservationSpec
from gyre_trainer.data.dataset import build_transitions
from gyre_trainer.data.mcap import read_messages
(t,), report = build_transitions(read_messages(["/out/bag"]), [ObservationSpec("velocity_history", 10)])
assert report["episodes_complete"] == 1 and len(t) == 800, report
print("smoke: 1 episode, 800 transitions recorded and read back")
PY
  # 4. ros2 bag play into a policy_node that starts after the latched messages were sent
  ros2 bag play /out/bag --topics /episode /goal_pose /flow/params /odom /flow/velocity \
      --rate 0.5 & play=$!
  sleep 3
  timeout 60 ros2 run gyre_agent policy_node --ckpt velhist.pt & late=$!
  timeout 60 ros2 topic echo --once /cmd_vel/stamped > /out/answer.txt
  kill -INT $late $play 2>/dev/null || true
  grep -q "linear" /out/answer.txt && echo "smoke: a late policy_node answered the played bag"
  # 5. a fleet: 3 robots in one flow, one policy_node for all
  ros2 launch gyre_sim fleet.launch.py robots:=3 ckpt:=velhist.pt episodes:=1
  echo "smoke: ros2 launch of a fleet of 3 robots"
'
ls -la "$out"
