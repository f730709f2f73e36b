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

Kept as one module (about 450 lines): the world, the renderer, the gripper and the grasp trial share
the PyBullet client and its units; the grip's force model without the simulator is `core.mechanics`.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
from adapgrasp_lite.sim.bullet import p

from adapgrasp_lite.core import camera
from adapgrasp_lite.core.mechanics import GRAVITY, GripperSpec, gripper_spec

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


def _yaw_quat(yaw: float):
    return p.getQuaternionFromEuler([0.0, 0.0, float(yaw)])


def part_shape(part: dict) -> tuple[int, dict, list, list]:
    """(shape type, size kwargs, frame position, frame orientation) of one part in the object frame."""
    shape, size, (ax, ay), yaw = part["shape"], part["size"], part["at"], part.get("yaw", 0.0)
    lying = p.getQuaternionFromEuler([0.0, math.pi / 2, float(yaw)])  # z axis turned onto x, then yaw
    if shape == "box":
        lx, wy, hz = size
        return p.GEOM_BOX, {"halfExtents": [lx / 2, wy / 2, hz / 2]}, [ax, ay, hz / 2], list(_yaw_quat(yaw))
    if shape == "cyl":
        length, d = size
        return p.GEOM_CYLINDER, {"radius": d / 2, "length": length}, [ax, ay, d / 2], list(lying)
    if shape == "cylz":
        d, hz = size
        return p.GEOM_CYLINDER, {"radius": d / 2, "length": hz}, [ax, ay, hz / 2], list(_yaw_quat(yaw))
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
    body = p.createMultiBody(0.0 if static else prof["mass"], col, vis, obj["position"], _yaw_quat(obj["yaw"]),
                             baseInertialFramePosition=prof["com"], physicsClientId=cid)
    p.changeDynamics(body, -1, lateralFriction=prof["friction"], spinningFriction=prof["spinning"],
                     rollingFriction=1e-4, contactStiffness=prof["stiffness"], contactDamping=prof["damping"],
                     physicsClientId=cid)
    return body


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
# gripper
# ----------------------------------------------------------------------------------------------


class Gripper:
    """A floating parallel-jaw gripper in a world: a palm moved by a fixed constraint, two prismatic fingers.

    Joint j in (0, 1) is the finger on the -y / +y side; its position is the distance of its
    pad's inner face from the gripper's centre, so the jaw separation is q0 + q1.
    """

    PALM_HALF = (0.02, 0.07, 0.01)

    def __init__(self, cid: int, spec: GripperSpec, position, yaw: float, width: float):
        self.cid, self.spec = cid, spec
        s = spec
        palm_z = s.pad_height + 0.01 + self.PALM_HALF[2]
        palm_col = p.createCollisionShape(p.GEOM_BOX, halfExtents=self.PALM_HALF, physicsClientId=cid)
        palm_vis = p.createVisualShape(p.GEOM_BOX, halfExtents=self.PALM_HALF, rgbaColor=[0.3, 0.3, 0.35, 1],
                                       physicsClientId=cid)
        # each finger: a spherical pad whose inner tip is at the joint position, and a finger
        # plate behind it, drawn only (its inner face at the pad centre)
        r = s.pad_radius
        top = s.pad_height
        plate_half = [s.pad_size / 2, s.pad_thickness / 2, (top + r) / 2]
        plate_z = (top - r) / 2 + 0.001
        fcol, fvis = [], []
        color = [0.9, 0.5, 0.1, 1] if spec.name == "compliant" else [0.5, 0.5, 0.55, 1]
        for side in (-1, 1):
            pos = [[0, side * r, 0], [0, side * (r + s.pad_thickness / 2), plate_z]]
            # only the pad collides (a plain sphere: Bullet's sphere contacts report exact depths)
            fcol.append(p.createCollisionShape(p.GEOM_SPHERE, radius=r, collisionFramePosition=pos[0],
                                               physicsClientId=cid))
            fvis.append(p.createVisualShapeArray(shapeTypes=[p.GEOM_SPHERE, p.GEOM_BOX], radii=[r, 0],
                                                 halfExtents=[[0, 0, 0], plate_half], rgbaColors=[color, color],
                                                 visualFramePositions=pos, physicsClientId=cid))
        q = float(np.clip(width / 2, 0.0, s.max_width / 2))
        self.body = p.createMultiBody(
            baseMass=0.5, baseCollisionShapeIndex=palm_col, baseVisualShapeIndex=palm_vis,
            basePosition=self._palm_position(position, palm_z), baseOrientation=_yaw_quat(yaw - math.pi / 2),
            linkMasses=[0.05, 0.05], linkCollisionShapeIndices=fcol, linkVisualShapeIndices=fvis,
            linkPositions=[[0, 0, -palm_z], [0, 0, -palm_z]], linkOrientations=[[0, 0, 0, 1]] * 2,
            linkInertialFramePositions=[[0, 0, 0]] * 2, linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2,
            linkParentIndices=[0, 0], linkJointTypes=[p.JOINT_PRISMATIC] * 2,
            linkJointAxis=[[0, -1, 0], [0, 1, 0]], physicsClientId=cid)
        self.palm_z = palm_z
        self._quat = _yaw_quat(yaw - math.pi / 2)  # body y axis onto the opening direction `yaw`
        for j in (0, 1):
            p.resetJointState(self.body, j, q, physicsClientId=cid)
            # Bullet combines spinning friction as s_a mu_b + s_b mu_a: a pad with s = 0 leaves the
            # object's own torsional friction (its contact patch) times the pad's mu
            p.changeDynamics(self.body, j, lateralFriction=s.pad_friction, spinningFriction=0.0,
                             contactStiffness=s.pad_stiffness, contactDamping=s.pad_damping,
                             jointLowerLimit=0.0, jointUpperLimit=s.max_width / 2, physicsClientId=cid)
        self.constraint = p.createConstraint(self.body, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0],
                                             childFramePosition=self._palm_position(position, palm_z),
                                             childFrameOrientation=self._quat, physicsClientId=cid)
        self.move_to(position, force=2000.0)
        self.command_width(2 * q)

    @staticmethod
    def _palm_position(position, palm_z):
        x, y, z = position
        return [float(x), float(y), float(z) + palm_z]

    def move_to(self, position, force: float = 2000.0) -> None:
        """Command the gripper frame origin to `position` (the constraint pulls the palm there)."""
        p.changeConstraint(self.constraint, self._palm_position(position, self.palm_z), self._quat,
                           maxForce=force, erp=0.9, physicsClientId=self.cid)

    def command_width(self, width: float, force: float | None = None, speed: float | None = None) -> None:
        """Drive both fingers toward jaw separation `width` (m) with at most `force` N each."""
        s = self.spec
        q = float(np.clip(width / 2, 0.0, s.max_width / 2))
        for j in (0, 1):
            p.setJointMotorControl2(self.body, j, p.POSITION_CONTROL, targetPosition=q,
                                    force=s.max_force if force is None else force,
                                    maxVelocity=s.close_speed if speed is None else speed, physicsClientId=self.cid)

    def width(self) -> float:
        """Current jaw separation, m."""
        return float(sum(p.getJointState(self.body, j, physicsClientId=self.cid)[0] for j in (0, 1)))

    def pose(self):
        """(position of the gripper frame origin, orientation quaternion) in the world."""
        pos, orn = p.getBasePositionAndOrientation(self.body, physicsClientId=self.cid)
        return np.array([pos[0], pos[1], pos[2] - self.palm_z]), orn

    def finger_forces(self, body: int) -> tuple[float, float]:
        """Total contact normal force of each finger on `body`, N."""
        out = []
        for j in (0, 1):
            pts = p.getContactPoints(self.body, body, j, -1, physicsClientId=self.cid)
            out.append(float(sum(c[9] for c in pts)))
        return out[0], out[1]

    def touching(self) -> set:
        """Body ids the gripper (palm or fingers) touches now."""
        return {c[2] for c in p.getContactPoints(bodyA=self.body, physicsClientId=self.cid)}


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
