"""A test-only detector that satisfies the detector contract of `adapgrasp_lite.training.train`.

It is small (a few thousand weights), has a `backbone.` part (two lr groups), BatchNorm buffers,
and draws random numbers inside `loss` (as the grasp noise queries do), so that the resume and
seed tests exercise every piece of state a real detector has.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

from adapgrasp_lite.core import grasp


class TinyDetector(nn.Module):
    """images (B, 3, H, W) -> Q normalised grasps [cx, cy, w, h, fgw, angle, gaw] and a logit each."""

    def __init__(self, config: dict):
        super().__init__()
        self.config = {"input_size": [32, 48], "queries": 4, **config}
        q = int(self.config["queries"])
        self.backbone = nn.Sequential(nn.Conv2d(3, 8, 3, 2, 1), nn.BatchNorm2d(8), nn.ReLU(),
                                      nn.Conv2d(8, 8, 3, 2, 1), nn.ReLU(), nn.AdaptiveAvgPool2d(1), nn.Flatten())
        self.head = nn.Linear(8, q * 8)

    def forward(self, images):
        out = self.head(self.backbone(images)).view(images.shape[0], -1, 8)
        return out[..., :7].sigmoid(), out[..., 7]

    def loss(self, images, targets):
        boxes, logits = self(images)
        l1, cls = [], []
        for b, t in enumerate(targets):
            h0, w0 = [int(v) for v in t["orig_size"]]
            g = t["grasps"].detach().cpu().numpy()
            want = torch.zeros(logits.shape[1])
            if len(g):
                n = torch.as_tensor(grasp.to_normalized(g, w0, h0), dtype=boxes.dtype)
                k = min(len(n), boxes.shape[1])
                # noised targets: torch's RNG is used inside the loss, as DN does
                noisy = (n[:k] + 0.01 * torch.randn_like(n[:k])).clamp(0, 1)
                l1.append((boxes[b, :k] - noisy).abs().mean())
                want[:k] = 1
            cls.append(nn.functional.binary_cross_entropy_with_logits(logits[b], want))
        loss_l1 = torch.stack(l1).mean() if l1 else boxes.sum() * 0
        loss_cls = torch.stack(cls).mean()
        return {"loss": loss_l1 * 5 + loss_cls, "loss_l1": loss_l1, "loss_cls": loss_cls}

    @torch.no_grad()
    def predict(self, images, orig_sizes, threshold: float = 0.0, topk=None):
        boxes, logits = self(images)
        out = []
        for b, (h0, w0) in enumerate(orig_sizes):
            s = logits[b].sigmoid().double().numpy()
            g = grasp.from_normalized(boxes[b].double().numpy(), w0, h0)
            g[:, grasp.FGW] = np.minimum(g[:, grasp.FGW], g[:, grasp.W])
            order = np.argsort(-s, kind="stable")
            keep = order[s[order] >= threshold]
            if topk is not None:
                keep = keep[:topk]
            out.append({"grasps": g[keep], "scores": s[keep], "labels": np.full(len(keep), -1, dtype=np.int64)})
        return out


def build(config: dict) -> TinyDetector:
    return TinyDetector(config)


# ---- a tiny dataset in the official layout ---------------------------------------------------

def write_dataset(root, counts=None, size=(48, 64), seed=0):
    """Write a tiny AdapGraspDataset-layout folder: a bright bar on a dark table per image and one
    to three grasps across it, category "0". counts: {split: images}. Returns root."""
    import json
    from pathlib import Path

    import cv2

    root = Path(root)
    counts = counts or {"train": 6, "val": 2, "test": 2}
    rng = np.random.default_rng(seed)
    h0, w0 = size
    for split, n in counts.items():
        (root / f"{split}_img").mkdir(parents=True, exist_ok=True)
        (root / f"{split}_label").mkdir(parents=True, exist_ok=True)
        for i in range(n):
            img = np.full((h0, w0, 3), 40, np.uint8)
            cx, cy = rng.uniform(16, w0 - 16), rng.uniform(12, h0 - 12)
            cv2.rectangle(img, (int(cx - 12), int(cy - 4)), (int(cx + 12), int(cy + 4)), (220, 180, 60), -1)
            rows = [[cx + dx, cy, 14.0, 9.0, 6.0, 90.0, int(rng.integers(1, 5))]
                    for dx in rng.choice([-6.0, 0.0, 6.0], size=int(rng.integers(1, 4)), replace=False)]
            cv2.imwrite(str(root / f"{split}_img" / f"{i:04d}.png"), img)
            (root / f"{split}_label" / f"{i:04d}.json").write_text(json.dumps({"0": rows}))
    return root
