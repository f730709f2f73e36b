#!/usr/bin/env bash
# The no-FGW&GAW arm (Table V) of the long run: the same recipe trained on rectangles only (uniform GAW, FGW = w).
# One thread, resumable after every epoch (run it again to continue), from a worktree at a fixed commit.
set -euo pipefail
tree=${TREE:-/work/wt-long}
cd "$tree"
export PYTHONPATH=$tree/src OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
exec /work/main/.venv/bin/adapgrasp train --model adapgrasp --config configs/adapgrasp-qfl-o2m-enc3.json \
  --data /work/main/data/generated/book --out /work/main/runs/long/adapgrasp-qfl-o2m-enc3-nofgwgaw --epochs 150 --seed 0 --no-fgw-gaw
