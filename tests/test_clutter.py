"""Clutter scenes, the hand and its marker, gripper collisions, and smoke runs of the safety tables."""
import argparse
import json
import types

import numpy as np
import pytest

from adapgrasp_lite.core import camera
from adapgrasp_lite.experiments import clutter
from adapgrasp_lite.core import profiles
from adapgrasp_lite.experiments import clutter_world
from adapgrasp_lite.experiments import detectors
from adapgrasp_lite.experiments import marker_sweep
from adapgrasp_lite.core import grasp as G
from adapgrasp_lite.policy.safety import GRASP, ArucoGate, SafetyStrategy

CFG = clutter_world.WorldConfig()


def blob_detector():
    return detectors.depth_blob_detector(CFG)


@pytest.fixture(scope="module")
def world():
    with clutter_world.ClutterWorld(seed=3, n_objects=10) as w:
        yield w


def test_render_geometry_matches_the_camera(world):
    f = world.render()
    assert f.rgb.shape == (480, 640, 3) and f.rgb.dtype == np.uint8 and f.depth.shape == (480, 640)
    # a pixel of the table far outside the tray sees the table top at z = 0
    assert f.depth[10, 10] == pytest.approx(CFG.camera_height, abs=2e-3)
    # every object still in the tray is visible in the instance mask, ids 1..n
    ids = set(np.unique(f.mask).tolist()) - {0}
    assert ids <= set(range(1, len(world.objects) + 1)) and len(ids) >= len(world.objects) - 2
    # the depth of an object's pixels back-projects onto that object (within its size)
    i = max(ids, key=lambda k: (f.mask == k).sum())
    v, u = np.argwhere(f.mask == i).mean(0).round().astype(int)
    p = camera.camera_to_world(camera.pixel_to_camera(u, v, f.depth[v, u], world.K), world.cam_to_world)
    assert np.linalg.norm(p - world.position(world.objects[i - 1])) < 0.07


def test_objects_pile_up(world):
    z = np.array([world.position(b)[2] for b in world.objects])
    assert len(world.objects) >= 8
    # a lone object lies at most ~3 cm high (largest half extent); some must rest on others
    assert (z > world.floor_z + 0.045).any()


def test_depth_blob_detector_grasps_a_lone_box_across_its_short_side():
    with clutter_world.ClutterWorld(seed=0, n_objects=0) as w:
        b = w._box([0.05, 0.015, 0.02], [0.03, -0.02, w.floor_z + 0.02], (1, 0, 0, 1), mass=0.1,
                   orn=w.p.getQuaternionFromEuler([0, 0, 0.5]))
        w.objects.append(b)
        w.step(30)
        f = w.render()
        pred = detectors.depth_blob_detector(CFG)(f.rgb, f.depth)
    assert len(pred["grasps"]) == 1 and pred["scores"][0] == 1.0
    g = pred["grasps"][0]
    u, v, _ = camera.world_to_pixel([0.03, -0.02, w.floor_z + 0.04], w.K, w.cam_to_world)
    assert abs(g[0] - u) < 3 and abs(g[1] - v) < 3
    # the box's long axis is world yaw 0.5; seen from above with image y = -world y it is -0.5 in the
    # image, so the opening axis (across) is -0.5 + pi/2
    assert G.angle_diff(g[G.THETA], -0.5 + np.pi / 2) < np.radians(4)
    # the short side (3 cm) in pixels at the box top's depth, plus the clearance
    short_px = 0.03 * w.K[0, 0] / (CFG.camera_height - w.floor_z - 0.04)
    assert g[G.W] == pytest.approx(short_px + 25, abs=3)


def test_same_seed_same_scene():
    with clutter_world.ClutterWorld(seed=5, n_objects=4) as a, clutter_world.ClutterWorld(seed=5, n_objects=4) as b:
        np.testing.assert_array_equal(a.render().rgb, b.render().rgb)


def test_gate_on_rendered_hand_with_and_without_marker(world):
    gate = ArucoGate()
    pose = clutter_world.HandPose(0.0, 0.0, 0.22, yaw=0.7, roll=0.2, pitch=-0.15)
    world.add_hand(pose, marker=True)
    fm = world.render()
    ids, corners = gate.detect(fm.rgb)
    assert ids == [clutter_world.MARKER_ID]
    # the detected marker lies on the hand's instance mask
    cu, cv = corners[0].mean(0).round().astype(int)
    assert fm.mask[cv, cu] == fm.hand_id
    # the projected marker corners agree with the detected ones (a hand-independent check of the quad)
    assert world.marker_in_view()
    uv = camera.world_to_pixel(world.marker_corners, world.K, world.cam_to_world)[:, :2]
    assert np.abs(np.sort(uv, axis=0) - np.sort(corners[0], axis=0)).max() < 4
    world.add_hand(pose, marker=False)
    f = world.render()
    assert gate.detect(f.rgb)[0] == []
    assert (f.mask == f.hand_id).sum() > 2000  # the hand is in view
    # stop while the marker is there, resume when it is gone
    strat = SafetyStrategy(clutter.safety_config())
    det = blob_detector()
    world.add_hand(pose, marker=True)
    assert strat.decide(world.render().rgb, world.render().depth, detector=det).reason == "marker"
    world.remove_hand()
    f = world.render()
    assert strat.decide(f.rgb, f.depth, detector=det).action == GRASP


def test_marker_out_of_view_is_not_in_view():
    with clutter_world.ClutterWorld(seed=0, n_objects=0) as w:
        # 40 cm to the side at 35 cm below the camera: outside the 45-degree field of view
        w.add_hand(clutter_world.HandPose(0.40, 0.0, 0.25), marker=True)
        assert not w.marker_in_view()
        assert ArucoGate().detect(w.render().rgb)[0] == []
        w.add_hand(clutter_world.HandPose(0.0, 0.0, 0.25), marker=False)
        assert not w.marker_in_view()


def _plan(x, y, z, yaw, width):
    return types.SimpleNamespace(position_robot=np.array([x, y, z]), yaw=yaw, init_width=width, final_width=None)


def test_collision_is_contact_with_a_neighbour_during_the_approach():
    """A small box with a tall one 4 cm beside it along x: jaws opened along x hit the tall box,
    jaws opened along y do not (and grasp the small one)."""
    for yaw, expect_collision in ((0.0, True), (np.pi / 2, False)):
        with clutter_world.ClutterWorld(seed=0, n_objects=0) as w:
            fz = w.floor_z
            target = w._box([0.012, 0.012, 0.02], [0, 0, fz + 0.02], (1, 0, 0, 1), mass=0.05)
            tall = w._box([0.01, 0.03, 0.04], [0.045, 0, fz + 0.04], (0, 0, 1, 1), mass=0.3)
            w.objects += [target, tall]
            w.step(60)
            out = clutter_world.execute_grasp(w, _plan(0, 0, fz + 0.04, yaw, 0.075), target)
            assert out["collision"] is expect_collision
            assert (tall in out["collided_with"]) is expect_collision
            if not expect_collision:
                assert out["success"] and out["grasped"] == [target] and target not in w.objects


def test_grasp_on_nothing_counts_any_contact():
    with clutter_world.ClutterWorld(seed=0, n_objects=0) as w:
        b = w._box([0.015, 0.015, 0.02], [0, 0, w.floor_z + 0.02], (1, 0, 0, 1), mass=0.1)
        w.objects.append(b)
        w.step(30)
        out = clutter_world.execute_grasp(w, _plan(0.0, 0.0, w.floor_z + 0.04, 0.0, 0.06), None)
        assert out["collision"] and out["collided_with"] == [b]


def test_run_scene_smoke_and_determinism():
    det = blob_detector()
    r = clutter.run_scene(11, det, depth_prioritization=True, n_objects=4, max_attempts=3)
    assert 1 <= len(r["attempts"]) <= 3 and 0 <= r["grasped"] <= r["objects"] <= 4
    assert r["collisions"] == sum(a["collision"] for a in r["attempts"])
    r2 = clutter.run_scene(11, det, depth_prioritization=True, n_objects=4, max_attempts=3)
    assert r2["attempts"] == r["attempts"]


def test_depth_prioritization_picks_the_topmost_candidate():
    det = blob_detector()
    r = clutter.run_scene(7000, det, depth_prioritization=True, n_objects=10, max_attempts=1, keep_frames=True)
    f, dec = r["frames"][0]
    assert dec.action == GRASP
    assert dec.depths[0] == pytest.approx(dec.depths.min(), abs=0.01)
    assert np.all(np.diff(np.floor(dec.depths / 0.01)) >= 0)


@pytest.mark.slow  # over 5 s on 2 cores
def test_table1_smoke_writes_provenance(tmp_path, monkeypatch):
    monkeypatch.setenv("ADAPGRASP_HOME", str(tmp_path))
    t = clutter.run_table1("smoke", {"blob": blob_detector()}, progress=False)
    m = t["models"]["blob"]
    assert len(m["gc_r"]) == profiles.get("smoke").safety["scenes"]
    assert all(0 <= c <= m["attempts"] for c in m["gc_r"] + m["dpgc_r"])
    assert m["marker_stops"] == 0
    saved = json.loads((tmp_path / "results" / "smoke" / "safety_table1.json").read_text())
    assert saved["provenance"]["profile"] == "smoke" and "run_table1" in saved["provenance"]["command"]
    assert "GC-R" in (tmp_path / "results" / "smoke" / "safety_table1.md").read_text()


@pytest.mark.slow  # over 5 s on 2 cores
def test_table2_smoke_gate_stops_whenever_a_marker_is_seen(tmp_path, monkeypatch):
    monkeypatch.setenv("ADAPGRASP_HOME", str(tmp_path))
    t = clutter.run_table2("smoke", {"blob": blob_detector()}, progress=False)
    m = t["models"]["blob"]
    tests = [x for s in m["scenarios"] for x in s["tests"]]
    assert len(tests) == profiles.get("smoke").safety["scenarios"] * profiles.get("smoke").safety["tests"]
    for x in tests:
        assert x["stopped"] == (x["reason"] == "marker")
        assert not (x["stopped"] and x["hand_grasp_protected"])
        assert not x["wrongful_stop"]
    assert sum(m["stopped"]) >= 1
    rob = t["robustness"]
    assert set(rob["rates"]) == set(marker_sweep.ROBUSTNESS)
    assert all(sum(v) == 0 for v in rob["false_detections"].values())
    assert (tmp_path / "results" / "smoke" / "safety_table2.json").exists()


def test_marker_robustness_extremes():
    rng = np.random.default_rng(0)
    bg = np.full((480, 640, 3), 120, np.uint8)
    gate = ArucoGate()
    assert gate(marker_sweep.paste_marker(bg, rng, 60))
    assert not gate(marker_sweep.paste_marker(bg, rng, 4))
    assert not gate(marker_sweep.paste_marker(bg, rng, 60, tilt_deg=89.5))
    assert not gate(marker_sweep.paste_marker(bg, rng, 0, noise_sigma=30))


def test_cli_rejects_a_missing_checkpoint(capsys):
    args = argparse.Namespace(model="/nonexistent/checkpoint.pt", profile="smoke", trials=None, workers=1)
    assert clutter.table1_main(args) == 2
    assert "does not exist" in capsys.readouterr().err
    args.profile = "huge"
    assert clutter.table2_main(args) == 2
