"""The safety-optimized strategy (Li, Zhou & Chong, Algorithm 1), composable with any grasp detector.

A post-processing layer between a detector and the robot. Per frame it decides either

    GRASP  an ordered list of candidates, the first one to execute, or
    STOP   no grasp at all, with a reason.

The policy, in the order it is applied:

1. Fail-safe frame check: an empty frame, an RGB image that is not (H, W, 3) uint8, a depth map that
   is not (H, W) or does not match the RGB size, or a depth map with too few valid pixels (all zero,
   all NaN) -> STOP ("invalid_frame").
2. ArUco gate (false-positive protection): the marker detector runs before the grasp detector, with
   the highest priority. A visible marker -> STOP ("marker"). The strategy holds no state, so the
   robot resumes on the first frame in which the marker is gone.
3. The detector runs; an exception, or predictions of the wrong shape or holding NaN -> STOP
   ("detector_error").
4. Top-k (k = 10): the k highest-scoring candidates, as the paper takes the detector's top-n points.
5. Safe depth range: D_i, the depth at the grasp centre pixel (the paper's "depth value of the grasp
   point"), must be finite and in [D_min, D_max] metres; depth holes (0 or NaN) and points outside the
   range are dropped. Nothing left -> STOP ("no_safe_candidate").
6. Ordering. With depth prioritization: ascending depth, topmost (smallest depth) first, the order
   of the paper's insertion sort (lines 12-18). Depths are compared on a grid of `depth_tie` metres
   (1 cm: about a depth camera's error at half a metre) so that objects at the same height count as
   a tie, and ties are broken by AdapGrasp's GAW (descending, AdapGrasp Algorithm 1 line 7), then by
   the detector score. Without depth prioritization: AdapGrasp's own order, GAW descending then score.

Why top-k by score first and GAW only as a tie-break: the score says whether a candidate is a grasp
at all, GAW where on an object to grasp, and depth which object to grasp first. Depth outranks GAW
because a collision with a neighbour can damage both objects, a grasp off the centre of mass only
risks a slip. For a detector without a GAW head (GAW constant) the tie-break falls to the score.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from adapgrasp_lite.core import grasp as G

GRASP, STOP = "grasp", "stop"


@dataclass(frozen=True)
class SafetyConfig:
    """Settings of the strategy; depths in metres."""

    d_min: float = 0.30              # safe depth range [d_min, d_max] from the camera, metres
    d_max: float = 0.90
    top_k: int = 10                  # candidates kept from the detector (the paper's top-10)
    depth_prioritization: bool = True
    aruco_gate: bool = True
    aruco_dictionary: str = "DICT_4X4_50"
    depth_tie: float = 0.01          # depths within one grid cell of this size are a tie, metres
    min_valid_depth_fraction: float = 0.2  # below this share of valid depth pixels the frame is invalid

    def __post_init__(self):
        if not (np.isfinite(self.d_min) and np.isfinite(self.d_max) and 0 <= self.d_min < self.d_max):
            raise ValueError(f"safe depth range must satisfy 0 <= d_min < d_max, got [{self.d_min}, {self.d_max}]")
        if self.top_k < 1:
            raise ValueError(f"top_k must be >= 1, got {self.top_k}")
        if self.depth_tie < 0:
            raise ValueError(f"depth_tie must be >= 0, got {self.depth_tie}")


@dataclass
class Decision:
    """What the strategy decided for one frame.

    action      GRASP or STOP
    reason      why: "ok", "marker", "invalid_frame: ...", "gate_error: ...", "detector_error: ...",
                "no_candidates" (the detector found none), "no_safe_candidate" (all filtered)
    grasps      (M, 7) ordered candidates, the first to execute; (0, 7) on STOP
    index       (M,) their rows in the detector's predictions
    depths      (M,) their depths D_i, metres
    marker_ids  ids of the ArUco markers seen (empty if none or the gate is off)
    dropped     {row in predictions: "depth_hole" | "out_of_range"} among the top-k
    """

    action: str
    reason: str
    grasps: np.ndarray = field(default_factory=G.empty)
    index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    depths: np.ndarray = field(default_factory=lambda: np.zeros(0))
    marker_ids: list = field(default_factory=list)
    marker_corners: list = field(default_factory=list)
    dropped: dict = field(default_factory=dict)

    @property
    def best(self):
        """The grasp to execute (7,), or None on STOP."""
        return self.grasps[0] if self.action == GRASP and len(self.grasps) else None


# --- 1. frame check ---------------------------------------------------------------------------

def check_frame(rgb, depth, min_valid_fraction: float = 0.2) -> str | None:
    """None if (rgb, depth) is a usable frame, else what is wrong with it.

    rgb (H, W, 3) uint8; depth (H, W) float metres, 0 or NaN where the sensor has no value.
    """
    if rgb is None or depth is None:
        return "missing rgb or depth image"
    rgb, depth = np.asarray(rgb), np.asarray(depth)
    if rgb.size == 0 or depth.size == 0:
        return f"empty image (rgb {rgb.shape}, depth {depth.shape})"
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        return f"rgb must have shape (H, W, 3), got {rgb.shape}"
    if rgb.dtype != np.uint8:
        return f"rgb must be uint8, got {rgb.dtype}"
    if depth.ndim != 2:
        return f"depth must have shape (H, W), got {depth.shape}"
    if depth.shape != rgb.shape[:2]:
        return f"depth {depth.shape} does not match rgb {rgb.shape[:2]}"
    if not np.issubdtype(depth.dtype, np.number):
        return f"depth must be numeric, got {depth.dtype}"
    valid = np.isfinite(depth) & (depth > 0)
    frac = float(valid.mean())
    if frac < min_valid_fraction:
        return f"only {frac:.0%} of depth pixels are valid (finite and > 0), need {min_valid_fraction:.0%}"
    return None


# --- 2. ArUco gate ------------------------------------------------------------------------------

class ArucoGate:
    """False-positive protection: is an ArUco marker of `dictionary` visible in the RGB image?

    OpenCV's `cv2.aruco.ArucoDetector` does the work (adaptive thresholding, quad fitting,
    bit decoding with error correction); we only wrap it. `ids`: restrict to these marker ids
    (None: any id of the dictionary stops the robot).
    """

    def __init__(self, dictionary: str = "DICT_4X4_50", ids=None):
        import cv2

        if not hasattr(cv2.aruco, dictionary):
            raise ValueError(f"unknown ArUco dictionary {dictionary!r}")
        self.dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
        self.detector = cv2.aruco.ArucoDetector(self.dictionary, cv2.aruco.DetectorParameters())
        self.ids = None if ids is None else {int(i) for i in ids}

    def detect(self, rgb):
        """Markers in an RGB uint8 image (H, W, 3) -> (ids list[int], corners list of (4, 2) pixels)."""
        import cv2

        gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
        corners, ids, _ = self.detector.detectMarkers(gray)
        if ids is None:
            return [], []
        out_ids, out_corners = [], []
        for i, c in zip(ids.ravel().tolist(), corners):
            if self.ids is None or i in self.ids:
                out_ids.append(int(i))
                out_corners.append(np.asarray(c, dtype=np.float64).reshape(4, 2))
        return out_ids, out_corners

    def __call__(self, rgb) -> bool:
        """True when a marker is visible (the robot must stop)."""
        return len(self.detect(rgb)[0]) > 0


# --- 3-6. candidates ------------------------------------------------------------------------------

def point_depth(depth, grasps) -> np.ndarray:
    """D_i: depth (H, W) at each grasp centre (rounded pixel), (K,) metres; NaN outside the image or in a hole."""
    d = np.asarray(depth, dtype=np.float64)
    a = G.as_grasps(grasps)
    out = np.full(len(a), np.nan)
    if len(a) == 0:
        return out
    u = np.rint(a[:, G.X])
    v = np.rint(a[:, G.Y])
    inside = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (v >= 0) & (u < d.shape[1]) & (v < d.shape[0])
    vals = d[v[inside].astype(int), u[inside].astype(int)]
    vals[~(vals > 0)] = np.nan  # 0 is a depth hole (NaN stays NaN)
    out[inside] = vals
    return out


def check_predictions(pred) -> str | None:
    """None if `pred` is a prediction dict {grasps (K, 7), scores (K,), ...} without NaN, else what is wrong."""
    if not isinstance(pred, dict) or "grasps" not in pred or "scores" not in pred:
        return "predictions must be a dict with 'grasps' and 'scores'"
    g, s = np.asarray(pred["grasps"], dtype=np.float64), np.asarray(pred["scores"], dtype=np.float64)
    if g.ndim != 2 or g.shape[1] != 7:
        return f"predictions 'grasps' must have shape (K, 7), got {g.shape}"
    if s.shape != (len(g),):
        return f"predictions 'scores' must have shape ({len(g)},), got {s.shape}"
    if not (np.isfinite(g).all() and np.isfinite(s).all()):
        bad = np.flatnonzero(~(np.isfinite(g).all(1) & np.isfinite(s)))
        return f"predictions hold NaN or inf at rows {bad[:5].tolist()}"
    return None


def order_candidates(grasps, scores, depths, config: SafetyConfig = SafetyConfig()):
    """Steps 4-6 on arrays: top-k by score, safe range, then the ordering of the policy.

    grasps (K, 7), scores (K,), depths (K,) metres (NaN = hole).
    Returns (index (M,) rows of the input in execution order, dropped {row: reason}).
    """
    g = G.as_grasps(grasps)
    s = np.asarray(scores, dtype=np.float64)
    d = np.asarray(depths, dtype=np.float64)
    if not (len(g) == len(s) == len(d)):
        raise ValueError(f"grasps ({len(g)}), scores ({len(s)}) and depths ({len(d)}) differ in length")
    # stable sort: equal scores keep the detector's order
    top = np.argsort(-s, kind="stable")[: config.top_k]
    dropped = {}
    keep = []
    for i in top.tolist():
        if not np.isfinite(d[i]):
            dropped[i] = "depth_hole"
        elif not (config.d_min <= d[i] <= config.d_max):
            dropped[i] = "out_of_range"
        else:
            keep.append(i)
    keep = np.asarray(keep, dtype=np.int64)
    if len(keep) == 0:
        return keep, dropped
    gaw, sc = g[keep, G.GAW], s[keep]
    if config.depth_prioritization:
        cell = np.floor(d[keep] / config.depth_tie) if config.depth_tie > 0 else d[keep]
        # np.lexsort sorts by the last key first: depth cell up, then GAW down, then score down
        order = np.lexsort((-sc, -gaw, cell))
    else:
        order = np.lexsort((-sc, -gaw))
    return keep[order], dropped


class SafetyStrategy:
    """Algorithm 1 of the safety paper around any detector; see the module docstring for the policy.

    detector: a callable (rgb (H, W, 3) uint8, depth (H, W) float) -> prediction dict, or None when
    predictions are passed to `decide` directly.
    """

    def __init__(self, config: SafetyConfig = SafetyConfig(), gate: ArucoGate | None = None):
        self.config = config
        self.gate = gate if gate is not None else (ArucoGate(config.aruco_dictionary) if config.aruco_gate else None)

    def decide(self, rgb, depth, detector=None, predictions=None) -> Decision:
        """One frame -> Decision. Give either `detector` (called only if the frame passes the gate)
        or the detector's `predictions` for this frame."""
        cfg = self.config
        bad = check_frame(rgb, depth, cfg.min_valid_depth_fraction)
        if bad is not None:
            return Decision(STOP, f"invalid_frame: {bad}")
        ids, corners = [], []
        if cfg.aruco_gate and self.gate is not None:
            try:
                ids, corners = self.gate.detect(rgb)
            except Exception as e:  # a failing gate must never let a grasp through
                return Decision(STOP, f"gate_error: {type(e).__name__}: {e}")
            if ids:
                return Decision(STOP, "marker", marker_ids=ids, marker_corners=corners)
        if predictions is None:
            if detector is None:
                return Decision(STOP, "detector_error: no detector and no predictions given")
            try:
                predictions = detector(rgb, depth)
            except Exception as e:
                return Decision(STOP, f"detector_error: {type(e).__name__}: {e}")
        bad = check_predictions(predictions)
        if bad is not None:
            return Decision(STOP, f"detector_error: {bad}")
        g = np.asarray(predictions["grasps"], dtype=np.float64)
        s = np.asarray(predictions["scores"], dtype=np.float64)
        if len(g) == 0:
            return Decision(STOP, "no_candidates")
        d = point_depth(depth, g)
        index, dropped = order_candidates(g, s, d, cfg)
        if len(index) == 0:
            return Decision(STOP, "no_safe_candidate", dropped=dropped)
        return Decision(GRASP, "ok", grasps=g[index], index=index, depths=d[index], dropped=dropped)
