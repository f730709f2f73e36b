"""Training and inference throughput of a detector at its preset size (default: AdapGraspNet `cpu`).

    .venv/bin/python benchmarks/bench_train.py [--model adapgrasp] [--config cpu] [--profile book]
                                               [--data DIR] [--steps 10] [--threads N]

Prints, measured in this run:
- training: images/s of `train`'s step (loss, backward, clip, AdamW) on batches of the profile's
  dataset (or random images with one grasp each when no dataset is given / generated), and the
  time per epoch it implies for the profile's train split; beside it the bare forward+backward
  of the same batches, so the ratio is the loop's own overhead (flips, targets, clipping, step);
- inference: images/s of `predict` at batch 1 and at the training batch size, and the ratio to
  the issue's target of 30 images/s on two cores.
"""
from __future__ import annotations

import argparse
import time

import torch

from adapgrasp_lite.training import artifacts, train
from adapgrasp_lite.core import profiles
from adapgrasp_lite.models import registry, schedule


def _batches(model_cfg, batch, steps, data):
    if data is not None:
        from adapgrasp_lite.data import datasets

        ds = train.TrainTargets(train._dataset(data, "train", model_cfg["input_size"], hflip=True, seed=0))
        ds.set_epoch(0)
        loader = torch.utils.data.DataLoader(ds, batch_size=batch, shuffle=True, collate_fn=datasets.collate,
                                             generator=torch.Generator().manual_seed(0))
        out = []
        for images, targets in loader:
            out.append((images, targets))
            if len(out) == steps:
                break
        return out, len(ds)
    h, w = model_cfg["input_size"]
    g = torch.Generator().manual_seed(0)
    out = []
    for _ in range(steps):
        images = torch.rand(batch, 3, h, w, generator=g)
        targets = [{"grasps": torch.tensor([[320.0, 240.0, 80.0, 30.0, 0.3, 50.0, 0.875]]),
                    "labels": torch.zeros(1, dtype=torch.int64), "orig_size": torch.tensor([480, 640]),
                    "image_id": str(i)} for i in range(batch)]
        out.append((images, targets))
    return out, None


def _time(fn, reps):
    fn()  # warm-up
    t0 = time.perf_counter()
    for _ in range(reps):
        fn()
    return (time.perf_counter() - t0) / reps


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="adapgrasp")
    ap.add_argument("--config", default="cpu")
    ap.add_argument("--profile", default="book")
    ap.add_argument("--data", default=None, help="dataset folder (default: the profile's, if generated)")
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--threads", type=int, default=None)
    a = ap.parse_args()
    if a.threads:
        torch.set_num_threads(a.threads)
    preset, cfg = registry.resolve_config(a.model, a.config)
    sched = schedule.schedule_for(a.model, preset, cfg)
    data = a.data
    if data is None and (artifacts.dataset_dir(a.profile) / "dataset.json").exists():
        data = artifacts.dataset_dir(a.profile)
    torch.manual_seed(0)
    det = registry.build_detector(a.model, cfg)
    batches, n_train = _batches(det.config, sched.batch_size, a.steps, data)
    opt = torch.optim.AdamW(train._param_groups(det, sched), lr=sched.lr, weight_decay=sched.weight_decay)
    print(f"{a.model} preset {preset}: {sum(p.numel() for p in det.parameters()) / 1e6:.2f} M parameters, "
          f"input {det.config['input_size']}, batch {sched.batch_size}, {torch.get_num_threads()} threads, "
          f"data: {data or 'random images'}")

    det.train()
    state = {"i": 0}

    def bare():
        images, targets = batches[state["i"] % len(batches)]
        state["i"] += 1
        det.zero_grad(set_to_none=True)
        det.loss(images, targets)["loss"].backward()

    def step():
        images, targets = batches[state["i"] % len(batches)]
        state["i"] += 1
        loss = det.loss(images, targets)["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(det.parameters(), sched.clip)
        opt.step()

    # interleaved rounds, best of each: the machine is shared, so a single timing is noisy
    t_bare, t_step = float("inf"), float("inf")
    for _ in range(3):
        t_bare = min(t_bare, _time(bare, len(batches)))
        t_step = min(t_step, _time(step, len(batches)))
    ips = sched.batch_size / t_step
    print(f"train  bare forward+backward {sched.batch_size / t_bare:7.2f} images/s")
    print(f"train  full step             {ips:7.2f} images/s  (loop overhead ratio {t_step / t_bare:.2f}x)")
    epochs = profiles.get(a.profile).epochs
    if n_train:
        print(f"epoch  {n_train} train images: {n_train / ips:6.1f} s per epoch, "
              f"{epochs} epochs ({a.profile}) ~ {epochs * n_train / ips / 60:.1f} min (plus validation)")

    det.eval()
    images = batches[0][0]
    sizes = [(480, 640)] * len(images)
    t1, tb = float("inf"), float("inf")
    with torch.no_grad():
        for _ in range(3):
            t1 = min(t1, _time(lambda: det.predict(images[:1], sizes[:1]), 10))
            tb = min(tb, _time(lambda: det.predict(images, sizes), 3))
    print(f"infer  batch 1                {1 / t1:7.2f} images/s  ({1 / t1 / 30:.2f}x the 30 images/s target)")
    print(f"infer  batch {len(images):<2}               {len(images) / tb:7.2f} images/s  "
          f"({len(images) / tb / 30:.2f}x the 30 images/s target)")


if __name__ == "__main__":
    main()
