"""Benchmark: exact vectorised `geometry.rotated_iou` vs shapely 2 and vs per-pair rasterised IoU.

    .venv/bin/python benchmarks/bench_iou.py                 # 1000 x 1000 pairs
    .venv/bin/python benchmarks/bench_iou.py --pairs 200     # a quick run (the book chapter)

Both sets are grasp-like rectangles in a 640 x 480 image (w 20..110 px, h 10..40 px), clustered
on a few "objects" as a detector's predictions and the ground truth are, so that many pairs
overlap. All three methods are timed in the same run on the same pairs:

- `rotated_iou`: the whole call (validation, pre-filter, clipping);
- shapely: `intersection` + `area` on (N, 1) x (1, M) broadcast geometry arrays, polygons built
  once outside the timing;
- rasterised: `geometry.rasterized_iou` (two cv2.fillPoly masks per pair) on --raster-pairs
  random pairs, extrapolated linearly to all N x M pairs (the output says so).

The three take turns in each of --repeats rounds (the rasterised pairs split across the rounds)
and each reports its best round, so background load on a shared machine hits all alike.

Writes the measured numbers to results/bench_iou.json (atomic, with provenance).
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np

from adapgrasp_lite.training import artifacts, results
from adapgrasp_lite.util import fileio
from adapgrasp_lite.core import geometry, grasp

IMAGE_H, IMAGE_W = 480, 640


def grasp_like_boxes(rng: np.random.Generator, n: int, objects: np.ndarray) -> np.ndarray:
    """n rectangles (n, 5) around the object centres `objects` (k, 2), pixels of a 640 x 480 image."""
    centre = objects[rng.integers(0, len(objects), n)] + rng.normal(0, 25, (n, 2))
    return np.stack([centre[:, 0], centre[:, 1], rng.uniform(20, 110, n), rng.uniform(10, 40, n),
                     rng.uniform(-np.pi / 2, np.pi / 2, n)], axis=1)


def timed(fn):
    """(wall time in seconds, result) of one call."""
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def run(pairs: int = 1000, raster_pairs: int = 2000, repeats: int = 3, seed: int = 0) -> dict:
    """Time the three IoU methods on pairs x pairs rectangles; returns the numbers as a dict.

    The methods take turns within each of `repeats` rounds and each keeps its best round, so
    that load from other processes on a shared machine hits all of them alike.
    """
    import shapely

    rng = np.random.default_rng(seed)
    objects = np.stack([rng.uniform(100, IMAGE_W - 100, 6), rng.uniform(80, IMAGE_H - 80, 6)], axis=1)
    a = grasp_like_boxes(rng, pairs, objects)
    b = grasp_like_boxes(rng, pairs, objects)
    n_pairs = pairs * pairs

    pa = shapely.polygons(grasp.to_corners(a))
    pb = shapely.polygons(grasp.to_corners(b))
    area_a, area_b = shapely.area(pa), shapely.area(pb)

    def shapely_iou():
        inter = shapely.area(shapely.intersection(pa[:, None], pb[None, :]))
        return inter / (area_a[:, None] + area_b[None, :] - inter)

    # The rasterised subset: random pairs, split into one slice per round.
    k = min(raster_pairs, n_pairs)
    ii, jj = np.unravel_index(rng.choice(n_pairs, size=k, replace=False), (pairs, pairs))
    slices = np.array_split(np.arange(k), repeats)
    rast = np.zeros(k)

    def rasterize(sl):
        for q in sl:
            rast[q] = geometry.rasterized_iou(a[ii[q]], b[jj[q]], (IMAGE_H, IMAGE_W))

    t_ours = t_shapely = t_rast_pair = np.inf
    t_rast_subset = 0.0
    for r in range(repeats):
        t, iou = timed(lambda: geometry.rotated_iou(a, b))
        t_ours = min(t_ours, t)
        t, ref = timed(shapely_iou)
        t_shapely = min(t_shapely, t)
        if len(slices[r]):
            t, _ = timed(lambda: rasterize(slices[r]))
            t_rast_subset += t
            t_rast_pair = min(t_rast_pair, t / len(slices[r]))
    t_rast = t_rast_pair * n_pairs

    cand_i, _ = geometry.candidate_pairs(a, b)
    return {
        "pairs": [pairs, pairs],
        "n_pairs": n_pairs,
        "fraction_candidates": len(cand_i) / n_pairs,
        "fraction_overlapping": float((ref > 0).mean()),
        "time_rotated_iou_s": t_ours,
        "time_shapely_s": t_shapely,
        "time_rasterized_subset_s": t_rast_subset,
        "rasterized_subset_pairs": int(k),
        "time_rasterized_per_pair_s": t_rast_pair,
        "time_rasterized_extrapolated_s": t_rast,
        "speedup_vs_shapely": t_shapely / t_ours,
        "speedup_vs_rasterized": t_rast / t_ours,
        "max_abs_error_vs_shapely": float(np.abs(iou - ref).max()),
        "rasterized_mean_abs_error": float(np.abs(rast - ref[ii, jj]).mean()),
        "rasterized_max_abs_error": float(np.abs(rast - ref[ii, jj]).max()),
        "repeats": repeats,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
                    "shapely": shapely.__version__},
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pairs", type=int, default=1000, help="N: time N x N pairs (default 1000)")
    p.add_argument("--raster-pairs", type=int, default=2000, help="pairs actually rasterised (extrapolated)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=str(artifacts.home() / "results" / "bench_iou.json"))
    args = p.parse_args(argv)
    if args.pairs < 1 or args.raster_pairs < 1 or args.repeats < 1:
        print("bench_iou: --pairs, --raster-pairs and --repeats must be >= 1", file=sys.stderr)
        return 2

    started = time.time()
    load_before = os.getloadavg()[0]
    r = run(args.pairs, args.raster_pairs, args.repeats, args.seed)
    r["machine"]["load_average_1min"] = [round(load_before, 2), round(os.getloadavg()[0], 2)]
    n = r["n_pairs"]
    print(f"{args.pairs} x {args.pairs} = {n:,} pairs in a {IMAGE_W}x{IMAGE_H} image; "
          f"{100 * r['fraction_candidates']:.1f}% pass the circle pre-filter, "
          f"{100 * r['fraction_overlapping']:.1f}% overlap")
    print(f"rotated_iou (exact, vectorised): {r['time_rotated_iou_s'] * 1e3:10.1f} ms  (best of {args.repeats})")
    print(f"shapely 2 intersection + area:   {r['time_shapely_s'] * 1e3:10.1f} ms  (best of {args.repeats})"
          f"  -> rotated_iou is {r['speedup_vs_shapely']:.1f}x faster")
    print(f"rasterised per pair (cv2):       {r['time_rasterized_extrapolated_s'] * 1e3:10.1f} ms  "
          f"EXTRAPOLATED from {r['rasterized_subset_pairs']} pairs timed in "
          f"{r['time_rasterized_subset_s']:.2f} s  -> rotated_iou is {r['speedup_vs_rasterized']:.0f}x faster")
    print(f"machine: {os.cpu_count()} CPUs, 1-minute load average {r['machine']['load_average_1min'][0]} "
          f"before, {r['machine']['load_average_1min'][1]} after (ratios are measured in the same run)")
    print(f"max |rotated_iou - shapely| = {r['max_abs_error_vs_shapely']:.2e}; rasterised IoU error "
          f"mean {r['rasterized_mean_abs_error']:.4f}, max {r['rasterized_max_abs_error']:.4f}")
    r["provenance"] = results.provenance(
        "benchmarks/bench_iou.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "none", [args.seed], started=started)
    fileio.write_json(args.out, r)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
