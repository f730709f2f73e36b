"""AdapGrasp Algorithm 1: from a detector's pixel grasps to executed robot grasps.

    candidates (K, 7) pixels  --sort by GAW-->  ExtractDepth  -->  PixelToCamera
        -->  T_c^r  -->  ProjectWidthToRobot (w and FGW)  -->  execute

The paper's Algorithm 1 (adapgrasp.txt, "ADAPGRASP EXECUTION") picks the candidate of
highest GAW, turns it into a gripper pose and two jaw separations and executes it. Here
the loop walks the candidates in that order: a candidate without valid depth is skipped
with a reason, and execution stops at the first success, after `max_executions`
executed grasps, or when no candidate is left. What executes a grasp (a simulated
gripper, an arm, a fake in the tests) is any callable `execute(plan) -> dict` whose
dict holds at least ``success`` (bool).

Gripper limits are respected: a width outside [min_width, max_width] is clipped to the
range and the clip is recorded in the plan (`GraspPlan.clipped`) and the result; it is
never executed silently.

Frames and units: pixels (x right, y down) for the image, metres for the camera
frame (OpenCV: x right, y down, z along the optical axis) and the robot frame.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from adapgrasp_lite.core import catalogue, mechanics
from adapgrasp_lite.core import grasp as G


class SkipCandidate(Exception):
    """A candidate that cannot be turned into a robot grasp (e.g. no valid depth); the message says why."""


@dataclass(frozen=True)
class GripperLimits:
    """Jaw separation range of the gripper, metres."""

    min_width: float = 0.0
    max_width: float = 0.085

    def __post_init__(self):
        if not (0.0 <= self.min_width < self.max_width):
            raise ValueError(f"gripper limits need 0 <= min_width < max_width, got "
                             f"[{self.min_width}, {self.max_width}]")


@dataclass
class GraspPlan:
    """One candidate turned into robot terms (Algorithm 1, lines 8-13).

    index           row of the candidate in the detector's `grasps`
    grasp           (7,) the pixel grasp (x, y, w, h, theta, fgw, gaw)
    score           detector score
    depth           m, extracted depth at the grasp (camera z)
    position_camera (3,) m, back-projected grasp centre in the camera frame
    position_robot  (3,) m, the same point in the robot frame
    axis_robot      (3,) unit jaw-opening direction in the robot frame
    yaw             rad, angle of `axis_robot` projected on the robot's xy-plane
    init_width      m, jaw separation to open to (after clipping)
    final_width     m, jaw separation to close to (after clipping); None = close until
                    the executor's force threshold (a detector without FGW)
    init_width_raw, final_width_raw  m, the projected widths before clipping
    clipped         human-readable notes, one per clipped width (empty if none)
    """

    index: int
    grasp: np.ndarray
    score: float
    depth: float
    position_camera: np.ndarray
    position_robot: np.ndarray
    axis_robot: np.ndarray
    yaw: float
    init_width: float
    final_width: float | None
    init_width_raw: float
    final_width_raw: float | None
    clipped: list = field(default_factory=list)

    def as_dict(self) -> dict:
        """Plain JSON-able data."""
        return {
            "index": int(self.index), "grasp": [float(v) for v in self.grasp], "score": float(self.score),
            "depth": float(self.depth), "position_camera": [float(v) for v in self.position_camera],
            "position_robot": [float(v) for v in self.position_robot],
            "axis_robot": [float(v) for v in self.axis_robot], "yaw": float(self.yaw),
            "init_width": float(self.init_width),
            "final_width": None if self.final_width is None else float(self.final_width),
            "init_width_raw": float(self.init_width_raw),
            "final_width_raw": None if self.final_width_raw is None else float(self.final_width_raw),
            "clipped": list(self.clipped),
        }


@dataclass
class Attempt:
    """One candidate visited by the loop: executed (`outcome` set) or skipped (`skipped` = reason)."""

    index: int
    plan: GraspPlan | None = None
    outcome: dict | None = None
    skipped: str | None = None

    def as_dict(self) -> dict:
        return {"index": int(self.index), "plan": None if self.plan is None else self.plan.as_dict(),
                "outcome": self.outcome, "skipped": self.skipped}


@dataclass
class ExecutionResult:
    """What Algorithm 1 did on one detection: every visited candidate in order."""

    attempts: list = field(default_factory=list)

    @property
    def executed(self) -> list:
        return [a for a in self.attempts if a.outcome is not None]

    @property
    def skipped(self) -> list:
        return [a for a in self.attempts if a.skipped is not None]

    @property
    def success(self) -> bool:
        return any(bool(a.outcome.get("success")) for a in self.executed)

    @property
    def last(self) -> Attempt | None:
        """The last executed attempt (the one that decided the result), or None."""
        ex = self.executed
        return ex[-1] if ex else None

    @property
    def clipped(self) -> list:
        """(candidate index, note) for every clipped width among executed plans."""
        return [(a.index, c) for a in self.executed for c in a.plan.clipped]

    def as_dict(self) -> dict:
        return {"success": self.success, "attempts": [a.as_dict() for a in self.attempts]}


def order_by_gaw(grasps, scores) -> np.ndarray:
    """Indices of candidates sorted by GAW descending, ties broken by score descending (stable).

    grasps: (K, 7), scores: (K,). Returns (K,) int64.
    """
    g = G.as_grasps(grasps)
    s = np.asarray(scores, dtype=np.float64).reshape(-1)
    if len(s) != len(g):
        raise ValueError(f"scores has {len(s)} entries but grasps has {len(g)} rows")
    # lexsort sorts by the last key first; negate for descending, stable on full ties.
    return np.lexsort((-s, -g[:, G.GAW])).astype(np.int64)


def select_candidates(prediction: dict, threshold: float = 0.5, top_k: int | None = None, relative: float = 0.0):
    """The detector's candidate set: grasps with score >= threshold and >= relative * the best
    score, at most `top_k` of them, by score.

    prediction: the detector contract, dict(grasps=(K, 7) original pixels, scores=(K,), ...).
    Returns (grasps (M, 7), scores (M,), original indices (M,)).
    """
    if "grasps" not in prediction or "scores" not in prediction:
        raise ValueError(f"prediction must hold 'grasps' and 'scores', got keys {sorted(prediction)}")
    g = G.as_grasps(prediction["grasps"]) if len(prediction["grasps"]) else G.empty()
    s = np.asarray(prediction["scores"], dtype=np.float64).reshape(-1)
    if len(s) != len(g):
        raise ValueError(f"prediction has {len(g)} grasps but {len(s)} scores")
    if not 0.0 <= relative <= 1.0:
        raise ValueError(f"relative must be in [0, 1], got {relative}")
    floor = max(threshold, relative * float(s.max())) if len(s) else threshold
    keep = np.flatnonzero(s >= floor)
    keep = keep[np.argsort(-s[keep], kind="stable")]
    if top_k is not None:
        keep = keep[:top_k]
    return g[keep], s[keep], keep


def _check_transform(T) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise ValueError(f"camera-to-robot transform must be a 4x4 homogeneous matrix, got shape {T.shape}")
    return T


def _clip(name: str, value: float, limits: GripperLimits, notes: list) -> float:
    if value > limits.max_width:
        notes.append(f"{name} {value * 1000:.1f} mm > gripper max {limits.max_width * 1000:.1f} mm: "
                     f"clipped to {limits.max_width * 1000:.1f} mm")
        return limits.max_width
    if value < limits.min_width:
        notes.append(f"{name} {value * 1000:.1f} mm < gripper min {limits.min_width * 1000:.1f} mm: "
                     f"clipped to {limits.min_width * 1000:.1f} mm")
        return limits.min_width
    return value


def plan_grasp(g, depth_image, K, T_cam_to_robot, limits: GripperLimits = GripperLimits(),
               use_fgw: bool = True, index: int = 0, score: float = float("nan")) -> GraspPlan:
    """Algorithm 1, lines 9-13, for one pixel grasp g (7,).

    depth_image: (H, W) float metres (0 or NaN = hole); K: (3, 3); T_cam_to_robot: (4, 4).
    Raises SkipCandidate when the rectangle has no valid depth.
    """
    from adapgrasp_lite.core import camera

    g = G.as_grasps(g)[0]
    T = _check_transform(T_cam_to_robot)
    x, y, w, h, theta, fgw = (float(g[i]) for i in (G.X, G.Y, G.W, G.H, G.THETA, G.FGW))
    d = camera.extract_depth(depth_image, g)
    if d is None or not np.isfinite(d) or d <= 0:
        raise SkipCandidate(f"no valid depth in the grasp rectangle at ({x:.0f}, {y:.0f})")
    d = float(d)
    p_cam = np.asarray(camera.pixel_to_camera(x, y, d, K), dtype=np.float64).reshape(3)
    p_rob = (T @ np.append(p_cam, 1.0))[:3]
    # The opening axis in the image is (cos, sin); at the grasp's depth its camera-frame
    # direction is (cos/fx, sin/fy, 0) up to scale (the axis lies in the plane z = d).
    Kf = np.asarray(K, dtype=np.float64)
    a_cam = np.array([np.cos(theta) / Kf[0, 0], np.sin(theta) / Kf[1, 1], 0.0])
    a_rob = T[:3, :3] @ (a_cam / np.linalg.norm(a_cam))
    yaw = float(G.fold_angle(np.arctan2(a_rob[1], a_rob[0])))
    notes: list = []
    w_raw = float(camera.project_width_to_robot(w, d, K, theta))
    f_raw = float(camera.project_width_to_robot(fgw, d, K, theta)) if use_fgw else None
    w_m = _clip("initial width", w_raw, limits, notes)
    f_m = None if f_raw is None else _clip("final width", f_raw, limits, notes)
    if f_m is not None and f_m > w_m:
        notes.append(f"final width {f_m * 1000:.1f} mm > initial width {w_m * 1000:.1f} mm: "
                     f"clipped to the initial width")
        f_m = w_m
    return GraspPlan(index=int(index), grasp=g.copy(), score=float(score), depth=d, position_camera=p_cam,
                     position_robot=p_rob, axis_robot=a_rob, yaw=yaw, init_width=w_m, final_width=f_m,
                     init_width_raw=w_raw, final_width_raw=f_raw, clipped=notes)


def adapgrasp_execution(prediction: dict, depth_image, K, T_cam_to_robot, execute: Callable[[GraspPlan], dict],
                        limits: GripperLimits = GripperLimits(), use_fgw: bool = True, threshold: float = 0.5,
                        top_k: int | None = None, max_executions: int | None = None,
                        order: str = "gaw", relative: float = 0.0) -> ExecutionResult:
    """Algorithm 1 on one detection: candidates by GAW (ties by score), plan, execute until success.

    prediction      detector output, dict(grasps=(K, 7) pixels, scores=(K,))
    depth_image     (H, W) metres; K (3, 3) intrinsics; T_cam_to_robot (4, 4)
    execute         callable(GraspPlan) -> dict with at least 'success'
    use_fgw         False: plans carry final_width=None (close until a force threshold)
    threshold, top_k, relative  which predictions count as candidates (see `select_candidates`)
    max_executions  stop after this many executed grasps (None: until success or no candidates)
    order           "gaw" (Algorithm 1) or "score" (the detector's own ranking: the ablation
                    that ignores GAW)

    Returns the ExecutionResult listing every candidate visited, skipped or executed.
    """
    if max_executions is not None and max_executions < 1:
        raise ValueError(f"max_executions must be >= 1 or None, got {max_executions}")
    if order not in ("gaw", "score"):
        raise ValueError(f"order must be 'gaw' or 'score', got {order!r}")
    grasps, scores, idx = select_candidates(prediction, threshold, top_k, relative)
    result = ExecutionResult()
    if len(grasps) == 0:
        return result
    # select_candidates already sorts by score (stable), so "score" is the identity order.
    sequence = order_by_gaw(grasps, scores) if order == "gaw" else np.arange(len(grasps))
    for j in sequence:
        try:
            plan = plan_grasp(grasps[j], depth_image, K, T_cam_to_robot, limits, use_fgw, int(idx[j]), scores[j])
        except SkipCandidate as e:
            result.attempts.append(Attempt(index=int(idx[j]), skipped=str(e)))
            continue
        outcome = dict(execute(plan))
        if "success" not in outcome:
            raise ValueError(f"execute() must return a dict with 'success', got keys {sorted(outcome)}")
        if plan.clipped:
            outcome.setdefault("clipped", list(plan.clipped))
        result.attempts.append(Attempt(index=int(idx[j]), plan=plan, outcome=outcome))
        if outcome["success"] or (max_executions is not None and len(result.executed) >= max_executions):
            break
    return result


# ----------------------------------------------------------------------------------------------
# The parameters of our robot: which predictions are candidates, where the pads close
# ----------------------------------------------------------------------------------------------
# Which predictions are Algorithm 1's candidates: the TOP_K best by score with a score of at least
# DEFAULT_THRESHOLD and at least RELATIVE x the best score. The paper's detector is thresholded
# at an absolute score; a model trained for minutes on a CPU is not calibrated (its best scores
# sit near 0.3), so an absolute 0.5 would leave it without candidates.
DEFAULT_THRESHOLD = 0.1
RELATIVE = 0.75
TOP_K = 10
MAX_GRIP_DEPTH = 0.03        # m, pads at most this far below the seen top surface (see `grasp_height`)
PAD_CLEARANCE = 0.001        # m, the spherical pads stay this far above the table (as `synth.annotate`)


def gripper_limits(gripper="compliant") -> GripperLimits:
    """`GripperLimits` of a gripper of `mechanics.GRIPPERS`: [0, its max opening]."""
    return GripperLimits(0.0, mechanics.gripper_spec(gripper).max_width)


def force_threshold(gripper="compliant") -> float:
    """The fixed closing force (N) of the strategy without FGW.

    Chosen as a practitioner would without stiffness knowledge: enough to hold the heaviest,
    most slippery catalogue object with the margin the annotation uses,
    max over categories of HOLD_MARGIN m_max g / (2 mu).
    """
    spec = mechanics.gripper_spec(gripper)
    return float(max(mechanics.HOLD_MARGIN * c["mass"][1] * mechanics.GRAVITY / (2.0 * c["friction"] * spec.pad_friction)
                     for c in catalogue.CATALOGUE))


def grasp_height(top_z: float, gripper="compliant") -> float:
    """Height (m) of the gripper frame (pad centres) for a grasp whose surface point is at `top_z`.

    The depth camera sees the object's top; the table plane (z = 0 in the robot frame) is known.
    The pads go down to the middle of the object's height, at most MAX_GRIP_DEPTH below its top,
    and the spherical pads (radius `pad_radius`) never come closer than PAD_CLEARANCE to the table.
    """
    spec = mechanics.gripper_spec(gripper)
    z = top_z - min(top_z / 2.0, MAX_GRIP_DEPTH)
    return float(max(z, spec.pad_radius + PAD_CLEARANCE))


def grasp_point(plan, cam_to_world, gripper="compliant"):
    """Where the gripper frame goes for a plan, and the factor its widths scale by.

    Algorithm 1 back-projects the grasp pixel at the depth of the surface the camera sees (the
    object's top). The pads close lower, at `grasp_height`; the point there is the one on the same
    camera ray (the pixel is the projection of the grasp centre, not of the top above it), and a
    width seen at the surface depth spans (depth there / surface depth) as much at that height.
    Returns (position (3,) m, scale).
    """
    T = np.asarray(cam_to_world, dtype=np.float64)
    origin, p_top = T[:3, 3], np.asarray(plan.position_robot, dtype=np.float64)
    z = grasp_height(p_top[2], gripper)
    ray = p_top - origin
    if abs(ray[2]) < 1e-9:
        return np.array([p_top[0], p_top[1], z]), 1.0
    t = (z - origin[2]) / ray[2]          # p_top is t = 1; depth (camera z) scales with t
    return origin + t * ray, float(t)
