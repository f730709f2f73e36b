"""Metrics on hand-computed cases (axis-aligned rectangles whose IoU is easy to work out)."""
import numpy as np
import pytest

from adapgrasp_lite.core import grasp, metrics

D = np.radians


def G(x, y, w=40, h=20, theta=0.0, fgw=30.0, gaw=0.875):
    return [x, y, w, h, theta, fgw, gaw]


def arr(*rows):
    return np.array(rows, dtype=float).reshape(-1, 7)


def pred(rows, scores):
    return {"grasps": arr(*rows), "scores": np.array(scores, float)}


# ---- rectangle metric -------------------------------------------------------------------------

def test_rectangle_metric_iou_threshold():
    gt = arr(G(100, 100))
    # Shift 10 px: overlap 30x20 = 600, union 800 + 800 - 600 = 1000, IoU 0.6 -> correct.
    # Shift 30 px: overlap 10x20 = 200, union 1400, IoU 0.143 -> wrong.
    # Shift 24 px: overlap 16x20 = 320, union 1280, IoU exactly 0.25 -> wrong (needs > 0.25).
    p = arr(G(110, 100), G(130, 100), G(124, 100), G(123, 100))
    assert metrics.rectangle_correct(p, gt)[:, 0].tolist() == [True, False, False, True]


def test_rectangle_metric_angle_threshold():
    # Squares at the same centre overlap with IoU >= 0.70 at any angle, so only the angle decides.
    gt = arr(G(50, 50, 40, 40, 0.0))
    p = arr(G(50, 50, 40, 40, D(29)), G(50, 50, 40, 40, D(31)), G(50, 50, 40, 40, D(-29.9)))
    assert metrics.rectangle_correct(p, gt)[:, 0].tolist() == [True, False, True]


def test_angle_wrap_89_vs_minus_89_is_2_degrees():
    gt = arr(G(50, 50, 40, 20, D(89)))
    p = arr(G(50, 50, 40, 20, D(-89)))
    assert metrics.rectangle_correct(p, gt).tolist() == [[True]]
    # A 90 degree crossing of 40x20 bars: IoU 400 / 1200 = 0.33 > 0.25, but the angle is wrong.
    assert metrics.rectangle_correct(arr(G(50, 50, 40, 20, D(90))), arr(G(50, 50, 40, 20, 0))).tolist() == [[False]]


def test_rectangle_metric_shape():
    assert metrics.rectangle_correct(arr(G(0, 0), G(5, 5), G(9, 9)), arr(G(0, 0), G(1, 1))).shape == (3, 2)
    assert metrics.rectangle_correct(np.zeros((0, 7)), arr(G(0, 0))).shape == (0, 1)


# ---- GP, recall, FW-MAE / FW-MRE, top-1 ---------------------------------------------------------

def scene():
    """Four images; see the comments for what each prediction is."""
    gts = [
        arr(G(100, 100, fgw=30, gaw=0.875), G(300, 200, fgw=20, gaw=0.375)),  # g1, g2
        arr(G(200, 200, theta=D(89), fgw=30, gaw=0.125)),                     # g3
        arr(),                                                                 # no gt
        arr(G(400, 300)),                                                      # g4, never predicted
    ]
    preds = [
        pred([G(105, 100, fgw=27, gaw=0.875),   # p1 0.9: IoU 700/900 with g1, same level: correct, |dFGW| 3, rel 0.1
              G(300, 200, fgw=22, gaw=0.625),   # p2 0.8: on g2 but two levels away: GAW mismatch
              G(300, 200, fgw=16, gaw=0.45),    # p3 0.7: on g2, 0.45 nearest to 0.375: correct, 4, rel 0.2
              G(500, 400),                      # p4 0.6: nothing there
              G(100, 100, fgw=10, gaw=0.875)],  # p5 0.3: correct on g1 (|dFGW| 20) but below 0.5
             [0.9, 0.8, 0.7, 0.6, 0.3]),
        pred([G(200, 200, theta=D(-89), fgw=33, gaw=0.125)], [0.95]),  # p6: angle wrap, correct, 3, rel 0.1
        pred([G(50, 50)], [0.99]),                                     # p7: image without gt
        pred([], []),
    ]
    return preds, gts


def test_evaluate_hand_computed():
    preds, gts = scene()
    r = metrics.evaluate(preds, gts)
    assert (r["n_images"], r["n_pred"], r["n_kept"], r["n_correct"], r["n_gt"]) == (4, 7, 6, 3, 4)
    assert r["gp"] == pytest.approx(3 / 6)
    assert r["recall"] == pytest.approx(3 / 4)  # g1, g2, g3 covered; g4 not
    assert r["fw_mae"] == pytest.approx((3 + 4 + 3) / 3)
    assert r["fw_mre"] == pytest.approx((0.1 + 0.2 + 0.1) / 3)
    # Top-1: image 1 (p1) and 2 (p6) hit; image 3 has no gt, image 4 no prediction.
    assert r["top1"] == pytest.approx(2 / 4)
    assert metrics.top1_accuracy(preds, gts) == pytest.approx(0.5)


def test_threshold_changes_what_is_kept():
    preds, gts = scene()
    low = metrics.evaluate(preds, gts, threshold=0.2)  # p5 kept too
    assert (low["n_kept"], low["n_correct"]) == (7, 4)
    assert low["gp"] == pytest.approx(4 / 7)
    assert low["recall"] == pytest.approx(3 / 4)  # p5 covers g1, already covered
    assert low["fw_mae"] == pytest.approx((3 + 4 + 3 + 20) / 4)
    assert low["fw_mre"] == pytest.approx((0.1 + 0.2 + 0.1 + 20 / 30) / 4)
    high = metrics.evaluate(preds, gts, threshold=0.85)  # p1, p6, p7
    assert (high["n_kept"], high["n_correct"]) == (3, 2)
    assert high["recall"] == pytest.approx(2 / 4)
    assert high["top1"] == pytest.approx(0.5)  # top-1 ignores the threshold


def test_fw_pairs_with_highest_iou_among_same_level():
    gts = [arr(G(100, 100, fgw=30), G(110, 100, fgw=20), G(108, 100, fgw=50, gaw=0.125))]
    # The prediction sits exactly on the third gt (IoU 1) but at another GAW level; of the two
    # same-level gts the second overlaps more (38 px vs 32 px of 40), so FGW error = |22 - 20|.
    preds = [pred([G(108, 100, fgw=22)], [0.9])]
    r = metrics.evaluate(preds, gts)
    assert r["fw_mae"] == pytest.approx(2.0)
    assert r["fw_mre"] == pytest.approx(0.1)
    assert r["recall"] == pytest.approx(2 / 3)  # it covers both same-level gts


def test_gaw_level_mismatch_is_not_gp_correct():
    gts = [arr(G(100, 100, gaw=0.375))]
    # Nearer to 0.375 than to its neighbours 0.125 and 0.625 is correct; the midpoints 0.25 and 0.5
    # (and what lies within round-off of them) are no level's, so they fail.
    for gaw, ok in [(0.375, 1), (0.2501, 1), (0.4999, 1), (0.25, 0), (0.5, 0), (0.5 - 1e-12, 0), (0.5001, 0),
                    (0.2499, 0), (0.125, 0), (0.625, 0), (0.875, 0)]:
        r = metrics.evaluate([pred([G(100, 100, gaw=gaw)], [1.0])], gts)
        assert r["n_correct"] == ok, gaw


def test_a_gaw_hedged_midway_between_two_levels_passes_against_neither():
    """The hole of the <= rule: a GAW of 0.5 was 'the same level' as both 0.375 and 0.625."""
    for level in (0.375, 0.625):
        r = metrics.evaluate([pred([G(100, 100, gaw=0.5)], [1.0])], [arr(G(100, 100, gaw=level))])
        assert r["n_correct"] == 0, level
    # the nearest-level rule, against gaw_to_rank as the oracle away from the midpoints
    p = np.linspace(-0.2, 1.2, 1401)
    for level in grasp.GAW_LEVELS:
        got = metrics.same_gaw_level(p, level)
        away = np.abs(((p - 0.25) / 0.25) - np.round((p - 0.25) / 0.25)) > 1e-6  # not a midpoint
        assert np.array_equal(got[away], (grasp.gaw_to_rank(p) == grasp.gaw_to_rank(level))[away])
        assert not got[~away & (p > 0.125) & (p < 0.875)].any()


def test_beyond_the_extreme_levels_the_nearest_level_is_the_extreme_one():
    for gaw, level, ok in [(0.0, 0.125, 1), (-0.3, 0.125, 1), (1.0, 0.875, 1), (1.4, 0.875, 1), (0.0, 0.375, 0)]:
        r = metrics.evaluate([pred([G(100, 100, gaw=gaw)], [1.0])], [arr(G(100, 100, gaw=level))])
        assert r["n_correct"] == ok, (gaw, level)


def test_missing_gaw_in_ground_truth_waives_the_level_condition():
    gts = [arr(G(100, 100, gaw=np.nan))]  # Cornell-style
    assert metrics.evaluate([pred([G(100, 100, gaw=0.125)], [1.0])], gts)["gp"] == 1.0
    # ...but a prediction without GAW does not satisfy it against a labelled gt.
    assert metrics.evaluate([pred([G(100, 100, gaw=np.nan)], [1.0])], [arr(G(100, 100))])["gp"] == 0.0


def test_empty_inputs_give_nan_and_zero_counts():
    r = metrics.evaluate([], [])
    assert np.isnan(r["gp"]) and np.isnan(r["recall"]) and np.isnan(r["top1"]) and np.isnan(r["fw_mae"])
    assert (r["n_images"], r["n_kept"], r["n_gt"]) == (0, 0, 0)
    r = metrics.evaluate([pred([G(0, 0)], [0.1])], [arr(G(0, 0))])  # nothing kept
    assert np.isnan(r["gp"]) and r["n_kept"] == 0 and r["recall"] == 0.0 and np.isnan(r["fw_mre"])
    r = metrics.evaluate([pred([], [])], [arr()])
    assert np.isnan(r["gp"]) and np.isnan(r["recall"]) and r["top1"] == 0.0


def test_bad_inputs():
    with pytest.raises(ValueError, match="2 predictions for 1 ground truths"):
        metrics.evaluate([pred([], []), pred([], [])], [arr()])
    with pytest.raises(ValueError, match=r"predictions\[0\]: 1 grasps but 2 scores"):
        metrics.evaluate([pred([G(0, 0)], [0.1, 0.2])], [arr()])
    with pytest.raises(ValueError, match=r"predictions\[0\]"):
        metrics.evaluate([{"grasps": arr(G(0, 0))}], [arr()])
    with pytest.raises(ValueError, match=r"ground_truths\[0\]"):
        metrics.evaluate([pred([], [])], [np.zeros((2, 5))])
    with pytest.raises(ValueError, match=r"ground_truths\[1\]\[0\] is degenerate"):
        metrics.evaluate([pred([], []), pred([], [])], [arr(), arr(G(0, 0, w=0))])


def test_degenerate_predictions_are_wrong_not_fatal():
    gts = [arr(G(100, 100))]
    preds = [pred([G(100, 100, w=0), G(100, 100, h=np.nan), G(100, 100)], [0.9, 0.8, 0.7])]
    r = metrics.evaluate(preds, gts)
    assert (r["n_kept"], r["n_correct"]) == (3, 1) and r["gp"] == pytest.approx(1 / 3)
    assert r["top1"] == 0.0  # the top-scoring prediction is the degenerate one


# ---- precision-recall curve -------------------------------------------------------------------

def test_pr_curve_hand_computed():
    preds, gts = scene()
    c = metrics.pr_curve(preds, gts)
    np.testing.assert_allclose(c["thresholds"], [0.99, 0.95, 0.9, 0.8, 0.7, 0.6, 0.3])
    np.testing.assert_allclose(c["precision"], [0, 1 / 2, 2 / 3, 2 / 4, 3 / 5, 3 / 6, 4 / 7])
    np.testing.assert_allclose(c["recall"], [0, 1 / 4, 2 / 4, 2 / 4, 3 / 4, 3 / 4, 3 / 4])


def test_pr_curve_agrees_with_evaluate():
    preds, gts = scene()
    ts = [1.0, 0.95, 0.5, 0.31, 0.0]
    c = metrics.pr_curve(preds, gts, thresholds=ts)
    for t, p, r in zip(ts, c["precision"], c["recall"]):
        e = metrics.evaluate(preds, gts, threshold=t)
        np.testing.assert_equal([p, r], [e["gp"], e["recall"]])
    assert np.isnan(c["precision"][0])  # nothing scores 1.0


def test_pr_curve_empty():
    c = metrics.pr_curve([], [])
    assert len(c["thresholds"]) == 0
    c = metrics.pr_curve([pred([G(0, 0)], [0.5])], [arr()], thresholds=[0.4])
    assert c["precision"].tolist() == [0.0] and np.isnan(c["recall"][0])


def test_torch_tensors_are_accepted():
    import torch

    preds, gts = scene()
    as_torch = [{"grasps": torch.as_tensor(p["grasps"], dtype=torch.float32),
                 "scores": torch.as_tensor(p["scores"]), "labels": torch.zeros(len(p["scores"]), dtype=torch.int64)}
                for p in preds]
    r, r_np = metrics.evaluate(as_torch, gts), metrics.evaluate(preds, gts)
    for k in ("gp", "recall", "top1", "n_kept", "n_correct"):
        assert r[k] == r_np[k]
    assert r["fw_mae"] == pytest.approx(r_np["fw_mae"], rel=1e-5)


def test_precision_at_recall_reads_the_highest_threshold_reaching_it():
    curve = {"thresholds": [0.9, 0.5, 0.2, 0.0], "precision": [1.0, 0.8, 0.6, None],
             "recall": [0.1, 0.4, 0.55, 0.7]}
    assert metrics.precision_at_recall(curve, 0.5) == 0.6       # 0.2 is the highest with recall >= 0.5
    assert metrics.precision_at_recall(curve, 0.4) == 0.8
    assert np.isnan(metrics.precision_at_recall(curve, 0.8))    # never reached


def test_best_f1_and_top_k_quality_by_hand():
    from adapgrasp_lite.core import metrics as M

    curve = {"precision": [1.0, 0.5, None], "recall": [0.2, 0.8, 0.9]}
    # F1: 2*1*0.2/1.2 = 0.333, 2*0.5*0.8/1.3 = 0.615
    assert M.best_f1(curve) == pytest.approx(2 * 0.5 * 0.8 / 1.3)
    gt = np.array([[100, 100, 40, 20, 0.0, 30, 0.875], [300, 200, 40, 20, 0.5, 30, 0.375]])
    hit = gt[0].copy()
    wrong_level = gt[1].copy()
    wrong_level[6] = 0.875
    wrong_level[5] = 26.0
    miss = gt[0].copy()
    miss[0] += 200
    pred = {"grasps": np.stack([hit, wrong_level, miss]), "scores": np.array([0.9, 0.8, 0.1])}
    q = M.top_k_quality([pred], [gt])   # top-2: hit (GP-correct) and wrong_level (rectangle only)
    assert q["n"] == 2 and q["rect_correct"] == 1.0 and q["gaw_given_rect"] == 0.5 and q["gp_correct"] == 0.5
    assert q["fw_mae"] == 0.0
    pred["scores"] = np.array([0.9, 0.1, 0.8])   # now the miss is in the top-2
    q = M.top_k_quality([pred], [gt])
    assert q["rect_correct"] == 0.5 and q["gaw_given_rect"] == 1.0
