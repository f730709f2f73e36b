"""The floating parallel-jaw gripper of AdapGrasp-Sim, with compliant (fin-ray-like) or rigid
fingers (`core.mechanics.gripper_spec`).

The gripper frame has its origin between the finger pads at pad-centre height, y along the opening
(jaw) axis, z up; its pose is (position, yaw) with the opening axis at angle `yaw` from world x.
Each finger collides through one spherical pad of contact stiffness k_f, which Bullet combines in
series with the object's (the contact model of `sim.physics`). Units: metres, newtons, m/s.
"""
from __future__ import annotations

import math

import numpy as np

from adapgrasp_lite.core.mechanics import GripperSpec
from adapgrasp_lite.sim.bodies import yaw_quat
from adapgrasp_lite.sim.bullet import p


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
            basePosition=self._palm_position(position, palm_z), baseOrientation=yaw_quat(yaw - math.pi / 2),
            linkMasses=[0.05, 0.05], linkCollisionShapeIndices=fcol, linkVisualShapeIndices=fvis,
            linkPositions=[[0, 0, -palm_z], [0, 0, -palm_z]], linkOrientations=[[0, 0, 0, 1]] * 2,
            linkInertialFramePositions=[[0, 0, 0]] * 2, linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2,
            linkParentIndices=[0, 0], linkJointTypes=[p.JOINT_PRISMATIC] * 2,
            linkJointAxis=[[0, -1, 0], [0, 1, 0]], physicsClientId=cid)
        self.palm_z = palm_z
        self._quat = yaw_quat(yaw - math.pi / 2)  # body y axis onto the opening direction `yaw`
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
