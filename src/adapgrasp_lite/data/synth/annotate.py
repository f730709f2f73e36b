"""Grasp annotations of one object: positions along its graspable axis, FGW from the stiffness
model, GAW from the distance to the centre of mass.

In the object frame (x = graspable axis, z = 0 at the table) a grasp is a row

    x, y, z      grasp centre (between the jaws, at the height where they close), m
    alpha        opening direction from the object's x axis, radians (pi/2: across the axis)
    contact      object width between the jaws there (first contact), m
    open         initial jaw separation w = contact + CLEARANCE, m
    fgw          final jaw separation, m: contact - squeeze, the squeeze making the grip force
                 F = k_c * squeeze / 2 equal to `mechanics.grip_force_target` (see `sim`)
    gaw          affordance weight, one of the four levels

`to_image` turns these into (K, 7) pixel grasps of a top-down camera (`adapgrasp_lite.core.grasp`).
"""
from __future__ import annotations

import math

import numpy as np

from adapgrasp_lite.core import camera, grasp as G
from adapgrasp_lite.core import mechanics

CLEARANCE = 0.02          # w = local width + CLEARANCE (1 cm each side), m
ANNOTATORS = 5            # simulated annotators, as the paper's five volunteers
ANNOTATOR_NOISE = 0.08    # std of each annotator's error on the affordance score (0..1)
GRASP_SPACING = 0.034     # spacing of grasp positions along the axis, m
MAX_PER_OBJECT = 6


def part_footprint(part: dict, n: int = 16) -> np.ndarray:
    """Convex footprint of a part on the table, (M, 2) object-frame xy, counter-clockwise."""
    shape, size, (ax, ay) = part["shape"], part["size"], part["at"]
    yaw = part.get("yaw", 0.0)
    if shape == "box":
        hx, hy = size[0] / 2, size[1] / 2
        pts = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    elif shape == "cyl":
        hx, hy = size[0] / 2, size[1] / 2
        pts = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    elif shape in ("cylz", "sphere"):
        r = size[0] / 2
        t = np.linspace(0, 2 * np.pi, n, endpoint=False)
        pts = np.stack([r * np.cos(t), r * np.sin(t)], axis=1)
    elif shape == "capsule":
        r, c = size[1] / 2, (size[0] - size[1]) / 2
        t = np.linspace(-np.pi / 2, np.pi / 2, n // 2 + 1)
        right = np.stack([c + r * np.cos(t), r * np.sin(t)], axis=1)
        pts = np.concatenate([right, -right])
    else:
        raise ValueError(f"unknown part shape {shape!r}")
    c, s = math.cos(yaw), math.sin(yaw)
    return pts @ np.array([[c, s], [-s, c]]) + [ax, ay]


def part_height(part: dict) -> float:
    """z extent of a part resting on the table, m."""
    shape, size = part["shape"], part["size"]
    return {"box": lambda: size[2], "cyl": lambda: size[1], "cylz": lambda: size[1],
            "sphere": lambda: size[0], "capsule": lambda: size[1]}[shape]()


def object_footprint(obj: dict, colliding_only: bool = False) -> np.ndarray:
    """Footprint vertices of an object's parts (all, or those that collide), (M, 2) object-frame xy."""
    return np.concatenate([part_footprint(pt) for pt in obj["parts"] if pt.get("collide", True) or not colliding_only])


def _chord(poly: np.ndarray, x: float):
    """(ymin, ymax) of the vertical line at x through a convex polygon, or None."""
    ys = []
    a, b = poly, np.roll(poly, -1, axis=0)
    for (x0, y0), (x1, y1) in zip(a, b):
        if (x0 - x) * (x1 - x) <= 0 and x0 != x1:
            ys.append(y0 + (x - x0) * (y1 - y0) / (x1 - x0))
        elif x0 == x:
            ys.append(y0)
    return (min(ys), max(ys)) if ys else None


def cross_section(obj: dict, x: float, half_span: float, alpha: float = math.pi / 2, samples: int = 5):
    """What the jaws meet at position x: (ymin, ymax, z), or None.

    The jaws (opening along `alpha` from the object x axis) cover x +- half_span along the axis;
    ymin, ymax bound every part they meet over that span, z is the centre height of the
    tallest part met (where the jaws close). For alpha != pi/2 the object is turned so that the
    opening axis becomes its y axis.
    """
    rot = alpha - math.pi / 2
    c, s = math.cos(-rot), math.sin(-rot)
    R = np.array([[c, s], [-s, c]])
    lo, hi, z = np.inf, -np.inf, 0.0
    for part in obj["parts"]:
        if not part.get("collide", True):
            continue
        poly = part_footprint(part) @ R
        met = False
        for xs in np.linspace(x - half_span, x + half_span, samples):
            ch = _chord(poly, xs)
            if ch is not None:
                lo, hi, met = min(lo, ch[0]), max(hi, ch[1]), True
        if met:
            z = max(z, part_height(part) / 2)
    if not np.isfinite(lo):
        return None
    return lo, hi, z


def gaw_from_score(score, rng: np.random.Generator | None, annotators: int = ANNOTATORS,
                   noise: float = ANNOTATOR_NOISE) -> np.ndarray:
    """Affordance scores in [0, 1] -> GAW levels, averaged over simulated annotators.

    Each annotator reads the score with Gaussian error, picks level floor(4 * score) (0..3), the
    level's GAW (0.125 ... 0.875) is averaged over annotators and snapped to the nearest level.
    """
    score = np.asarray(score, dtype=np.float64)
    if rng is None or annotators <= 0:
        votes = np.clip(np.floor(score * 4), 0, 3)[None]
    else:
        noisy = score[None, :] + rng.normal(0.0, noise, (annotators, score.size))
        votes = np.clip(np.floor(noisy * 4), 0, 3)
    return G.quantize_gaw((votes * 0.25 + 0.125).mean(axis=0))


def object_grasps(obj: dict, rng: np.random.Generator | None = None, gripper="compliant") -> np.ndarray:
    """Object-frame grasps of one object, (K, 8): x, y, z, alpha, contact, open, fgw, gaw (see module doc)."""
    spec = mechanics.gripper_spec(gripper)
    prof = obj["profile"]
    half = spec.pad_size / 2
    foot = object_footprint(obj, colliding_only=True)
    x0, x1 = foot[:, 0].min(), foot[:, 0].max()
    com = prof["com"][0]
    rows = []
    if obj.get("round", False):
        r = 0.5 * min(x1 - x0, foot[:, 1].max() - foot[:, 1].min())
        cx = 0.5 * (x0 + x1)
        cands = [(cx + f * r, math.pi / 2) for f in (-0.4, 0.0, 0.4)] + [(cx, math.pi / 2 + math.pi / 3)]
        reach = 0.4 * r / 0.75 if r > 0 else 1.0  # the chords at +-0.4 r score 0.25 (level 1)
    else:
        a, b = x0 + half + 0.004, x1 - half - 0.004
        n = int(np.clip(round((b - a) / GRASP_SPACING) + 1, 3, MAX_PER_OBJECT))
        xs = np.linspace(a, b, n)
        if a <= com <= b:  # an annotator always marks the grasp at the centre of mass
            xs[np.argmin(np.abs(xs - com))] = com
        cands = [(float(x), math.pi / 2) for x in xs]
        reach = max(abs(a - com), abs(b - com), 1e-6)
    force = mechanics.grip_force_target(prof, spec)
    squeeze = mechanics.squeeze_for_force(force, prof, spec)
    for x, alpha in cands:
        cs = cross_section(obj, x, 0.002, alpha, samples=3)  # the spherical pads touch near the centre line
        if cs is None:
            continue
        lo, hi, z = cs
        contact = hi - lo
        open_w = contact + CLEARANCE
        if open_w > spec.max_width or contact <= 0.002:
            continue
        fgw = max(contact - squeeze, 0.15 * contact)
        z = max(z, spec.pad_radius + 0.001)  # the pads must clear the table
        # the grasp centre in the object frame: mid-way between the contacts along the opening axis
        mid = 0.5 * (lo + hi)
        rot = alpha - math.pi / 2
        gx = x * math.cos(rot) - mid * math.sin(rot)
        gy = x * math.sin(rot) + mid * math.cos(rot)
        score = 1.0 - abs(gx - com) / reach
        rows.append([gx, gy, z, alpha, contact, open_w, fgw, score])
    if not rows:
        return np.zeros((0, 8))
    out = np.array(rows)
    out[:, 7] = gaw_from_score(np.clip(out[:, 7], 0.0, 1.0), rng)
    return out


def to_world(obj: dict, g_obj: np.ndarray) -> np.ndarray:
    """Object-frame grasps (K, 8) -> world rows (K, 7): x, y, z, yaw (opening axis), open, fgw, gaw."""
    yaw = obj["yaw"]
    c, s = math.cos(yaw), math.sin(yaw)
    px, py, pz = obj["position"]
    out = np.empty((len(g_obj), 7))
    out[:, 0] = px + c * g_obj[:, 0] - s * g_obj[:, 1]
    out[:, 1] = py + s * g_obj[:, 0] + c * g_obj[:, 1]
    out[:, 2] = pz + g_obj[:, 2]
    out[:, 3] = G.fold_angle(yaw + g_obj[:, 3])
    out[:, 4:7] = g_obj[:, 5:8]
    return out


def to_image(g_world: np.ndarray, K, cam_to_world, pad_size: float) -> np.ndarray:
    """World grasps (K, 7) -> pixel grasps (K, 7) x, y, w, h, theta, fgw, gaw for a top-down camera.

    The centre is projected; theta is the image direction of the opening axis; widths are
    converted at the centre's depth (exact for segments parallel to the image plane).
    """
    gw = np.asarray(g_world, dtype=np.float64)
    if len(gw) == 0:
        return G.empty()
    centre = gw[:, :3]
    axis = np.stack([np.cos(gw[:, 3]), np.sin(gw[:, 3]), np.zeros(len(gw))], axis=1)
    uvz = camera.world_to_pixel(centre, K, cam_to_world)
    tip = camera.world_to_pixel(centre + 0.01 * axis, K, cam_to_world)
    theta = G.fold_angle(np.arctan2(tip[:, 1] - uvz[:, 1], tip[:, 0] - uvz[:, 0]))
    depth = uvz[:, 2]
    out = np.empty((len(gw), 7))
    out[:, G.X], out[:, G.Y] = uvz[:, 0], uvz[:, 1]
    out[:, G.W] = camera.project_width_to_image(gw[:, 4], depth, K, theta)
    out[:, G.H] = camera.project_width_to_image(pad_size, depth, K, theta + np.pi / 2)
    out[:, G.THETA] = theta
    out[:, G.FGW] = camera.project_width_to_image(gw[:, 5], depth, K, theta)
    out[:, G.GAW] = gw[:, 6]
    return out


def inside_image(g_px: np.ndarray, width: int, height: int) -> np.ndarray:
    """(K,) bool: the grasp rectangle lies inside the image."""
    if len(g_px) == 0:
        return np.zeros(0, dtype=bool)
    c = G.to_corners(g_px)
    return ((c[..., 0] >= 0) & (c[..., 0] <= width - 1) & (c[..., 1] >= 0) & (c[..., 1] <= height - 1)).all(axis=1)
