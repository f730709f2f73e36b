"""Exact intersection-over-union of rotated rectangles, vectorised over N x M pairs.

A rotated rectangle is a row (cx, cy, w, h, theta): centre in pixels, side w along the
direction theta (radians, from +x toward +y), side h across it. Grasp arrays (K, 7) can
be passed directly: only their first five columns are read.

The intersection of two convex polygons is computed by Sutherland-Hodgman clipping of one
rectangle by the four half-planes of the other, followed by the shoelace formula. Both run
on all candidate pairs at once in numpy. We write the clipping by hand because no library
does it vectorised: shapely/GEOS is exact too but goes pair by pair in C with a general
polygon algorithm (see `benchmarks/bench_iou.py` for the comparison; shapely serves as the
test oracle).

Work is spent only where it is needed: pairs whose circumscribed circles are disjoint are
skipped (a cheap N x M distance test, in blocks to bound memory), the remaining candidates go
through an exact separating-axis test, and each of the four clipping steps touches only the
polygons that have a vertex outside that half-plane (a rectangle inside the other needs no
clipping at all; the smaller rectangle of a pair is the one clipped).

`rasterized_iou` is the approximate per-pair pixel IoU of the GG-CNN lineage, kept for the
benchmark and the book chapter that explains why we do not use it.
"""
from __future__ import annotations

import numpy as np

# Bounds on temporary memory: rows of `a` per pre-filter block (block * M distances) and
# candidate pairs clipped at once (small enough for the temporaries to stay in cache).
_PREFILTER_ELEMENTS = 1 << 21
_PAIR_CHUNK = 1 << 12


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


# Corner offsets of a rectangle in its own frame, in order around it, as multiples of
# (w/2, h/2). Points are complex numbers u + iv throughout, so that one array holds both
# coordinates and a rotation by phi is a product with exp(i phi).
_CORNER_U = np.array([-1.0, 1.0, 1.0, -1.0])
_CORNER_V = np.array([-1.0, -1.0, 1.0, 1.0])


def _local_corners(a: np.ndarray) -> np.ndarray:
    """(N, 5) -> corners (N, 4) as complex u + iv in each rectangle's own frame, in order around it."""
    return _CORNER_U * (a[:, 2:3] / 2) + 1j * (_CORNER_V * (a[:, 3:4] / 2))


def _corners(a: np.ndarray) -> np.ndarray:
    """(N, 5) -> corners (N, 4) as complex x + iy, in order around each rectangle."""
    return (a[:, 0] + 1j * a[:, 1])[:, None] + _local_corners(a) * np.exp(1j * a[:, 4])[:, None]


def _next(z: np.ndarray) -> np.ndarray:
    """The following slot of every slot, cyclically: (P, K) -> (P, K)."""
    return np.concatenate([z[:, 1:], z[:, :1]], axis=1)


# numpy reduces slowly along a short last axis (here 4..16 polygon slots against thousands
# of pairs); the helpers below loop over the few columns instead, each step vectorised over
# all pairs, which is several times faster.

def _any_negative(s: np.ndarray) -> np.ndarray:
    """(P, K) -> bool (P,): whether any entry of a row is < 0."""
    out = s[:, 0] < 0
    for k in range(1, s.shape[1]):
        out |= s[:, k] < 0
    return out


def _running_count(mask: np.ndarray) -> np.ndarray:
    """(P, K) bool -> (P, K) int: the number of True entries up to and including each column."""
    out = np.empty(mask.shape, dtype=np.int64)
    c = np.zeros(mask.shape[0], dtype=np.int64)
    for k in range(mask.shape[1]):
        c += mask[:, k]
        out[:, k] = c
    return out


def _row_sum(x: np.ndarray) -> np.ndarray:
    """(P, K) -> (P,): the sum of each row."""
    out = x[:, 0].copy()
    for k in range(1, x.shape[1]):
        out += x[:, k]
    return out


def _widen(z: np.ndarray, width: int) -> np.ndarray:
    """Padded polygons (P, K) -> (P, width >= K), the new slots copies of vertex 0."""
    K = z.shape[1]
    if width == K:
        return z
    return np.concatenate([z, np.repeat(z[:, :1], width - K, axis=1)], axis=1)


def _clip_rows(z: np.ndarray, n: np.ndarray, s: np.ndarray):
    """Sutherland-Hodgman step on every row (see `_clip_halfplane`)."""
    P, K = z.shape
    valid = np.arange(K)[None, :] < n[:, None]
    zn, sn = _next(z), _next(s)
    inside, inside_n = s >= 0, sn >= 0
    keep = valid & inside
    cross = valid & (inside != inside_n)
    # Where the edge crosses the line, s and sn have opposite signs, so s - sn != 0.
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(cross, s / (s - sn), 0.0)
    # Candidates in polygon order: vertex i (if inside), then the crossing on edge i -> i+1.
    cand = np.stack([z, z + t * (zn - z)], axis=2).reshape(P, 2 * K)
    mask = np.stack([keep, cross], axis=2).reshape(P, 2 * K)
    dest = _running_count(mask) - 1
    n_out = dest[:, -1] + 1
    width = max(int(n_out.max()), 1)
    # Scatter the kept candidates to their slots; dropped ones go to a spare last column.
    flat = np.where(mask, dest, width) + (np.arange(P, dtype=np.int64) * (width + 1))[:, None]
    out = np.zeros((P, width + 1), dtype=np.complex128)
    out.reshape(-1)[flat.reshape(-1)] = cand.reshape(-1)
    pad = np.arange(width)[None, :] >= n_out[:, None]
    return np.where(pad, out[:, :1], out[:, :width]), n_out


def _clip_halfplane(z: np.ndarray, n: np.ndarray, s: np.ndarray):
    """One Sutherland-Hodgman step on P padded polygons.

    z: (P, K) complex vertices, of which the first n[p] are valid and the rest copies of
    vertex 0 (so the slot after the last vertex closes the polygon); s: (P, K) signed
    distance of each slot to the clipping line, inside where s >= 0. Returns (z, n) of the
    clipped polygons in the same padded form, as wide as the largest vertex count in the
    batch (K + 1 for convex input). Only rows with a vertex outside are clipped; `z` may be
    modified in place.
    """
    K = z.shape[1]
    # Padding repeats vertex 0 and empty rows hold zeros (s > 0 at the centre of B), so the
    # rows with a vertex outside are those with a negative s anywhere.
    todo = _any_negative(s)
    if not todo.any():
        return z, n
    if todo.all():
        return _clip_rows(z, n, s)
    cz, cn = _clip_rows(z[todo], n[todo], s[todo])
    width = max(K, cz.shape[1])
    z, n = _widen(z, width), n.copy()
    z[todo], n[todo] = _widen(cz, width), cn
    return z, n


def _shoelace(z: np.ndarray) -> np.ndarray:
    """Unsigned area of P padded polygons (P, K) complex (padding = copies of vertex 0) -> (P,).

    Im(conj(z_i) z_{i+1}) = x_i y_{i+1} - x_{i+1} y_i; the padding only adds zero-length
    edges, which contribute nothing.
    """
    return 0.5 * np.abs(_row_sum((np.conj(z) * _next(z)).imag))


def _separated(a: np.ndarray, b: np.ndarray, da: np.ndarray, db: np.ndarray, rel: np.ndarray) -> np.ndarray:
    """Separating-axis test for P pairs of rectangles a (P, 5), b (P, 5) -> bool (P,).

    da, db: the centre offset of B from A in A's and in B's frame (complex (P,)); rel:
    exp(i (theta_b - theta_a)). True where one of the four side directions separates the
    pair (exact for rectangles), so it has no overlap and need not be clipped: on an axis of
    A that is when the offset projected on it exceeds A's half-extent plus B's projected
    half-extent, and likewise on B's axes.
    """
    hwa, hha, hwb, hhb = a[:, 2] / 2, a[:, 3] / 2, b[:, 2] / 2, b[:, 3] / 2
    c, s = np.abs(rel.real), np.abs(rel.imag)
    return ((np.abs(da.real) > hwa + hwb * c + hhb * s) | (np.abs(da.imag) > hha + hwb * s + hhb * c)
            | (np.abs(db.real) > hwb + hwa * c + hha * s) | (np.abs(db.imag) > hhb + hwa * s + hha * c))


def _pair_intersection(a: np.ndarray, ea: np.ndarray, b: np.ndarray, eb: np.ndarray) -> np.ndarray:
    """Intersection areas of P pairs of rectangles a (P, 5), b (P, 5) -> (P,).

    ea, eb: exp(i theta) of each (complex (P,)). A is clipped in B's own frame, where B is
    the axis-aligned box |u| <= w/2, |v| <= h/2; coordinates relative to B's centre also keep
    the shoelace sums small and accurate.
    """
    d = (b[:, 0] - a[:, 0]) + 1j * (b[:, 1] - a[:, 1])
    rel = eb * np.conj(ea)
    db = d * np.conj(eb)
    out = np.zeros(len(b))
    live = ~_separated(a, b, d * np.conj(ea), db, rel)
    a, b, db, rel = a[live], b[live], db[live], rel[live]
    # A's corners in B's frame: its own corner offsets turned by theta_a - theta_b, around
    # A's centre, which sits at -db (no large absolute coordinates, so no cancellation).
    z = _local_corners(a) * np.conj(rel)[:, None] - db[:, None]
    hw, hh = (b[:, 2] / 2)[:, None], (b[:, 3] / 2)[:, None]
    n = np.full(len(b), 4)
    z, n = _clip_halfplane(z, n, hw - z.real)
    z, n = _clip_halfplane(z, n, z.real + hw)
    z, n = _clip_halfplane(z, n, hh - z.imag)
    z, n = _clip_halfplane(z, n, z.imag + hh)
    out[live] = _shoelace(z)
    return out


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
    ii, jj = candidate_pairs(a, b)
    area_a, area_b = a[:, 2] * a[:, 3], b[:, 2] * b[:, 3]
    ea, eb = np.exp(1j * a[:, 4]), np.exp(1j * b[:, 4])
    for start in range(0, len(ii), _PAIR_CHUNK):
        i, j = ii[start:start + _PAIR_CHUNK], jj[start:start + _PAIR_CHUNK]
        # The area is symmetric; clipping the smaller rectangle by the larger needs fewer
        # clipping steps (a contained rectangle needs none).
        swap = area_a[i] > area_b[j]
        p, q = np.where(swap[:, None], b[j], a[i]), np.where(swap[:, None], a[i], b[j])
        ep, eq = np.where(swap, eb[j], ea[i]), np.where(swap, ea[i], eb[j])
        # Round-off can put an intersection a few ulps above the smaller area.
        out[i, j] = np.minimum(_pair_intersection(p, ep, q, eq), np.minimum(area_a[i], area_b[j]))
    return out


def rotated_iou(a, b) -> np.ndarray:
    """Exact IoU of rotated rectangles: a (N, 5), b (M, 5) (cx, cy, w, h, theta rad) -> (N, M) float64.

    IoU = |A n B| / (|A| + |B| - |A n B|), in [0, 1]. Raises ValueError for degenerate or
    non-finite rows (naming `a` or `b` and the row).
    """
    a, b = as_boxes(a, "a"), as_boxes(b, "b")
    inter = rotated_intersection_area(a, b)
    union = (a[:, 2] * a[:, 3])[:, None] + (b[:, 2] * b[:, 3])[None, :] - inter
    return inter / union


def rotated_iou_pairs(a, b) -> np.ndarray:
    """Exact IoU of row i of `a` with row i of `b`: a, b (P, 5) -> (P,) float64.

    The diagonal of `rotated_iou(a, b)` at P instead of P^2 pairs of work, by the same steps
    (the circle pre-filter, the separating-axis test, clipping the smaller rectangle by the
    larger), so each value is the one `rotated_iou` gives for that pair (up to the round-off
    of zero-length padding edges, ~1e-16). Raises ValueError as `rotated_iou` does, and for
    `a` and `b` of different lengths.
    """
    a, b = as_boxes(a, "a"), as_boxes(b, "b")
    if len(a) != len(b):
        raise ValueError(f"rotated_iou_pairs needs as many rows in a as in b, got {len(a)} and {len(b)}")
    inter = np.zeros(len(a), dtype=np.float64)
    area_a, area_b = a[:, 2] * a[:, 3], b[:, 2] * b[:, 3]
    ra, rb = 0.5 * np.hypot(a[:, 2], a[:, 3]), 0.5 * np.hypot(b[:, 2], b[:, 3])
    near = np.flatnonzero((a[:, 0] - b[:, 0]) ** 2 + (a[:, 1] - b[:, 1]) ** 2 <= (ra + rb) ** 2)
    ea, eb = np.exp(1j * a[:, 4]), np.exp(1j * b[:, 4])
    for start in range(0, len(near), _PAIR_CHUNK):
        i = near[start:start + _PAIR_CHUNK]
        swap = area_a[i] > area_b[i]
        p, q = np.where(swap[:, None], b[i], a[i]), np.where(swap[:, None], a[i], b[i])
        ep, eq = np.where(swap, eb[i], ea[i]), np.where(swap, ea[i], eb[i])
        inter[i] = np.minimum(_pair_intersection(p, ep, q, eq), np.minimum(area_a[i], area_b[i]))
    return inter / (area_a + area_b - inter)


def rasterized_iou(a_row, b_row, shape) -> float:
    """Approximate IoU of two rotated rectangles by filling both on a pixel mask of `shape` (H, W).

    This is how the GG-CNN lineage scores grasps (a polygon fill per pair, then pixel counts):
    the result depends on the pixel grid, parts outside the image are lost, and each pair costs
    two image-sized fills. Returns 0.0 when neither rectangle covers a pixel.
    """
    import cv2

    boxes = as_boxes(np.stack([np.asarray(a_row, dtype=np.float64)[:5],
                               np.asarray(b_row, dtype=np.float64)[:5]]), "rasterized_iou input")
    z = _corners(boxes)
    shift = 8  # sub-pixel vertex precision (fixed point, 1/256 px), like skimage's float vertices
    pts = np.round(np.stack([z.real, z.imag], axis=2) * (1 << shift)).astype(np.int32)
    h, w = int(shape[0]), int(shape[1])
    ma = np.zeros((h, w), dtype=np.uint8)
    mb = np.zeros((h, w), dtype=np.uint8)
    cv2.fillPoly(ma, [pts[0]], 1, lineType=cv2.LINE_8, shift=shift)
    cv2.fillPoly(mb, [pts[1]], 1, lineType=cv2.LINE_8, shift=shift)
    inter = int(np.count_nonzero(ma & mb))
    union = int(np.count_nonzero(ma | mb))
    return inter / union if union else 0.0
