"""The pixel-wise baselines GG-CNN-M, GR-CNN-M and TF-Grasp-M of the AdapGrasp paper.

`build(name, config)` returns a `PixelwiseDetector` (the detector contract of `train`);
`default_config(name)` is its CPU-sized configuration, including the optimiser settings the
training loop reads (`lr`, `batch_size`).

Choices shared by the three (stated in chapter 08):
- input 120 x 160 (the 640 x 480 image at 1/4, aspect kept, so that an epoch of the book dataset
  takes seconds on two CPU cores); maps at the input resolution, 1 map pixel = 4 image pixels;
- CPU-sized widths: GG-CNN keeps its original filters (32-16-8-8-16-32), GR-ConvNet runs with
  channel_size 8 (32 in the paper), TF-Grasp-M is a 2-layer, 64-dim encoder;
- quality trained on GAW (the "-M" variants), plus an FGW map beside the width map;
- width and FGW maps in units of `max_width` = 200 original pixels;
- decoding: Gaussian-filtered quality (sigma 1 map px = 4 image px; GR-ConvNet uses 2 px at its
  finer 224-px input), peaks at least
  `peak_min_distance` map px apart above `peak_threshold`, h = the mean jaw size of the training
  labels (the maps carry no h; GG-CNN's h = w / 2 with h_mode "ratio"), score = GAW = the
  filtered quality clipped to [0, 1] (raw, not snapped to the four levels).
- optimiser (read by `schedule.schedule_for` from the keys lr, batch_size, weight_decay, clip): Adam
  (AdamW without weight decay), no gradient clipping, batch 8, lr 1e-3 for GG-CNN and GR-ConvNet
  (their papers), 1e-4 for the transformer (the rate of AdapGraspNet's transformer: a transformer
  trained from scratch is unstable at 1e-3, and 1e-4 left it far from fitting in the book's
  schedule: 5e-4); the lr decay rule is the one AdapGraspNet uses
  (x0.1 after 40% of the epochs), so every model shares data, epochs and schedule shape.
- loss weighting "painted" (`detector.painted_losses`): the quality loss balanced between the
  ~1.25 % painted pixels and the rest, the other maps on painted pixels only. With the
  originals' mean over all pixels ("pixel", still available) the quality on painted pixels
  stayed at 0.04-0.16 against a target of 0.51 after the book's training; on a 40-image probe
  "painted" brings GR-CNN-M to 0.43 in 150 steps.
"""
from __future__ import annotations

import copy

from adapgrasp_lite.models.baselines import maps, nets
from adapgrasp_lite.models.baselines.detector import PixelwiseDetector
from adapgrasp_lite.models.baselines.maps import grasps_to_maps, maps_to_grasps, peak_local_max

NAMES = ("ggcnn", "grcnn", "tfgrasp")

_COMMON = {
    "input_size": [120, 160],
    "max_width": 200.0,
    "h_mode": "train_mean",
    "h_ratio": 0.5,
    "quality_sigma": 1.0,
    "angle_sigma": 1.0,
    "width_sigma": 1.0,
    "peak_min_distance": 2,
    "peak_threshold": 0.1,
    "max_peaks": 50,
    # outputs cropped/padded to the input size, never resized (nets.fit_to); a key of its own so
    # that runs of an earlier, resizing version are retrained rather than reused
    "output_fit": "crop",
    # the quality loss balanced between painted and unpainted pixels, the other maps on painted
    # pixels only (`detector.painted_losses`); "pixel" is the originals' mean over all pixels
    "loss_weighting": "painted",
    # schedule keys read by `schedule.schedule_for`: AdamW with no weight decay is Adam, no clipping
    "weight_decay": 0.0,
    "clip": 0.0,
}

_DEFAULTS = {
    "ggcnn": {"filters": [32, 16, 8, 8, 16, 32], "loss": "mse", "lr": 1e-3, "batch_size": 8},
    "grcnn": {"channels": 8, "n_res": 5, "loss": "smooth_l1", "lr": 1e-3, "batch_size": 8},
    "tfgrasp": {"channels": 8, "dim": 64, "depth": 2, "heads": 4, "patch": 2, "loss": "smooth_l1",
                "lr": 5e-4, "batch_size": 8},
}


def default_config(name: str) -> dict:
    """The CPU-sized default configuration of baseline `name` (a fresh dict)."""
    if name not in _DEFAULTS:
        raise ValueError(f"unknown baseline {name!r}; choose one of {', '.join(NAMES)}")
    return {"name": name, **copy.deepcopy(_COMMON), **copy.deepcopy(_DEFAULTS[name])}


def build(name: str, config: dict | None = None) -> PixelwiseDetector:
    """Build baseline `name`; keys missing from `config` take their defaults."""
    cfg = default_config(name)
    if config:
        cfg.update(copy.deepcopy(dict(config)))
    cfg["name"] = name
    if name == "ggcnn":
        net = nets.GGCNN(filters=cfg["filters"])
    elif name == "grcnn":
        net = nets.GRConvNet(channels=int(cfg["channels"]), n_res=int(cfg["n_res"]))
    else:
        net = nets.TFGrasp(channels=int(cfg["channels"]), dim=int(cfg["dim"]), depth=int(cfg["depth"]),
                           heads=int(cfg["heads"]), patch=int(cfg["patch"]))
    if name != "tfgrasp":
        nets.init_weights(net)
    return PixelwiseDetector(net, cfg)


__all__ = ["NAMES", "build", "default_config", "grasps_to_maps", "maps_to_grasps", "peak_local_max",
           "PixelwiseDetector", "maps", "nets"]
