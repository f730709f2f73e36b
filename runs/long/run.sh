#!/usr/bin/env bash
# The long run of issue 18: the gated recipe (configs/adapgrasp-qfl-o2m-enc3.json), 150 epochs, one
# thread, resumable after every epoch (run it again to continue). From a worktree at a fixed commit.
set -euo pipefail
tree=${TREE:-/work/wt-long}
cd "$tree"
export PYTHONPATH=$tree/src OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
exec /work/main/.venv/bin/adapgrasp train --model adapgrasp --config configs/adapgrasp-qfl-o2m-enc3.json \
  --data /work/main/data/generated/book --out /work/main/runs/long/adapgrasp-qfl-o2m-enc3 --epochs 150 --seed 0
