"""The arm demo: a Franka Panda (PyBullet's bundled URDF) clearing a table with Algorithm 1.

A fixed overhead camera renders the scene, the detector proposes grasps, Algorithm 1
(`execution.adapgrasp_execution`) turns the best one into a gripper pose and widths in
the robot frame (the arm's base), and the arm executes it with inverse kinematics
(`p.calculateInverseKinematics`): pre-grasp above the object, descend, close the
fingers to the final width, lift, carry to a drop zone beside the table, release. The
loop re-detects after every grasp (the paper's `while True`) until the table is empty,
the detector proposes nothing, or `max_grasps` is spent. Frames from a side camera are
kept as a strip of images.

Units: metres, radians; the robot frame is the Panda's base frame.

Kept as one module (about 410 lines): the Panda, its scene and the demo loop drive one PyBullet
client together, and the frames the loop renders are laid out here (`frame_strip`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from adapgrasp_lite.sim.bullet import p
import pybullet_data
from adapgrasp_lite.experiments import detectors
from adapgrasp_lite.experiments import adapgrasp_trials

PANDA_URDF = "franka_panda/panda.urdf"
ARM_JOINTS = tuple(range(7))
FINGER_JOINTS = (9, 10)
GRASP_LINK = 11                     # panda_grasptarget: between the fingertips
HOME = (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785)
MAX_WIDTH = 0.08                    # two fingers x 0.04 m travel
FINGER_FORCE = 20.0                 # N per finger, the URDF's effort limit
DT = 1.0 / 240.0


@dataclass
class DemoFrame:
    """One saved frame of the demo: an RGB image (H, W, 3) uint8, what was happening, and when
    (`t`: simulated seconds since the demo began, the arm's steps x DT)."""

    image: np.ndarray
    caption: str
    t: float = 0.0


class Panda:
    """A Franka Panda on a fixed base in an existing PyBullet client, driven by position control.

    base_position: (3,) world position of the arm base; the robot frame is the base frame.
    """

    def __init__(self, client: int, base_position=(0.0, 0.0, 0.0)):
        self.client = client
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
        self.base_position = np.asarray(base_position, dtype=np.float64)
        self.id = p.loadURDF(PANDA_URDF, self.base_position.tolist(), useFixedBase=True,
                             flags=p.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT, physicsClientId=client)
        lims = [p.getJointInfo(self.id, j, physicsClientId=client)[8:10] for j in ARM_JOINTS]
        self.lower = [lo for lo, _ in lims]
        self.upper = [hi for _, hi in lims]
        for j, q in zip(ARM_JOINTS, HOME):
            p.resetJointState(self.id, j, q, physicsClientId=client)
        for j in FINGER_JOINTS:
            p.resetJointState(self.id, j, 0.04, physicsClientId=client)
            p.changeDynamics(self.id, j, lateralFriction=1.5, physicsClientId=client)
        self._arm_target = list(HOME)
        self._finger_target = 0.04
        self.steps = 0                  # simulation steps taken (x DT: simulated seconds)

    # --- frames -------------------------------------------------------------
    def robot_to_world(self) -> np.ndarray:
        """4x4 transform from the robot (base) frame to the world frame."""
        T = np.eye(4)
        T[:3, 3] = self.base_position
        return T

    def grasp_pose(self):
        """World position (3,) and quaternion (4,) of the grasp target link."""
        s = p.getLinkState(self.id, GRASP_LINK, computeForwardKinematics=True, physicsClientId=self.client)
        return np.asarray(s[4]), np.asarray(s[5])

    def finger_width(self) -> float:
        """Current jaw separation, metres."""
        return float(sum(p.getJointState(self.id, j, physicsClientId=self.client)[0] for j in FINGER_JOINTS))

    # --- commands -----------------------------------------------------------
    @staticmethod
    def down_orientation(yaw: float):
        """Quaternion of a top-down grasp whose finger axis points along `yaw` in the world xy-plane."""
        # The Panda's fingers open along the hand's y axis; pointing z down (roll pi) and
        # turning by yaw - pi/2 about the world z puts that axis at `yaw`.
        return p.getQuaternionFromEuler([np.pi, 0.0, -(yaw - np.pi / 2)])

    def set_arm_target(self, position_world, yaw: float):
        """Solve IK for the grasp link at `position_world` (3,) pointing down with finger axis at `yaw`."""
        q = p.calculateInverseKinematics(self.id, GRASP_LINK, list(position_world), self.down_orientation(yaw),
                                         lowerLimits=self.lower, upperLimits=self.upper,
                                         jointRanges=[hi - lo for lo, hi in zip(self.lower, self.upper)],
                                         restPoses=list(HOME), maxNumIterations=100, residualThreshold=1e-5,
                                         physicsClientId=self.client)
        self._arm_target = list(q[:7])

    def set_width(self, width: float):
        """Command the jaw separation (metres, clipped to [0, MAX_WIDTH])."""
        self._finger_target = float(np.clip(width, 0.0, MAX_WIDTH)) / 2

    def _apply(self):
        p.setJointMotorControlArray(self.id, list(ARM_JOINTS), p.POSITION_CONTROL, targetPositions=self._arm_target,
                                    forces=[87.0] * 4 + [12.0] * 3, positionGains=[0.05] * 7,
                                    physicsClientId=self.client)
        p.setJointMotorControlArray(self.id, list(FINGER_JOINTS), p.POSITION_CONTROL,
                                    targetPositions=[self._finger_target] * 2, forces=[FINGER_FORCE] * 2,
                                    positionGains=[0.03] * 2, physicsClientId=self.client)

    def step(self, n: int):
        """Advance the simulation n steps under the current targets."""
        for _ in range(n):
            self._apply()
            p.stepSimulation(physicsClientId=self.client)
            self.steps += 1

    def move_to(self, position_world, yaw: float, steps: int = 240, tol: float = 0.005) -> float:
        """Drive the grasp link to a pose (re-solving IK as it goes); returns the final position error (m)."""
        err = np.inf
        for k in range(0, steps, 24):
            self.set_arm_target(position_world, yaw)
            self.step(24)
            err = float(np.linalg.norm(self.grasp_pose()[0] - np.asarray(position_world)))
            if err < tol:
                break
        return err

    def move_linear(self, position_world, yaw: float, speed: float = 0.25, tol: float = 0.005) -> float:
        """Move the grasp link along a straight line to a pose at about `speed` m/s (carrying objects
        gently); returns the final position error (m)."""
        start = self.grasp_pose()[0]
        goal = np.asarray(position_world, dtype=np.float64)
        n = max(1, int(np.ceil(np.linalg.norm(goal - start) / (speed * DT * 12))))
        for k in range(1, n + 1):
            self.set_arm_target(start + (goal - start) * k / n, yaw)
            self.step(12)
        return self.move_to(goal, yaw, steps=240, tol=tol)


# --------------------------------------------------------------------------------------------
# The demo: clear a table with Algorithm 1
# --------------------------------------------------------------------------------------------
ARM_BASE = (-0.5, 0.0, 0.0)          # world position of the Panda's base (the table top is z = 0)
CAMERA_HEIGHT = 0.5                  # the overhead camera, m above the table
DROP_ZONE = (-0.3, 0.45, 0.0)        # world point beside the table view where grasped objects are released
APPROACH = 0.15                      # pre-grasp height above the grasp point, m
LIFT = 0.2                           # lift height, m
SIDE_VIEW = dict(eye=(0.45, -0.5, 0.45), target=(-0.12, 0.1, 0.05), size=(320, 240), fov=55.0)
BIN_HALF = 0.14                      # the bin at the drop zone: inner half side, m
BIN_WALL = 0.08                      # its wall height, m


def demo_camera():
    """K (3, 3) and cam_to_world (4, 4) of the demo's overhead camera (image x along world y)."""
    from adapgrasp_lite.core import camera
    from adapgrasp_lite.data.synth import scene as S

    K = camera.intrinsics_from_fov(S.FOV_DEG, S.WIDTH, S.HEIGHT)
    T = camera.look_at([0.0, 0.0, CAMERA_HEIGHT], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0])
    return K, T


MIN_HEIGHT = 0.015                   # the Panda's fingertips cannot pinch flatter objects off the table
MIN_SLACK = 0.01                     # the opening must exceed the object's width by this much, m
MIN_GRASP_Z = 0.012                  # lowest grasp-link height: the fingertips reach 7 mm below it


def panda_categories() -> list:
    """Seen categories the Panda's hand can take: the largest instance's width across the graspable
    axis fits the 80 mm opening with MIN_SLACK to spare (a wider annotated w is clipped to the
    opening, and reported), and it stands at least MIN_HEIGHT tall."""
    from adapgrasp_lite.data.synth import annotate
    from adapgrasp_lite.core import catalogue as C
    from adapgrasp_lite.data.synth import scene as S

    out = []
    for cid in C.SEEN_IDS:
        obj = S.instantiate(cid, np.random.default_rng(0), (0.0, 0.0), 0.0, str(cid), 1)
        s = C.SCALE_RANGE[1] / obj["scale"]
        foot = annotate.object_footprint(obj) * s
        height = max(annotate.part_height(pt) for pt in obj["parts"]) * s
        across = foot[:, 1].max() - foot[:, 1].min()
        if C.CATALOGUE[cid]["round"]:
            across = min(across, foot[:, 0].max() - foot[:, 0].min())
        if across + MIN_SLACK <= MAX_WIDTH and height >= MIN_HEIGHT:
            out.append(int(cid))
    return out


def demo_scene(seed: int = 0, objects: int = 4, categories=None) -> dict:
    """A table with `objects` instances inside the overhead camera's view (seeded), drawn from
    `categories` (default: `panda_categories()`).

    Objects are kept apart by their footprint's bounding circles (plus 2 cm), and the whole
    footprint stays 40 px inside the image, so every object can be seen and reached.
    """
    from adapgrasp_lite.core import camera
    from adapgrasp_lite.data.synth import scene as S

    rng = np.random.default_rng(seed)
    K, T = demo_camera()
    ids = panda_categories() if categories is None else list(categories)
    placed, circles = [], []
    margin = 40
    for _ in range(400):
        if len(placed) == objects:
            break
        cat = int(rng.choice(ids))
        uv = rng.uniform([margin, margin], [S.WIDTH - margin, S.HEIGHT - margin])
        pos = camera.camera_to_world(camera.pixel_to_camera(uv[0], uv[1], T[2, 3], K), T)
        obj = S.instantiate(cat, rng, (pos[0], pos[1]), float(rng.uniform(-np.pi, np.pi)), str(cat),
                            len(placed) + 1)
        foot = S.world_footprint(obj)
        pix = camera.world_to_pixel(np.c_[foot, np.zeros(len(foot))], K, T)
        if pix[:, 0].min() < margin or pix[:, 0].max() > S.WIDTH - 1 - margin or \
                pix[:, 1].min() < margin or pix[:, 1].max() > S.HEIGHT - 1 - margin:
            continue
        c = foot.mean(axis=0)
        r = float(np.max(np.linalg.norm(foot - c, axis=1)))
        if any(np.linalg.norm(c - c2) < r + r2 + 0.02 for c2, r2 in circles):
            continue
        obj["key"] = str(cat) + ("a" if any(o["category"] == cat for o in placed) else "")
        placed.append(obj)
        circles.append((c, r))
    return {"image_size": [S.WIDTH, S.HEIGHT], "K": K.tolist(), "cam_to_world": T.tolist(), "objects": placed}


@dataclass
class DemoResult:
    """What the demo did: one entry per grasp, the frames, and whether the table ended empty."""

    grasps: list = field(default_factory=list)
    frames: list = field(default_factory=list)
    cleared: bool = False
    remaining: int = 0
    stop_reason: str = ""


def add_bin(cid: int, centre=DROP_ZONE) -> int:
    """A static open box (floor and four walls) on the table at `centre`; returns its body id."""
    h, t, w = BIN_HALF, 0.005, BIN_WALL
    boxes = [([h + t, h + t, t], [0, 0, t])] + \
            [([t, h + t, w / 2], [sx * (h + t), 0, w / 2]) for sx in (-1, 1)] + \
            [([h + t, t, w / 2], [0, sy * (h + t), w / 2]) for sy in (-1, 1)]
    kw = dict(shapeTypes=[p.GEOM_BOX] * 5, halfExtents=[b[0] for b in boxes],
              physicsClientId=cid)
    col = p.createCollisionShapeArray(collisionFramePositions=[b[1] for b in boxes], **kw)
    vis = p.createVisualShapeArray(visualFramePositions=[b[1] for b in boxes], rgbaColors=[[0.2, 0.35, 0.6, 1]] * 5,
                                   **kw)
    return p.createMultiBody(0.0, col, vis, list(centre), physicsClientId=cid)


def _on_table(world, bodies) -> list:
    """Bodies not yet cleared: neither in the bin nor fallen off the table.

    An object the arm pushed out of the camera's view still counts as on the table.
    """
    out = []
    for b in bodies:
        pos = np.asarray(p.getBasePositionAndOrientation(b, physicsClientId=world.cid)[0])
        in_bin = np.all(np.abs(pos[:2] - np.asarray(DROP_ZONE[:2])) < BIN_HALF + 0.02)
        if not in_bin and pos[2] > -0.05:
            out.append(b)
    return out


def run_demo(model: str, seed: int = 0, objects: int = 4, max_grasps: int | None = None, frames: bool = True,
             threshold: float | None = None) -> DemoResult:
    """Clear a table of `objects` objects with the Panda and Algorithm 1; see the module docstring.

    model: a checkpoint path, or `adapgrasp_trials.ORACLE` (the scene's annotation as detector).
    max_grasps: grasp attempts allowed (default 2 x objects). Frames (side view, 320 x 240) are
    kept at each grasp's pre-grasp, closed and lifted moments, and at the start and the end.
    """
    from adapgrasp_lite.core import camera
    from adapgrasp_lite.policy import execution
    from adapgrasp_lite.sim import physics as sim

    max_grasps = 2 * objects if max_grasps is None else max_grasps
    threshold = execution.DEFAULT_THRESHOLD if threshold is None else threshold
    scene = demo_scene(seed, objects)
    K, T = np.asarray(scene["K"]), np.asarray(scene["cam_to_world"])
    cid = sim.connect()
    out = DemoResult()
    try:
        world = sim.build_scene(cid, scene)
        arm = Panda(cid, ARM_BASE)
        add_bin(cid)
        T_c_r = np.linalg.inv(arm.robot_to_world()) @ T      # camera -> robot (base) frame
        W = arm.robot_to_world()
        side_K = camera.intrinsics_from_fov(SIDE_VIEW["fov"], *SIDE_VIEW["size"])
        side_T = camera.look_at(SIDE_VIEW["eye"], SIDE_VIEW["target"], (0, 0, 1))

        def snap(caption):
            if frames:
                rgb, _, _ = sim.render(world, side_K, side_T, *SIDE_VIEW["size"])
                out.frames.append(DemoFrame(rgb, caption, arm.steps * DT))

        park = np.array([ARM_BASE[0] + 0.05, ARM_BASE[1] + 0.25, 0.45])
        arm.move_to(park, 0.0, steps=480)
        arm.step(60)
        snap("start")
        detector = None if model == adapgrasp_trials.ORACLE else adapgrasp_trials.cached_detector(model)
        for k in range(max_grasps):
            left = _on_table(world, world.bodies)
            if not left:
                break
            rgb, depth, inst = sim.render(world, K, T)
            if detector is None:
                live = {**scene, "objects": [o for o, b in zip(scene["objects"], world.bodies) if b in left]}
                live = _with_current_poses(live, world, left)
                pred = adapgrasp_trials.oracle_prediction(live, seed + k)
            else:
                pred = detectors.trial_prediction(detector, rgb)

            def execute(plan, k=k):
                pos_r, scale = execution.grasp_point(plan, T_c_r)
                pos = (W @ np.append(pos_r, 1.0))[:3]
                pos[2] = max(pos[2], MIN_GRASP_Z)   # the Panda's fingertips must not hit the table
                yaw = plan.yaw  # robot and world axes are parallel (the base is only translated)
                target_i = adapgrasp_trials.target_under(plan, inst, world.bodies)
                target = world.bodies[target_i] if target_i >= 0 else None
                z0 = None if target is None else p.getBasePositionAndOrientation(target, physicsClientId=cid)[0][2]
                arm.set_width(min(plan.init_width * scale, MAX_WIDTH))
                arm.move_to(pos + [0, 0, APPROACH], yaw, steps=480)
                snap(f"grasp {k + 1}: pre-grasp")
                err = arm.move_to(pos, yaw, steps=360)
                if plan.final_width is not None:
                    arm.set_width(plan.final_width * scale)
                else:
                    arm.set_width(0.0)
                arm.step(120)
                snap(f"grasp {k + 1}: closed to {arm.finger_width() * 1000:.0f} mm")
                arm.move_linear(pos + [0, 0, LIFT], yaw)
                arm.step(60)
                lifted = (target is not None and
                          p.getBasePositionAndOrientation(target, physicsClientId=cid)[0][2] - z0 > 0.5 * LIFT)
                snap(f"grasp {k + 1}: lifted" if lifted else f"grasp {k + 1}: missed")
                if lifted:
                    arm.move_linear(np.asarray(DROP_ZONE) + [0, 0, LIFT], yaw)
                arm.set_width(MAX_WIDTH)
                arm.step(90)
                arm.move_to(park, 0.0, steps=480)
                arm.step(60)
                return {"success": bool(lifted), "target": target_i, "ik_error": float(err)}

            res = execution.adapgrasp_execution(pred, depth, K, T_c_r, execute, limits=execution.GripperLimits(
                0.0, MAX_WIDTH), threshold=threshold, top_k=execution.TOP_K,
                relative=execution.RELATIVE, max_executions=1)
            if res.last is None:
                out.stop_reason = "the detector proposed no graspable candidate"
                break
            out.grasps.append({"attempt": k + 1, "plan": res.last.plan.as_dict(), **res.last.outcome,
                               "skipped": [a.skipped for a in res.skipped]})
        left = _on_table(world, world.bodies)
        out.remaining, out.cleared = len(left), not left
        if out.cleared:
            out.stop_reason = "table empty"
        elif not out.stop_reason:
            out.stop_reason = f"{max_grasps} grasp attempts spent"
        snap("end: " + out.stop_reason)
    finally:
        sim.disconnect(cid)
    return out


def _with_current_poses(scene: dict, world, bodies) -> dict:
    """A copy of `scene` whose objects carry the bodies' current positions and yaws (for the oracle)."""
    import copy

    sc = copy.deepcopy(scene)
    for o, b in zip(sc["objects"], bodies):
        pos, orn = p.getBasePositionAndOrientation(b, physicsClientId=world.cid)
        o["position"] = [float(pos[0]), float(pos[1]), 0.0]
        o["yaw"] = float(p.getEulerFromQuaternion(orn)[2])
    return sc


def distinct_frames(frames, threshold: float | None = None) -> list:
    """The frames that show something new (`plotting.distinct_images`: mean |pixel difference|
    from the last kept one at least `threshold`, default `plotting.SAME_IMAGE`); the last frame
    (why the demo ended) always stays."""
    from adapgrasp_lite.util import plotting

    return [frames[i] for i in plotting.distinct_images([f.image for f in frames], threshold)]


def frame_strip(frames, columns: int = 3, path=None, threshold: float | None = None):
    """Lay out the demo's `distinct_frames` in a grid, each titled with its time (simulated s)
    and caption (matplotlib); optionally save a PNG atomically. Returns the Figure."""
    from adapgrasp_lite.util import fileio, plotting

    frames = distinct_frames(frames, threshold)
    fig, axes = plotting.panels(max(1, len(frames)), max_columns=columns, panel_size=(4.2, 3.3))
    for ax in axes:
        ax.axis("off")
    for ax, f in zip(axes, frames):
        ax.imshow(f.image)
        ax.set_title(f"t = {f.t:.1f} s: {f.caption}", fontsize=9)
    fig.tight_layout()
    if path is not None:
        with fileio.atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=80)
    return fig
