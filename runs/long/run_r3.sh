#!/usr/bin/env bash
# Round 3 of the recipe search (issue 26): each arm named on the command line trains 24 epochs
# (about 30 core-minutes) on one thread, then every snapshot is scored threshold-free on the
# search set (seed 4242: val + test + unseen, 300 images) and on 100 of its own train images.
#   bash runs/long/run_r3.sh SEED ARM [ARM ...]     e.g. bash runs/long/run_r3.sh 0 r3-control r3-lr8e-4
# Runs go to /work/main/runs/search/r3-sSEED/ARM (resumable: run again to continue), results to
# results/search/r3-ARM-sSEED.json. From a worktree at a fixed commit (TREE=, default /work/wt-r3).
set -euo pipefail
tree=${TREE:-/work/wt-r3}
main=/work/main
seed=$1; shift
cd "$tree"
export PYTHONPATH=$tree/src OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
for arm in "$@"; do
  echo "== $arm seed $seed $(date -Is)"
  $main/.venv/bin/python benchmarks/bench_convergence.py --variants "$arm" --jobs 1 --epochs 24 --eval-every 24 \
    --seed "$seed" --data $main/data/generated/book --work $main/runs/search/r3-s$seed \
    --score-data $main/data/generated/search-4242 --score-split val test unseen --train-images 100 \
    --out $main/results/search/r3-$arm-s$seed.json
done
