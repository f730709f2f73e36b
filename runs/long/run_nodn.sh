#!/usr/bin/env bash
# The no-DN arm (Table III) of the long run: the same recipe without grasp noise queries.
# One thread, resumable after every epoch (run it again to continue), from a worktree at a fixed commit.
set -euo pipefail
tree=${TREE:-/work/wt-long}
cd "$tree"
export PYTHONPATH=$tree/src OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
exec /work/main/.venv/bin/adapgrasp train --model adapgrasp --config configs/adapgrasp-qfl-o2m-enc3.json \
  --data /work/main/data/generated/book --out /work/main/runs/long/adapgrasp-qfl-o2m-enc3_nodn --epochs 150 --seed 0 --no-dn
