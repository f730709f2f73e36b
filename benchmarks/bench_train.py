"""Where a training step of AdapGraspNet spends its time, and its images per core-second.

    .venv/bin/python benchmarks/bench_train.py [--config configs/adapgrasp-qfl-o2m-enc3.json]
        [--data DIR] [--steps 8] [--warmup 2] [--threads 1] [--batches 4,8,16]
        [--against REV [--rounds 3]] [--no-parts] [--infer]

Prints, measured in this run (default: the gated recipe, 1 thread, on the book dataset if it is
generated, else random images with one grasp each):

- per step of `train`'s loop at the schedule's batch size (loss, backward, clip, AdamW), the time
  of each part: backbone, input projection, encoder, query selection, DN query construction,
  decoder, heads; per loss part (final layer, auxiliary layers, encoder proposals, DN) the
  matching, the QFL rotated-IoU targets and the loss terms (class term, the L1 terms, the angle
  term, the rest); backward; the optimiser (zero_grad, clip, step). One row per step, then the
  median. The parts are timed from outside the library: forward hooks on the submodules
  (`backbone`, `encoder`, `decoder`, `criterion.matcher`) and wrappers around the module-level
  functions the forward and the loss call (`denoising.build_dn_queries`, `losses.matched_iou`,
  `losses.quality_focal_loss`, ...), all removed afterwards; their own overhead is a few
  microseconds a call;
- images per core-second of the full step at each of `--batches`: images per CPU-second of this
  process (`--clock cpu`, the default), or images per wall-second / threads (`--clock wall`);
- with `--against REV`: the same step at the first of `--batches`, with the library of git
  revision REV (exported by `git archive` into a temporary folder) against this working tree
  (or, with `--against A..B`, revision A against revision B: a shared tree holds other edits),
  in alternating subprocesses, `--rounds` times each; the ratio of the medians is the speed-up.
  The machine is shared, so only such interleaved ratios mean anything, never one absolute time;
- with `--infer`: images/s of `predict` at batch 1 and at the training batch size.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
GATED = ROOT / "configs" / "adapgrasp-qfl-o2m-enc3.json"

# Every time below is read from `clock`: the CPU time of this process by default (`--clock cpu`),
# which a machine loaded by other work inflates far less than wall time; `--clock wall` for wall time.
clock = time.process_time


def _setup(config, data, batch, steps, seed=0):
    """(detector, optimiser, schedule, batches, data description) for `steps` batches of `batch`."""
    from adapgrasp_lite.training import artifacts, train
    from adapgrasp_lite.models import registry, schedule

    preset, cfg = registry.resolve_config("adapgrasp", config)
    sched = schedule.schedule_for("adapgrasp", preset, cfg)
    if data is None and (artifacts.dataset_dir("book") / "dataset.json").exists():
        data = artifacts.dataset_dir("book")
    torch.manual_seed(seed)
    det = registry.build_detector("adapgrasp", cfg)
    batches = _batches(det.config, batch, steps, data)
    opt = torch.optim.AdamW(train._param_groups(det, sched), lr=sched.lr, weight_decay=sched.weight_decay)
    det.train()
    return det, opt, sched, batches, str(data or "random images")


def _batches(model_cfg, batch, steps, data):
    """`steps` (images, targets) batches of `batch` from the train split of `data` (seeded
    shuffle and flips, as `train` draws them), or random images with one grasp each."""
    from adapgrasp_lite.training import train

    if data is not None:
        from adapgrasp_lite.data import datasets

        ds = train.TrainTargets(train._dataset(data, "train", model_cfg["input_size"], hflip=True, seed=0))
        ds.set_epoch(0)
        loader = torch.utils.data.DataLoader(ds, batch_size=batch, shuffle=True, collate_fn=datasets.collate,
                                             generator=torch.Generator().manual_seed(0))
        out = []
        while len(out) < steps:
            for images, targets in loader:
                out.append((images, targets))
                if len(out) == steps:
                    break
        return out
    h, w = model_cfg["input_size"]
    g = torch.Generator().manual_seed(0)
    return [(torch.rand(batch, 3, h, w, generator=g),
             [{"grasps": torch.tensor([[320.0, 240.0, 80.0, 30.0, 0.3, 50.0, 0.875]]),
               "labels": torch.zeros(1, dtype=torch.int64), "orig_size": torch.tensor([480, 640]),
               "image_id": str(i)} for i in range(batch)]) for _ in range(steps)]


def _step(det, opt, sched, images, targets):
    """One optimiser step as `train._epochs` takes it; returns the loss."""
    loss = det.loss(images, targets)["loss"]
    opt.zero_grad(set_to_none=True)
    loss.backward()
    if sched.clip > 0:
        torch.nn.utils.clip_grad_norm_(det.parameters(), sched.clip)
    opt.step()
    return float(loss.detach())


# ------------------------------------------------------------------------------ per-part timing
class PartTimer:
    """Context manager that times the parts of `det.loss` from outside (see the module docstring).

    `times` maps a part name to the seconds spent in it during the current step; `reset()`
    starts a new step. Nested parts are exclusive where it matters: the loss terms exclude the
    IoU targets, "loss other" is the criterion less matching, IoU targets and terms.
    """

    FORWARD = ("backbone", "input proj", "encoder", "query selection", "dn queries", "decoder", "heads")

    def __init__(self, det):
        self.det, self.times, self._undo = det, defaultdict(float), []
        self._marks, self._part, self._in_part = {}, "query", False

    def reset(self):
        self.times = defaultdict(float)

    # ---- helpers
    def _hook(self, module, name):
        def pre(mod, args, kwargs=None):
            self._marks[name] = clock()

        def post(mod, args, out, kwargs=None):
            t = clock()
            self._marks[name + ".end"] = t
            self.times[name if name != "matcher" else f"{self._part}: matching"] += t - self._marks[name]

        h1, h2 = module.register_forward_pre_hook(pre), module.register_forward_hook(post)
        self._undo += [h1.remove, h2.remove]

    def _wrap(self, owner, attr, label):
        """Replace owner.attr by a timed call; nested timed calls are exclusive (a wrapped call
        inside another counts for itself only)."""
        orig = getattr(owner, attr)

        def wrapped(*a, **k):
            self._stack.append(0.0)
            t0 = clock()
            try:
                return orig(*a, **k)
            finally:
                dt = clock() - t0
                children = self._stack.pop()
                name = label(self._part) if callable(label) else label
                self.times[name] += dt - children
                if self._stack:
                    self._stack[-1] += dt

        setattr(owner, attr, wrapped)
        self._undo.append(lambda: setattr(owner, attr, orig))

    def __enter__(self):
        from adapgrasp_lite.models import denoising, losses

        det = self.det
        self._stack = []
        for mod, name in ((det.backbone, "backbone"), (det.encoder, "encoder"), (det.decoder, "decoder"),
                          (det.criterion.matcher, "matcher")):
            self._hook(mod, name)
        self._wrap(denoising, "build_dn_queries", "dn queries")
        # inside a loss part, or once for every part (`SetCriterion.part_qualities`)
        self._wrap(losses, "matched_iou", lambda p: f"{p}: IoU targets" if self._in_part else "all parts: IoU targets")
        for fn, term in (("quality_focal_loss", "cls"), ("sigmoid_focal_loss", "cls"), ("l1", "L1"),
                         ("angle_loss", "angle")):
            if hasattr(losses, fn):
                self._wrap(losses, fn, lambda p, term=term: f"{p}: term {term}")
        # the forward: total time, from which the gaps between hooks give the unhooked parts
        fwd = det.forward

        def forward(*a, **k):
            m = self._marks
            m.clear()
            t0 = clock()
            self.times["dn queries"] += 0.0
            dn0 = self.times["dn queries"]
            out = fwd(*a, **k)
            t1 = clock()
            self.times["input proj"] += m["encoder"] - m["backbone.end"]
            self.times["query selection"] += m["decoder"] - m["encoder.end"] - (self.times["dn queries"] - dn0)
            self.times["heads"] += t1 - m["decoder.end"]
            self.times["forward other"] += m["backbone"] - t0
            return out

        det.forward = forward
        self._undo.append(lambda: delattr(det, "forward"))
        crit = det.criterion
        crit_fwd, part = crit.forward, crit.part

        def criterion(outputs, targets):
            self._outputs = outputs
            self._part = "query"
            t0 = clock()
            res = crit_fwd(outputs, targets)
            total = clock() - t0
            self.times["loss other"] += total - self._loss_inner()
            return res

        def timed_part(logits, grasps, *a, **k):
            o = self._outputs
            if logits is o["logits"]:
                self._part = "query"
            elif any(logits is layer["logits"] for layer in o.get("aux", [])):
                self._part = "aux"
            elif o.get("enc") is not None and logits is o["enc"]["logits"]:
                self._part = "enc"
            else:
                self._part = "dn"
            self._in_part = True
            try:
                return part(logits, grasps, *a, **k)
            finally:
                self._in_part = False

        crit.forward, crit.part = criterion, timed_part
        self._undo += [lambda: delattr(crit, "forward"), lambda: delattr(crit, "part")]
        # the matcher is called before `part` for query / aux / enc: name it by what comes next
        mf = crit.matcher.forward

        def matcher(logits, *a, **k):
            o = self._outputs
            self._part = ("query" if logits is o["logits"] else "enc"
                          if o.get("enc") is not None and logits is o["enc"]["logits"] else "aux")
            return mf(logits, *a, **k)

        crit.matcher.forward = matcher
        self._undo.append(lambda: delattr(crit.matcher, "forward"))
        return self

    def _loss_inner(self):
        return sum(v for k, v in self.times.items() if ": " in k)

    def __exit__(self, *exc):
        for undo in reversed(self._undo):
            undo()
        self._undo = []


def parts(config, data, batch, steps, warmup, threads):
    """Per-part times of `steps` steps after `warmup`: (rows of {part: seconds}, step losses)."""
    det, opt, sched, batches, what = _setup(config, data, batch, warmup + steps)
    rows, losses = [], []
    with PartTimer(det) as pt:
        for i, (images, targets) in enumerate(batches):
            pt.reset()
            t0 = clock()
            loss = det.loss(images, targets)["loss"]
            t1 = clock()
            opt.zero_grad(set_to_none=True)
            t2 = clock()
            loss.backward()
            t3 = clock()
            if sched.clip > 0:
                torch.nn.utils.clip_grad_norm_(det.parameters(), sched.clip)
            opt.step()
            t4 = clock()
            r = dict(pt.times)
            r["forward + loss"] = t1 - t0
            r["backward"] = t3 - t2
            r["optimiser (zero_grad, clip, step)"] = (t2 - t1) + (t4 - t3)
            r["step"] = t4 - t0
            losses.append(float(loss.detach()))
            if i >= warmup:
                rows.append(r)
    return rows, losses, what


def _print_parts(rows, batch, threads, what, config):
    keys = (["backbone", "input proj", "encoder", "query selection", "dn queries", "decoder", "heads",
             "forward other"]
            + sorted({k for r in rows for k in r if ": " in k},
                     key=lambda k: (["query", "aux", "enc", "dn", "all parts"].index(k.split(":")[0]), k))
            + ["loss other", "forward + loss", "backward", "optimiser (zero_grad, clip, step)", "step"])
    print(f"\nper-part time of a step, ms ({Path(str(config)).name}, batch {batch}, {threads} thread(s), "
          f"data: {what}); one column per step, then the median and its share of the step")
    med = {k: statistics.median(r.get(k, 0.0) for r in rows) for k in keys}
    head = " ".join(f"{'s' + str(i + 1):>6}" for i in range(len(rows)))
    print(f"{'part':<36} {head} {'median':>8} {'share':>6}")
    for k in keys:
        vals = " ".join(f"{1e3 * r.get(k, 0.0):6.1f}" for r in rows)
        print(f"{k:<36} {vals} {1e3 * med[k]:8.1f} {100 * med[k] / med['step']:5.1f}%")
    for group in ("query", "aux", "enc", "dn", "all parts"):
        tot = sum(med[k] for k in keys if k.startswith(group + ":"))
        print(f"  loss part {group:<6} (matching + IoU targets + terms) {1e3 * tot:7.1f} ms")


# ------------------------------------------------------------------------------ throughput
def throughput(config, data, batch, steps, warmup):
    """Seconds per step (median of `steps` after `warmup`) of the full step at `batch`."""
    det, opt, sched, batches, _ = _setup(config, data, batch, warmup + steps)
    times, losses = [], []
    for i, (images, targets) in enumerate(batches):
        t0 = clock()
        losses.append(_step(det, opt, sched, images, targets))
        if i >= warmup:
            times.append(clock() - t0)
    return statistics.median(times), times, losses


def _per_core_s(batch, seconds, threads):
    """Images per core-second of a step of `batch` that took `seconds` by `clock`."""
    return batch / seconds if clock is time.process_time else batch / seconds / threads


def _export(rev, dest):
    """The `src` tree of git revision `rev` under `dest` (a temporary folder)."""
    arch = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "src"], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=arch, check=True)
    return Path(dest) / "src"


def against(rev, config, data, batch, steps, warmup, threads, rounds):
    """Interleaved subprocess timings at `batch` of revision `rev` against this working tree, or,
    with `rev` = "A..B", of revision A against revision B."""
    clock_name = "cpu" if clock is time.process_time else "wall"
    with tempfile.TemporaryDirectory(prefix="bench_train_") as tmp:
        if ".." in rev:   # two committed revisions, free of anyone's uncommitted edits
            a, b = rev.split("..", 1)
            (Path(tmp) / "a").mkdir(), (Path(tmp) / "b").mkdir()
            trees = {f"{a} (before)": _export(a, Path(tmp) / "a"), f"{b} (after)": _export(b, Path(tmp) / "b")}
        else:
            trees = {f"{rev} (before)": _export(rev, tmp), "working tree (after)": ROOT / "src"}
        res = {k: [] for k in trees}
        losses = {}
        for r in range(rounds):
            for name, src in (trees.items() if r % 2 == 0 else reversed(list(trees.items()))):
                env = {**os.environ, "PYTHONPATH": str(src), "OMP_NUM_THREADS": str(threads)}
                cmd = [sys.executable, __file__, "--_throughput", "--clock", clock_name, "--config", str(config),
                       "--batches", str(batch),
                       "--steps", str(steps), "--warmup", str(warmup), "--threads", str(threads)]
                if data:
                    cmd += ["--data", str(data)]
                out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True, cwd=tmp).stdout
                d = json.loads(out.strip().splitlines()[-1])
                if not Path(d["library"]).resolve().is_relative_to(Path(src).resolve()):
                    raise RuntimeError(f"{name}: the subprocess imported {d['library']}, not the library under {src}")
                res[name].append(d["median_s"])
                losses[name] = d["losses"]
                print(f"  round {r + 1} {name:<28} {1e3 * d['median_s']:8.1f} ms/step", flush=True)
    (before, tb), (after, ta) = res.items()
    mb, ma = statistics.median(tb), statistics.median(ta)
    print(f"\nbatch {batch}, {threads} thread(s), median of {rounds} interleaved rounds x {steps} steps:")
    print(f"  {before:<28} {_per_core_s(batch, mb, threads):7.2f} images per core-second")
    print(f"  {after:<28} {_per_core_s(batch, ma, threads):7.2f} images per core-second")
    print(f"  speed-up {mb / ma:.2f}x")
    lb, la = losses[before], losses[after]
    rel = max(abs(a - b) / max(abs(b), 1e-12) for a, b in zip(la, lb))
    print(f"  step losses of the {len(lb)} steps: largest relative difference {rel:.2e}")


def infer(config, data):
    det, _, sched, batches, _ = _setup(config, data, 4, 1)
    det.eval()
    images = batches[0][0]
    sizes = [(480, 640)] * len(images)
    with torch.no_grad():
        for n, reps in ((1, 10), (len(images), 3)):
            det.predict(images[:n], sizes[:n])
            t0 = clock()
            for _ in range(reps):
                det.predict(images[:n], sizes[:n])
            t = (clock() - t0) / reps
            print(f"infer  batch {n:<2} {n / t:7.2f} images/s")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(GATED), help="AdapGraspNet preset or config JSON (default: the gated recipe)")
    ap.add_argument("--data", default=None, help="dataset folder (default: the book's, if generated)")
    ap.add_argument("--steps", type=int, default=8, help="timed steps (after --warmup)")
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--batches", default="4,8,16", help="batch sizes of the throughput (comma-separated)")
    ap.add_argument("--against", default=None, metavar="REV",
                    help="time git revision REV against this tree, or A..B: revision A against B")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--no-parts", action="store_true", help="skip the per-part table")
    ap.add_argument("--infer", action="store_true")
    ap.add_argument("--clock", choices=("cpu", "wall"), default="cpu",
                    help="time by this process's CPU time (default) or by wall time")
    ap.add_argument("--_throughput", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    global clock
    clock = time.process_time if a.clock == "cpu" else time.perf_counter
    torch.set_num_threads(a.threads)
    batches = [int(b) for b in a.batches.split(",")]
    if a._throughput:   # the subprocess of --against: one JSON line
        med, times, losses = throughput(a.config, a.data, batches[0], a.steps, a.warmup)
        import adapgrasp_lite

        print(json.dumps({"median_s": med, "times": times, "losses": losses, "library": adapgrasp_lite.__file__}))
        return
    if a.against:
        against(a.against, a.config, a.data, batches[0], a.steps, a.warmup, a.threads, a.rounds)
        return
    if not a.no_parts:
        rows, _, what = parts(a.config, a.data, batches[0], a.steps, a.warmup, a.threads)
        _print_parts(rows, batches[0], a.threads, what, a.config)
    print(f"\nimages per core-second of the full step ({a.threads} thread(s), median of {a.steps} steps "
          f"after {a.warmup}):")
    for b in batches:
        med, _, _ = throughput(a.config, a.data, b, a.steps, a.warmup)
        print(f"  batch {b:>2}: {1e3 * med:8.1f} ms/step  {_per_core_s(b, med, a.threads):6.2f} images per core-second",
              flush=True)
    if a.infer:
        infer(a.config, a.data)


if __name__ == "__main__":
    main()
