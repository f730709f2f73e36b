"""Exact intersection-over-union of rotated rectangles, vectorised over N x M pairs.

A rotated rectangle is a row (cx, cy, w, h, theta): centre in pixels, side w along the
direction theta (radians, from +x toward +y), side h across it. Grasp arrays (K, 7) can
be passed directly: only their first five columns are read.

The intersection of two convex polygons is computed by Sutherland-Hodgman clipping of one
rectangle by the four half-planes of the other, followed by the shoelace formula. Both run
on all candidate pairs at once in numpy. We write the clipping by hand because no library
does it vectorised: shapely/GEOS is exact too but goes pair by pair in C with a general
polygon algorithm (see `benchmarks/bench_iou.py` for the comparison; shapely serves as the
test oracle). Pairs whose circumscribed circles are disjoint cannot overlap and are skipped.

`rasterized_iou` is the approximate per-pair pixel IoU of the GG-CNN lineage, kept for the
benchmark and the book chapter that explains why we do not use it.
"""
from __future__ import annotations

import numpy as np

# Bounds on temporary memory: rows of `a` per pre-filter block (block * M distances) and
# candidate pairs clipped at once (each pair holds a few arrays of at most ~16 floats).
_PREFILTER_ELEMENTS = 1 << 21
_PAIR_CHUNK = 1 << 16


def as_boxes(boxes, name: str = "boxes") -> np.ndarray:
    """Validate rotated rectangles and return them as a float64 array (N, 5).

    `boxes` is (N, k) with k >= 5; columns beyond the fifth are ignored. An empty input
    (any array of size 0) gives (0, 5). Raises ValueError naming `name` and the first bad
    row for non-finite values or for w <= 0 or h <= 0.
    """
    a = np.asarray(boxes, dtype=np.float64)
    if a.size == 0:
        return np.zeros((0, 5), dtype=np.float64)
    if a.ndim != 2 or a.shape[1] < 5:
        raise ValueError(f"{name} must have shape (N, 5) (cx, cy, w, h, theta), got {a.shape}")
    a = a[:, :5]
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{name}[{i}] is not finite: {a[i].tolist()}")
    bad = (a[:, 2] <= 0) | (a[:, 3] <= 0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{name}[{i}] is degenerate: w = {a[i, 2]}, h = {a[i, 3]} (both must be > 0)")
    return a


def box_area(boxes) -> np.ndarray:
    """Areas w * h of rotated rectangles (N, 5) -> (N,), square pixels."""
    a = as_boxes(boxes)
    return a[:, 2] * a[:, 3]


def _corners(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 5) -> corner x and y, each (N, 4), in order around the rectangle."""
    c, s = np.cos(a[:, 4]), np.sin(a[:, 4])
    hw, hh = a[:, 2] / 2, a[:, 3] / 2
    # Corner offsets in the rectangle's own frame (u along theta, v across).
    su = np.array([-1.0, 1.0, 1.0, -1.0])
    sv = np.array([-1.0, -1.0, 1.0, 1.0])
    du = su[None, :] * hw[:, None]
    dv = sv[None, :] * hh[:, None]
    x = a[:, 0:1] + du * c[:, None] - dv * s[:, None]
    y = a[:, 1:2] + du * s[:, None] + dv * c[:, None]
    return x, y


def _clip_halfplane(x: np.ndarray, y: np.ndarray, n: np.ndarray, s: np.ndarray):
    """One Sutherland-Hodgman step on P padded polygons.

    x, y: (P, K) vertices, of which the first n[p] are valid; s: (P, K) signed distance to
    the clipping line, inside where s >= 0. Returns (x, y, n) of the clipped polygons,
    padded to the largest vertex count in the batch (K + 1 for convex input).
    """
    P, K = x.shape
    idx = np.arange(K)[None, :]
    valid = idx < n[:, None]
    nxt = np.where(idx + 1 < n[:, None], idx + 1, 0)
    xn = np.take_along_axis(x, nxt, axis=1)
    yn = np.take_along_axis(y, nxt, axis=1)
    sn = np.take_along_axis(s, nxt, axis=1)
    inside, inside_n = s >= 0, sn >= 0
    keep = valid & inside
    cross = valid & (inside != inside_n)
    # Where the edge crosses the line, s and sn have opposite signs, so s - sn != 0.
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(cross, s / (s - sn), 0.0)
    xc = x + t * (xn - x)
    yc = y + t * (yn - y)
    # Candidates in polygon order: vertex i (if inside), then the crossing on edge i -> i+1.
    cand_x = np.stack([x, xc], axis=2).reshape(P, 2 * K)
    cand_y = np.stack([y, yc], axis=2).reshape(P, 2 * K)
    mask = np.stack([keep, cross], axis=2).reshape(P, 2 * K)
    dest = np.cumsum(mask, axis=1) - 1
    n_out = dest[:, -1] + 1
    width = max(int(n_out.max()) if P else 0, 1)
    rows, cols = np.nonzero(mask)
    out_x = np.zeros((P, width))
    out_y = np.zeros((P, width))
    out_x[rows, dest[rows, cols]] = cand_x[rows, cols]
    out_y[rows, dest[rows, cols]] = cand_y[rows, cols]
    return out_x, out_y, n_out


def _shoelace(x: np.ndarray, y: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Unsigned area of P padded polygons (P, K) with n valid vertices each -> (P,)."""
    K = x.shape[1]
    idx = np.arange(K)[None, :]
    valid = idx < n[:, None]
    nxt = np.where(idx + 1 < n[:, None], idx + 1, 0)
    xn = np.take_along_axis(x, nxt, axis=1)
    yn = np.take_along_axis(y, nxt, axis=1)
    cross = np.where(valid, x * yn - xn * y, 0.0)
    return 0.5 * np.abs(cross.sum(axis=1))


def _pair_intersection(ax: np.ndarray, ay: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Intersection areas of P pairs: corners of A (P, 4) each, rectangles B (P, 5) -> (P,).

    A is clipped in B's own frame, where B is the axis-aligned box |u| <= w/2, |v| <= h/2;
    coordinates relative to B's centre also keep the shoelace sums small and accurate.
    """
    c, s = np.cos(b[:, 4])[:, None], np.sin(b[:, 4])[:, None]
    dx, dy = ax - b[:, 0:1], ay - b[:, 1:2]
    u = dx * c + dy * s
    v = -dx * s + dy * c
    hw, hh = (b[:, 2] / 2)[:, None], (b[:, 3] / 2)[:, None]
    n = np.full(len(b), 4)
    u, v, n = _clip_halfplane(u, v, n, hw - u)
    u, v, n = _clip_halfplane(u, v, n, u + hw)
    u, v, n = _clip_halfplane(u, v, n, hh - v)
    u, v, n = _clip_halfplane(u, v, n, v + hh)
    return _shoelace(u, v, n)


def candidate_pairs(a, b) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j) whose circumscribed circles intersect (a necessary overlap condition).

    a (N, 5), b (M, 5) -> two int arrays (P,), row-major order.
    """
    a, b = as_boxes(a, "a"), as_boxes(b, "b")
    ra = 0.5 * np.hypot(a[:, 2], a[:, 3])
    rb = 0.5 * np.hypot(b[:, 2], b[:, 3])
    ii, jj = [], []
    step = max(1, _PREFILTER_ELEMENTS // max(len(b), 1))
    for start in range(0, len(a), step):
        sl = slice(start, start + step)
        d2 = (a[sl, 0:1] - b[None, :, 0]) ** 2 + (a[sl, 1:2] - b[None, :, 1]) ** 2
        i, j = np.nonzero(d2 <= (ra[sl, None] + rb[None, :]) ** 2)
        ii.append(i + start)
        jj.append(j)
    if not ii:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    return np.concatenate(ii).astype(np.int64), np.concatenate(jj).astype(np.int64)


def rotated_intersection_area(a, b) -> np.ndarray:
    """Exact intersection areas of rotated rectangles: a (N, 5), b (M, 5) -> (N, M) float64, px^2."""
    a, b = as_boxes(a, "a"), as_boxes(b, "b")
    out = np.zeros((len(a), len(b)), dtype=np.float64)
    if len(a) == 0 or len(b) == 0:
        return out
    ax, ay = _corners(a)
    ii, jj = candidate_pairs(a, b)
    for start in range(0, len(ii), _PAIR_CHUNK):
        i, j = ii[start:start + _PAIR_CHUNK], jj[start:start + _PAIR_CHUNK]
        out[i, j] = _pair_intersection(ax[i], ay[i], b[j])
    # Round-off can put an intersection a few ulps above the smaller area.
    return np.minimum(out, np.minimum((a[:, 2] * a[:, 3])[:, None], (b[:, 2] * b[:, 3])[None, :]))


def rotated_iou(a, b) -> np.ndarray:
    """Exact IoU of rotated rectangles: a (N, 5), b (M, 5) (cx, cy, w, h, theta rad) -> (N, M) float64.

    IoU = |A n B| / (|A| + |B| - |A n B|), in [0, 1]. Raises ValueError for degenerate or
    non-finite rows (naming `a` or `b` and the row).
    """
    a, b = as_boxes(a, "a"), as_boxes(b, "b")
    inter = rotated_intersection_area(a, b)
    union = (a[:, 2] * a[:, 3])[:, None] + (b[:, 2] * b[:, 3])[None, :] - inter
    return inter / union


def rasterized_iou(a_row, b_row, shape) -> float:
    """Approximate IoU of two rotated rectangles by filling both on a pixel mask of `shape` (H, W).

    This is how the GG-CNN lineage scores grasps (a polygon fill per pair, then pixel counts):
    the result depends on the pixel grid, parts outside the image are lost, and each pair costs
    two image-sized fills. Returns 0.0 when neither rectangle covers a pixel.
    """
    import cv2

    boxes = as_boxes(np.stack([np.asarray(a_row, dtype=np.float64)[:5],
                               np.asarray(b_row, dtype=np.float64)[:5]]), "rasterized_iou input")
    x, y = _corners(boxes)
    shift = 8  # sub-pixel vertex precision (fixed point, 1/256 px), like skimage's float vertices
    pts = np.round(np.stack([x, y], axis=2) * (1 << shift)).astype(np.int32)
    h, w = int(shape[0]), int(shape[1])
    ma = np.zeros((h, w), dtype=np.uint8)
    mb = np.zeros((h, w), dtype=np.uint8)
    cv2.fillPoly(ma, [pts[0]], 1, lineType=cv2.LINE_8, shift=shift)
    cv2.fillPoly(mb, [pts[1]], 1, lineType=cv2.LINE_8, shift=shift)
    inter = int(np.count_nonzero(ma & mb))
    union = int(np.count_nonzero(ma | mb))
    return inter / union if union else 0.0
