"""Detectors as the safety experiments call them: (rgb, depth) -> prediction dict.

`checkpoint_detector(path)` wraps a trained checkpoint (RGB only, every score kept),
`depth_blob_detector()` is the geometric reference (one grasp per depth blob above the tray floor),
`make_detector(spec)` builds either from a spec (a checkpoint path or `REFERENCE`);
`trial_prediction(detector, rgb)` runs a loaded AdapGrasp detector on one frame for Algorithm 1.
"""
from __future__ import annotations

import numpy as np

from adapgrasp_lite.core import camera
from adapgrasp_lite.experiments.clutter_world import WorldConfig

# --- the detectors -----------------------------------------------------------------------------------

def checkpoint_detector(path, topk: int = 100):
    """A trained checkpoint as a callable (rgb, depth) -> prediction dict (RGB only, every score kept:
    the strategy takes the top-10 itself, as the paper takes the detector's top-n points)."""
    from adapgrasp_lite.training import evaluate

    det = evaluate.load_detector(path)

    def detect(rgb, depth):
        return evaluate.predict_image(det, rgb, threshold=0.0, topk=topk)

    detect.info = getattr(det, "checkpoint_info", {"path": str(path)})
    return detect


REFERENCE = "depth-blobs"  # the name of the geometric reference detector in a detector spec


def depth_blob_detector(world: WorldConfig = WorldConfig(), min_pixels: int = 40, clearance_px: float = 25.0):
    """A geometric reference detector (not a learned one) as a callable (rgb, depth) -> prediction dict.

    The depth image inside the tray, above its floor, is split at depth edges into connected regions;
    each region larger than `min_pixels` gets one grasp at its centroid across its short side
    (cv2.minAreaRect), w = short side + `clearance_px`, FGW = short side, GAW 0.875, score = region
    area / largest area. It is blind to height (the largest region first), which is the situation
    depth prioritization is for, and it isolates the strategy's effect from a learned detector's quality.
    """
    import cv2

    from adapgrasp_lite.core import grasp as G

    K = camera.intrinsics_from_fov(world.fov_deg, world.width, world.height)
    a = (world.tray_inner / 2 - 0.004) * K[0, 0] / world.camera_height
    x0, x1, y0, y1 = int(K[0, 2] - a), int(K[0, 2] + a), int(K[1, 2] - a), int(K[1, 2] + a)
    floor = world.camera_height - world.tray_thickness

    def detect(rgb, depth):
        d = np.nan_to_num(np.asarray(depth, dtype=np.float32), nan=floor)
        m = np.zeros(d.shape, np.uint8)
        m[y0:y1, x0:x1] = d[y0:y1, x0:x1] < floor - 0.006
        m[np.hypot(cv2.Sobel(d, cv2.CV_32F, 1, 0), cv2.Sobel(d, cv2.CV_32F, 0, 1)) > 0.02] = 0
        n, lab = cv2.connectedComponents(m)
        gs, sc = [], []
        for i in range(1, n):
            ys, xs = np.nonzero(lab == i)
            if len(xs) < min_pixels:
                continue
            (cx, cy), (sa, sb), ang = cv2.minAreaRect(np.stack([xs, ys], 1).astype(np.float32))
            th = np.radians(ang) if sa < sb else np.radians(ang + 90)  # the side of length sa lies along ang
            short = min(sa, sb)
            gs.append([cx, cy, short + clearance_px, 15.0, float(G.fold_angle(th)), short, 0.875])
            sc.append(len(xs))
        g, s = np.asarray(gs, dtype=np.float64).reshape(-1, 7), np.asarray(sc, dtype=np.float64)
        o = np.argsort(-s, kind="stable")
        return {"grasps": g[o], "scores": s[o] / max(s.max(initial=1.0), 1.0), "labels": np.zeros(len(o), np.int64)}

    detect.__name__ = REFERENCE
    return detect


def make_detector(spec):
    """A detector from a spec: a callable as is, REFERENCE for `depth_blob_detector`, else a checkpoint path."""
    if callable(spec):
        return spec
    if str(spec) == REFERENCE:
        return depth_blob_detector()
    return checkpoint_detector(spec)


def trial_prediction(detector, rgb) -> dict:
    """The detector's predictions on one frame with every query kept (thresholding is Algorithm 1's)."""
    import torch

    from adapgrasp_lite.training import evaluate

    # one thread: the network is small, and on a shared 2-core machine more threads only contend
    # (measured here: 0.15 s with one thread, 1.8 s with two under load)
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return evaluate.predict_image(detector, rgb, threshold=0.0)
    finally:
        torch.set_num_threads(before)
