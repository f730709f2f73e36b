"""What a detector proposes in the safety tables' clutter: its top-10 candidates on the first frame
of each Safety Table I scene, judged against the scene's instance mask.

    .venv/bin/python benchmarks/bench_clutter_candidates.py [--checkpoints runs/book/adapgrasp/checkpoint.pt ...]
        [--scenes 6] [--out results/bench_clutter_candidates.json]

Per checkpoint: the share of candidates whose centre lies on an object, and, for those, the angle
between the grasp's opening axis and the object's short axis (the short side of the min-area
rectangle of its mask pixels, `cv2.minAreaRect`) and the distance of the centre from the mask's
centroid (pixels). Scenes are `clutter.SCENE_SEED + i`, 10 objects, as Safety Table I renders them.
This is a diagnostic of why a detector's clutter grasps fail (the training scenes hold 1-5
objects, the tray 10), not a table of the papers.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from adapgrasp_lite.core import grasp as G
from adapgrasp_lite.experiments import detectors
from adapgrasp_lite.experiments.clutter_world import SCENE_SEED, ClutterWorld, WorldConfig
from adapgrasp_lite.training import results
from adapgrasp_lite.util import fileio


def judge(frame, pred: dict, k: int = 10) -> list[dict]:
    """The top-k candidates of `pred` on `frame`: on_object, angle_err_deg and centre_dist_px."""
    import cv2

    g, s = np.asarray(pred["grasps"]), np.asarray(pred["scores"])
    rows = []
    for j in np.argsort(-s)[:k]:
        x, y = int(round(g[j, 0])), int(round(g[j, 1]))
        row = {"score": float(s[j]), "on_object": False}
        inside = 0 <= y < frame.mask.shape[0] and 0 <= x < frame.mask.shape[1]
        oid = int(frame.mask[y, x]) if inside else 0
        ys, xs = np.nonzero(frame.mask == oid) if oid >= 1 else (np.zeros(0), np.zeros(0))
        if len(xs) >= 20:
            (_, _), (rw, rh), ang = cv2.minAreaRect(np.stack([xs, ys], 1).astype(np.float32))
            short = np.deg2rad(ang) + (0.0 if rw < rh else np.pi / 2)  # direction of the short side
            row.update(on_object=True, angle_err_deg=float(np.rad2deg(G.angle_diff(g[j, G.THETA], short))),
                       centre_dist_px=float(np.hypot(g[j, 0] - xs.mean(), g[j, 1] - ys.mean())))
        rows.append(row)
    return rows


def summary(rows: list[dict]) -> dict:
    on = [r for r in rows if r["on_object"]]
    ang = np.array([r["angle_err_deg"] for r in on])
    return {"candidates": len(rows), "on_object": len(on),
            "angle_err_deg_median": float(np.median(ang)) if len(on) else None,
            "angle_within_30deg": float((ang < 30).mean()) if len(on) else None,
            "centre_dist_px_median": float(np.median([r["centre_dist_px"] for r in on])) if on else None,
            "score_median": float(np.median([r["score"] for r in rows])) if rows else None}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoints", nargs="+", default=["runs/book/adapgrasp/checkpoint.pt"])
    ap.add_argument("--scenes", type=int, default=6)
    ap.add_argument("--out", default="results/bench_clutter_candidates.json")
    args = ap.parse_args(argv)
    if args.scenes < 1:
        print(f"error: --scenes must be >= 1, got {args.scenes}", file=sys.stderr)
        return 2
    for c in args.checkpoints:
        if not Path(c).is_file():
            print(f"error: --checkpoints {c} is not a file", file=sys.stderr)
            return 2
    started = time.time()
    dets = {c: detectors.checkpoint_detector(c) for c in args.checkpoints}
    rows = {c: [] for c in dets}
    for i in range(args.scenes):
        with ClutterWorld(SCENE_SEED + i, 10, WorldConfig()) as w:
            frame = w.render()
        for c, d in dets.items():
            rows[c] += judge(frame, d(frame.rgb, frame.depth))
    out = {"scenes": [SCENE_SEED + i for i in range(args.scenes)], "models": {c: summary(r) for c, r in rows.items()}}
    for c, s in out["models"].items():
        print(f"{c}: on an object {s['on_object']}/{s['candidates']}, angle error median {s['angle_err_deg_median']} deg, "
              f"centre distance median {s['centre_dist_px_median']} px, score median {s['score_median']}")
    cmd = "benchmarks/bench_clutter_candidates.py " + " ".join(sys.argv[1:] if argv is None else argv)
    out["provenance"] = results.provenance(cmd, "book", [], started=started)
    fileio.write_json(Path(args.out), out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
