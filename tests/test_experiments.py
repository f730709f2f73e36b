"""The simulated experiments (experiments/adapgrasp_sim.py, adapgrasp_trials.py, policy/execution.py): dispatch, geometry of the executor, trials, results files."""
import argparse
import json

import numpy as np
import pytest

from adapgrasp_lite.policy import execution as E
from adapgrasp_lite.experiments import adapgrasp_sim as X
from adapgrasp_lite.experiments.adapgrasp_failures import annotation_error
from adapgrasp_lite.experiments import adapgrasp_trials
from adapgrasp_lite.sim import physics as sim
from adapgrasp_lite.core import mechanics
from adapgrasp_lite.core import catalogue as C


def ns(**kw):
    base = dict(experiment="table4", model=adapgrasp_trials.ORACLE, profile="smoke", trials=1, workers=1)
    base.update(kw)
    return argparse.Namespace(**base)


def test_dispatch_table_and_bad_arguments(capsys):
    assert set(X.EXPERIMENTS) == {"table4", "table5", "fig5", "fig6", "safety-table1", "safety-table2"}
    assert X.EXPERIMENTS["safety-table1"] == "experiments.clutter:table1_main"
    assert X.EXPERIMENTS["safety-table2"] == "experiments.clutter:table2_main"
    from adapgrasp_lite.experiments import clutter
    assert callable(clutter.table1_main) and callable(clutter.table2_main)
    assert X.main(ns(experiment="table9")) == 2
    assert "unknown experiment 'table9'" in capsys.readouterr().err
    assert X.main(ns(trials=0)) == 2
    assert "--trials" in capsys.readouterr().err
    assert X.main(ns(workers=0)) == 2
    assert X.main(ns(model="/nonexistent/checkpoint.pt")) == 2
    assert "no such checkpoint" in capsys.readouterr().err
    assert X.main(ns(profile="huge")) == 2


def test_count_outcomes_by_hand():
    rs = [{"outcome": o} for o in ["success", "success", "damaged", "unstable", "no_grasp"]]
    c = adapgrasp_trials.count_outcomes(rs)
    assert (c["success"], c["damaged"], c["unstable"], c["no_grasp"], c["trials"]) == (2, 1, 1, 1, 5)
    assert c["accuracy"] == pytest.approx(40.0)


def test_grasp_point_moves_along_the_camera_ray():
    # camera 0.5 m above the origin looking down; the surface point seen at (0.1, 0, 0.04)
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[2, 3] = 0.5
    plan = type("P", (), {"position_robot": np.array([0.1, 0.0, 0.04])})()
    pos, scale = E.grasp_point(plan, T)
    z = E.grasp_height(0.04)
    assert z == pytest.approx(0.02)                         # mid-height of a 4 cm object
    t = (0.5 - z) / (0.5 - 0.04)
    np.testing.assert_allclose(pos, [0.1 * t, 0.0, z], atol=1e-12)
    assert scale == pytest.approx(t)
    # a thin object: the pads stop above the table
    assert E.grasp_height(0.005) == pytest.approx(mechanics.gripper_spec("compliant").pad_radius + E.PAD_CLEARANCE)


def test_target_under_uses_the_mask_then_the_nearest_object():
    inst = np.zeros((40, 60), dtype=np.uint8)
    inst[10:20, 10:20] = 1
    inst[25:35, 40:50] = 2
    plan = lambda x, y: type("P", (), {"grasp": np.array([x, y, 10, 5, 0, 5, 0.5])})()
    assert adapgrasp_trials.target_under(plan(15, 15), inst, [7, 8]) == 0
    assert adapgrasp_trials.target_under(plan(45, 30), inst, [7, 8]) == 1
    assert adapgrasp_trials.target_under(plan(38, 30), inst, [7, 8]) == 1    # on the table, nearest to object 2
    assert adapgrasp_trials.target_under(plan(5, 5), np.zeros_like(inst), [7, 8]) == -1


def test_force_threshold_holds_every_catalogue_object():
    f = E.force_threshold()
    spec = mechanics.gripper_spec("compliant")
    need = [mechanics.HOLD_MARGIN * c["mass"][1] * mechanics.GRAVITY / (2 * c["friction"] * spec.pad_friction) for c in C.CATALOGUE]
    assert f >= max(need) - 1e-12 and f == pytest.approx(max(need))
    # ... and it exceeds the damage limit of the weakest objects: the reason FGW matters
    assert f > min(c["damage_force"] for c in C.CATALOGUE)


def test_single_object_scene_is_seeded_and_in_view():
    a, b = adapgrasp_trials.single_object_scene(3, seed=11), adapgrasp_trials.single_object_scene(3, seed=11)
    assert json.dumps(a) == json.dumps(b)
    assert json.dumps(a) != json.dumps(adapgrasp_trials.single_object_scene(3, seed=12))
    assert [o["category"] for o in a["objects"]] == [3]


def test_oracle_trial_result_fields_and_rigid_force_closing_damages_the_cup():
    cup = C.category("plastic_cup")["id"]
    r = adapgrasp_trials.run_trial(adapgrasp_trials.TrialSpec(model=adapgrasp_trials.ORACLE, categories=(cup,), seed=5, gripper="rigid", use_fgw=False))
    assert r["outcome"] in ("success", "damaged", "unstable", "no_grasp")
    assert r["target_category"] == cup and r["plan"]["final_width"] is None
    json.dumps(r)
    # the rigid finger closing to the fixed force exceeds the cup's damage limit (paper Fig. 5)
    assert r["outcome"] == "damaged" and r["sim"]["peak_force"] > r["sim"]["damage_force"]


def test_run_trials_parallel_equals_serial():
    specs = [adapgrasp_trials.TrialSpec(model=adapgrasp_trials.ORACLE, categories=(c,), seed=c) for c in (0, 7)]
    serial = adapgrasp_trials.run_trials(specs, workers=1, progress=False)
    par = adapgrasp_trials.run_trials(specs, workers=2, progress=False)
    strip = lambda r: {k: v for k, v in r.items() if k not in ("wall_s", "stage_s")}
    assert [strip(r) for r in serial] == [strip(r) for r in par]


def test_table4_command_writes_results_with_provenance(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ADAPGRASP_HOME", str(tmp_path))
    assert X.main(ns(experiment="table4", trials=2)) == 0
    out = json.loads((tmp_path / "results" / "smoke" / "table4-oracle.json").read_text())
    assert out["rows"]["single"]["trials"] == 2 and out["rows"]["multi"]["trials"] == 2
    assert out["provenance"]["profile"] == "smoke" and "adapgrasp sim table4" in out["provenance"]["command"]
    from adapgrasp_lite.sim import fingerprint

    assert out["provenance"]["fingerprint"] == fingerprint.fingerprint()
    assert all(len(t["categories"]) >= 2 for t in out["trials"] if t["label"] == "multi")
    assert set(c for t in out["trials"] for c in t["categories"]) <= set(C.UNSEEN_IDS)
    md = (tmp_path / "results" / "smoke" / "table4-oracle.md").read_text()
    assert md.startswith("| Method |") and "Single object" in md


def test_annotation_error_is_zero_for_the_oracle_and_counts_a_shift():
    r = adapgrasp_trials.run_trial(adapgrasp_trials.TrialSpec(model=adapgrasp_trials.ORACLE, categories=(12,), seed=3))
    e = annotation_error(r)
    assert e["centre_px"] == pytest.approx(0.0, abs=1e-9) and e["angle_deg"] == pytest.approx(0.0, abs=1e-9)
    moved = json.loads(json.dumps(r))
    moved["plan"]["grasp"][0] += 3.0
    moved["plan"]["grasp"][4] += np.radians(10.0)
    e2 = annotation_error(moved)
    assert e2["centre_px"] <= 3.0 + 1e-9 and e2["angle_deg"] <= 10.0 + 1e-9
    assert annotation_error({"outcome": "no_grasp"}) is None


def _fig5_trial(obj, col, seed, forces):
    trace = [{"t": 0.01 * k, "force": [f, f]} for k, f in enumerate(forces)]
    return {"label": f"{obj}|{col}", "seed": seed, "outcome": "success", "trace": trace, "rgb": np.zeros(1),
            "prediction": {}, "sim": {"peak_force": max(forces)}}


def test_fig5_shows_for_each_object_a_trial_whose_fingers_touched_it():
    """The apple's first trial missed in one column (a flat 0 N trace), its second touched in all
    three: the row shows the second, and only the shown trials keep their trace and image. The
    cup's first trial touched everywhere: shown. Where no trial touched in every column, the one
    that touched in the most columns is shown."""
    cols = ["rigid", "soft", "fgw"]
    trials = ([_fig5_trial("apple", c, 10, [0.0, 0.0] if c == "soft" else [0.0, 3.0]) for c in cols]
              + [_fig5_trial("apple", c, 11, [0.0, 2.0]) for c in cols]
              + [_fig5_trial("cup", c, 20, [1.0, 4.0]) for c in cols]
              + [_fig5_trial("cup", c, 21, [1.0, 4.0]) for c in cols]
              + [_fig5_trial("egg", c, 30, [0.0]) for c in cols]
              + [_fig5_trial("egg", c, 31, [0.0] if c == "rigid" else [5.0]) for c in cols])
    assert not X.touched(trials[1]) and X.touched(trials[0]) and not X.touched({"label": "a|b"})
    shown = X.fig5_shown(trials, ["apple", "cup", "egg", "pear"], cols)
    assert shown == {"apple": 11, "cup": 20, "egg": 31}
    kept = X.keep_shown(trials, shown)
    assert [r["seed"] for r in kept if "trace" in r] == [11] * 3 + [20] * 3 + [31] * 3
    assert [r["seed"] for r in kept if "rgb" in r or "prediction" in r] == [11] * 3 + [20] * 3 + [31] * 3
    assert [r["seed"] for r in kept] == [r["seed"] for r in trials] and all("sim" in r for r in kept)
