"""Learning curves of training recipes on two CPU cores: val GP, recall, FW-MAE, top-1 against
images seen and CPU-seconds.

    .venv/bin/python benchmarks/bench_convergence.py [--variants cpu-b4 cpu-b8] [--epochs 20]
        [--data data/generated/book] [--jobs 2] [--runs runs/book/adapgrasp ...]
        [--out results/bench_convergence.json]

Each variant is a recipe: a model, its preset, config overrides and schedule overrides
(`VARIANTS`). The variants train side by side, one single-thread process each (`--jobs`), with
`train.train` and its per-epoch val evaluation; the curve of a variant is read from its
`log.jsonl`. `--runs` adds finished run folders (the shipped book runs) as curves without
training them. Every point: epoch, images seen, optimiser steps, CPU-seconds (the training
process's CPU time, `train.epoch_cpu_s`: other work on the machine does not inflate it; val
evaluation excluded), loss and the val metrics at score >= 0.5. The JSON carries a provenance
block (command, dataset, commit, date). The ratios that matter are between variants measured on
the same machine.

`--score-data DIR` scores every snapshot of each variant (and of `--runs`) threshold-free with
`evaluate.recipe_scores` on DIR's `--score-split` splits together (the search set: the val, test
and unseen splits of `adapgrasp data generate --images 1000 --seed 4242`, 300 images of a seed the
book does not use) and on `--train-images` of its own train split; `--score-only` scores runs
that an earlier call trained into `--work`.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from adapgrasp_lite.training import artifacts, results, train
from adapgrasp_lite.models import checkpoint, registry
from adapgrasp_lite.util import fileio

# the gated recipe's levers with the lr drop past the end: the base of round 3's arms
R3 = {"drop_at": 1.0, "cls_target": "iou", "enc_repeat": 3}

# name -> (model, preset, config overrides incl. schedule keys, what it tests)
VARIANTS = {
    "cpu-b4": ("adapgrasp", "cpu", {}, "the shipped recipe: cpu preset, batch 4, lr 4e-4, x0.1 at 75 %"),
    "cpu-b8": ("adapgrasp", "cpu", {"batch_size": 8}, "the first session's recipe: batch 8"),
    "cpu-b4-nodn": ("adapgrasp", "cpu", {"use_dn": False}, "no grasp noise queries (Table III arm)"),
    "cpu-b4-lr2e-4": ("adapgrasp", "cpu", {"lr": 2e-4}, "half the learning rate"),
    "cpu-b4-q50": ("adapgrasp", "cpu", {"num_queries": 50, "dn_number": 50}, "half the queries and DN queries"),
    "deform-8-16-32": ("adapgrasp", "cpu", {"feature_strides": [8, 16, 32], "attention": "deformable"},
                       "a stride-8 level with deformable attention (the paper's kind of encoder)"),
    "paper-schedule": ("adapgrasp", "cpu", {"lr": 1e-4, "lr_backbone": 1e-5, "batch_size": 16, "drop_at": 0.4},
                       "the paper's optimiser settings on the cpu model (from scratch)"),
    # the recipe levers (models.adapgrasp.config.LEVERS; issue 18), without the lr drop (drop_at 1.0) so that
    # a 30-epoch curve compares the levers and not the decay; "cpu-b4-nodrop" is their control
    "cpu-b4-nodrop": ("adapgrasp", "cpu", {"drop_at": 1.0}, "the shipped recipe without its lr drop (control)"),
    "qfl": ("adapgrasp", "cpu", {"drop_at": 1.0, "cls_target": "iou"},
            "IoU-quality class targets with the quality focal loss"),
    "o2m-enc3": ("adapgrasp", "cpu", {"drop_at": 1.0, "enc_repeat": 3},
                 "one-to-many encoder matching, ground truth x3"),
    "qfl-o2m-enc3": ("adapgrasp", "cpu", {"drop_at": 1.0, "cls_target": "iou", "enc_repeat": 3},
                     "both levers"),
    "qfl-o2m-enc5": ("adapgrasp", "cpu", {"drop_at": 1.0, "cls_target": "iou", "enc_repeat": 5},
                     "both levers, ground truth x5 for the encoder"),
    # round 3 (issue 26): the levers not yet measured, each against the gated recipe
    # (configs/adapgrasp-qfl-o2m-enc3.json) without its lr drop, "r3-control", run with 2 seeds
    "r3-control": ("adapgrasp", "cpu", {**R3}, "the gated recipe (QFL + one-to-many encoder), no lr drop (control)"),
    "r3-lr8e-4": ("adapgrasp", "cpu", {**R3, "lr": 8e-4}, "twice the learning rate"),
    "r3-lr2e-4": ("adapgrasp", "cpu", {**R3, "lr": 2e-4}, "half the learning rate"),
    "r3-clip1": ("adapgrasp", "cpu", {**R3, "clip": 1.0}, "gradient clipping at norm 1.0 instead of 0.1"),
    "r3-b8": ("adapgrasp", "cpu", {**R3, "batch_size": 8, "lr": 5.66e-4},
              "batch 8 with the lr scaled by sqrt(8/4)"),
    "r3-gaw4": ("adapgrasp", "cpu", {**R3, "gaw_head": "levels"}, "GAW as a 4-way classification over its levels"),
    "r3-ema": ("adapgrasp", "cpu", {**R3, "ema_decay": 0.999}, "weight EMA 0.999 with a ramp"),
    "r3-warmup": ("adapgrasp", "cpu", {**R3, "warmup_steps": 400}, "a 400-step linear lr warm-up"),
    "ggcnn": ("ggcnn", "cpu", {}, "GG-CNN-M"),
    "grcnn": ("grcnn", "cpu", {}, "GR-CNN-M"),
    "tfgrasp": ("tfgrasp", "cpu", {}, "TF-Grasp-M"),
}


def recipe(name: str) -> tuple[str, dict]:
    """(model, config dict) of a variant: the preset's config with the overrides applied."""
    model, preset, over, _ = VARIANTS[name]
    _, cfg = registry.resolve_config(model, preset)
    return model, {**cfg, **over, "preset": preset}


def _train_one(job):
    import torch

    torch.set_num_threads(1)
    name, data, out, epochs, seed, eval_every = job
    model, cfg = recipe(name)
    t = time.time()
    train.train(model, data, out, config=cfg, profile="book", epochs=epochs, seed=seed, progress=False,
                eval_every=eval_every)
    return name, time.time() - t


def score_run(run: Path, score_data: Path, splits, train_images: int, data: Path) -> list[dict]:
    """`evaluate.recipe_scores` of every snapshot of a run folder (checkpoint_epochNN.pt and the
    final checkpoint.pt) on the `splits` of `score_data` (together) and on the first
    `train_images` images of the run's own train split; each point also carries the CPU-seconds
    of training up to it."""
    import torch

    from adapgrasp_lite.data import datasets
    from adapgrasp_lite.training import evaluate

    cpu = {p["epoch"]: p["cpu_s"] for p in train.learning_curve(run)}
    cum, t = {}, 0.0
    for row in train.read_log(run):
        t += train.epoch_cpu_s(row)
        cum[row["epoch"]] = round(t, 1)
    files = sorted(run.glob("checkpoint_epoch*.pt")) + [run / "checkpoint.pt"]
    points, seen = [], set()
    for f in files:
        det = evaluate.load_detector(f)
        epoch = det.checkpoint_info["epoch"]
        if epoch in seen:
            continue
        seen.add(epoch)
        size = tuple(det.config["input_size"])
        ev = torch.utils.data.ConcatDataset([datasets.AdapGraspDataset(score_data, sp, input_size=size)
                                             for sp in splits])
        tr = torch.utils.data.Subset(datasets.AdapGraspDataset(data, "train", input_size=size),
                                     range(min(train_images, len(datasets.AdapGraspDataset(data, "train", input_size=size)))))
        points.append({"epoch": epoch, "cpu_s": cum.get(epoch, cpu.get(epoch)),
                       "eval": evaluate.recipe_scores(det, ev), "train": evaluate.recipe_scores(det, tr)})
        e = points[-1]["eval"]
        print(f"  {run.name} epoch {epoch}: GP@50%R {e['gp_at_recall50']}  F1 {e['best_f1']}  top-1 {e['top1']}  "
              f"rect {e['rect_correct']}  GAW|rect {e['gaw_given_rect']}  FW-MAE {e['fw_mae']}", flush=True)
    return points


def summarize_main(files, control: str, out: Path, argv) -> int:
    """`--summarize`: group the scored curves of `files` by variant (one seed each), judge every
    variant against `control` at equal CPU-seconds (`training.search`), print and write the table."""
    from adapgrasp_lite.training import search

    curves, sources = {}, {}
    for f in files:
        try:
            d = json.loads(Path(f).read_text())
        except (OSError, ValueError) as e:
            print(f"error: --summarize {f}: not a readable results file ({e})", file=sys.stderr)
            return 2
        for name, v in d.get("variants", {}).items():
            if not v.get("scores"):
                print(f"error: --summarize {f}: variant {name} has no scores (run it with --score-data)",
                      file=sys.stderr)
                return 2
            curves.setdefault(name, []).append(v["scores"])
            sources.setdefault(name, []).append({"file": str(f), "seeds": d.get("provenance", {}).get("seeds")})
    if control not in curves:
        print(f"error: --control {control} is in none of the --summarize files", file=sys.stderr)
        return 2
    rows = search.summarize(curves, control)
    md = search.markdown(rows)
    print(md)
    cmd = "benchmarks/bench_convergence.py " + " ".join(sys.argv[1:] if argv is None else argv)
    fileio.write_json(out, {"control": control, "rows": rows, "markdown": md, "sources": sources,
                            "provenance": results.provenance(cmd, "book", [], started=time.time())})
    print(f"wrote {out}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", nargs="*", default=["cpu-b4", "cpu-b8"], choices=sorted(VARIANTS))
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eval-every", type=int, default=1, help="val evaluation every N epochs (and at the end)")
    ap.add_argument("--data", default=None, help="dataset folder (default: the book profile's)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--runs", nargs="*", default=[], help="finished run folders to add as curves")
    ap.add_argument("--work", default=None, help="folder for the variants' runs (default: a temporary one)")
    ap.add_argument("--out", default="results/bench_convergence.json")
    ap.add_argument("--score-data", default=None,
                    help="score every snapshot (evaluate.recipe_scores) on this dataset folder's --score-split")
    ap.add_argument("--score-split", nargs="+", default=["val"], help="split(s) of --score-data, scored together")
    ap.add_argument("--train-images", type=int, default=100, help="train images scored beside it (underfitting)")
    ap.add_argument("--score-only", action="store_true",
                    help="train nothing: score the finished runs of --variants in --work, and --runs")
    ap.add_argument("--summarize", nargs="+", metavar="JSON", default=None,
                    help="train nothing: the table and verdicts (training.search) of these results files, "
                         "one seed per file and variant, against --control; written to --out")
    ap.add_argument("--control", default="r3-control", help="the control variant of --summarize")
    args = ap.parse_args(argv)
    if args.summarize:
        return summarize_main(args.summarize, args.control, Path(args.out), argv)
    if args.score_only and not (args.work and args.score_data):
        print("error: --score-only needs --work (the runs) and --score-data", file=sys.stderr)
        return 2
    if args.score_data and not Path(args.score_data).is_dir():
        print(f"error: --score-data {args.score_data} is not a dataset folder", file=sys.stderr)
        return 2
    out = Path(args.out)
    if out.exists() and not out.is_file():
        print(f"error: --out {out} is not a file", file=sys.stderr)
        return 2
    runs = [Path(r) for r in args.runs]
    for r in runs:
        if not (r / "checkpoint.pt").exists():
            print(f"error: --runs {r} holds no checkpoint.pt", file=sys.stderr)
            return 2
    data = Path(args.data) if args.data else artifacts.ensure_dataset("book", progress=False)
    if not data.is_dir():
        print(f"error: --data {data} is not a dataset folder", file=sys.stderr)
        return 2
    started = time.time()
    result = {"variants": {}, "runs": {}}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.work) if args.work else Path(tmp)
        jobs = [(n, data, work / n, args.epochs, args.seed, args.eval_every) for n in args.variants]
        if args.score_only:
            done = {n: sum(float(r.get("epoch_time_s", 0)) for r in train.read_log(work / n)) for n in args.variants}
        elif args.jobs > 1 and len(jobs) > 1:
            import multiprocessing as mp

            with mp.get_context("spawn").Pool(args.jobs, maxtasksperchild=1) as pool:
                done = dict(pool.imap_unordered(_train_one, jobs))
        else:
            done = dict(_train_one(j) for j in jobs)
        for n in args.variants:
            model, cfg = recipe(n)
            result["variants"][n] = {"model": model, "what": VARIANTS[n][3], "config": cfg, "epochs": args.epochs,
                                     "wall_s": round(done[n], 1), "curve": train.learning_curve(work / n)}
            last = result["variants"][n]["curve"][-1]
            print(f"{n:<16} {args.epochs} epochs {done[n]:7.0f} s  val GP {last['gp']}  recall {last['recall']}  "
                  f"FW-MAE {last['fw_mae']}  top-1 {last['top1']}")
            if args.score_data:
                result["variants"][n]["scores"] = score_run(work / n, Path(args.score_data), args.score_split,
                                                            args.train_images, data)
    for r in runs:
        result["runs"][str(r)] = {"settings": checkpoint.load_checkpoint(r / "checkpoint.pt")["settings"]["schedule"],
                                  "curve": train.learning_curve(r)}
        if args.score_data:
            result["runs"][str(r)]["scores"] = score_run(r, Path(args.score_data), args.score_split,
                                                         args.train_images, data)
    cmd = "benchmarks/bench_convergence.py " + " ".join(sys.argv[1:] if argv is None else argv)
    result["provenance"] = results.provenance(cmd, "book", [args.seed], data_dir=data, started=started)
    fileio.write_json(out, result)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
