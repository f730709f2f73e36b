"""The AdapGrasp grasp representation G = (x, y, w, h, theta, FGW, GAW).

A set of K grasps is a float array of shape (K, 7) with columns

    x, y    centre, pixels of the original image (x right, y down)
    w       initial (open) jaw separation along theta, pixels
    h       jaw size across theta, pixels
    theta   direction of the jaw-opening axis, radians, from +x toward +y
            (clockwise on screen), folded into [-pi/2, pi/2)
    fgw     final grasp width: jaw separation after closing, pixels, 0 < fgw <= w
    gaw     grasp affordance weight in [0, 1]; the four levels are
            0.125, 0.375, 0.625, 0.875 (rank 1..4, rank 4 strongest)

The model works on a normalised 7-vector in [0, 1] in the order of the official
configuration: [cx, cy, w, h, fgw, angle, gaw] with cx, w, fgw / image width,
cy, h / image height and angle = (theta_deg + 90) / 180.
"""
from __future__ import annotations

import numpy as np

X, Y, W, H, THETA, FGW, GAW = range(7)
COLUMNS = ("x", "y", "w", "h", "theta", "fgw", "gaw")
GAW_LEVELS = np.array([0.125, 0.375, 0.625, 0.875])


def as_grasps(g) -> np.ndarray:
    """Return `g` as a float64 array of shape (K, 7); a single grasp (7,) becomes (1, 7)."""
    a = np.asarray(g, dtype=np.float64)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 7:
        raise ValueError(f"grasps must have shape (K, 7), got {a.shape}")
    return a


def empty() -> np.ndarray:
    """An empty grasp array of shape (0, 7)."""
    return np.zeros((0, 7), dtype=np.float64)


def fold_angle(theta):
    """Fold angles (radians) into [-pi/2, pi/2): a grasp and its 180 degree turn are one grasp."""
    t = np.asarray(theta, dtype=np.float64)
    return (t + np.pi / 2) % np.pi - np.pi / 2


def angle_diff(a, b):
    """Unsigned angle between grasp axes a and b (radians), modulo pi, in [0, pi/2]."""
    d = np.abs(fold_angle(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)))
    return np.minimum(d, np.pi - d)


def rank_to_gaw(rank):
    """Official rank 1..4 -> GAW = rank / 4 - 0.125."""
    return np.asarray(rank, dtype=np.float64) / 4.0 - 0.125


def gaw_to_rank(gaw):
    """GAW -> nearest official rank 1..4 (int array)."""
    r = np.rint((np.asarray(gaw, dtype=np.float64) + 0.125) * 4.0)
    return np.clip(r, 1, 4).astype(np.int64)


def quantize_gaw(gaw):
    """Snap GAW values to the nearest of the four levels."""
    return rank_to_gaw(gaw_to_rank(gaw))


def to_corners(g) -> np.ndarray:
    """Corners of the initial rectangles, shape (K, 4, 2), pixels.

    Accepts (K, >=5) arrays (x, y, w, h, theta, ...). Order p0, p1, p2, p3 with
    p0 -> p1 along the opening axis (length w) and p1 -> p2 across it (length h),
    the Cornell convention.
    """
    a = np.asarray(g, dtype=np.float64)
    if a.ndim == 1:
        a = a[None, :]
    x, y, w, h, t = a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4]
    u = np.stack([np.cos(t), np.sin(t)], axis=1)  # opening axis
    v = np.stack([-np.sin(t), np.cos(t)], axis=1)  # across
    c = np.stack([x, y], axis=1)
    hw, hh = (w / 2)[:, None], (h / 2)[:, None]
    p0 = c - hw * u - hh * v
    p1 = c + hw * u - hh * v
    p2 = c + hw * u + hh * v
    p3 = c - hw * u + hh * v
    return np.stack([p0, p1, p2, p3], axis=1)


def from_corners(corners) -> np.ndarray:
    """Rectangles (K, 4, 2) in Cornell order -> (K, 5) (x, y, w, h, theta).

    w = |p1 - p0| (opening direction p0 -> p1), h = |p2 - p1|, centre = mean of
    the corners, theta folded into [-pi/2, pi/2).
    """
    c = np.asarray(corners, dtype=np.float64)
    if c.ndim == 2:
        c = c[None]
    if c.ndim != 3 or c.shape[1:] != (4, 2):
        raise ValueError(f"corners must have shape (K, 4, 2), got {c.shape}")
    d01 = c[:, 1] - c[:, 0]
    d12 = c[:, 2] - c[:, 1]
    centre = c.mean(axis=1)
    w = np.hypot(d01[:, 0], d01[:, 1])
    h = np.hypot(d12[:, 0], d12[:, 1])
    theta = fold_angle(np.arctan2(d01[:, 1], d01[:, 0]))
    return np.stack([centre[:, 0], centre[:, 1], w, h, theta], axis=1)


def to_normalized(g, width: float, height: float) -> np.ndarray:
    """(K, 7) pixel grasps -> (K, 7) model targets [cx, cy, w, h, fgw, angle, gaw] in [0, 1]."""
    a = as_grasps(g)
    out = np.empty_like(a)
    out[:, 0] = a[:, X] / width
    out[:, 1] = a[:, Y] / height
    out[:, 2] = a[:, W] / width
    out[:, 3] = a[:, H] / height
    out[:, 4] = a[:, FGW] / width
    out[:, 5] = (np.degrees(fold_angle(a[:, THETA])) + 90.0) / 180.0
    out[:, 6] = a[:, GAW]
    return out


def from_normalized(n, width: float, height: float) -> np.ndarray:
    """Inverse of `to_normalized`: (K, 7) [cx, cy, w, h, fgw, angle, gaw] -> pixel grasps (K, 7)."""
    a = np.asarray(n, dtype=np.float64)
    if a.ndim == 1:
        a = a[None, :]
    out = np.empty_like(a)
    out[:, X] = a[:, 0] * width
    out[:, Y] = a[:, 1] * height
    out[:, W] = a[:, 2] * width
    out[:, H] = a[:, 3] * height
    out[:, FGW] = a[:, 4] * width
    out[:, THETA] = fold_angle(np.radians(a[:, 5] * 180.0 - 90.0))
    out[:, GAW] = a[:, 6]
    return out


def hflip(g, width: float) -> np.ndarray:
    """Mirror grasps for a horizontally flipped image of `width` pixels: x -> width - x, theta -> -theta."""
    a = as_grasps(g).copy()
    a[:, X] = width - a[:, X]
    a[:, THETA] = fold_angle(-a[:, THETA])
    return a


def resize(g, sx: float, sy: float) -> np.ndarray:
    """Grasps of an image scaled by sx along x and sy along y.

    Exact for sx == sy. For sx != sy a rectangle maps to a parallelogram; we keep
    the image of the opening axis (its direction gives theta, its stretch scales
    w and FGW) and scale h by the stretch of the axis across it.
    """
    a = as_grasps(g).copy()
    t = a[:, THETA]
    ux, uy = np.cos(t) * sx, np.sin(t) * sy
    vx, vy = -np.sin(t) * sx, np.cos(t) * sy
    su, sv = np.hypot(ux, uy), np.hypot(vx, vy)
    a[:, X] *= sx
    a[:, Y] *= sy
    a[:, W] *= su
    a[:, FGW] *= su
    a[:, H] *= sv
    a[:, THETA] = fold_angle(np.arctan2(uy, ux))
    return a


def jaw_segments(g) -> np.ndarray:
    """Final jaw positions as segments, shape (K, 2, 2, 2): [grasp, jaw, end, xy].

    Each jaw is a segment of length h across the axis, at +-fgw/2 from the centre.
    """
    a = as_grasps(g)
    t = a[:, THETA]
    u = np.stack([np.cos(t), np.sin(t)], axis=1)
    v = np.stack([-np.sin(t), np.cos(t)], axis=1)
    c = a[:, [X, Y]]
    hf, hh = (a[:, FGW] / 2)[:, None], (a[:, H] / 2)[:, None]
    jaws = []
    for s in (-1.0, 1.0):
        m = c + s * hf * u
        jaws.append(np.stack([m - hh * v, m + hh * v], axis=1))
    return np.stack(jaws, axis=1)


def gaw_color(gaw, cmap: str = "RdYlGn"):
    """RGB floats in [0, 1], shape (K, 3), for GAW values (red = low, green = high)."""
    import matplotlib

    cm = matplotlib.colormaps[cmap]
    return np.asarray(cm(np.clip(np.asarray(gaw, dtype=np.float64), 0, 1)))[..., :3]


def draw_grasps(image: np.ndarray, g, thickness: int = 1, jaw_thickness: int = 2) -> np.ndarray:
    """Draw grasps on a copy of an RGB uint8 image (H, W, 3) with OpenCV.

    The initial rectangle is drawn in the GAW colour, its two jaw edges darker,
    and the FGW jaw marks as thick white-outlined lines.
    """
    import cv2

    out = np.ascontiguousarray(image.copy())
    a = as_grasps(g)
    colors = (gaw_color(a[:, GAW]) * 255).astype(int)
    corners = to_corners(a)
    jaws = jaw_segments(a)
    for k in range(len(a)):
        col = tuple(int(c) for c in colors[k])
        pts = np.round(corners[k]).astype(np.int32)
        cv2.polylines(out, [pts], True, col, thickness, cv2.LINE_AA)
        for j in range(2):
            p, q = np.round(jaws[k, j]).astype(int)
            cv2.line(out, tuple(p), tuple(q), (255, 255, 255), jaw_thickness + 2, cv2.LINE_AA)
            cv2.line(out, tuple(p), tuple(q), col, jaw_thickness, cv2.LINE_AA)
    return out


def plot_grasps(ax, g, linewidth: float = 1.0, show_fgw: bool = True, color=None):
    """Draw grasps on a matplotlib Axes (image coordinates): rectangle in GAW colour, FGW jaws as thick bars."""
    from matplotlib.patches import Polygon

    a = as_grasps(g)
    colors = gaw_color(a[:, GAW]) if color is None else [color] * len(a)
    corners = to_corners(a)
    jaws = jaw_segments(a)
    for k in range(len(a)):
        ax.add_patch(Polygon(corners[k], closed=True, fill=False, edgecolor=colors[k], linewidth=linewidth))
        if show_fgw:
            for j in range(2):
                seg = jaws[k, j]
                ax.plot(seg[:, 0], seg[:, 1], color="white", linewidth=linewidth * 4, solid_capstyle="butt")
                ax.plot(seg[:, 0], seg[:, 1], color=colors[k], linewidth=linewidth * 2.5, solid_capstyle="butt")
    return ax
