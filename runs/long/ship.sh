#!/usr/bin/env bash
# Ship a finished long run as the book's checkpoint: copy its final checkpoint, log and kept
# snapshots into runs/book/<name>/ and slim them there with artifacts.ship_run (model-only weights,
# half precision where it moves no val metric, run.json with the float64 replay of the first steps).
#
#   bash runs/long/ship.sh adapgrasp-qfl-o2m-enc3 adapgrasp
#   bash runs/long/ship.sh adapgrasp-qfl-o2m-enc3_nodn adapgrasp_nodn 131
#
# The third argument is the last epoch trained on the AVX2 EPYC of sessions 4-5 (default 112;
# 0: every epoch on this machine).
# The first 112 (no-DN arm: 131) epochs trained on an AMD EPYC with AVX2, the rest on an AMD EPYC
# with AVX-512 (sessions 4-6); run.json's "kernels" are those of the machine that trained the
# first steps, which the float32 retraining test compares with, and "machines" lists both stretches.
set -euo pipefail
cd "$(dirname "$0")/../.."
src="runs/long/$1"; dst="runs/book/$2"; split="${3:-112}"
[ -f "$src/checkpoint.pt" ] || { echo "ship.sh: $src/checkpoint.pt is missing" >&2; exit 1; }
mkdir -p "$dst"
rm -f "$dst"/checkpoint*.pt "$dst"/run.json
cp "$src/checkpoint.pt" "$src/log.jsonl" "$dst/"
for f in "$src"/checkpoint_epoch*.pt; do [ -e "$f" ] && cp "$f" "$dst/"; done
.venv/bin/python - "$dst" "$split" <<'PY'
import sys
from adapgrasp_lite.models import numerics
from adapgrasp_lite.training import artifacts

run, split = sys.argv[1], int(sys.argv[2])
avx2_epyc = {"cpu": "AMD EPYC", "aten_capability": "AVX2", "onednn_isa": "AVX2", "mkl_instructions": "auto",
             "torch": "2.13.0+cpu"}
here = numerics.kernel_fingerprint()
if split:  # the first `split` epochs on the AVX2 EPYC, the rest here
    machines = [{"epochs": f"1-{split}", "kernels": avx2_epyc}, {"epochs": f"{split + 1}-150", "kernels": here}]
    first = avx2_epyc
else:      # every epoch here
    machines, first = None, None
rec = artifacts.ship_run(artifacts.home() / run, artifacts.dataset_dir("book"), threads=1,
                         trained_on=first, machines=machines)
print(run, {k: (v["precision"], v["metric_gap"]) for k, v in rec["files"].items()})
PY
