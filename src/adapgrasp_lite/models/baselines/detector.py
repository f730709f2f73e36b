"""`PixelwiseDetector`: a pixel-wise network behind the detector contract of `train`.

The contract (CONTRIBUTING.md, shared with `model.AdapGraspNet`): `config` (a JSON-able dict that
rebuilds the model), `loss(images, targets) -> dict` and `predict(images, orig_sizes, threshold,
topk) -> list[dict]` with grasps in original-image pixels.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from adapgrasp_lite.models.baselines import maps as M
from adapgrasp_lite.models.baselines import nets
from adapgrasp_lite.models import numerics

LOSSES = {"mse": F.mse_loss, "smooth_l1": F.smooth_l1_loss}


WEIGHTINGS = ("pixel", "painted")


def painted_losses(pred: torch.Tensor, target: torch.Tensor, fn) -> dict:
    """The "painted" loss weighting: pred, target (B, 5, H, W) in `maps.MAP_NAMES` order.

    The GG-CNN lineage averages every map's loss over all pixels ("pixel"). On AdapGrasp-Sim at
    120 x 160 only ~1.25 % of the pixels are painted, so that mean is ~99 % background: the
    quality map learns "0 everywhere" first and its painted pixels stay at 0.04-0.16 against a
    target of 0.51 (chapter 08). Here the quality loss is half the mean over the painted pixels
    (target > 0; every GAW level is > 0) and half the mean over the rest, and the angle, width
    and FGW maps, which mean nothing where no grasp is painted, are averaged over the painted
    pixels only (0 for a batch with none). Returns {loss_<map>: scalar}.
    """
    painted = target[:, 0] > 0                                   # (B, H, W)
    n_pos = painted.sum()

    def masked_mean(j, mask):
        n = mask.sum()
        if int(n) == 0:
            return pred[:, j].sum() * 0.0  # keeps the graph (DistributedDataParallel)
        return fn(pred[:, j][mask], target[:, j][mask], reduction="sum") / n

    out = {"loss_quality": 0.5 * masked_mean(0, painted) + 0.5 * masked_mean(0, ~painted)}
    for j, k in enumerate(M.MAP_NAMES[1:], start=1):
        out[f"loss_{k}"] = masked_mean(j, painted) if int(n_pos) else pred[:, j].sum() * 0.0
    return out


class PixelwiseDetector(nn.Module):
    """Wraps `net` (images (B, 3, H, W) -> maps (B, 5, H, W)) with label conversion and decoding.

    config keys used here: input_size [H, W], loss ("mse" | "smooth_l1"), loss_weighting
    ("pixel": every pixel alike, the originals; "painted": see `painted_losses`), max_width (pixels of
    the original image that map to 1.0 in the width/FGW maps), h_mode, h_ratio, quality_sigma,
    angle_sigma, width_sigma, peak_min_distance (map pixels), peak_threshold, max_peaks.

    The maps carry no jaw size h. With h_mode "train_mean" (the default) a predicted grasp gets
    the mean h of the training labels, counted in two buffers while training (like BatchNorm's
    running statistics, saved with the weights); before any training, and with h_mode "ratio",
    h = h_ratio * w (GG-CNN's h = w / 2).
    """

    def __init__(self, net: nn.Module, config: dict):
        super().__init__()
        if config.get("loss") not in LOSSES:
            raise ValueError(f"config['loss'] must be one of {sorted(LOSSES)}, got {config.get('loss')!r}")
        if config.get("loss_weighting", "pixel") not in WEIGHTINGS:
            raise ValueError(f"config['loss_weighting'] must be one of {list(WEIGHTINGS)}, "
                             f"got {config.get('loss_weighting')!r}")
        if config.get("h_mode", "train_mean") not in ("train_mean", "ratio"):
            raise ValueError(f"config['h_mode'] must be 'train_mean' or 'ratio', got {config.get('h_mode')!r}")
        self.net = net
        self.config = dict(config)
        self.register_buffer("h_sum", torch.zeros((), dtype=torch.float64))
        self.register_buffer("h_count", torch.zeros((), dtype=torch.float64))

    def jaw_size(self):
        """The h given to predicted grasps: the training labels' mean h (pixels), or None for h_ratio * w."""
        if self.config.get("h_mode", "train_mean") == "ratio" or float(self.h_count) == 0:
            return None
        return float(self.h_sum / self.h_count)

    @property
    def input_size(self):
        return tuple(int(s) for s in self.config["input_size"])

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """images (B, 3, H, W) in [0, 1] -> raw maps (B, 5, H, W) in `maps.MAP_NAMES` order."""
        if images.ndim != 4 or images.shape[1] != 3:
            raise ValueError(f"images must have shape (B, 3, H, W), got {tuple(images.shape)}")
        return self.net(images)

    def target_maps(self, targets, out_size) -> torch.Tensor:
        """Dataset targets -> training maps (B, 5, H, W) float32 (the GG-CNN label conversion)."""
        out = []
        for i, t in enumerate(targets):
            try:
                g = t["grasps"].detach().cpu().numpy() if torch.is_tensor(t["grasps"]) else np.asarray(t["grasps"])
                orig = [int(s) for s in (t["orig_size"].tolist() if torch.is_tensor(t["orig_size"]) else t["orig_size"])]
                m = M.grasps_to_maps(g, out_size, orig, max_width=float(self.config["max_width"]))
            except (KeyError, ValueError) as e:
                raise ValueError(f"target {i} ({t.get('image_id', '?')}): {e}") from e
            out.append(np.stack([m[k] for k in M.MAP_NAMES]))
        return torch.from_numpy(np.stack(out))

    def loss(self, images: torch.Tensor, targets) -> dict:
        """The per-map regression losses (MSE for GG-CNN, smooth L1 for GR-ConvNet / TF-Grasp) and their sum."""
        if len(targets) != len(images):
            raise ValueError(f"{len(images)} images but {len(targets)} targets")
        pred = self(images)
        target = self.target_maps(targets, pred.shape[-2:]).to(pred.device, pred.dtype)
        if self.training:
            with torch.no_grad():
                for t in targets:
                    self.h_sum += t["grasps"][:, 3].double().sum().to(self.h_sum.device)
                    self.h_count += float(len(t["grasps"]))
        fn = LOSSES[self.config["loss"]]
        if self.config.get("loss_weighting", "pixel") == "pixel":
            parts = {f"loss_{k}": fn(pred[:, j], target[:, j]) for j, k in enumerate(M.MAP_NAMES)}
        else:
            parts = painted_losses(pred, target, fn)
        parts["loss"] = sum(parts.values())
        return parts

    @torch.no_grad()
    def map_statistics(self, images: torch.Tensor, targets) -> dict:
        """How well the predicted quality map fits its target on a batch (a diagnostic, eval mode).

        Returns plain floats: painted_fraction (share of pixels some grasp paints), target_quality
        and predicted_quality (means over the painted pixels), predicted_background (mean over the
        rest), predicted_max (mean over images of the highest predicted quality).
        """
        was_training = self.training
        self.eval()
        try:
            q = self(images)[:, 0]
        finally:
            self.train(was_training)
        t = self.target_maps(targets, q.shape[-2:])[:, 0].to(q.device)
        painted = t > 0
        mean = lambda v: float(v.mean()) if v.numel() else float("nan")
        return {"painted_fraction": float(painted.float().mean()), "target_quality": mean(t[painted]),
                "predicted_quality": mean(q[painted]), "predicted_background": mean(q[~painted]),
                "predicted_max": float(q.amax(dim=(1, 2)).mean())}

    @torch.no_grad()
    def predict(self, images: torch.Tensor, orig_sizes, threshold: float = 0.0, topk: int | None = None) -> list:
        """Decode each image's maps into grasps in original pixels, scores descending, labels -1."""
        maps = numerics.portable_forward(self, images).cpu().numpy()  # the inference rule: float64, rounded
        c = self.config
        h_px = self.jaw_size()
        out = []
        for b in range(len(maps)):
            orig = [int(s) for s in (orig_sizes[b].tolist() if torch.is_tensor(orig_sizes[b]) else orig_sizes[b])]
            g, s = M.maps_to_grasps({k: maps[b, j] for j, k in enumerate(M.MAP_NAMES)}, orig,
                                    max_width=float(c["max_width"]), h_ratio=float(c["h_ratio"]),
                                    quality_sigma=float(c["quality_sigma"]), angle_sigma=float(c["angle_sigma"]),
                                    width_sigma=float(c["width_sigma"]), min_distance=int(c["peak_min_distance"]),
                                    threshold=float(c["peak_threshold"]), num_peaks=int(c["max_peaks"]))
            if h_px is not None:
                g[:, 3] = h_px
            keep = s >= threshold
            g, s = g[keep], s[keep]
            if topk is not None:
                g, s = g[:topk], s[:topk]
            out.append({"grasps": g.astype(np.float64), "scores": s.astype(np.float64),
                        "labels": np.full(len(g), -1, dtype=np.int64)})
        return out
