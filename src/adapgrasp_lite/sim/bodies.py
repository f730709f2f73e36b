"""The PyBullet bodies of scene objects: each part of a catalogue object (box, lying cylinder,
standing cylinder, sphere, capsule) as a collision and a visual shape in the object frame, and one
multi-body per object with its profile's mass, centre of mass, friction and contact stiffness.

Frames and units as in `sim.physics`: metres, kilograms; an object's frame has x along its
graspable axis and z = 0 at its bottom (see `synth.catalogue`), its pose in a scene is
(position [x, y, 0], yaw).
"""
from __future__ import annotations

import math

from adapgrasp_lite.sim.bullet import p


def yaw_quat(yaw: float):
    """The quaternion (x, y, z, w) of a turn by `yaw` radians about world z."""
    return p.getQuaternionFromEuler([0.0, 0.0, float(yaw)])


def part_shape(part: dict) -> tuple[int, dict, list, list]:
    """(shape type, size kwargs, frame position, frame orientation) of one part in the object frame."""
    shape, size, (ax, ay), yaw = part["shape"], part["size"], part["at"], part.get("yaw", 0.0)
    lying = p.getQuaternionFromEuler([0.0, math.pi / 2, float(yaw)])  # z axis turned onto x, then yaw
    if shape == "box":
        lx, wy, hz = size
        return p.GEOM_BOX, {"halfExtents": [lx / 2, wy / 2, hz / 2]}, [ax, ay, hz / 2], list(yaw_quat(yaw))
    if shape == "cyl":
        length, d = size
        return p.GEOM_CYLINDER, {"radius": d / 2, "length": length}, [ax, ay, d / 2], list(lying)
    if shape == "cylz":
        d, hz = size
        return p.GEOM_CYLINDER, {"radius": d / 2, "length": hz}, [ax, ay, hz / 2], list(yaw_quat(yaw))
    if shape == "sphere":
        (d,) = size
        return p.GEOM_SPHERE, {"radius": d / 2}, [ax, ay, d / 2], [0, 0, 0, 1]
    if shape == "capsule":
        length, d = size
        if length < d:
            raise ValueError(f"capsule length {length} shorter than its diameter {d}")
        return p.GEOM_CAPSULE, {"radius": d / 2, "length": length - d}, [ax, ay, d / 2], list(lying)
    raise ValueError(f"unknown part shape {shape!r} (box, cyl, cylz, sphere, capsule)")


def add_object(cid: int, obj: dict, static: bool = False) -> int:
    """Create the body of one scene object (a dict as in a scene JSON: parts, pose, profile);
    `static` makes it immovable (mass 0). Returns the body id.

    A part with `"collide": false` is drawn only, one with `"visual": false` collides only
    (a grape bunch is drawn as berries and collides as its envelope).
    """
    def arrays(parts):
        a = {"shapeTypes": [], "radii": [], "halfExtents": [], "lengths": [], "pos": [], "orn": [], "rgba": []}
        for part in parts:
            t, kw, pos, orn = part_shape(part)
            a["shapeTypes"].append(t)
            a["radii"].append(kw.get("radius", 0.0))
            a["halfExtents"].append(kw.get("halfExtents", [0.0, 0.0, 0.0]))
            a["lengths"].append(kw.get("length", 0.0))
            a["pos"].append(pos)
            a["orn"].append(orn)
            a["rgba"].append([*part["color"], 1.0])
        return a

    c = arrays([pt for pt in obj["parts"] if pt.get("collide", True)])
    v = arrays([pt for pt in obj["parts"] if pt.get("visual", True)])
    col = p.createCollisionShapeArray(shapeTypes=c["shapeTypes"], radii=c["radii"], halfExtents=c["halfExtents"],
                                      lengths=c["lengths"], collisionFramePositions=c["pos"],
                                      collisionFrameOrientations=c["orn"], physicsClientId=cid)
    vis = p.createVisualShapeArray(shapeTypes=v["shapeTypes"], radii=v["radii"], halfExtents=v["halfExtents"],
                                   lengths=v["lengths"], rgbaColors=v["rgba"], visualFramePositions=v["pos"],
                                   visualFrameOrientations=v["orn"], physicsClientId=cid)
    prof = obj["profile"]
    body = p.createMultiBody(0.0 if static else prof["mass"], col, vis, obj["position"], yaw_quat(obj["yaw"]),
                             baseInertialFramePosition=prof["com"], physicsClientId=cid)
    p.changeDynamics(body, -1, lateralFriction=prof["friction"], spinningFriction=prof["spinning"],
                     rollingFriction=1e-4, contactStiffness=prof["stiffness"], contactDamping=prof["damping"],
                     physicsClientId=cid)
    return body
