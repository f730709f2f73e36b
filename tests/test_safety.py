"""The safety-optimized strategy: ordering and filtering on hand-made candidates, the ArUco gate, fail-safe."""
import cv2
import numpy as np
import pytest

from adapgrasp_lite.policy import safety
from adapgrasp_lite.policy.safety import GRASP, STOP, SafetyConfig, SafetyStrategy, order_candidates


def cands(rows):
    """rows of (x, y, gaw) -> (K, 7) grasps with w=40, h=20, theta=0, fgw=30."""
    g = np.zeros((len(rows), 7))
    for k, (x, y, gaw) in enumerate(rows):
        g[k] = [x, y, 40, 20, 0.0, 30, gaw]
    return g


# --- ordering and filtering -----------------------------------------------------------------------

def test_depth_first_topmost_first():
    g = cands([(0, 0, 0.875)] * 4)
    scores = np.array([0.9, 0.8, 0.7, 0.6])
    depths = np.array([0.60, 0.45, 0.55, 0.40])
    idx, dropped = order_candidates(g, scores, depths, SafetyConfig(d_min=0.3, d_max=0.9))
    assert idx.tolist() == [3, 1, 2, 0]  # ascending depth, by hand
    assert dropped == {}


def test_without_depth_prioritization_gaw_then_score():
    g = cands([(0, 0, 0.375), (0, 0, 0.875), (0, 0, 0.875), (0, 0, 0.125)])
    scores = np.array([0.9, 0.5, 0.8, 0.7])
    depths = np.array([0.40, 0.50, 0.60, 0.45])
    idx, _ = order_candidates(g, scores, depths, SafetyConfig(depth_prioritization=False))
    # GAW 0.875 (rows 2 then 1 by score), then 0.375 (row 0), then 0.125 (row 3)
    assert idx.tolist() == [2, 1, 0, 3]


def test_ties_in_depth_broken_by_gaw_then_score():
    g = cands([(0, 0, 0.375), (0, 0, 0.875), (0, 0, 0.875), (0, 0, 0.625)])
    scores = np.array([0.95, 0.6, 0.7, 0.9])
    # rows 0..2 lie in the same 1 cm cell [0.50, 0.51); row 3 is higher (0.42)
    depths = np.array([0.501, 0.505, 0.509, 0.42])
    idx, _ = order_candidates(g, scores, depths, SafetyConfig(depth_tie=0.01))
    assert idx.tolist() == [3, 2, 1, 0]
    # with an exact comparison (tie grid 0) the raw depth decides
    idx0, _ = order_candidates(g, scores, depths, SafetyConfig(depth_tie=0.0))
    assert idx0.tolist() == [3, 0, 1, 2]


def test_exact_ties_everything_equal_keep_detector_order():
    g = cands([(0, 0, 0.5)] * 3)
    idx, _ = order_candidates(g, np.array([0.5, 0.5, 0.5]), np.array([0.5, 0.5, 0.5]))
    assert idx.tolist() == [0, 1, 2]


def test_safe_range_and_holes_are_dropped():
    g = cands([(0, 0, 0.5)] * 5)
    scores = np.array([0.9, 0.8, 0.7, 0.6, 0.5])
    depths = np.array([0.25, np.nan, 0.95, 0.5, 0.30])  # below, hole, above, in, on the bound
    idx, dropped = order_candidates(g, scores, depths, SafetyConfig(d_min=0.3, d_max=0.9))
    assert idx.tolist() == [4, 3]
    assert dropped == {0: "out_of_range", 1: "depth_hole", 2: "out_of_range"}


def test_all_candidates_filtered():
    g = cands([(0, 0, 0.5)] * 3)
    idx, dropped = order_candidates(g, np.ones(3), np.array([0.1, np.nan, 2.0]))
    assert len(idx) == 0 and set(dropped) == {0, 1, 2}


def test_only_top_k_by_score_are_considered():
    rng = np.random.default_rng(0)
    g = cands([(0, 0, 0.5)] * 15)
    scores = rng.permutation(15) / 15.0
    depths = np.linspace(0.8, 0.4, 15)  # lower-scoring ones are not necessarily higher
    idx, _ = order_candidates(g, scores, depths, SafetyConfig(top_k=10))
    top10 = set(np.argsort(-scores)[:10].tolist())
    assert set(idx.tolist()) == top10
    assert np.all(np.diff(depths[idx]) >= 0)


def test_fewer_than_k_candidates():
    g = cands([(0, 0, 0.5)] * 3)
    idx, _ = order_candidates(g, np.array([0.3, 0.2, 0.1]), np.array([0.7, 0.5, 0.6]))
    assert idx.tolist() == [1, 2, 0]


def test_order_is_the_papers_insertion_sort():
    """Algorithm 1, lines 12-18, transcribed: with depth_tie=0 and distinct depths we agree with it."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        d = rng.uniform(0.3, 0.9, size=10)
        P = list(range(10))
        D = list(d)
        for j in range(1, len(P)):
            pc, dc, t = P[j], D[j], j - 1
            while t >= 0 and D[t] > dc:
                D[t + 1], P[t + 1] = D[t], P[t]
                t -= 1
            D[t + 1], P[t + 1] = dc, pc
        idx, _ = order_candidates(cands([(0, 0, 0.5)] * 10), np.linspace(1, 0.1, 10), d,
                                  SafetyConfig(depth_tie=0.0))
        assert idx.tolist() == P


def test_point_depth_reads_centre_pixel_and_marks_holes():
    depth = np.full((10, 20), 0.5, dtype=np.float32)
    depth[2, 3] = 0.0
    depth[4, 5] = np.nan
    depth[7, 11] = 0.42
    g = cands([(3, 2, 0.5), (5, 4, 0.5), (11.4, 6.6, 0.5), (25, 1, 0.5)])
    d = safety.point_depth(depth, g)
    assert np.isnan(d[0]) and np.isnan(d[1]) and np.isnan(d[3])
    assert d[2] == pytest.approx(0.42)


# --- the ArUco gate ----------------------------------------------------------------------------------

def marker_frame(size=120, with_marker=True, shape=(480, 640), marker_id=7):
    rgb = np.full(shape + (3,), 200, dtype=np.uint8)
    if with_marker:
        d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
        m = cv2.aruco.generateImageMarker(d, marker_id, size)
        pad = size // 5  # the white quiet zone the detector needs
        y0, x0 = 100, 200
        rgb[y0 - pad:y0 + size + pad, x0 - pad:x0 + size + pad] = 255
        rgb[y0:y0 + size, x0:x0 + size] = m[..., None]
    return rgb


def test_gate_detects_plain_cv2_marker_and_reads_its_id():
    gate = safety.ArucoGate()
    ids, corners = gate.detect(marker_frame(marker_id=7))
    assert ids == [7]
    # the corners enclose the square we drew
    c = corners[0]
    assert c[:, 0].min() == pytest.approx(200, abs=2) and c[:, 0].max() == pytest.approx(319, abs=2)
    assert not gate(marker_frame(with_marker=False))


def test_gate_id_filter():
    assert not safety.ArucoGate(ids=[3])(marker_frame(marker_id=7))
    assert safety.ArucoGate(ids=[7])(marker_frame(marker_id=7))


def test_marker_stops_and_resumes_when_gone():
    depth = np.full((480, 640), 0.6, dtype=np.float32)
    pred = dict(grasps=cands([(300, 300, 0.875)]), scores=np.array([0.9]), labels=np.zeros(1, int))
    calls = []

    def detector(rgb, d):
        calls.append(1)
        return pred

    strat = SafetyStrategy(SafetyConfig())
    frames = [marker_frame(with_marker=False), marker_frame(), marker_frame(), marker_frame(with_marker=False)]
    actions = [strat.decide(f, depth, detector=detector) for f in frames]
    assert [a.action for a in actions] == [GRASP, STOP, STOP, GRASP]
    assert actions[1].reason == "marker" and actions[1].best is None and actions[1].marker_ids == [7]
    assert len(calls) == 2  # the gate runs first: no detection while the marker is visible
    np.testing.assert_allclose(actions[3].best, pred["grasps"][0])


def test_gate_off_lets_the_detector_through():
    depth = np.full((480, 640), 0.6, dtype=np.float32)
    pred = dict(grasps=cands([(300, 300, 0.875)]), scores=np.array([0.9]), labels=np.zeros(1, int))
    dec = SafetyStrategy(SafetyConfig(aruco_gate=False)).decide(marker_frame(), depth, predictions=pred)
    assert dec.action == GRASP


# --- fail-safe -----------------------------------------------------------------------------------------

GOOD_PRED = dict(grasps=cands([(300, 300, 0.875)]), scores=np.array([0.9]), labels=np.zeros(1, int))


@pytest.mark.parametrize("rgb, depth, words", [
    (np.zeros((0, 0, 3), np.uint8), np.zeros((0, 0), np.float32), "empty"),
    (np.zeros((480, 640, 3), np.uint8), np.zeros((480, 640), np.float32), "valid"),
    (np.zeros((480, 640, 3), np.uint8), np.full((480, 640), np.nan, np.float32), "valid"),
    (np.zeros((480, 640), np.uint8), np.full((480, 640), 0.5, np.float32), "(H, W, 3)"),
    (np.zeros((480, 640, 3), np.uint8), np.full((480, 640, 1), 0.5, np.float32), "(H, W)"),
    (np.zeros((480, 640, 3), np.uint8), np.full((240, 320), 0.5, np.float32), "does not match"),
    (np.zeros((480, 640, 3), np.float32), np.full((480, 640), 0.5, np.float32), "uint8"),
    (None, np.full((480, 640), 0.5, np.float32), "missing"),
])
def test_invalid_frame_stops(rgb, depth, words):
    dec = SafetyStrategy().decide(rgb, depth, predictions=GOOD_PRED)
    assert dec.action == STOP and dec.best is None
    assert dec.reason.startswith("invalid_frame") and words in dec.reason


def test_detector_exception_stops():
    def broken(rgb, depth):
        raise RuntimeError("cuda out of memory")

    dec = SafetyStrategy().decide(marker_frame(with_marker=False), np.full((480, 640), 0.5, np.float32),
                                  detector=broken)
    assert dec.action == STOP and "RuntimeError" in dec.reason and "cuda out of memory" in dec.reason


@pytest.mark.parametrize("pred", [
    dict(grasps=np.zeros((2, 5)), scores=np.ones(2)),
    dict(grasps=cands([(1, 1, 0.5)] * 2), scores=np.ones(3)),
    dict(grasps=np.full((1, 7), np.nan), scores=np.ones(1)),
    [1, 2, 3],
])
def test_malformed_predictions_stop(pred):
    dec = SafetyStrategy().decide(marker_frame(with_marker=False), np.full((480, 640), 0.5, np.float32),
                                  predictions=pred)
    assert dec.action == STOP and dec.reason.startswith("detector_error")


def test_no_candidates_and_all_filtered_stop():
    rgb = marker_frame(with_marker=False)
    depth = np.full((480, 640), 0.5, np.float32)
    empty = dict(grasps=np.zeros((0, 7)), scores=np.zeros(0), labels=np.zeros(0, int))
    assert SafetyStrategy().decide(rgb, depth, predictions=empty).reason == "no_candidates"
    depth[300, 300] = 0.0  # a hole under the only candidate
    dec = SafetyStrategy().decide(rgb, depth, predictions=GOOD_PRED)
    assert dec.action == STOP and dec.reason == "no_safe_candidate" and dec.dropped == {0: "depth_hole"}


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="d_min < d_max"):
        SafetyConfig(d_min=0.9, d_max=0.3)
    with pytest.raises(ValueError, match="top_k"):
        SafetyConfig(top_k=0)
