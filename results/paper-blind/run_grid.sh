#!/bin/bash
# The blind grid of issue 17 (15 agents, preset paper, UTD 1/4, fp32), resumable: run it from
# the gyre-grid worktree (git worktree add ../gyre-grid b97dafe; make setup there).
# GRID_THREADS: torch threads (1 while the machine does other work: 2 threads on one free core
# run 4x slower than 1; 2 when nothing else runs: 2.2x faster; the count may change between
# resumes). Stop it with SIGTERM (kill): started in the background it ignores SIGINT.
set -euo pipefail
cd "$(dirname "$0")"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=77 RERUN_TELEMETRY_ENABLED=false
resume=()
[ -e runs/paper-blind/train_state.pt ] && resume=(--resume)
exec nice -n 19 .venv/bin/gyre train \
  --observation naive velocity vorticity velocity_history vorticity_history --memory 10 \
  --seeds 1 5 10 --episodes 8000 --utd 0.25 --envs-per-agent 8 \
  --eval-every 200 --eval-episodes 200 --checkpoint-minutes 15 --threads "${GRID_THREADS:-1}" \
  --no-progress --preset paper --out runs/paper-blind "${resume[@]}"
