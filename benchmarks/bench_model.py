"""AdapGraspNet throughput on this machine: inference and training images/s of a preset.

    .venv/bin/python benchmarks/bench_model.py [--preset cpu] [--batch 8] [--threads 2]

Prints images/s of `predict` at the preset's input size, of the backbone alone (the
baseline measured in the same run, so a loaded machine shows up as both numbers
falling), their ratio, the same per CPU-second of this process (which a shared machine's
load affects much less; with --threads 1 it estimates one idle core), and training steps (loss + backward + AdamW step) in images/s
with ~30 grasps per image. The target for the cpu preset is >= 30 images/s inference
on two cores. Random weights and images: throughput does not depend on them.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from adapgrasp_lite.models.adapgrasp import AdapGraspNet, ModelConfig


def rate(fn, images: int, repeats: int) -> tuple[float, float]:
    """(images per wall-clock second, images per CPU-second of this process), medians over repeats.

    On a machine shared with other jobs the wall-clock rate falls with the load; the CPU-time
    rate does not (much), and with one thread it estimates the rate on one idle core.
    """
    fn()  # warm-up
    wall, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return images / float(np.median(wall)), images / float(np.median(cpu))


def fake_targets(batch, k, h0=480, w0=640, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(batch):
        g = np.stack([rng.uniform(50, w0 - 50, k), rng.uniform(50, h0 - 50, k), rng.uniform(30, 90, k),
                      rng.uniform(15, 30, k), rng.uniform(-1.5, 1.5, k), rng.uniform(10, 30, k),
                      rng.choice([0.125, 0.375, 0.625, 0.875], k)], 1)
        out.append({"grasps": torch.tensor(g, dtype=torch.float32), "labels": torch.tensor(rng.integers(0, 22, k)),
                    "orig_size": torch.tensor([h0, w0])})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--grasps", type=int, default=30, help="ground-truth grasps per image for the training step")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cfg = ModelConfig.preset(args.preset)
    h, w = cfg.input_size
    model = AdapGraspNet(cfg)
    images = torch.rand(args.batch, 3, h, w)
    sizes = [(480, 640)] * args.batch
    print(f"preset {args.preset}: input {h}x{w}, batch {args.batch}, {args.threads} threads, "
          f"{sum(p.numel() for p in model.parameters()) / 1e6:.2f} M parameters, "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    model.eval()
    with torch.inference_mode():
        base = rate(lambda: model.backbone(images), args.batch, args.repeats)
    infer = rate(lambda: model.predict(images, sizes), args.batch, args.repeats)
    print(f"{'':27}{'images/s':>10}{'per CPU-s':>11}")
    print(f"backbone only (baseline)   {base[0]:10.1f}{base[1]:11.1f}")
    print(f"predict (full model)       {infer[0]:10.1f}{infer[1]:11.1f}   = {infer[0] / base[0]:.2f} x backbone, "
          f"{infer[0] / 30.0:.2f} x the 30 images/s target (wall clock)")
    model.train()
    targets = fake_targets(args.batch, args.grasps)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=1e-4)

    def step():
        loss = model.loss(images, targets)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()

    train = rate(step, args.batch, max(2, args.repeats // 2))
    print(f"training step              {train[0]:10.1f}{train[1]:11.1f}   = {train[0] / infer[0]:.2f} x predict; "
          f"600 images / epoch = {600 / train[0]:.0f} s (wall clock)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
