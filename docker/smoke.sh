#!/usr/bin/env bash
# The container end to end, for a machine with Docker: build the image, run one closed-loop
# lockstep episode with the recorder, check the bag with the stock tools and gyre's reader.
#   bash docker/smoke.sh            (from the repository root)
set -euo pipefail
cd "$(dirname "$0")/.."
docker build -f docker/Dockerfile -t gyre:jazzy .
out=$(mktemp -d)
docker run --rm -v "$out:/out" -e ROS_DOMAIN_ID=77 gyre:jazzy bash -c '
  set -e
  ros2 launch gyre_sim closed_loop.launch.py ckpt:=velhist.pt episodes:=1 record:=/out/bag
  ros2 bag info /out/bag
  gyre viz /out/bag --out /out/run.rrd
  /opt/gyre/bin/python -E - <<PY
from gyre_agent.observations import ObservationSpec
from gyre_trainer.data.dataset import build_transitions
from gyre_trainer.data.mcap import read_messages
(t,), report = build_transitions(read_messages(["/out/bag"]), [ObservationSpec("velocity_history", 10)])
assert report["episodes_complete"] == 1 and len(t) == 800, report
print("smoke: 1 episode, 800 transitions recorded and read back")
PY'
ls -la "$out"
