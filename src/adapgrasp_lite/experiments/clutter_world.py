"""A high-clutter tray scene in PyBullet, for the safety-optimized strategy (safety paper, Tables I-II).

A `ClutterWorld` is a PyBullet world (DIRECT, CPU renderer) with

    a table (z = 0) and a tray on it, 10 objects dropped into the tray so that they pile up,
    a camera looking straight down from `camera_height` metres (eye-to-hand, as the paper's D415),
    optionally a hand-like object (palm, four fingers, thumb and forearm, skin-coloured) held above
    the pile, optionally carrying an ArUco marker (a textured quad on the back of the palm).

`execute_grasp` runs one planned grasp in it with the floating parallel-jaw gripper of `sim.gripper`
(open to w, descend, close with a force limit or to FGW, lift), recording every contact with an object
other than the target. The objects are instances of the synthetic catalogue (seen split only).

Units: metres, radians; world z up; the camera frame and pixels follow `camera` (OpenCV).
"""
from __future__ import annotations

import math
import os
import shutil
import tempfile
from dataclasses import dataclass

import numpy as np

from adapgrasp_lite.core import camera
from adapgrasp_lite.core import mechanics

SKIN = (0.87, 0.67, 0.55, 1.0)
MARKER_DICT = "DICT_4X4_50"
MARKER_ID = 7
# Seeds of the safety tables' scenes and hand poses (scene i uses SCENE_SEED + i).
SCENE_SEED, HAND_SEED = 7000, 8000


@dataclass(frozen=True)
class WorldConfig:
    """Geometry of the clutter set-up (metres, degrees, pixels)."""

    width: int = 640
    height: int = 480
    fov_deg: float = 45.0
    camera_height: float = 0.60      # camera above the table, looking straight down
    near: float = 0.1
    far: float = 2.0
    tray_inner: float = 0.30         # inner side of the square tray
    tray_wall: float = 0.05          # wall height
    tray_thickness: float = 0.01
    drop_height: tuple = (0.08, 0.30)  # objects are released this high above the tray floor
    drop_spread: float = 0.045       # ... within this distance of the tray centre, so that they pile up
    settle_steps: int = 240
    marker_size: float = 0.05        # side of the black marker square on the palm
    time_step: float = 1.0 / 240.0


@dataclass
class SimFrame:
    """One rendered frame.

    rgb (H, W, 3) uint8; depth (H, W) float32 metres (camera z); mask (H, W) int32 instance ids
    (0 = background, table or tray; i = objects[i - 1]; `hand_id` for the hand and its marker).
    """

    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    hand_id: int = -1


def _obj_quad(path: str) -> None:
    """A unit square in z = 0 with texture coordinates, as an OBJ mesh (PyBullet maps textures on meshes)."""
    with open(path, "w") as f:
        f.write("v -0.5 -0.5 0\nv 0.5 -0.5 0\nv 0.5 0.5 0\nv -0.5 0.5 0\n"
                "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n"
                "f 1/1/1 2/2/1 3/3/1\nf 1/1/1 3/3/1 4/4/1\n")


def marker_image(marker_id: int = MARKER_ID, pixels: int = 200, border: float = 0.25,
                 dictionary: str = MARKER_DICT) -> np.ndarray:
    """The printed marker: `cv2.aruco.generateImageMarker` with a white quiet zone of `border` x side, (N, N) uint8."""
    import cv2

    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    m = cv2.aruco.generateImageMarker(d, marker_id, pixels)
    pad = int(round(border * pixels))
    out = np.full((pixels + 2 * pad, pixels + 2 * pad), 255, dtype=np.uint8)
    out[pad:pad + pixels, pad:pad + pixels] = m
    return out


@dataclass(frozen=True)
class HandPose:
    """Where the hand is held: palm centre (x, y, z) world metres, yaw and tilt (roll, pitch) radians."""

    x: float
    y: float
    z: float
    yaw: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0


class ClutterWorld:
    """A tray of piled objects under a top-down camera. Use as a context manager (disconnects)."""

    def __init__(self, seed: int, n_objects: int = 10, config: WorldConfig = WorldConfig()):
        from adapgrasp_lite.sim.bullet import p

        self.p = p
        self.config = config
        self.rng = np.random.default_rng(seed)
        self.client = p.connect(p.DIRECT)
        self._tmp = tempfile.mkdtemp(prefix="adapgrasp_clutter_")
        c = self.client
        p.setGravity(0, 0, -9.81, physicsClientId=c)
        p.setTimeStep(config.time_step, physicsClientId=c)
        p.setPhysicsEngineParameter(deterministicOverlappingPairs=1, physicsClientId=c)
        self.K = camera.intrinsics_from_fov(config.fov_deg, config.width, config.height)
        self.cam_to_world = camera.look_at([0, 0, config.camera_height], [0, 0, 0], [0, 1, 0])
        self._view = camera.view_matrix(self.cam_to_world)
        self._proj = p.computeProjectionMatrixFOV(config.fov_deg, config.width / config.height,
                                                  config.near, config.far)
        self.static = [self._box([0.6, 0.6, 0.01], [0, 0, -0.01], (0.55, 0.5, 0.45, 1))]  # table, top at z=0
        self._build_tray()
        self.objects: list[int] = []
        self.categories: list[int] = []
        self.hand: int | None = None
        self.marker: int | None = None
        self.marker_corners = None
        from adapgrasp_lite.core.catalogue import SEEN_IDS

        for cat in self.rng.choice(SEEN_IDS, size=n_objects, replace=n_objects > len(SEEN_IDS)):
            self._drop_object(cat)
            self.step(40)
        self.step(config.settle_steps)
        self.remove_outside()

    # --- building ---------------------------------------------------------------------------
    def _box(self, half, pos, rgba, mass=0.0, orn=(0, 0, 0, 1)):
        p, c = self.p, self.client
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=c)
        return p.createMultiBody(mass, col, vis, basePosition=pos, baseOrientation=orn, physicsClientId=c)

    def _build_tray(self):
        cfg = self.config
        a, t, h = cfg.tray_inner / 2, cfg.tray_thickness / 2, cfg.tray_wall / 2
        col = (0.35, 0.38, 0.42, 1)
        self.floor_z = cfg.tray_thickness
        self.static.append(self._box([a + 2 * t, a + 2 * t, t], [0, 0, t], col))
        for sx, sy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            half = [t, a + 2 * t, h] if sx else [a + 2 * t, t, h]
            self.static.append(self._box(half, [sx * (a + t), sy * (a + t), 2 * t + h], col))

    def _drop_object(self, category: int):
        """One instance of a catalogue category (`synth.scene.instantiate`, `bodies.add_object`), released
        above the tray with a random yaw and a small tilt, so that it lands on what is already there."""
        from adapgrasp_lite.sim import bodies
        from adapgrasp_lite.data.synth import scene as synth_scene

        p, c, r = self.p, self.client, self.rng
        a = self.config.drop_spread
        k = len(self.objects)
        obj = synth_scene.instantiate(int(category), r, [0.0, 0.0, 0.0], 0.0, str(category), k + 1)
        b = bodies.add_object(c, obj)
        pos = [r.uniform(-a, a), r.uniform(-a, a), self.floor_z + r.uniform(*self.config.drop_height)]
        orn = p.getQuaternionFromEuler([r.uniform(-0.3, 0.3), r.uniform(-0.3, 0.3), r.uniform(-np.pi, np.pi)])
        p.resetBasePositionAndOrientation(b, pos, orn, physicsClientId=c)
        self.objects.append(b)
        self.categories.append(int(category))

    def add_hand(self, pose: HandPose, marker: bool = False):
        """Place the hand-like object (static, held in the air) at `pose`, with a marker on the palm's back."""
        p, c = self.p, self.client
        self.remove_hand()
        ph = [0.042, 0.048, 0.012]  # palm half extents: x across, y toward the fingers, z thickness
        parts = [(ph, [0, 0, 0], (0, 0, 0))]
        for k, fx in enumerate((-0.03, -0.01, 0.01, 0.03)):
            ln = (0.030, 0.036, 0.034, 0.026)[k]
            parts.append(([0.0085, ln, 0.0085], [fx, ph[1] + ln, -0.002], (0.12, 0, 0)))
        parts.append(([0.009, 0.028, 0.009], [ph[0] + 0.018, -0.005, -0.002], (0, 0, -0.7)))  # thumb
        parts.append(([0.034, 0.13, 0.028], [0, -ph[1] - 0.13, 0.01], (0, 0, 0)))  # forearm, out of the tray
        col = p.createCollisionShapeArray(
            [p.GEOM_BOX] * len(parts), halfExtents=[q[0] for q in parts],
            collisionFramePositions=[q[1] for q in parts],
            collisionFrameOrientations=[p.getQuaternionFromEuler(q[2]) for q in parts], physicsClientId=c)
        vis = p.createVisualShapeArray(
            [p.GEOM_BOX] * len(parts), halfExtents=[q[0] for q in parts],
            visualFramePositions=[q[1] for q in parts],
            visualFrameOrientations=[p.getQuaternionFromEuler(q[2]) for q in parts], physicsClientId=c)
        orn = p.getQuaternionFromEuler([pose.roll, pose.pitch, pose.yaw])
        self.hand = p.createMultiBody(0, col, vis, basePosition=[pose.x, pose.y, pose.z], baseOrientation=orn,
                                      physicsClientId=c)
        p.changeVisualShape(self.hand, -1, rgbaColor=SKIN, physicsClientId=c)
        if marker:
            side = self.config.marker_size * 1.5  # the printed square with its white quiet zone
            png, obj = os.path.join(self._tmp, "marker.png"), os.path.join(self._tmp, "quad.obj")
            if not os.path.exists(png):
                import cv2

                cv2.imwrite(png, cv2.cvtColor(marker_image(border=0.25), cv2.COLOR_GRAY2BGR))
                _obj_quad(obj)
            vis_m = p.createVisualShape(p.GEOM_MESH, fileName=obj, meshScale=[side, side, 1], physicsClientId=c)
            mpos, morn = p.multiplyTransforms([pose.x, pose.y, pose.z], orn, [0, 0, ph[2] + 0.0008],
                                              [0, 0, 0, 1])
            self.marker = p.createMultiBody(0, -1, vis_m, basePosition=mpos, baseOrientation=morn,
                                            physicsClientId=c)
            half = self.config.marker_size / 2  # the black square's corners, world frame
            self.marker_corners = np.array([p.multiplyTransforms(mpos, morn, [sx * half, sy * half, 0], [0, 0, 0, 1])[0]
                                            for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
            tex = p.loadTexture(png, physicsClientId=c)
            p.changeVisualShape(self.marker, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1], physicsClientId=c)

    def remove_hand(self):
        for b in (self.hand, self.marker):
            if b is not None:
                self.p.removeBody(b, physicsClientId=self.client)
        self.hand = self.marker = None
        self.marker_corners = None

    def marker_in_view(self) -> bool:
        """Do all four corners of the marker's black square project inside the image (in front of the camera)?"""
        if self.marker_corners is None:
            return False
        uvz = camera.world_to_pixel(self.marker_corners, self.K, self.cam_to_world)
        return bool(np.all((uvz[:, 0] >= 0) & (uvz[:, 0] <= self.config.width - 1) & (uvz[:, 1] >= 0)
                           & (uvz[:, 1] <= self.config.height - 1)))

    # --- running ------------------------------------------------------------------------------
    def step(self, n: int = 1):
        for _ in range(n):
            self.p.stepSimulation(physicsClientId=self.client)

    def position(self, body) -> np.ndarray:
        return np.asarray(self.p.getBasePositionAndOrientation(body, physicsClientId=self.client)[0])

    def in_tray(self, body) -> bool:
        x, y, z = self.position(body)
        a = self.config.tray_inner / 2 + 0.005
        return abs(x) <= a and abs(y) <= a and z > 0.0

    def remove(self, body):
        self.p.removeBody(body, physicsClientId=self.client)
        self.objects.remove(body)

    def remove_outside(self) -> int:
        """Remove objects that left the tray (knocked out or fell over a wall); returns how many."""
        out = [b for b in self.objects if not self.in_tray(b)]
        for b in out:
            self.remove(b)
        return len(out)

    def render(self) -> SimFrame:
        """RGB, depth and instance mask from the top-down camera (TinyRenderer, CPU)."""
        p, cfg = self.p, self.config
        _, _, rgba, zbuf, seg = p.getCameraImage(cfg.width, cfg.height, self._view, self._proj,
                                                 renderer=p.ER_TINY_RENDERER, physicsClientId=self.client)
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(cfg.height, cfg.width, 4)[..., :3].copy()
        depth = camera.linearize_depth(np.asarray(zbuf).reshape(cfg.height, cfg.width), cfg.near, cfg.far)
        seg = np.asarray(seg).reshape(cfg.height, cfg.width)
        body = seg & ((1 << 24) - 1)
        body[seg < 0] = -1
        mask = np.zeros(seg.shape, dtype=np.int32)
        for i, b in enumerate(self.objects, start=1):
            mask[body == b] = i
        hand_id = len(self.objects) + 1
        for b in (self.hand, self.marker):
            if b is not None:
                mask[body == b] = hand_id
        return SimFrame(rgb, depth, mask, hand_id if self.hand is not None else -1)

    def close(self):
        try:
            self.p.disconnect(physicsClientId=self.client)
        finally:
            shutil.rmtree(self._tmp, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# --- the gripper -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class GripperConfig:
    """How the floating gripper (`sim.gripper.Gripper`) executes a clutter grasp (metres, newtons, m/s)."""

    kind: str = "compliant"          # `mechanics.GRIPPERS` entry
    grip_depth: float = 0.015        # the jaws close this far below the grasp point's surface
    clearance: float = 0.004         # the pads stay this far above the tray floor
    approach_height: float = 0.10    # start of the descent above the grasp point
    speed: float = 0.4               # descent and lift
    close_force: float = 10.0        # closing without FGW: each finger pushes at most this (mechanics.FIRM_FORCE)
    close_speed: float = 0.15        # each finger, m/s
    settle_steps: int = 30           # after the fingers could have met
    lift: float = 0.10
    success_rise: float = 0.06       # an object that rose this much with the gripper is grasped


def _hold_orientation(world: ClutterWorld, g) -> None:
    """Re-create the gripper's fixed constraint with the yaw as the *child* (world-side) frame.

    `gripper.Gripper` (as of this writing) passes its orientation positionally as the constraint's
    parent frame and later as its child frame, which cancel: the gripper keeps yaw 0 whatever is
    asked. Replacing the constraint here makes `move_to` hold the commanded yaw; it stays correct
    once `sim.gripper` is fixed.
    """
    p = world.p
    pos, _ = p.getBasePositionAndOrientation(g.body, physicsClientId=world.client)
    p.removeConstraint(g.constraint, physicsClientId=world.client)
    p.resetBasePositionAndOrientation(g.body, pos, g._quat, physicsClientId=world.client)
    g.constraint = p.createConstraint(g.body, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], pos,
                                      childFrameOrientation=g._quat, physicsClientId=world.client)


def execute_grasp(world: ClutterWorld, plan, target: int | None, config: GripperConfig = GripperConfig()) -> dict:
    """Open to plan.init_width above the grasp, descend, close (to plan.final_width, or with the force
    limit when it is None), lift; record every contact of the gripper with a non-target object during
    the descent and the closing.

    plan: `execution.GraspPlan` (world = robot frame) or anything with position_robot, yaw,
    init_width, final_width. target: the body the grasp is meant for (None when the grasp centre lies
    on no object; then every contact with an object is a collision).
    Returns dict(success, grasped [bodies lifted], collision, collided_with [bodies], grasp_z).
    """
    from adapgrasp_lite.sim.gripper import Gripper

    cfg = config
    spec = mechanics.gripper_spec(cfg.kind)
    dt = world.config.time_step
    x, y, z = (float(v) for v in plan.position_robot)
    gz = max(z - cfg.grip_depth, world.floor_z + cfg.clearance + spec.pad_radius)
    top = gz + cfg.approach_height
    others = [b for b in world.objects if b != target]
    collided: set = set()
    g = Gripper(world.client, spec, [x, y, top], float(plan.yaw), float(plan.init_width))
    _hold_orientation(world, g)
    world.step(10)
    n = max(1, int(math.ceil(cfg.approach_height / (cfg.speed * dt))))
    for k in range(1, n + 1):  # descent
        g.move_to([x, y, top - cfg.approach_height * k / n])
        world.step(1)
        collided |= g.touching() & set(others)
    for _ in range(15):  # the palm lags the commanded path by a few millimetres: let it arrive
        world.step(1)
        collided |= g.touching() & set(others)
    if plan.final_width is None:
        g.command_width(0.0, force=cfg.close_force, speed=cfg.close_speed)
    else:
        g.command_width(float(plan.final_width), speed=cfg.close_speed)
    steps = int(math.ceil(float(plan.init_width) / 2 / cfg.close_speed / dt)) + cfg.settle_steps
    for _ in range(steps):  # closing
        world.step(1)
        collided |= g.touching() & set(others)
    before = {b: world.position(b)[2] for b in world.objects}
    n = max(1, int(math.ceil(cfg.lift / (cfg.speed * dt))))
    for k in range(1, n + 1):
        g.move_to([x, y, gz + cfg.lift * k / n])
        world.step(1)
    world.step(20)
    touching = g.touching()
    lifted = [b for b in world.objects if world.position(b)[2] - before[b] > cfg.success_rise and b in touching]
    p = world.p
    p.removeConstraint(g.constraint, physicsClientId=world.client)
    p.removeBody(g.body, physicsClientId=world.client)
    for b in lifted:
        world.remove(b)
    world.step(30)
    return {"success": bool(lifted), "grasped": lifted, "collision": bool(collided),
            "collided_with": sorted(collided), "grasp_z": float(gz)}
