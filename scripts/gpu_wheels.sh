#!/usr/bin/env bash
# Fetch (here, with network) the pure-Python and numpy wheels that scripts/gpu_check.sh
# needs on a GPU machine without network, for that machine's Python (default 3.12), into
# .gpu-wheels/ (git-ignored; carry it to the machine). torch is not among them: the GPU
# machine brings its own CUDA build.
#   bash scripts/gpu_wheels.sh [PYTHON_VERSION]
set -euo pipefail
cd "$(dirname "$0")/.."
version=${1:-3.12}
rm -rf .gpu-wheels
python3 -m pip download --quiet --only-binary=:all: --python-version "$version" \
  --implementation cp --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 \
  -d .gpu-wheels numpy==2.2.6 gymnasium==1.4.0 tqdm==4.70.1 pytest==9.2.0
ls .gpu-wheels
du -sh .gpu-wheels
