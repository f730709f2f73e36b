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
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pybullet as p
import pybullet_data

PANDA_URDF = "franka_panda/panda.urdf"
ARM_JOINTS = tuple(range(7))
FINGER_JOINTS = (9, 10)
GRASP_LINK = 11                     # panda_grasptarget: between the fingertips
HOME = (0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785)
MAX_WIDTH = 0.08                    # two fingers x 0.04 m travel
FINGER_FORCE = 20.0                 # N per finger, the URDF's effort limit
DT = 1.0 / 240.0


@dataclass
class Frame:
    """One saved frame of the demo: an RGB image (H, W, 3) uint8 and what was happening."""

    image: np.ndarray
    caption: str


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
