"""Pixel-wise grasp maps of the GG-CNN lineage: label conversion and peak decoding.

GG-CNN (Morrison et al. 2018), GR-ConvNet (Kumra et al. 2020) and TF-Grasp (Wang et al. 2022)
predict, for every pixel of the model's input, a grasp quality and the grasp that would be
made there. A set of rectangle labels is turned into such maps by painting the centre third of
each rectangle (along the opening axis, full jaw size across it), and predicted maps are turned
back into grasps by local-maximum peak finding on the smoothed quality map.

The "-M" variants of the AdapGrasp paper train the quality map on GAW and add an FGW map, so the
maps are (each an (H, W) float32 array at the model's resolution):

    quality   GAW of the grasp painted at the pixel, 0 where there is none
    cos, sin  cos(2 theta), sin(2 theta) (0 where there is no grasp)
    width     w / max_width  (w in ORIGINAL-image pixels)
    fgw       FGW / max_width (ORIGINAL-image pixels)

Coordinates are continuous, pixel j covering [j, j + 1) (its centre at j + 0.5), the convention
of `grasp.hflip` (x -> W - x) and of an image resize with align_corners=False, so a map is the
image scaled: x_map = x * W_map / W0. Widths and angles are painted in original-image units, so
decoding needs no rescaling of them.
"""
from __future__ import annotations

import numpy as np
from scipy import ndimage

from adapgrasp_lite.core import grasp as G

MAP_NAMES = ("quality", "cos", "sin", "width", "fgw")


def to_map_coords(x, y, orig_size, out_size):
    """Original pixel coordinates -> map pixel coordinates. Sizes are (H, W)."""
    (h0, w0), (h1, w1) = orig_size, out_size
    return np.asarray(x) * (w1 / w0), np.asarray(y) * (h1 / h0)


def to_orig_coords(xm, ym, orig_size, out_size):
    """Inverse of `to_map_coords`."""
    (h0, w0), (h1, w1) = orig_size, out_size
    return np.asarray(xm) * (w0 / w1), np.asarray(ym) * (h0 / h1)


def _check_size(size, name):
    if len(size) != 2 or int(size[0]) <= 0 or int(size[1]) <= 0:
        raise ValueError(f"{name} must be (H, W) with positive entries, got {tuple(size)}")
    return int(size[0]), int(size[1])


def grasps_to_maps(grasps, out_size, orig_size, max_width: float = 200.0, fraction: float = 1.0 / 3.0) -> dict:
    """Paint K grasps into pixel-wise training maps.

    grasps: (K, 7) in original-image pixels (x, y, w, h, theta, fgw, gaw).
    out_size: (H, W) of the maps; orig_size: (H0, W0) of the image the grasps refer to.
    Each grasp paints the pixels whose centres (j + 0.5, i + 0.5) fall inside its compact rectangle
    (`fraction` * w along the opening axis, full h across it), at least the pixel nearest its
    centre. Where grasps overlap the one with the higher GAW wins (ties: the later one).
    Returns a dict of (H, W) float32 arrays named as `MAP_NAMES`.
    """
    g = G.as_grasps(grasps)
    hm, wm = _check_size(out_size, "out_size")
    h0, w0 = _check_size(orig_size, "orig_size")
    if not np.all(np.isfinite(g)):
        bad = int(np.argwhere(~np.isfinite(g))[0, 0])
        raise ValueError(f"grasp {bad} has a non-finite value: {g[bad].tolist()}")
    maps = {k: np.zeros((hm, wm), dtype=np.float32) for k in MAP_NAMES}
    if len(g) == 0:
        return maps
    # compact rectangles in map space (grasp.resize handles sx != sy approximately)
    compact = g.copy()
    compact[:, G.W] = g[:, G.W] * fraction
    sx, sy = wm / w0, hm / h0
    rect = G.resize(compact, sx, sy)
    rect[:, G.X], rect[:, G.Y] = to_map_coords(g[:, G.X], g[:, G.Y], (h0, w0), (hm, wm))
    values = {
        "quality": g[:, G.GAW],
        "cos": np.cos(2 * g[:, G.THETA]),
        "sin": np.sin(2 * g[:, G.THETA]),
        "width": g[:, G.W] / max_width,
        "fgw": g[:, G.FGW] / max_width,
    }
    for k in np.argsort(g[:, G.GAW], kind="stable"):  # ascending GAW: higher GAW painted last wins
        cx, cy, w, h, t = rect[k, :5]
        u = np.array([np.cos(t), np.sin(t)])
        v = np.array([-np.sin(t), np.cos(t)])
        r = 0.5 * (abs(w * u) + abs(h * v))  # half extent of the bounding box
        x_lo, x_hi = max(int(np.floor(cx - r[0])) - 1, 0), min(int(np.ceil(cx + r[0])), wm - 1)
        y_lo, y_hi = max(int(np.floor(cy - r[1])) - 1, 0), min(int(np.ceil(cy + r[1])), hm - 1)
        inside = np.zeros((0, 0), dtype=bool)
        if x_lo <= x_hi and y_lo <= y_hi:
            yy, xx = np.mgrid[y_lo:y_hi + 1, x_lo:x_hi + 1]
            dx, dy = xx + 0.5 - cx, yy + 0.5 - cy
            inside = (np.abs(dx * u[0] + dy * u[1]) <= w / 2) & (np.abs(dx * v[0] + dy * v[1]) <= h / 2)
        if inside.any():
            sel = (yy[inside], xx[inside])
        else:  # a grasp smaller than a map pixel still marks its centre pixel
            ci, cj = int(np.floor(cy)), int(np.floor(cx))
            if not (0 <= ci < hm and 0 <= cj < wm):
                continue
            sel = (np.array([ci]), np.array([cj]))
        for name in MAP_NAMES:
            maps[name][sel] = values[name][k]
    return maps


def peak_local_max(image, min_distance: int = 1, threshold_abs: float = 0.0, num_peaks: int | None = None,
                   tol: float = 1e-6):
    """Coordinates (N, 2) [row, col] of local maxima of `image`, highest first.

    Like skimage.feature.peak_local_max (not a dependency here, hence written with scipy): a
    pixel is a candidate when it is within `tol` of the maximum of its (2 * min_distance + 1)^2
    window and exceeds `threshold_abs`. A plateau (8-connected candidates) gives one peak, its
    pixel nearest the plateau's centroid, so a painted (flat-topped) grasp decodes to one grasp
    at its centre rather than to float-noise maxima scattered over the flat top. Of peaks closer
    than `min_distance` (Chebyshev) only the highest is kept. The border is not excluded.
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2:
        raise ValueError(f"image must be 2-D, got shape {img.shape}")
    size = 2 * int(min_distance) + 1
    local_max = ndimage.maximum_filter(img, size=size, mode="constant", cval=-np.inf)
    mask = (img >= local_max - tol) & (img > threshold_abs)
    labels, n = ndimage.label(mask, structure=np.ones((3, 3), dtype=bool))
    if n == 0:
        return np.zeros((0, 2), dtype=np.int64)
    cand = []
    for sl, lab in zip(ndimage.find_objects(labels), range(1, n + 1)):
        rr, cc = np.nonzero(labels[sl] == lab)
        rr, cc = rr + sl[0].start, cc + sl[1].start
        k = np.argmin((rr - rr.mean()) ** 2 + (cc - cc.mean()) ** 2)
        cand.append((img[rr, cc].max(), rr[k], cc[k]))
    cand.sort(key=lambda t: -t[0])  # stable: equal heights keep row-major order
    kept = []
    for _, r, c in cand:
        if kept and np.max(np.abs(np.asarray(kept) - (r, c)), axis=1).min() <= min_distance:
            continue
        kept.append((r, c))
        if num_peaks is not None and len(kept) >= num_peaks:
            break
    return np.asarray(kept, dtype=np.int64).reshape(-1, 2)


def maps_to_grasps(maps: dict, orig_size, max_width: float = 200.0, h_ratio: float = 0.5,
                   quality_sigma: float = 1.0, angle_sigma: float = 1.0, width_sigma: float = 1.0,
                   min_distance: int = 2, threshold: float = 0.1, num_peaks: int | None = 50):
    """Decode pixel-wise maps (each (H, W)) into grasps in original-image pixels.

    The quality map is Gaussian-filtered (GR-ConvNet's post-processing), its local maxima are
    the grasp centres; the angle is 0.5 * atan2(sin, cos) of the filtered cos/sin maps (filtering
    the vector, not the angle, so the +-90 deg wrap is not smeared), w and FGW are read from the
    filtered width/FGW maps (times `max_width`), h = `h_ratio` * w (GG-CNN's h = w / 2), FGW is
    clipped to [1, w]. The score and the GAW are both the filtered quality clipped to [0, 1].
    Returns (grasps (N, 7) float64, scores (N,) float64), highest score first.
    """
    for k in MAP_NAMES:
        if k not in maps:
            raise KeyError(f"maps lack {k!r}; expected {MAP_NAMES}")
    q = np.asarray(maps["quality"], dtype=np.float64)
    out_size = q.shape
    smooth = (lambda a, s: ndimage.gaussian_filter(np.asarray(a, dtype=np.float64), s) if s > 0
              else np.asarray(a, dtype=np.float64))
    q = smooth(q, quality_sigma)
    peaks = peak_local_max(q, min_distance=min_distance, threshold_abs=threshold, num_peaks=num_peaks)
    if len(peaks) == 0:
        return G.empty(), np.zeros(0)
    r, c = peaks[:, 0], peaks[:, 1]
    cos2 = smooth(maps["cos"], angle_sigma)[r, c]
    sin2 = smooth(maps["sin"], angle_sigma)[r, c]
    width = np.maximum(smooth(maps["width"], width_sigma)[r, c] * max_width, 1.0)
    fgw = np.clip(smooth(maps["fgw"], width_sigma)[r, c] * max_width, 1.0, width)
    x, y = to_orig_coords(c + 0.5, r + 0.5, tuple(orig_size), out_size)
    score = np.clip(q[r, c], 0.0, 1.0)
    out = np.stack([x, y, width, h_ratio * width, G.fold_angle(0.5 * np.arctan2(sin2, cos2)), fgw, score], axis=1)
    return out, score
