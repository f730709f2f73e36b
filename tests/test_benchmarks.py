"""Every benchmark runs, at smoke scale, in seconds: a benchmark that rots fails here, not in a
reader's hands. A new `benchmarks/*.py` needs an entry in SMOKE (the test says so)."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from conftest import ROOT

TINY = str(ROOT / "data" / "fixtures" / "adapgrasp_tiny")

# file -> arguments that make it tiny (and write into the test's folder, never results/)
SMOKE = {
    "bench_baselines.py": ["--steps", "1", "--batch", "1", "--repeats", "1", "--threads", "1", "--out", "{tmp}/b.json"],
    "bench_clutter_candidates.py": ["--scenes", "1", "--out", "{tmp}/cc.json"],
    "bench_convergence.py": ["--variants", "cpu-b4", "--epochs", "1", "--jobs", "1", "--data", TINY,
                             "--score-data", TINY, "--score-split", "val", "--train-images", "2",
                             "--work", "{tmp}/work", "--out", "{tmp}/c.json"],
    "bench_inference.py": ["--models", "ggcnn", "--batch", "1", "--repeats", "1", "--out", "{tmp}/i.json"],
    "bench_iou.py": ["--pairs", "20", "--raster-pairs", "5", "--repeats", "1", "--out", "{tmp}/iou.json"],
    "bench_model.py": ["--batch", "1", "--threads", "1", "--repeats", "1", "--grasps", "2"],
    "bench_synth.py": ["--images", "2", "--trials", "1", "--workers", "1"],
    "bench_train.py": ["--data", TINY, "--steps", "1", "--warmup", "0", "--batches", "2", "--threads", "1", "--infer"],
    "bench_trials.py": ["--trials", "1", "--workers", "1"],
}


def test_every_benchmark_has_a_smoke_entry():
    files = sorted(p.name for p in (ROOT / "benchmarks").glob("bench_*.py"))
    assert files == sorted(SMOKE), f"benchmarks without a smoke entry: {sorted(set(files) - set(SMOKE))}"


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SMOKE))
def test_benchmark_runs_at_smoke_scale(name, tmp_path):
    args = [a.format(tmp=tmp_path) for a in SMOKE[name]]
    env = {**os.environ, "ADAPGRASP_HOME": str(tmp_path), "OMP_NUM_THREADS": "1"}
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / name), *args], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, f"{name} failed:\n{r.stdout[-1500:]}\n{r.stderr[-3000:]}"
    assert r.stdout.strip(), f"{name} printed nothing"
