"""Benchmark: simulated grasp trials per second (the Table V workload), serial and in parallel workers.

    .venv/bin/python benchmarks/bench_trials.py                         # annotation oracle, 22 trials
    .venv/bin/python benchmarks/bench_trials.py --model runs/book/adapgrasp/checkpoint.pt --trials 44

A trial is what `adapgrasp sim table5` runs: a fresh single-object scene, the 640 x 480 render,
detection (the checkpoint, or the scene's annotation with `--model oracle`, which has no network
cost), Algorithm 1 and the simulated grasp (descend, close, lift, hold). The same trial list (one
per category, cycling) runs serially in this process and then with `--workers` processes (spawn,
one torch thread each); both are timed in this run.

Targets (issue 6): one trial <= 0.5 s wall on one core; the 220 trials of Table V <= 3 min with two
workers. Printed: trials/s serial and parallel, the parallel speed-up (ratio to serial in this
run), the mean per-stage time of a trial, the mean trial wall time / 0.5 s, and the projected
Table V time (220 / parallel rate, plus the measured pool start-up) / 180 s.
Writes results/bench_trials.json (atomic, with provenance).
"""
from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from adapgrasp_lite.training import artifacts, results
from adapgrasp_lite.experiments import adapgrasp_sim as experiments
from adapgrasp_lite.experiments import adapgrasp_trials
from adapgrasp_lite.util import fileio
from adapgrasp_lite.core import catalogue

TRIAL_TARGET_S = 0.5
TABLE5_TRIALS = 220
TABLE5_TARGET_S = 180.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=adapgrasp_trials.ORACLE, help="checkpoint, or 'oracle' (default)")
    ap.add_argument("--trials", type=int, default=22)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    started = time.time()
    n_cat = len(catalogue.CATALOGUE)
    specs = [adapgrasp_trials.TrialSpec(model=args.model, categories=(i % n_cat,), seed=args.seed + i)
             for i in range(args.trials)]
    # warm-up: imports, detector load, first pybullet client (not part of a trial's cost)
    adapgrasp_trials.run_trial(specs[0])

    t = time.perf_counter()
    serial = adapgrasp_trials.run_trials(specs, workers=1, progress=False)
    t_serial = time.perf_counter() - t

    t = time.perf_counter()
    adapgrasp_trials.run_trials(specs[:args.workers], workers=args.workers, progress=False)
    t_startup = time.perf_counter() - t   # pool start (spawn, imports) plus one trial per worker
    t = time.perf_counter()
    adapgrasp_trials.run_trials(specs, workers=args.workers, progress=False)
    t_par = time.perf_counter() - t

    per_trial = float(np.mean([r["wall_s"] for r in serial]))
    stages = {k: float(np.mean([r["stage_s"][k] for r in serial])) for k in serial[0]["stage_s"]}
    rate_s, rate_p = args.trials / t_serial, args.trials / t_par
    table5_s = TABLE5_TRIALS / rate_p
    res = {
        "model": args.model, "trials": args.trials, "workers": args.workers, "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "serial_s": t_serial, "parallel_s": t_par, "serial_trials_per_s": rate_s, "parallel_trials_per_s": rate_p,
        "speedup": t_serial / t_par, "mean_trial_s": per_trial, "stage_s": stages,
        "trial_vs_target": per_trial / TRIAL_TARGET_S, "projected_table5_s": table5_s,
        "table5_vs_target": table5_s / TABLE5_TARGET_S,
        "outcomes": adapgrasp_trials.count_outcomes(serial),
    }
    print(f"model {args.model}, {args.trials} trials, {args.workers} workers, {os.cpu_count()} CPUs")
    print(f"serial    {rate_s:6.2f} trials/s   ({t_serial:.1f} s)")
    print(f"parallel  {rate_p:6.2f} trials/s   ({t_par:.1f} s)   speed-up x{res['speedup']:.2f} over serial")
    print("mean stage time per trial: " + ", ".join(f"{k} {v * 1000:.0f} ms" for k, v in stages.items()))
    print(f"mean trial {per_trial:.3f} s = {res['trial_vs_target']:.2f} x the 0.5 s target")
    print(f"Table V ({TABLE5_TRIALS} trials) projected {table5_s:.0f} s (+ {t_startup:.0f} s pool start) "
          f"= {res['table5_vs_target']:.2f} x the 180 s target")
    res["pool_startup_s"] = t_startup
    res["provenance"] = results.provenance("benchmarks/bench_trials.py " + " ".join(
        f"--{k} {v}" for k, v in vars(args).items()), "bench", [args.seed], started=started)
    fileio.write_json(artifacts.home() / "results" / "bench_trials.json", res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
