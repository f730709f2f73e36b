"""Random scenes: object instances from the catalogue placed on the table under a top-down camera.

A scene is a plain dict (it is saved as the image's scene JSON):

    image_size      [W, H]
    K               3x3 intrinsics, pixels
    cam_to_world    4x4, OpenCV camera axes (z along the view), metres
    near, far       render clip planes, m
    table_color, light_direction
    objects         list of object dicts: category, name, key (label-file key), instance (mask id),
                    position [x, y, 0], yaw, parts (scaled, coloured), round, profile
                    (mass, com, friction, spinning, stiffness, damping, damage_force, kind), and
                    after `annotate_scene`: grasps_world (rows x, y, z, yaw, open width, FGW, GAW;
                    metres, radians, world frame: what `sim.run_grasp_trial` takes) and grasps_px
                    (rows of the (K, 7) pixel grasp array, as in the label file)
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from adapgrasp_lite.core import camera
from adapgrasp_lite.sim import physics as sim
from adapgrasp_lite.data.synth import annotate
from adapgrasp_lite.core.catalogue import CATALOGUE, COLOR_JITTER, SCALE_RANGE, SEEN_IDS, UNSEEN_IDS
from adapgrasp_lite.core import mechanics

WIDTH, HEIGHT = 640, 480
FOV_DEG = 45.0                                # vertical field of view (RealSense D435 colour: 42)
CAMERA_HEIGHTS = (0.45, 0.55, 0.65, 0.75)     # multi-distance, m (+- 0.02 jitter)
OBJECTS_P = (0.3, 0.25, 0.2, 0.15, 0.1)       # P(1 .. 5 objects) for seen splits
UNSEEN_OBJECTS_P = (0.5, 0.3, 0.2)            # P(1 .. 3 objects) for the unseen split
GAP = 0.015                                   # free space kept between object footprints, m
MARGIN_PX = 12                                # object footprints stay this far inside the image


def instantiate(cat_id: int, rng: np.random.Generator, position, yaw: float, key: str, instance: int) -> dict:
    """One instance of a category: scale and colours drawn, mass drawn in its range, the profile attached."""
    c = CATALOGUE[cat_id]
    s = float(rng.uniform(*SCALE_RANGE))
    parts = []
    for pt in c["parts"]:
        col = np.clip(np.asarray(pt["color"]) + rng.uniform(-COLOR_JITTER, COLOR_JITTER, 3), 0, 1)
        part = {"shape": pt["shape"], "size": [round(v * s, 6) for v in pt["size"]],
                "at": [round(v * s, 6) for v in pt["at"]], "yaw": pt["yaw"], "color": [round(float(v), 4) for v in col]}
        for flag in ("collide", "visual"):
            if flag in pt:
                part[flag] = bool(pt[flag])
        parts.append(part)
    solid = [pt for pt in parts if pt.get("collide", True)]
    vols = np.array([_volume(pt) for pt in solid])
    zc = np.array([annotate.part_height(pt) / 2 for pt in solid])
    mass = float(rng.uniform(*c["mass"]))
    profile = {"mass": round(mass, 5), "com": [round(c["com_x"] * s, 6), 0.0, round(float(vols @ zc / vols.sum()), 6)],
               "friction": c["friction"], "spinning": c["spinning"], "stiffness": c["stiffness"],
               "damping": c["damping"], "damage_force": c["damage_force"], "kind": c["kind"]}
    return {"category": cat_id, "name": c["name"], "key": key, "instance": instance,
            "position": [round(float(position[0]), 6), round(float(position[1]), 6), 0.0],
            "yaw": round(float(yaw), 6), "scale": round(s, 5), "round": c["round"], "parts": parts,
            "profile": profile}


def _volume(pt) -> float:
    sz = pt["size"]
    return {"box": lambda: sz[0] * sz[1] * sz[2], "cyl": lambda: math.pi * sz[1] ** 2 / 4 * sz[0],
            "cylz": lambda: math.pi * sz[0] ** 2 / 4 * sz[1], "sphere": lambda: math.pi * sz[0] ** 3 / 6,
            "capsule": lambda: math.pi * sz[1] ** 2 / 4 * (sz[0] - sz[1]) + math.pi * sz[1] ** 3 / 6}[pt["shape"]]()


def sample_camera(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(K, cam_to_world) of a top-down camera at one of the CAMERA_HEIGHTS, turned at random about z."""
    h = float(rng.choice(CAMERA_HEIGHTS) + rng.uniform(-0.02, 0.02))
    xy = rng.uniform(-0.03, 0.03, 2)
    a = rng.uniform(-np.pi, np.pi)
    T = camera.look_at([xy[0], xy[1], h], [xy[0], xy[1], 0.0], [math.cos(a), math.sin(a), 0.0])
    return camera.intrinsics_from_fov(FOV_DEG, WIDTH, HEIGHT), T


def world_footprint(obj: dict) -> np.ndarray:
    """Footprint vertices of an object in world xy, (M, 2)."""
    f = annotate.object_footprint(obj)
    c, s = math.cos(obj["yaw"]), math.sin(obj["yaw"])
    return f @ np.array([[c, s], [-s, c]]) + obj["position"][:2]


def _rect(points) -> tuple:
    """Minimum-area rectangle of points (cv2 RotatedRect), grown by GAP on every side."""
    (cx, cy), (w, h), a = cv2.minAreaRect(np.asarray(points, dtype=np.float32))
    return (cx, cy), (w + 2 * GAP, h + 2 * GAP), a


def _overlaps(r1, r2) -> bool:
    return cv2.rotatedRectangleIntersection(r1, r2)[0] != cv2.INTERSECT_NONE


def sample_scene(rng: np.random.Generator, unseen: bool = False) -> dict:
    """A random scene: camera, 1..5 objects of seen categories (1..3 unseen ones if `unseen`)."""
    K, T = sample_camera(rng)
    ids = UNSEEN_IDS if unseen else SEEN_IDS
    probs = UNSEEN_OBJECTS_P if unseen else OBJECTS_P
    n = int(rng.choice(len(probs), p=probs)) + 1
    depth = T[2, 3]
    objects, rects, used = [], [], {}
    for _ in range(n):
        # the category is drawn once per object and kept while its placement is retried, so that
        # large objects are not crowded out by small ones (the category distribution stays flat)
        free = [c for c in ids if used.get(c, 0) < 2]  # keys "c" and "ca" only: at most two of a category
        cat = int(rng.choice(free))
        for _try in range(40):
            yaw = float(rng.uniform(-np.pi, np.pi))
            uv = rng.uniform([MARGIN_PX, MARGIN_PX], [WIDTH - MARGIN_PX, HEIGHT - MARGIN_PX])
            pos = camera.camera_to_world(camera.pixel_to_camera(uv[0], uv[1], depth, K), T)
            key = str(cat) + ("a" if used.get(cat, 0) == 1 else "")
            obj = instantiate(cat, rng, (pos[0], pos[1]), yaw, key, len(objects) + 1)
            foot = world_footprint(obj)
            top = max(annotate.part_height(pt) for pt in obj["parts"])
            pts3 = np.concatenate([np.c_[foot, np.zeros(len(foot))], np.c_[foot, np.full(len(foot), top)]])
            pix = camera.world_to_pixel(pts3, K, T)  # the top of a tall object looks larger
            if (pix[:, 0].min() < MARGIN_PX or pix[:, 0].max() > WIDTH - 1 - MARGIN_PX
                    or pix[:, 1].min() < MARGIN_PX or pix[:, 1].max() > HEIGHT - 1 - MARGIN_PX):
                continue
            r = _rect(foot)
            if any(_overlaps(r, q) for q in rects):
                continue
            objects.append(obj)
            rects.append(r)
            used[cat] = used.get(cat, 0) + 1
            break
    table = np.clip(np.asarray(sim.TABLE_COLOR) + rng.uniform(-0.12, 0.12, 3), 0, 1)
    light = [float(v) for v in rng.uniform([-0.5, -0.5, 0.8], [0.5, 0.5, 1.2])]
    return {"image_size": [WIDTH, HEIGHT], "K": K.round(6).tolist(), "cam_to_world": T.round(9).tolist(),
            "near": sim.NEAR, "far": sim.FAR, "table_color": [round(float(v), 4) for v in table],
            "light_direction": [round(v, 4) for v in light], "objects": objects}


def annotate_scene(scene: dict, rng: np.random.Generator, gripper="compliant") -> None:
    """Add `grasps_world` (K, 7 rows) and `grasps_px` (K, 7 rows) to every object of `scene`, in place.

    Grasps whose rectangle leaves the image are dropped (from both lists).
    """
    spec = mechanics.gripper_spec(gripper)
    K, T = np.asarray(scene["K"]), np.asarray(scene["cam_to_world"])
    W, H = scene["image_size"]
    for obj in scene["objects"]:
        gw = annotate.to_world(obj, annotate.object_grasps(obj, rng, spec))
        gp = annotate.to_image(gw, K, T, spec.pad_size)
        keep = annotate.inside_image(gp, W, H)
        obj["grasps_world"] = gw[keep].round(6).tolist()
        obj["grasps_px"] = gp[keep].round(3).tolist()
