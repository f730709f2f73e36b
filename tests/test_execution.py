"""Algorithm 1 (execution.py) with fake candidates and a fake executor; geometry by hand."""
import numpy as np
import pytest

from adapgrasp_lite.policy import execution as E
from adapgrasp_lite.core import grasp as G

FX, FY, CX, CY = 600.0, 500.0, 320.0, 240.0
K = np.array([[FX, 0, CX], [0, FY, CY], [0, 0, 1.0]])


def flat_depth(z=0.5, shape=(480, 640)):
    return np.full(shape, z, dtype=np.float32)


def cand(x, y, w=60, h=20, theta=0.0, fgw=40, gaw=0.875):
    return [x, y, w, h, theta, fgw, gaw]


class Recorder:
    """A fake executor: succeeds on the candidate indices in `ok`, records every plan."""

    def __init__(self, ok=()):
        self.ok = set(ok)
        self.plans = []

    def __call__(self, plan):
        self.plans.append(plan)
        return {"success": plan.index in self.ok, "outcome": "success" if plan.index in self.ok else "unstable"}


def test_order_by_gaw_ties_broken_by_score():
    g = np.array([cand(0, 0, gaw=0.375), cand(0, 0, gaw=0.875), cand(0, 0, gaw=0.875), cand(0, 0, gaw=0.125)])
    s = np.array([0.99, 0.6, 0.9, 0.95])
    assert E.order_by_gaw(g, s).tolist() == [2, 1, 0, 3]
    # full ties keep the input order
    assert E.order_by_gaw(g[[1, 1]], [0.5, 0.5]).tolist() == [0, 1]
    with pytest.raises(ValueError, match="scores"):
        E.order_by_gaw(g, s[:2])


def test_select_candidates_threshold_and_topk():
    pred = {"grasps": np.array([cand(1, 1), cand(2, 2), cand(3, 3)]), "scores": np.array([0.4, 0.9, 0.7])}
    g, s, idx = E.select_candidates(pred, threshold=0.5)
    assert idx.tolist() == [1, 2] and s.tolist() == [0.9, 0.7]
    _, _, idx = E.select_candidates(pred, threshold=0.0, top_k=1)
    assert idx.tolist() == [1]
    # relative: at least 0.8 x the best score (0.9) = 0.72 -> only the 0.9 one
    _, _, idx = E.select_candidates(pred, threshold=0.0, relative=0.8)
    assert idx.tolist() == [1]
    _, _, idx = E.select_candidates(pred, threshold=0.0, relative=0.7)
    assert idx.tolist() == [1, 2]
    with pytest.raises(ValueError, match="relative"):
        E.select_candidates(pred, relative=1.5)
    with pytest.raises(ValueError, match="scores"):
        E.select_candidates({"grasps": pred["grasps"]})


def test_plan_geometry_by_hand():
    # camera 0.5 m above a flat surface; grasp at pixel (380, 200), theta = 0 -> width along x.
    T = np.eye(4)
    T[:3, 3] = [0.1, -0.2, 0.3]
    p = E.plan_grasp(cand(380, 200, w=60, fgw=30, theta=0.0), flat_depth(0.5), K, T)
    Xc, Yc = (380 - CX) * 0.5 / FX, (200 - CY) * 0.5 / FY
    assert p.depth == pytest.approx(0.5, abs=1e-6)
    np.testing.assert_allclose(p.position_camera, [Xc, Yc, 0.5], atol=1e-6)
    np.testing.assert_allclose(p.position_robot, [Xc + 0.1, Yc - 0.2, 0.8], atol=1e-6)
    assert p.init_width == pytest.approx(60 * 0.5 / FX, rel=1e-6)
    assert p.final_width == pytest.approx(30 * 0.5 / FX, rel=1e-6)
    assert p.yaw == pytest.approx(0.0, abs=1e-9) and p.clipped == []
    # theta = -90 deg: the width is measured along image y (fy); a camera turned by 90 deg about z
    # maps the image's -y direction onto robot +x, so the jaw axis is the robot x axis (yaw 0)
    Rz = np.array([[0, -1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    p = E.plan_grasp(cand(320, 240, w=50, fgw=50, theta=-np.pi / 2), flat_depth(0.4), K, Rz)
    assert p.init_width == pytest.approx(50 * 0.4 / FY, rel=1e-6)
    assert p.yaw == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(p.axis_robot, [1, 0, 0], atol=1e-9)


def test_yaw_follows_the_rotated_axis():
    # 45 deg in the image with fx != fy: the metric direction is atan2(sin/fy, cos/fx)
    p = E.plan_grasp(cand(320, 240, theta=np.pi / 4), flat_depth(0.5), K, np.eye(4))
    assert p.yaw == pytest.approx(np.arctan2(np.sin(np.pi / 4) / FY, np.cos(np.pi / 4) / FX), abs=1e-9)
    np.testing.assert_allclose(np.linalg.norm(p.axis_robot), 1.0)


def test_width_beyond_gripper_is_clipped_and_reported():
    lim = E.GripperLimits(min_width=0.01, max_width=0.04)
    # w = 120 px at 0.5 m = 0.1 m > 0.04; fgw = 6 px = 0.005 m < 0.01
    p = E.plan_grasp(cand(320, 240, w=120, fgw=6), flat_depth(0.5), K, np.eye(4), lim)
    assert p.init_width == 0.04 and p.final_width == 0.01
    assert p.init_width_raw == pytest.approx(0.1) and p.final_width_raw == pytest.approx(0.005)
    assert len(p.clipped) == 2 and "initial width" in p.clipped[0] and "final width" in p.clipped[1]
    rec = Recorder(ok={0})
    res = E.adapgrasp_execution({"grasps": [cand(320, 240, w=120, fgw=6)], "scores": [0.9]}, flat_depth(0.5), K,
                                np.eye(4), rec, lim)
    assert res.success and res.clipped and res.last.outcome["clipped"] == p.clipped
    with pytest.raises(ValueError, match="min_width"):
        E.GripperLimits(0.05, 0.04)


def test_no_fgw_plans_close_by_force():
    p = E.plan_grasp(cand(320, 240), flat_depth(0.5), K, np.eye(4), use_fgw=False)
    assert p.final_width is None and p.final_width_raw is None


def test_no_depth_skips_with_reason_and_loop_continues():
    depth = flat_depth(0.5)
    depth[:, :200] = 0.0           # a hole under candidate 0
    depth[:, 500:] = np.nan        # and under candidate 1
    pred = {"grasps": np.array([cand(100, 240, gaw=0.875), cand(560, 240, gaw=0.625), cand(320, 240, gaw=0.125)]),
            "scores": np.array([0.9, 0.9, 0.9])}
    rec = Recorder(ok={2})
    res = E.adapgrasp_execution(pred, depth, K, np.eye(4), rec)
    assert [a.index for a in res.attempts] == [0, 1, 2]
    assert [a.index for a in res.skipped] == [0, 1] and "no valid depth" in res.skipped[0].skipped
    assert res.success and len(rec.plans) == 1 and rec.plans[0].index == 2


def test_loop_order_stop_on_success_and_max_executions():
    pred = {"grasps": np.array([cand(300, 240, gaw=0.375), cand(320, 240, gaw=0.875), cand(340, 240, gaw=0.625)]),
            "scores": np.array([0.9, 0.8, 0.7])}
    rec = Recorder(ok={0})
    res = E.adapgrasp_execution(pred, flat_depth(), K, np.eye(4), rec)
    assert [p.index for p in rec.plans] == [1, 2, 0] and res.success and res.last.index == 0
    rec = Recorder(ok=set())
    res = E.adapgrasp_execution(pred, flat_depth(), K, np.eye(4), rec)
    assert len(rec.plans) == 3 and not res.success            # ran out of candidates
    rec = Recorder(ok={0})
    res = E.adapgrasp_execution(pred, flat_depth(), K, np.eye(4), rec, max_executions=1)
    assert len(rec.plans) == 1 and rec.plans[0].index == 1 and not res.success
    # the GAW-blind ablation follows the detector's scores
    rec = Recorder()
    E.adapgrasp_execution(pred, flat_depth(), K, np.eye(4), rec, order="score")
    assert [p.index for p in rec.plans] == [0, 1, 2]
    with pytest.raises(ValueError, match="order"):
        E.adapgrasp_execution(pred, flat_depth(), K, np.eye(4), rec, order="depth")
    # below threshold: nothing to do, the executor is never called
    rec = Recorder()
    res = E.adapgrasp_execution(pred, flat_depth(), K, np.eye(4), rec, threshold=0.95)
    assert res.attempts == [] and not res.success and rec.plans == []


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match="4x4"):
        E.plan_grasp(cand(320, 240), flat_depth(), K, np.eye(3))
    with pytest.raises(ValueError, match="success"):
        E.adapgrasp_execution({"grasps": [cand(320, 240)], "scores": [1.0]}, flat_depth(), K, np.eye(4),
                              lambda p: {"ok": True})
    with pytest.raises(ValueError, match="max_executions"):
        E.adapgrasp_execution({"grasps": [], "scores": []}, flat_depth(), K, np.eye(4), Recorder(), max_executions=0)


def test_result_is_json_able():
    import json

    res = E.adapgrasp_execution({"grasps": [cand(320, 240)], "scores": [1.0]}, flat_depth(), K, np.eye(4),
                                Recorder(ok={0}))
    d = json.loads(json.dumps(res.as_dict()))
    assert d["success"] and d["attempts"][0]["plan"]["grasp"][G.GAW] == 0.875
