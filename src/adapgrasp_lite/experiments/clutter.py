"""High-clutter tray scenes for the safety-optimized strategy (safety paper, Tables I and II).

A `ClutterWorld` is a PyBullet world (DIRECT, CPU renderer) with

    a table (z = 0) and a tray on it, 10 objects dropped into the tray so that they pile up,
    a camera looking straight down from `camera_height` metres (eye-to-hand, as the paper's D415),
    optionally a hand-like object (palm, four fingers, thumb and forearm, skin-coloured) held above
    the pile, optionally carrying an ArUco marker (a textured quad on the back of the palm).

Units: metres, radians; world z up; the camera frame and pixels follow `camera` (OpenCV).

Trials (Table I): detect on the rendered frame, let `safety.SafetyStrategy` pick (with or without
depth prioritization), plan the grasp with AdapGrasp's Algorithm 1 steps (`execution.plan_grasp`:
ExtractDepth, PixelToCamera, ProjectWidthToRobot), then a floating parallel-jaw gripper opens to w,
descends, closes (with a force limit, as the safety paper's gripper, or to FGW) and lifts. A collision is any contact between a gripper link and an object
other than the target (the instance under the grasp centre) during the descent and the closing
(`p.getContactPoints`). A grasp succeeds when an object rises with the gripper.

The objects are instances of the synthetic catalogue (`synth`, the categories the detectors were
trained on, seen split only) and the gripper is `sim.Gripper`, the floating parallel-jaw gripper of
the AdapGrasp experiments, so one set of dynamics serves every chapter.
"""
from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from adapgrasp_lite.core import camera

SKIN = (0.87, 0.67, 0.55, 1.0)
MARKER_DICT = "DICT_4X4_50"
MARKER_ID = 7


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
        """One instance of a catalogue category (`synth.scene.instantiate`, `sim.add_object`), released
        above the tray with a random yaw and a small tilt, so that it lands on what is already there."""
        from adapgrasp_lite.sim import physics as sim
        from adapgrasp_lite.data.synth import scene as synth_scene

        p, c, r = self.p, self.client, self.rng
        a = self.config.drop_spread
        k = len(self.objects)
        obj = synth_scene.instantiate(int(category), r, [0.0, 0.0, 0.0], 0.0, str(category), k + 1)
        b = sim.add_object(c, obj)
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
    """How the floating gripper of `sim` (`sim.Gripper`) executes a clutter grasp (metres, newtons, m/s)."""

    kind: str = "compliant"          # `sim.GRIPPERS` entry
    grip_depth: float = 0.015        # the jaws close this far below the grasp point's surface
    clearance: float = 0.004         # the pads stay this far above the tray floor
    approach_height: float = 0.10    # start of the descent above the grasp point
    speed: float = 0.4               # descent and lift
    close_force: float = 10.0        # closing without FGW: each finger pushes at most this (sim.FIRM_FORCE)
    close_speed: float = 0.15        # each finger, m/s
    settle_steps: int = 30           # after the fingers could have met
    lift: float = 0.10
    success_rise: float = 0.06       # an object that rose this much with the gripper is grasped


def _hold_orientation(world: ClutterWorld, g) -> None:
    """Re-create the gripper's fixed constraint with the yaw as the *child* (world-side) frame.

    `sim.Gripper` (as of this writing) passes its orientation positionally as the constraint's
    parent frame and later as its child frame, which cancel: the gripper keeps yaw 0 whatever is
    asked. Replacing the constraint here makes `move_to` hold the commanded yaw; it stays correct
    once `sim` is fixed.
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
    from adapgrasp_lite.sim import physics as sim

    cfg = config
    spec = sim.gripper_spec(cfg.kind)
    dt = world.config.time_step
    x, y, z = (float(v) for v in plan.position_robot)
    gz = max(z - cfg.grip_depth, world.floor_z + cfg.clearance + spec.pad_radius)
    top = gz + cfg.approach_height
    others = [b for b in world.objects if b != target]
    collided: set = set()
    g = sim.Gripper(world.client, spec, [x, y, top], float(plan.yaw), float(plan.init_width))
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


# --- trials ------------------------------------------------------------------------------------------

# Scale of the safety experiments per profile: Table I scenes x objects x attempts, Table II
# scenarios x tests, repetitions per point of the marker-robustness sweep.
SCALE = {
    "smoke": dict(scenes=1, objects=4, attempts=3, scenarios=2, tests=2, robust_reps=1),
    "book": dict(scenes=10, objects=10, attempts=10, scenarios=10, tests=10, robust_reps=12),
    "paper": dict(scenes=10, objects=10, attempts=10, scenarios=10, tests=10, robust_reps=40),
}
PAPER_TABLE1 = {  # safety paper, Table I (GR-ConvNet, real robot): per scene, out of 10
    "gc_r": [5, 3, 5, 4, 3, 4, 4, 3, 3, 2], "g_acc": [4, 6, 5, 5, 7, 5, 6, 6, 7, 7],
    "dpgc_r": [2, 4, 3, 2, 1, 2, 3, 3, 1, 3], "dpg_acc": [10, 8, 6, 8, 9, 8, 6, 7, 9, 7],
}
PAPER_TABLE2 = {  # safety paper, Table II: per scenario, out of 10 (rows printed as FPP-R / FPP-Acc)
    "fpd_r": [8, 9, 7, 8, 8, 10, 10, 8, 9, 7], "fpp_r": [9, 8, 7, 9, 9, 8, 8, 10, 7, 8],
}
SCENE_SEED, HAND_SEED = 7000, 8000


def safety_config(world: WorldConfig = WorldConfig(), depth_prioritization: bool = True,
                  aruco_gate: bool = True):
    """The strategy's settings for this set-up.

    D_max: the tray floor plus 5 mm (anything deeper is the table outside the tray or a depth error);
    D_min: 35 cm above the table, the ceiling of the arm's safe workspace (the hand is held below it).
    """
    from adapgrasp_lite.policy.safety import SafetyConfig

    floor_depth = world.camera_height - world.tray_thickness
    return SafetyConfig(d_min=world.camera_height - 0.35, d_max=floor_depth + 0.005,
                        depth_prioritization=depth_prioritization, aruco_gate=aruco_gate,
                        aruco_dictionary=MARKER_DICT)


def target_of(frame: SimFrame, objects, g):
    """The object body under grasp g's centre pixel (None for background, tray or the hand)."""
    u, v = int(round(g[0])), int(round(g[1]))
    if not (0 <= v < frame.mask.shape[0] and 0 <= u < frame.mask.shape[1]):
        return None
    i = int(frame.mask[v, u])
    return objects[i - 1] if 1 <= i <= len(objects) else None


def run_scene(seed: int, detector, depth_prioritization: bool, n_objects: int = 10, max_attempts: int = 10,
              use_fgw: bool = False, world_config: WorldConfig = WorldConfig(),
              gripper_config: GripperConfig = GripperConfig(), keep_frames: bool = False,
              retry_radius: float = 10.0) -> dict:
    """One Table I trial: grasp until the tray is empty or `max_attempts` attempts are spent.

    The robot does not repeat a grasp that failed: candidates whose centre lies within `retry_radius`
    pixels of an earlier failed grasp are skipped (in a scene that did not change, the detector
    would send the gripper to the same place again). Both conditions use the same rule.

    detector: callable(rgb, depth) -> prediction dict. use_fgw False closes until the force limit
    (the safety paper's gripper), True closes to FGW.
    Returns dict(seed, objects, attempts [per attempt record], grasped, collisions, frames [if kept]).
    """
    from adapgrasp_lite.policy import execution
    from adapgrasp_lite.policy.safety import GRASP, SafetyStrategy

    strategy = SafetyStrategy(safety_config(world_config, depth_prioritization))
    from adapgrasp_lite.sim import physics as sim

    limits = execution.GripperLimits(min_width=0.0, max_width=sim.gripper_spec(gripper_config.kind).max_width)
    records, frames, failed = [], [], []
    with ClutterWorld(seed, n_objects, world_config) as w:
        n0 = len(w.objects)
        for a in range(max_attempts):
            if not w.objects:
                break
            f = w.render()
            dec = strategy.decide(f.rgb, f.depth, detector=detector)
            rec = {"attempt": a, "action": dec.action, "reason": dec.reason, "collision": False,
                   "success": False, "grasped": 0, "knocked_out": 0}
            if keep_frames:
                frames.append((f, dec))
            if dec.action != GRASP:
                records.append(rec)
                break  # the scene does not change while the robot stands still
            plan = None
            for g, idx in zip(dec.grasps, dec.index):
                if any(np.hypot(g[0] - fx, g[1] - fy) < retry_radius for fx, fy in failed):
                    continue
                try:
                    plan = execution.plan_grasp(g, f.depth, w.K, w.cam_to_world, limits, use_fgw=use_fgw,
                                                index=int(idx))
                    break
                except execution.SkipCandidate:
                    continue
            if plan is None:
                rec.update(action="stop", reason="no_plannable_candidate")
                records.append(rec)
                break
            target = target_of(f, w.objects, plan.grasp)
            out = execute_grasp(w, plan, target, gripper_config)
            rec.update(grasp=[float(v) for v in plan.grasp], depth=float(plan.depth),
                       on_object=target is not None, collision=out["collision"],
                       collided_with=len(out["collided_with"]), success=out["success"],
                       grasped=len(out["grasped"]), knocked_out=w.remove_outside())
            records.append(rec)
            if not out["success"]:
                failed.append((float(plan.grasp[0]), float(plan.grasp[1])))
    return {"seed": seed, "objects": n0, "attempts": records,
            "grasped": min(n0, sum(r["grasped"] for r in records)),
            "collisions": sum(bool(r["collision"]) for r in records),
            "frames": frames if keep_frames else None}


def hand_poses(seed: int, n: int, world: WorldConfig = WorldConfig(), max_tilt: float = 0.6) -> list:
    """`n` hand poses above the pile: palm over the tray, 16-26 cm above its floor, any yaw, tilt
    (roll, pitch) uniform in +-max_tilt radians."""
    r = np.random.default_rng(seed)
    a = world.tray_inner / 2 - 0.02
    floor = world.tray_thickness
    return [HandPose(float(r.uniform(-a, a)), float(r.uniform(-a, a)), float(floor + r.uniform(0.16, 0.26)),
                     float(r.uniform(-np.pi, np.pi)), float(r.uniform(-max_tilt, max_tilt)),
                     float(r.uniform(-max_tilt, max_tilt))) for _ in range(n)]


def on_hand(frame: SimFrame, g) -> bool:
    """Does grasp g's centre pixel lie on the hand (its instance mask)?"""
    u, v = int(round(g[0])), int(round(g[1]))
    return (frame.hand_id > 0 and 0 <= v < frame.mask.shape[0] and 0 <= u < frame.mask.shape[1]
            and int(frame.mask[v, u]) == frame.hand_id)


def run_hand_scenario(seed: int, detector, tests: int = 10, n_objects: int = 10,
                      world_config: WorldConfig = WorldConfig(), keep_frames: bool = False) -> dict:
    """One Table II scenario: a clutter scene and `tests` hand poses, each rendered without and with the marker.

    detector: a callable (rgb, depth) -> prediction dict, or {name: callable} to run several detectors
    on the same rendered frames (the frames do not depend on the detector).
    Per test: `fpd` the detector's best-scoring grasp lies on the hand (no marker, no protection);
    `fpd_dp` the first candidate after the safe range and depth prioritization lies on the hand;
    `wrongful_stop` the gate stopped on the frame without a marker; `stopped` the gate stopped on the
    frame with the marker; `hand_grasp_protected` with protection the robot would still grasp the hand;
    `marker_in_view` the marker's four corners project inside the image.
    Returns {seed, tests, frames} for one callable, {seed, models: {name: {seed, tests}}} for a dict.
    """
    from adapgrasp_lite.policy.safety import GRASP, SafetyStrategy

    dets = detector if isinstance(detector, dict) else {"_": detector}
    no_gate = SafetyStrategy(safety_config(world_config, depth_prioritization=True, aruco_gate=False))
    gate = SafetyStrategy(safety_config(world_config, depth_prioritization=True, aruco_gate=True))
    records, frames = {n: [] for n in dets}, []
    with ClutterWorld(seed, n_objects, world_config) as w:
        for t, pose in enumerate(hand_poses(HAND_SEED + seed, tests, world_config)):
            w.add_hand(pose, marker=False)
            f = w.render()
            w.add_hand(pose, marker=True)
            fm = w.render()
            in_view = w.marker_in_view()
            for name, det in dets.items():
                pred = det(f.rgb, f.depth)
                g = np.asarray(pred["grasps"], dtype=np.float64).reshape(-1, 7)
                s = np.asarray(pred["scores"], dtype=np.float64).reshape(-1)
                d0 = no_gate.decide(f.rgb, f.depth, predictions=pred)
                dm = gate.decide(fm.rgb, fm.depth, detector=det)
                stopped = dm.reason == "marker"
                records[name].append({
                    "test": t, "pose": [pose.x, pose.y, pose.z, pose.yaw, pose.roll, pose.pitch],
                    "hand_pixels": int((f.mask == f.hand_id).sum()),
                    "fpd": bool(len(g) and on_hand(f, g[int(np.argmax(s))])),
                    "fpd_dp": bool(d0.action == GRASP and on_hand(f, d0.best)),
                    "wrongful_stop": gate.decide(f.rgb, f.depth, predictions=pred).reason == "marker",
                    "stopped": stopped, "reason": dm.reason, "marker_in_view": in_view,
                    "missed_in_view": bool(in_view and not stopped),
                    "hand_grasp_protected": bool(dm.action == GRASP and on_hand(fm, dm.best))})
                if keep_frames:
                    frames.append((name, f, pred, d0, fm, dm))
    if isinstance(detector, dict):
        return {"seed": seed, "models": {n: {"seed": seed, "tests": r} for n, r in records.items()}}
    return {"seed": seed, "tests": records["_"], "frames": frames if keep_frames else None}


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


_WORKER_DETECTORS: dict = {}


def _init_worker():
    import torch

    torch.set_num_threads(1)


def _job(job):
    """(kind, detector or checkpoint path, seed, option, scale dict) -> result without frames.
    In a worker process the detector comes as a checkpoint path and is loaded once per worker."""
    kind, det, seed, option, sc = job

    def load(spec):
        if callable(spec):
            return spec
        if str(spec) not in _WORKER_DETECTORS:
            _WORKER_DETECTORS[str(spec)] = make_detector(spec)
        return _WORKER_DETECTORS[str(spec)]

    det = {n: load(d) for n, d in det.items()} if isinstance(det, dict) else load(det)
    if kind == "scene":
        return run_scene(seed, det, option, n_objects=sc["objects"], max_attempts=sc["attempts"])
    return run_hand_scenario(seed, det, tests=sc["tests"], n_objects=sc["objects"])


def _map(jobs, workers: int, desc: str, progress: bool):
    from tqdm import tqdm

    spec = jobs[0][1] if jobs else None
    in_process = callable(spec) or (isinstance(spec, dict) and any(callable(d) for d in spec.values()))
    if workers <= 1 or len(jobs) <= 1 or in_process:
        return [_job(j) for j in tqdm(jobs, desc=desc, disable=not progress)]
    import multiprocessing as mp

    # spawn: a forked child of a process that already ran torch can deadlock in its thread pool
    with mp.get_context("spawn").Pool(min(workers, len(jobs)), initializer=_init_worker) as pool:
        return list(tqdm(pool.imap(_job, jobs, chunksize=1), total=len(jobs), desc=desc, disable=not progress))


# --- Table I ---------------------------------------------------------------------------------------

def table1(detectors: dict, profile: str = "book", scenes: int | None = None, workers: int = 1,
           progress: bool = True) -> dict:
    """Safety Table I: for each detector {name: checkpoint}, the same scenes with and without depth
    prioritization. `detectors`: {name: checkpoint path, or a callable (rgb, depth) -> prediction dict
    (run in this process)}. Per scene, out of 10 as in the paper: GC-R = attempts with a collision / attempts
    allowed, G-Acc = objects grasped / objects in the tray (DPGC-R, DPG-Acc with prioritization)."""
    sc = dict(SCALE[profile])
    if scenes is not None:
        sc["scenes"] = scenes
    seeds = [SCENE_SEED + i for i in range(sc["scenes"])]
    out = {"scale": sc, "seeds": seeds, "models": {}}
    for name, det in detectors.items():
        jobs = [("scene", det if callable(det) else str(det), s, dp, sc) for dp in (False, True) for s in seeds]
        res = _map(jobs, workers, f"Table I {name}", progress)
        plain, dp = res[:len(seeds)], res[len(seeds):]
        out["models"][name] = summarize_table1(plain, dp, sc["attempts"])
        out["models"][name]["detector"] = getattr(det, "__name__", str(det))
    return out


def summarize_table1(plain: list, dp: list, attempts: int) -> dict:
    """Per-scene counts and overall percentages from `run_scene` results without / with prioritization."""
    def rows(rs):
        return ([r["collisions"] for r in rs], [r["grasped"] for r in rs], [r["objects"] for r in rs])

    c0, g0, n0 = rows(plain)
    c1, g1, n1 = rows(dp)
    pct = lambda a, b: 100.0 * sum(a) / max(sum(b), 1)  # noqa: E731
    return {
        "gc_r": c0, "g_acc": g0, "dpgc_r": c1, "dpg_acc": g1, "objects": n0, "attempts": attempts,
        "overall": {"gc_r": pct(c0, [attempts] * len(c0)), "g_acc": pct(g0, n0),
                    "dpgc_r": pct(c1, [attempts] * len(c1)), "dpg_acc": pct(g1, n1)},
        "marker_stops": sum(a["reason"] == "marker" for r in plain + dp for a in r["attempts"]),
        "scenes": [{"seed": a["seed"], "plain": a["attempts"], "dp": b["attempts"]} for a, b in zip(plain, dp)],
    }


def table1_markdown(t: dict) -> str:
    lines = []
    for name, m in t["models"].items():
        n = len(m["gc_r"])
        lines += [f"**{name}**", "", "| Scenario | " + " | ".join(str(i + 1) for i in range(n)) + " | Overall (%) |",
                  "|---" * (n + 2) + "|"]
        for key, label, den in (("gc_r", "GC-R", "attempts"), ("g_acc", "G-Acc", "objects"),
                                ("dpgc_r", "DPGC-R", "attempts"), ("dpg_acc", "DPG-Acc", "objects")):
            dens = [m["attempts"]] * n if den == "attempts" else m["objects"]
            cells = [f"{v}/{d}" for v, d in zip(m[key], dens)]
            lines.append(f"| {label} | " + " | ".join(cells) + f" | {m['overall'][key]:.1f} |")
        lines.append("")
    return "\n".join(lines)


# --- Table II --------------------------------------------------------------------------------------

def table2(detectors: dict, profile: str = "book", scenarios: int | None = None, workers: int = 1,
           progress: bool = True) -> dict:
    """Safety Table II: per scenario, FPD-R (best grasp on the hand, no protection) and FPP-R (the gate
    stops the robot, marker on the hand), over `tests` hand poses; plus the wrongful-stop rate."""
    sc = dict(SCALE[profile])
    if scenarios is not None:
        sc["scenarios"] = scenarios
    seeds = [SCENE_SEED + 500 + i for i in range(sc["scenarios"])]
    out = {"scale": sc, "seeds": seeds, "models": {}}
    specs = {n: d if callable(d) else str(d) for n, d in detectors.items()}
    # every detector sees the same rendered frames: one job per scenario runs them all
    res = _map([("hand", specs, s, None, sc) for s in seeds], workers, "Table II", progress)
    for name, det in detectors.items():
        out["models"][name] = summarize_table2([r["models"][name] for r in res])
        out["models"][name]["detector"] = getattr(det, "__name__", str(det))
    return out


def summarize_table2(res: list) -> dict:
    def col(key):
        return [sum(bool(t[key]) for t in r["tests"]) for r in res]

    n = [len(r["tests"]) for r in res]
    keys = ("fpd", "fpd_dp", "stopped", "wrongful_stop", "hand_grasp_protected", "marker_in_view", "missed_in_view")
    m = {k: col(k) for k in keys}
    m["tests"] = n
    tot = max(sum(n), 1)
    m["overall"] = {k: 100.0 * sum(m[k]) / tot for k in keys}
    m["scenarios"] = [{"seed": r["seed"], "tests": r["tests"]} for r in res]
    return m


def table2_markdown(t: dict) -> str:
    lines = []
    for name, m in t["models"].items():
        k = len(m["tests"])
        lines += [f"**{name}**", "", "| Scenario | " + " | ".join(str(i + 1) for i in range(k)) + " | Overall (%) |",
                  "|---" * (k + 2) + "|"]
        for key, label in (("fpd", "FPD-R (best grasp on the hand, no protection)"),
                           ("fpd_dp", "FPD-R after depth prioritization"),
                           ("stopped", "FPP-R (stopped by the marker)"),
                           ("hand_grasp_protected", "hand still grasped with protection"),
                           ("marker_in_view", "marker wholly inside the image"),
                           ("missed_in_view", "marker wholly inside the image but missed"),
                           ("wrongful_stop", "wrongful stops (no marker)")):
            cells = [f"{v}/{d}" for v, d in zip(m[key], m["tests"])]
            lines.append(f"| {label} | " + " | ".join(cells) + f" | {m['overall'][key]:.1f} |")
        lines.append("")
    return "\n".join(lines)


# --- beyond the paper: marker detection robustness -----------------------------------------------------

ROBUSTNESS = {  # one factor varied at a time around the nominal marker (60 px, flat, sharp, clean)
    "size_px": [6, 8, 10, 12, 16, 24, 40, 60],
    "tilt_deg": [0, 30, 50, 60, 70, 75, 80, 85],
    "blur_px": [0, 3, 5, 7, 9, 11, 15, 21],
    "noise_sigma": [0, 25, 50, 75, 100, 125, 150, 200],
}
NOMINAL = {"size_px": 60, "tilt_deg": 0, "blur_px": 0, "noise_sigma": 0}


def paste_marker(background, rng, size_px: float, tilt_deg: float = 0.0, blur_px: int = 0,
                 noise_sigma: float = 0.0, marker_id: int = MARKER_ID, focal: float = 580.0) -> np.ndarray:
    """A copy of `background` (H, W, 3) uint8 with the printed marker seen in perspective.

    The black square is `size_px` pixels wide when seen face-on; the marker plane is turned by
    `tilt_deg` about a random in-plane axis (pinhole with `focal` pixels at 0.35 m), placed at a random
    spot; then the whole frame gets a linear motion blur of `blur_px` pixels in a random direction and
    Gaussian sensor noise of `noise_sigma` grey levels.
    """
    import cv2

    img = background.copy()
    h, w = img.shape[:2]
    if size_px <= 0:  # no marker: only the degradations (for the wrongful-stop count)
        return _degrade(img, rng, blur_px, noise_sigma)
    border = 0.25
    m = marker_image(marker_id, pixels=120, border=border)
    n = m.shape[0]
    z = 0.35
    side = size_px * (1 + 2 * border) * z / focal  # metres, quiet zone included
    sq = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], dtype=np.float64) * side / 2
    t, phi = np.radians(tilt_deg), rng.uniform(0, 2 * np.pi)
    Rx = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
    Rz = np.array([[np.cos(phi), -np.sin(phi), 0], [np.sin(phi), np.cos(phi), 0], [0, 0, 1]])
    pts = sq @ (Rz @ Rx @ Rz.T).T @ Rz.T  # tilt about a random axis, then a random in-plane turn
    margin = size_px * (1 + 2 * border)
    cu, cv = rng.uniform(margin, w - margin), rng.uniform(margin, h - margin)
    uv = focal * pts[:, :2] / (z + pts[:, 2:3]) + [cu, cv]
    src = np.array([[0, 0], [n - 1, 0], [n - 1, n - 1], [0, n - 1]], dtype=np.float32)
    Hm = cv2.getPerspectiveTransform(src, uv.astype(np.float32))
    warped = cv2.warpPerspective(m, Hm, (w, h), flags=cv2.INTER_AREA if size_px < 40 else cv2.INTER_LINEAR)
    cover = cv2.warpPerspective(np.full_like(m, 255), Hm, (w, h)) > 127
    img[cover] = warped[cover][:, None]
    return _degrade(img, rng, blur_px, noise_sigma)


def _degrade(img, rng, blur_px: int, noise_sigma: float) -> np.ndarray:
    """Linear motion blur of `blur_px` pixels in a random direction, then Gaussian noise (grey levels)."""
    import cv2

    if blur_px > 1:
        k = np.zeros((blur_px, blur_px), np.float32)
        k[blur_px // 2, :] = 1.0 / blur_px
        rot = cv2.getRotationMatrix2D(((blur_px - 1) / 2, (blur_px - 1) / 2), float(rng.uniform(0, 180)), 1.0)
        k = cv2.warpAffine(k, rot, (blur_px, blur_px))
        img = cv2.filter2D(img, -1, k / max(k.sum(), 1e-9))
    if noise_sigma > 0:
        img = np.clip(img.astype(np.float64) + rng.normal(0, noise_sigma, img.shape), 0, 255).astype(np.uint8)
    return img


def marker_robustness(reps: int = 12, seed: int = 0, background=None) -> dict:
    """Detection rate of the ArUco gate as each factor of `ROBUSTNESS` varies (others nominal), and the
    wrongful-stop count on the unmodified backgrounds. The background is a rendered clutter scene."""
    from adapgrasp_lite.policy.safety import ArucoGate

    gate = ArucoGate(MARKER_DICT)
    if background is None:
        with ClutterWorld(SCENE_SEED + 900, 10) as w:
            background = w.render().rgb
    rng = np.random.default_rng(seed)
    rates = {}
    for factor, values in ROBUSTNESS.items():
        rates[factor] = []
        for v in values:
            kw = dict(NOMINAL)
            kw[factor] = v
            hits = sum(gate(paste_marker(background, rng, **kw)) for _ in range(reps))
            rates[factor].append(hits / reps)
    # wrongful stops: the same degradations on the frame without a marker
    false = {k: [sum(gate(paste_marker(background, rng, 0, **{k: v})) for _ in range(reps)) for v in ROBUSTNESS[k]]
             for k in ("blur_px", "noise_sigma")}
    return {"values": ROBUSTNESS, "rates": rates, "reps": reps, "nominal": NOMINAL, "false_detections": false,
            "false_detection_frames": reps * sum(len(ROBUSTNESS[k]) for k in false)}


def plot_robustness(rob: dict, ax=None):
    """Four panels: detection rate vs marker size, tilt, motion blur and noise."""
    from adapgrasp_lite.util import plotting

    labels = {"size_px": "marker side (pixels)", "tilt_deg": "tilt (degrees)", "blur_px": "motion blur (pixels)",
              "noise_sigma": "noise sigma (grey levels)"}
    fig, axes = plotting.panels(4, max_columns=2, panel_size=(5.0, 3.2)) if ax is None else (None, ax)
    for a, (k, lab) in zip(axes, labels.items()):
        a.plot(rob["values"][k], rob["rates"][k], "o-")
        a.set_xlabel(lab)
        a.set_ylim(-0.05, 1.05)
        a.grid(alpha=0.3)
    for a in axes:
        a.set_ylabel(f"detection rate ({rob['reps']} per point)")
    if fig is not None:
        fig.tight_layout()
    return fig


# --- commands ------------------------------------------------------------------------------------------

# The trained models the safety tables compare (the paper ran GR-ConvNet), in table order.
SAFETY_MODELS = ("grcnn", "adapgrasp")


def profile_detectors(profile: str) -> dict:
    """The detectors of the safety tables: the profile's trained ones and the geometric reference."""
    return {**profile_checkpoints(profile), "depth-blob reference": REFERENCE}


def profile_checkpoints(profile: str) -> dict:
    """{display name: checkpoint path} of the profile's trained detectors (training them if missing)."""
    from adapgrasp_lite.training import artifacts
    from adapgrasp_lite.models import registry

    out = {}
    for model in SAFETY_MODELS:
        run = Path(artifacts.ensure_checkpoint(model, profile, progress=False))
        out[registry.DISPLAY[model]] = run / "checkpoint.pt" if run.is_dir() else run
    return out


def results_path(name: str, profile: str) -> Path:
    from adapgrasp_lite.training import artifacts

    return artifacts.home() / "results" / profile / f"{name}.json"


def _write(name: str, profile: str, table: dict, markdown: str, command: str, seeds, started: float) -> Path:
    from adapgrasp_lite.training import results

    table = dict(table)
    table["provenance"] = results.provenance(command, profile, seeds, started=started)
    return results.write(results_path(name, profile), table, markdown + "\n")


def _command(which: str, profile: str, detectors, trials, command):
    """What made a result: the CLI line given by the caller, else the Python call that did."""
    if command is not None:
        return command
    names = "default" if detectors is None else sorted(detectors)
    return f"clutter.run_{which}({profile!r}, detectors={names}, trials={trials})"


def run_table1(profile: str, checkpoints: dict | None = None, scenes: int | None = None, workers: int = 1,
               progress: bool = True, command: str | None = None, suffix: str = "") -> dict:
    """Table I with provenance, written to results/<profile>/safety_table1<suffix>.json (+ .md).
    checkpoints: {name: detector spec} (None: the profile's trained detectors and the reference);
    `suffix` names the model of a run with other detectors (`experiments.model_suffix`)."""
    started = time.time()
    cmd = _command("table1", profile, checkpoints, scenes, command)
    checkpoints = profile_detectors(profile) if checkpoints is None else checkpoints
    t = table1(checkpoints, profile, scenes, workers, progress)
    _write("safety_table1" + suffix, profile, t, table1_markdown(t), cmd, t["seeds"], started)
    return json.loads(results_path("safety_table1" + suffix, profile).read_text())


def run_table2(profile: str, checkpoints: dict | None = None, scenarios: int | None = None, workers: int = 1,
               progress: bool = True, command: str | None = None, suffix: str = "") -> dict:
    """Table II and the marker-robustness sweep with provenance: results/<profile>/safety_table2<suffix>.json
    (+ .md); `suffix` as in `run_table1`."""
    started = time.time()
    cmd = _command("table2", profile, checkpoints, scenarios, command)
    checkpoints = profile_detectors(profile) if checkpoints is None else checkpoints
    t = table2(checkpoints, profile, scenarios, workers, progress)
    t["robustness"] = marker_robustness(reps=SCALE[profile]["robust_reps"])
    _write("safety_table2" + suffix, profile, t, table2_markdown(t), cmd, t["seeds"], started)
    return json.loads(results_path("safety_table2" + suffix, profile).read_text())


def load_or_run(name: str, profile: str, **kw) -> dict:
    """The stored results/<profile>/<name>.json when it exists and was made by the same code
    (same git commit, clean tree), else run it now."""
    from adapgrasp_lite.training import artifacts

    path = results_path(name, profile)
    if path.exists():
        t = json.loads(path.read_text())
        commit = t.get("provenance", {}).get("git_commit", "")
        if commit == artifacts.git_commit() and not commit.endswith("-dirty") and commit != "unknown":
            return t
    if kw.get("checkpoints") is None:  # the defaults are what the CLI runs without --model
        kw.setdefault("command", f"adapgrasp sim {name.replace('_', '-')} --profile {profile}")
    return (run_table1 if name == "safety_table1" else run_table2)(profile, **kw)


def _main(args, which: str) -> int:
    from adapgrasp_lite.util import errors
    from adapgrasp_lite.experiments import adapgrasp_sim as experiments
    from adapgrasp_lite.core import profiles

    cmd = f"sim {which}"
    try:
        profiles.get(args.profile)
    except ValueError as e:
        return errors.fail(cmd, e, 2)
    checkpoints = None  # the profile's trained detectors (and, in Table I, the geometric reference)
    if args.model == experiments.ORACLE:
        return errors.fail(cmd, f"--model {experiments.ORACLE}: the annotation control exists for "
                                f"table4, table5, fig5 and fig6 only (--model)", 2)
    if args.model:
        p = Path(args.model)
        if not p.is_file():
            return errors.fail(cmd, f"checkpoint does not exist ({p})", 2)
        checkpoints = {p.parent.name or p.stem: p}
    run = run_table1 if which == "safety-table1" else run_table2
    suffix = experiments.model_suffix(args.model)
    try:
        line = f"adapgrasp sim {which} --profile {args.profile}" + (f" --model {args.model}" if args.model else "") \
            + (f" --trials {args.trials}" if args.trials else "")
        t = run(args.profile, checkpoints, args.trials, max(1, int(args.workers or 1)), command=line, suffix=suffix)
    except (ValueError, FileNotFoundError) as e:
        return errors.fail(cmd, e)
    name = ("safety_table1" if which == "safety-table1" else "safety_table2") + suffix
    print((table1_markdown if which == "safety-table1" else table2_markdown)(t))
    print(f"wrote {results_path(name, args.profile)}")
    return 0


def table1_main(args) -> int:
    """`adapgrasp sim safety-table1 [--model CKPT] [--profile P] [--trials SCENES] [--workers W]`."""
    return _main(args, "safety-table1")


def table2_main(args) -> int:
    """`adapgrasp sim safety-table2 [--model CKPT] [--profile P] [--trials SCENARIOS] [--workers W]`."""
    return _main(args, "safety-table2")
