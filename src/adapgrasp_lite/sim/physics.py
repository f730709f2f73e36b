"""PyBullet worlds for AdapGrasp-Sim: a table, objects from the catalogue, a top-down camera,
and a floating parallel-jaw gripper with compliant (fin-ray-like) or rigid fingers.

Frames and units: world z up, metres, kilograms, newtons, the table top at z = 0. An object's
frame has x along its graspable axis and z = 0 at its bottom (see `synth.catalogue`); its pose in
a scene is (position [x, y, 0], yaw). The gripper frame has its origin between the finger pads
at pad-centre height, y along the opening (jaw) axis, z up; its pose is (position, yaw) with the
opening axis at angle `yaw` from world x.

Contact model. Every object carries a contact stiffness k_o (Bullet's `contactStiffness`), and so
do the gripper's spherical finger pads (k_f; one contact point per pad, so the force is exactly
stiffness x depth). Bullet combines two stiffnesses in series, k_c = 1 / (1/k_o + 1/k_f)
(btManifoldResult::calculateCombinedContactStiffness), so the finger's compliance adds to the
object's: a fin-ray finger is a soft k_f, a rigid finger a very stiff one. A jaw pressed a depth
d into an object pushes with F = k_c d; when both jaws close a distance s beyond first contact
(the squeeze) each contact takes s / 2: F = k_c s / 2. `synth.annotate` uses the same relation to
place FGW, so the annotation and these dynamics are one model.

Everything runs in DIRECT mode with a fixed time step and `deterministicOverlappingPairs`, so the
same scene and commands give the same numbers.

The bodies of the objects are `sim.bodies`, the gripper `sim.gripper`; the grip's force model without
the simulator is `core.mechanics`.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
from adapgrasp_lite.sim.bullet import p

from adapgrasp_lite.core import camera
from adapgrasp_lite.core.mechanics import GRAVITY, gripper_spec
from adapgrasp_lite.sim.bodies import add_object
from adapgrasp_lite.sim.gripper import Gripper

TIME_STEP = 1.0 / 240.0
TABLE_HALF = (1.0, 1.0, 0.02)          # table slab half extents, top at z = 0
TABLE_COLOR = (0.55, 0.45, 0.35)
TABLE_FRICTION = 0.5
NEAR, FAR = 0.05, 2.5                  # camera clip planes, metres


# ----------------------------------------------------------------------------------------------
# world
# ----------------------------------------------------------------------------------------------

def connect() -> int:
    """A new PyBullet DIRECT client with the deterministic settings; returns its id."""
    cid = p.connect(p.DIRECT)
    reset(cid)
    return cid


def disconnect(cid: int) -> None:
    p.disconnect(physicsClientId=cid)


def reset(cid: int, table_color=TABLE_COLOR) -> int:
    """Empty the world of client `cid` and add the table; returns the table's body id."""
    p.resetSimulation(physicsClientId=cid)
    p.setPhysicsEngineParameter(fixedTimeStep=TIME_STEP, deterministicOverlappingPairs=1,
                                numSolverIterations=50, physicsClientId=cid)
    p.setGravity(0, 0, -GRAVITY, physicsClientId=cid)
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=TABLE_HALF, physicsClientId=cid)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=TABLE_HALF, rgbaColor=[*table_color, 1],
                              physicsClientId=cid)
    table = p.createMultiBody(0, col, vis, [0, 0, -TABLE_HALF[2]], physicsClientId=cid)
    p.changeDynamics(table, -1, lateralFriction=TABLE_FRICTION, physicsClientId=cid)
    return table


@dataclass
class World:
    """A built scene: the client, the table's and the objects' body ids (objects in scene order)."""
    cid: int
    table: int
    bodies: list

    def instance_of(self, body: int) -> int:
        """1-based instance id of a body (0 for the table or anything else)."""
        return self.bodies.index(body) + 1 if body in self.bodies else 0


def build_scene(cid: int, scene: dict) -> World:
    """Reset client `cid` and build `scene` (a scene JSON dict: `objects`, optional `table_color`)."""
    table = reset(cid, tuple(scene.get("table_color", TABLE_COLOR)))
    bodies = [add_object(cid, o) for o in scene["objects"]]
    return World(cid, table, bodies)


# ----------------------------------------------------------------------------------------------
# rendering
# ----------------------------------------------------------------------------------------------

def render(world: World, K, cam_to_world, width: int = 640, height: int = 480, light_direction=(0.3, 0.2, 1.0)):
    """Render RGB (H, W, 3) uint8, metric depth (H, W) float32 and instance ids (H, W) uint8.

    The projection is built from K (square pixels, principal point at the centre, as
    `camera.intrinsics_from_fov` gives); depth is the camera-frame z (linearised depth buffer);
    instance i >= 1 is the i-th object of the scene, 0 the table or background.
    """
    K = np.asarray(K, dtype=np.float64)
    fov = math.degrees(2.0 * math.atan((height / 2.0) / K[1, 1]))
    proj = p.computeProjectionMatrixFOV(fov, width / height, NEAR, FAR)
    _, _, rgba, zbuf, seg = p.getCameraImage(width, height, camera.view_matrix(cam_to_world), proj,
                                             renderer=p.ER_TINY_RENDERER, lightDirection=list(light_direction),
                                             shadow=0, physicsClientId=world.cid)
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[..., :3]
    depth = camera.linearize_depth(np.asarray(zbuf, dtype=np.float32).reshape(height, width), NEAR, FAR)
    seg = np.asarray(seg, dtype=np.int64).reshape(height, width)
    inst = np.zeros((height, width), dtype=np.uint8)
    for i, b in enumerate(world.bodies):
        inst[seg == b] = i + 1
    return np.ascontiguousarray(rgb), depth, inst


def projection_matrix(K, width: int, height: int) -> list:
    """The PyBullet projection matrix `render` uses for K (16-list)."""
    fov = math.degrees(2.0 * math.atan((height / 2.0) / np.asarray(K)[1, 1]))
    return list(p.computeProjectionMatrixFOV(fov, width / height, NEAR, FAR))


# ----------------------------------------------------------------------------------------------
# grasp trials
# ----------------------------------------------------------------------------------------------

@dataclass
class TrialResult:
    """Outcome of one grasp trial.

    outcome: "success" | "damaged" | "unstable"; reason: what decided it.
    peak_force: the largest finger normal force on the target, N (close, lift and hold);
    hold_force: the mean finger force over the hold, N; slip: displacement of the object relative
    to the gripper from the end of closing to the end of the hold, m; rotation: the object's turn
    relative to the gripper over the same span, degrees; lift: how far the object rose, m;
    final_width: jaw separation at the end of closing, m; collisions: body ids other than the
    target (and the table) the gripper touched during the approach.
    """
    outcome: str
    reason: str
    peak_force: float
    hold_force: float
    slip: float
    rotation: float
    lift: float
    final_width: float
    damage_force: float
    collisions: list = field(default_factory=list)
    clipped: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


SLIP_LIMIT = 0.015        # m
ROTATION_LIMIT = 15.0     # degrees
LIFT_HEIGHT = 0.10        # m


def _smooth(u: float) -> float:
    """Smooth-step 0 -> 1 (zero velocity at both ends): moves without jolts."""
    return u * u * (3.0 - 2.0 * u)


def _rotation_deg(q0, q1) -> float:
    """Angle (degrees) of the rotation taking orientation q0 to q1."""
    d = p.getDifferenceQuaternion(q0, q1)
    w = min(1.0, abs(d[3]))
    return math.degrees(2.0 * math.acos(w))


def _in_frame(pos, orn, ref_pos, ref_orn):
    inv_p, inv_o = p.invertTransform(ref_pos, ref_orn)
    return p.multiplyTransforms(inv_p, inv_o, pos, orn)


def run_grasp_trial(scene, target: int, grasp_position, grasp_yaw: float, open_width: float,
                    final_width: float | None = None, force_threshold: float | None = None,
                    gripper="compliant", seed: int = 0, position_noise: float = 0.0,
                    cid: int | None = None, approach_height: float = 0.06,
                    steps: dict | None = None, trace: list | None = None) -> TrialResult:
    """One grasp: open to `open_width`, descend onto `grasp_position`, close, lift, hold.

    scene: a scene dict (`objects` as in the scene JSON) or a single object dict;
    target: index of the object to grasp in `scene["objects"]`;
    grasp_position: world (x, y, z) of the gripper frame (between the pads, pad-centre height), m;
    grasp_yaw: direction of the opening axis from world x, radians;
    final_width: close to this jaw separation (m) by position control (the FGW strategy), or
    force_threshold: close until the finger force reaches this (N): the motors are force-limited
    to it (the strategy without FGW). Exactly one of the two is given.
    Widths beyond the gripper's range are clipped and reported (`clipped`).
    seed and position_noise (m, std of a Gaussian on x, y) perturb the executed position.
    trace: if a list, one dict per step of closing, lift and hold is appended (phase, time s,
    finger forces N, jaw width m, object height m, number of finger contact points).
    """
    if (final_width is None) == (force_threshold is None):
        raise ValueError("give exactly one of final_width and force_threshold")
    spec = gripper_spec(gripper)
    if "objects" not in scene:
        scene = {"objects": [scene]}
    if not 0 <= target < len(scene["objects"]):
        raise IndexError(f"target {target} out of range for {len(scene['objects'])} objects")
    n = {"settle": 10, "descend": 40, "close": 90, "lift": 70, "hold": 60}
    n.update(steps or {})
    own = cid is None
    cid = connect() if own else cid
    try:
        world = build_scene(cid, scene)
        body = world.bodies[target]
        profile = scene["objects"][target]["profile"]
        clipped = open_width > spec.max_width or (final_width is not None and not 0 <= final_width <= spec.max_width)
        open_width = float(np.clip(open_width, 0.0, spec.max_width))
        if final_width is not None:
            final_width = float(np.clip(final_width, 0.0, open_width))
        rng = np.random.default_rng(seed)
        goal = np.asarray(grasp_position, dtype=np.float64).copy()
        if position_noise > 0:
            goal[:2] += rng.normal(0.0, position_noise, 2)
        start = goal + [0, 0, approach_height]
        g = Gripper(cid, spec, start, grasp_yaw, open_width)
        for _ in range(n["settle"]):
            p.stepSimulation(physicsClientId=cid)
        collisions = set()
        ignore = {world.table, body, g.body}
        for k in range(1, n["descend"] + 1):
            g.move_to(start + (goal - start) * _smooth(k / n["descend"]))
            p.stepSimulation(physicsClientId=cid)
            collisions |= g.touching() - ignore
        for _ in range(n["settle"]):
            p.stepSimulation(physicsClientId=cid)
            collisions |= g.touching() - ignore
        if final_width is not None:
            g.command_width(final_width)
        else:
            g.command_width(0.0, force=force_threshold)
        peak, forces = 0.0, []

        def record(phase, f):
            if trace is not None:
                o = p.getBasePositionAndOrientation(body, physicsClientId=cid)[0]
                pts = p.getContactPoints(g.body, body, physicsClientId=cid)
                trace.append({"phase": phase, "t": len(trace) * TIME_STEP, "force": [f[0], f[1]],
                              "width": g.width(), "object_z": o[2], "contacts": len(pts),
                              "depth": [-c[8] for c in pts]})

        for _ in range(n["close"]):
            p.stepSimulation(physicsClientId=cid)
            f = g.finger_forces(body)
            peak = max(peak, *f)
            record("close", f)
        width_closed = g.width()
        g_pos0, g_orn0 = g.pose()
        o_pos0, o_orn0 = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        rel0 = _in_frame(o_pos0, o_orn0, g_pos0, g_orn0)
        for k in range(1, n["lift"] + 1):
            g.move_to(goal + [0, 0, LIFT_HEIGHT * _smooth(k / n["lift"])])
            p.stepSimulation(physicsClientId=cid)
            f = g.finger_forces(body)
            peak = max(peak, *f)
            record("lift", f)
        for _ in range(n["hold"]):
            p.stepSimulation(physicsClientId=cid)
            f = g.finger_forces(body)
            peak = max(peak, *f)
            forces.append(0.5 * (f[0] + f[1]))
            record("hold", f)
        g_pos1, g_orn1 = g.pose()
        o_pos1, o_orn1 = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        rel1 = _in_frame(o_pos1, o_orn1, g_pos1, g_orn1)
        slip = float(np.linalg.norm(np.subtract(rel1[0], rel0[0])))
        rotation = _rotation_deg(rel0[1], rel1[1])
        lift = float(o_pos1[2] - o_pos0[2])
        damage = float(profile["damage_force"])
        if peak > damage:
            outcome, reason = "damaged", f"peak force {peak:.1f} N > damage limit {damage:.1f} N"
        elif lift < 0.5 * LIFT_HEIGHT:
            outcome, reason = "unstable", f"dropped (lifted {lift * 100:.1f} cm of {LIFT_HEIGHT * 100:.0f})"
        elif slip > SLIP_LIMIT:
            outcome, reason = "unstable", f"slipped {slip * 100:.1f} cm"
        elif rotation > ROTATION_LIMIT:
            outcome, reason = "unstable", f"turned {rotation:.0f} deg"
        else:
            outcome, reason = "success", "lifted and held intact"
        return TrialResult(outcome, reason, float(peak), float(np.mean(forces)) if forces else 0.0, slip,
                           rotation, lift, width_closed, damage, sorted(int(c) for c in collisions), bool(clipped))
    finally:
        if own:
            disconnect(cid)
