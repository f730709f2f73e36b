"""Benchmark: training throughput and inference rate of the four Table I/II models side by side.

    .venv/bin/python benchmarks/bench_baselines.py                # 8 timed steps per model
    .venv/bin/python benchmarks/bench_baselines.py --steps 3      # a quick run

Every model gets the same images and labels (the first --batch training images of the smoke
dataset, generated if missing), each resized to the model's own input size: GG-CNN-M, GR-CNN-M and
TF-Grasp-M at `baselines.default_config` (120 x 160), AdapGraspNet at the `cpu` preset (240 x 320).

- training: images/s of `loss` + backward + an Adam step (the training loop's work without data
  loading), after one warm-up step;
- inference: images/s of `predict` (network and decoding: peak finding for the pixel-wise models,
  the top-k of the query scores for AdapGraspNet), in eval mode.

The models take turns in each of --repeats rounds and report their best round, so background load
on a shared machine hits all alike; ratios are against GG-CNN-M measured in the same run. Prints a
table and the CPU-hours each shipped book run took (its run.json); --out FILE also writes the
numbers as JSON (atomic, with provenance).
"""
from __future__ import annotations

import argparse
import os
import time

import torch

from adapgrasp_lite.training import artifacts, results, train
from adapgrasp_lite.data import datasets
from adapgrasp_lite.util import fileio
from adapgrasp_lite.models import registry
from adapgrasp_lite.experiments import reproduce


def batch_for(model_name: str, config: dict, data, n: int):
    """(images (n, 3, H, W), targets) at the model's input size from the first n training images."""
    ds = datasets.AdapGraspDataset(data, "train", input_size=tuple(config["input_size"]))
    items = [ds[i] for i in range(min(n, len(ds)))]
    return datasets.collate(items)


def time_model(det, images, targets, steps: int) -> tuple[float, float]:
    """(training images/s, inference images/s) of one round."""
    opt = torch.optim.Adam(det.parameters(), lr=1e-4)
    det.train()
    det.loss(images, targets)["loss"].backward()  # warm-up
    opt.zero_grad(set_to_none=True)
    t0 = time.perf_counter()
    for _ in range(steps):
        loss = det.loss(images, targets)["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    t_train = time.perf_counter() - t0
    det.eval()
    sizes = [tuple(int(v) for v in t["orig_size"]) for t in targets]
    det.predict(images, sizes)  # warm-up
    t0 = time.perf_counter()
    for _ in range(steps):
        det.predict(images, sizes, threshold=0.0)
    t_inf = time.perf_counter() - t0
    n = len(images) * steps
    return n / t_train, n / t_inf


def shipped_costs() -> dict:
    """run name -> the training cost a shipped book run recorded in its run.json (epochs, train_time_s,
    cpu_hours, threads, machine); runs without a run.json are left out."""
    import json

    out = {}
    for name in artifacts.run_names():
        f = artifacts.run_dir("", "book") / name / "run.json"
        if f.exists():
            r = json.loads(f.read_text())
            out[name] = {k: r[k] for k in ("epochs", "train_time_s", "cpu_hours", "threads", "machine")}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    started = time.time()
    data = artifacts.ensure_dataset("smoke", progress=False)
    models = {}
    for name in reproduce.TABLE_ORDER:
        _, cfg = registry.resolve_config(name, "cpu")
        torch.manual_seed(0)
        det = registry.build_detector(name, cfg)
        models[name] = (det, *batch_for(name, det.config, data, args.batch),
                        sum(p.numel() for p in det.parameters()))
    best = {m: [0.0, 0.0] for m in models}
    for _ in range(args.repeats):
        for m, (det, images, targets, _) in models.items():
            tr, inf = time_model(det, images, targets, args.steps)
            best[m] = [max(best[m][0], tr), max(best[m][1], inf)]
    ref = best["ggcnn"]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    print(f"torch threads {torch.get_num_threads()}, load average {load:.2f}, batch {args.batch}, "
          f"{args.steps} steps x best of {args.repeats}")
    print(f"{'model':<14}{'input':>12}{'weights':>11}{'train img/s':>13}{'x GG-CNN':>10}{'infer img/s':>13}{'x GG-CNN':>10}")
    rows = {}
    for m, (det, images, _, n) in models.items():
        tr, inf = best[m]
        print(f"{registry.DISPLAY[m]:<14}{str(list(images.shape[-2:])):>12}{n:>11,}{tr:>13.1f}{tr / ref[0]:>10.2f}"
              f"{inf:>13.1f}{inf / ref[1]:>10.2f}")
        rows[m] = {"input_size": list(images.shape[-2:]), "weights": n, "train_images_per_s": round(tr, 2),
                   "infer_images_per_s": round(inf, 2), "train_ratio_to_ggcnn": round(tr / ref[0], 3),
                   "infer_ratio_to_ggcnn": round(inf / ref[1], 3)}
    shipped = shipped_costs()
    if shipped:
        print(f"\nshipped book runs (run.json): {'run':<20}{'epochs':>7}{'train h':>9}{'CPU-h':>7}{'threads':>8}")
        for name, r in shipped.items():
            print(f"{'':<30}{name:<20}{r['epochs']:>7}{r['train_time_s'] / 3600:>9.2f}{r['cpu_hours']:>7.2f}"
                  f"{r['threads']:>8}")
    if args.out:
        cmd = "benchmarks/bench_baselines.py " + " ".join(f"--{k} {v}" for k, v in vars(args).items()
                                                           if v is not None and k != "out")
        fileio.write_json(args.out, {"models": rows, "shipped_runs": shipped, "threads": torch.get_num_threads(), "load_average": load,
                                     "batch": args.batch, "steps": args.steps, "repeats": args.repeats,
                                     "provenance": results.provenance(cmd, "smoke", 0, data_dir=data,
                                                                        started=started)})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
