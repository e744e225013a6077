#!/usr/bin/env bash
# gyre's CUDA checks in one go on a GPU machine without network (at most 8 minutes):
#   1. the device tests (CUDA graph against the eager update, a CPU state resumed on CUDA)
#   2. gyre bench td3 at K = 1, 8, 15, 42: CUDA graph and eager against the same row on the CPU
#   3. the paper budget's projection on the CPU and on CUDA, the CUDA one also from a
#      32-episode slice of the 42-agent grid trained for real
# Needs: python3 with a CUDA build of torch; the wheels of scripts/gpu_wheels.sh in
# ${WHEELS:-.gpu-wheels} (used only for modules the machine lacks). gyre runs from src/ on
# PYTHONPATH, without rclpy, ROS messages or rerun (training needs none of them).
# Writes ${OUT:-gpu-check}/{env,tests,bench,estimate_cpu,estimate_cuda}.txt and JSON.
# A dry run of the plumbing on a machine without a GPU: GPU_CHECK_DEVICE=cpu (small sizes).
set -uo pipefail
cd "$(dirname "$0")/.."
out=${OUT:-gpu-check}
wheels=${WHEELS:-.gpu-wheels}
py=${PYTHON:-python3}
device=${GPU_CHECK_DEVICE:-cuda}
mkdir -p "$out"
site=$(mktemp -d)
for whl in "$wheels"/*.whl; do
  [ -e "$whl" ] || { echo "no wheels in $wheels (run scripts/gpu_wheels.sh first)"; exit 2; }
  mod=$(basename "$whl" | cut -d- -f1)  # these wheels' import names are their names
  if ! "$py" -c "import $mod" 2>/dev/null; then
    "$py" -m zipfile -e "$whl" "$site"
  fi
done
export PYTHONPATH="$site:$PWD/src/gyre_agent:$PWD/src/gyre_sim:$PWD/src/gyre_trainer"
export RERUN_TELEMETRY_ENABLED=false RAY_USAGE_STATS_ENABLED=0 PYTHONDONTWRITEBYTECODE=1
gyre=("$py" -m gyre_trainer.cli)
status=0
step() {  # step NAME SECONDS COMMAND...: run with a time limit, keep going on failure
  local name=$1 limit=$2
  shift 2
  local t0=$SECONDS
  timeout "$limit" "$@" > "$out/$name.txt" 2>&1
  local rc=$?
  echo "## $name: exit $rc after $((SECONDS - t0)) s" | tee -a "$out/summary.txt"
  tail -n 40 "$out/$name.txt"
  [ $rc -eq 0 ] || status=1
}
{
  date -u; (nvidia-smi || echo 'no nvidia-smi') 2>&1 | head -15; nproc
  "$py" -c "import sys, torch, numpy; print(sys.version); print('torch', torch.__version__, 'cuda', torch.version.cuda, 'available', torch.cuda.is_available(), torch.cuda.get_device_name(0) if torch.cuda.is_available() else ''); print('numpy', numpy.__version__)"
} > "$out/env.txt" 2>&1
cat "$out/env.txt"
if [ "$device" = cuda ]; then
  agents=(1 8 15 42); rounds=3; seconds=0.5; slice=32; budget=paper
  "$py" -c 'import torch, sys; sys.exit(0 if torch.cuda.is_available() else 1)' ||
    { echo 'torch sees no CUDA device: nothing to check (GPU_CHECK_DEVICE=cpu for a dry run)'; exit 2; }
else
  agents=(1 2); rounds=1; seconds=0.1; slice=16; budget=smoke
fi
step tests 60 "$py" -m pytest -q -p no:cacheprovider -W ignore::pytest.PytestConfigWarning src/gyre_trainer/test/test_device.py \
  src/gyre_trainer/test/test_td3.py
step bench 180 "${gyre[@]}" bench td3 --device "$device" --agents "${agents[@]}" --rounds "$rounds" \
  --seconds "$seconds"
step estimate_cpu 80 "${gyre[@]}" experiment paper --budget "$budget" --estimate --device cpu \
  --workers 1 4 14 --json "$out/estimate_cpu.json"
step estimate_cuda 140 "${gyre[@]}" experiment paper --budget "$budget" --estimate --device "$device" \
  --slice-episodes "$slice" --workers 1 3 14 --json "$out/estimate_cuda.json"
cat "$out/summary.txt"
exit $status
