"""What the inference rule costs: `predict` (float64 forward, rounded to float32) against a plain
float32 forward of the same model, measured in the same run.

    .venv/bin/python benchmarks/bench_inference.py [--models adapgrasp ggcnn grcnn tfgrasp] [--batch 4]
        [--threads 1] [--repeats 4] [--out results/bench_inference.json]

Random weights and images (throughput does not depend on them). For each model: images per
CPU-second of the float32 forward (the baseline), of `predict` (the rule, with its decoding), and
their ratio; best of `--repeats`. The ratio is what to quote: both are measured under the same
load, so it holds on a shared machine where the absolute rates do not.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

from adapgrasp_lite.models import registry


def best_rate(fn, images: int, repeats: int) -> float:
    """Images per CPU-second of this process, best of `repeats` (after one warm-up)."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        c = time.process_time()
        fn()
        best = min(best, time.process_time() - c)
    return images / max(best, 1e-9)


def measure(model: str, batch: int, repeats: int) -> dict:
    torch.manual_seed(0)
    _, cfg = registry.resolve_config(model, "cpu")
    det = registry.build_detector(model, cfg).eval()
    h, w = det.config["input_size"]
    x = torch.rand(batch, 3, h, w)
    sizes = [(480, 640)] * batch

    def plain():
        with torch.inference_mode():
            det(x)

    f32 = best_rate(plain, batch, repeats)
    rule = best_rate(lambda: det.predict(x, sizes), batch, repeats)
    return {"input": [h, w], "float32_images_per_cpu_s": round(f32, 2), "rule_images_per_cpu_s": round(rule, 2),
            "cost_ratio": round(f32 / rule, 2)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="*", default=["adapgrasp", "ggcnn", "grcnn", "tfgrasp"],
                    choices=["adapgrasp", "ggcnn", "grcnn", "tfgrasp"])
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--out", default=None, help="write the numbers as JSON here")
    args = ap.parse_args(argv)
    if args.batch < 1 or args.repeats < 1 or args.threads < 1:
        print("error: --batch, --repeats and --threads must be >= 1", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    out = {"batch": args.batch, "threads": args.threads, "repeats": args.repeats,
           "cpu_capability": torch.backends.cpu.get_cpu_capability(), "models": {}}
    print(f"{'model':<10}{'float32 img/CPU-s':>19}{'rule img/CPU-s':>16}{'cost (x)':>10}")
    for m in args.models:
        r = out["models"][m] = measure(m, args.batch, args.repeats)
        print(f"{m:<10}{r['float32_images_per_cpu_s']:19.1f}{r['rule_images_per_cpu_s']:16.1f}{r['cost_ratio']:10.2f}")
    if args.out:
        from adapgrasp_lite.util import fileio

        fileio.write_json(Path(args.out), out)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
