"""Benchmark: AdapGrasp-Sim generation (images/s) and simulated grasp trials (trials/s).

    .venv/bin/python benchmarks/bench_synth.py [--images 60] [--trials 44] [--workers 2]

Generation: `synth.generate` writes `--images` images into a temporary folder, once with one
worker and once with `--workers`; both are timed in this run. Printed: images/s of each, the
parallel speed-up (ratio to the serial run), the per-image cost of each stage (scene sampling and
annotation, rendering, encoding and writing) measured serially, and the projected time for the
paper's 3000 images against the target of 300 s (issue 3).

Trials: `--trials` calls of `sim.run_grasp_trial` (the validation's FGW condition, cycling
through the 22 categories, one fresh world each); printed: trials/s and the mean wall time of one
trial against the target of 0.5 s (issue 6).
"""
from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from adapgrasp_lite.sim import physics as sim
from adapgrasp_lite.data.synth import generator, scene as S
from adapgrasp_lite.data.synth import validate as V

TARGET_3000_S = 300.0
TRIAL_TARGET_S = 0.5


def stage_costs(n: int, seed: int = 0) -> dict:
    """Mean seconds per image of each generation stage, serial, in this process."""
    cid = sim.connect()
    t = {"scene + annotation": 0.0, "render": 0.0, "encode + write": 0.0}
    tmp = Path(tempfile.mkdtemp(prefix="bench_synth_stage_"))
    try:
        for i in range(n):
            t0 = time.perf_counter()
            sc = S.sample_scene(np.random.default_rng([seed, i, 0]))
            S.annotate_scene(sc, np.random.default_rng([seed, i, 1]))
            t1 = time.perf_counter()
            world = sim.build_scene(cid, sc)
            sim.render(world, sc["K"], sc["cam_to_world"], S.WIDTH, S.HEIGHT, sc["light_direction"])
            t2 = time.perf_counter()
            generator.write_image(tmp, "train", i, generator.make_image(seed, i, "train", cid))
            t3 = time.perf_counter()
            t["scene + annotation"] += t1 - t0
            t["render"] += t2 - t1
            # make_image repeats scene and render: its extra over them is the encoding; plus the writes
            t["encode + write"] += max((t3 - t2) - (t2 - t0), 0.0)
    finally:
        sim.disconnect(cid)
        shutil.rmtree(tmp, ignore_errors=True)
    return {k: v / n for k, v in t.items()}


def time_generate(images: int, workers: int) -> float:
    tmp = Path(tempfile.mkdtemp(prefix="bench_synth_"))
    try:
        t = time.perf_counter()
        generator.generate(tmp / "ds", images=images, seed=0, workers=workers, progress=False)
        return time.perf_counter() - t
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def time_trials(n: int) -> float:
    cid = sim.connect()
    try:
        V.run_condition(0, "fgw_high_gaw", 0, cid=cid)  # warm-up
        t = time.perf_counter()
        for i in range(n):
            V.run_condition(i % 22, "fgw_high_gaw", i // 22, cid=cid)
        return time.perf_counter() - t
    finally:
        sim.disconnect(cid)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=60)
    ap.add_argument("--trials", type=int, default=44)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)

    stages = stage_costs(min(args.images, 20))
    print("per-image cost, serial:")
    for k, v in stages.items():
        print(f"  {k:20s} {v * 1000:7.1f} ms")
    t1 = time_generate(args.images, 1)
    tw = time_generate(args.images, args.workers)
    r1, rw = args.images / t1, args.images / tw
    print(f"generate {args.images} images: 1 worker {r1:.2f} img/s, {args.workers} workers {rw:.2f} img/s "
          f"(speed-up {rw / r1:.2f}x)")
    proj = 3000 / rw
    print(f"projected 3000 images with {args.workers} workers: {proj:.0f} s = {proj / TARGET_3000_S:.2f} x the "
          f"{TARGET_3000_S:.0f} s target")
    tt = time_trials(args.trials)
    per = tt / args.trials
    print(f"grasp trials: {args.trials / tt:.2f} trials/s serial, {per:.3f} s per trial = "
          f"{per / TRIAL_TARGET_S:.2f} x the {TRIAL_TARGET_S} s target")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
