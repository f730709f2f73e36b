"""book.readings: each negative-result paragraph follows its numbers.

Hand-made results flip each computed claim (which is larger, the sign, whether an interval holds
zero, which arm is at fault) and the sentence must flip with it; on the committed results/book
files every number a reading quotes must be one of those files' numbers (or the report's).
"""
import copy
import json
import re

import pytest

from conftest import ROOT
from adapgrasp_lite.book import readings
from adapgrasp_lite.experiments.detectors import REFERENCE

BOOK = ROOT / "results" / "book"
SKIP = {"provenance", "trials", "scenes", "per_image", "pr_curve"}   # per-trial records: too many numbers to match against
NUMBER = re.compile(r"(?<![\w.])\d+(?:\.\d+)?")


def load(name):
    p = BOOK / f"{name}.json"
    if not p.exists():
        pytest.skip(f"{p} is not committed")
    return json.loads(p.read_text())


def numbers_of(obj, skip=SKIP, out=None):
    """Every number of a parsed results file: numeric leaves and the numbers written in its strings."""
    out = [] if out is None else out
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k not in skip:
                numbers_of(v, skip, out)
    elif isinstance(obj, list):
        for v in obj:
            numbers_of(v, skip, out)
    elif isinstance(obj, bool) or obj is None:
        pass
    elif isinstance(obj, (int, float)):
        out.append(float(obj))
    elif isinstance(obj, str):
        out += [float(x) for x in NUMBER.findall(obj)]
    return out


def corpus(names, skip=SKIP):
    """The numbers of results files `names`, their Markdown tables and the report."""
    vals = []
    for n in list(names) + ["report"]:
        vals += numbers_of(load(n), skip)
        md = BOOK / f"{n}.md"
        if md.exists():
            vals += [float(x) for x in NUMBER.findall(md.read_text())]
    return vals


def unquoted(text, values):
    """Numbers of `text` that no value rounds to (at the number's own decimals)."""
    bad = []
    for tok in NUMBER.findall(text):
        d = len(tok.split(".")[1]) if "." in tok else 0
        x = float(tok)
        if not any(abs(abs(v) - x) <= 0.5 * 10 ** -d + 1e-9 for v in values):
            bad.append(tok)
    return bad


def test_the_number_check_catches_a_typed_number():
    assert unquoted("ours 65.5 % against 12.34", [65.4545, 12.3]) == ["12.34"]


# ----------------------------------------------------------------------------------------------
# On the committed results
# ----------------------------------------------------------------------------------------------
def test_table5_quotes_only_its_files():
    text = readings.table5(load("table5"), load("table5-oracle"))
    assert "Table V" in text and not unquoted(text, corpus(["table5", "table5-oracle"]))
    claims = {c["id"]: c for c in load("report")["claims"]}
    assert f"the report's verdict: {claims['adapgrasp/table5/fgw-gaw-raise-success']['verdict']})" in text


def test_fig6_quotes_only_its_files():
    text = readings.fig6(load("fig6"), load("fig6-oracle"))
    assert not unquoted(text, corpus(["fig6", "fig6-oracle"]))
    claims = {c["id"]: c for c in load("report")["claims"]}
    assert f"the report's verdict: {claims['adapgrasp/fig6/gaw-stabilises']['verdict']})" in text


def test_reproduce_gaps_quote_only_their_files():
    text = readings.reproduce_gaps({t: load(t) for t in ("table1", "table2", "table3")})
    assert text.count("\n1. ") == 1 and "\n3. " in text
    assert not unquoted(text, corpus(["table1", "table2", "table3"]))


def test_depth_prioritization_quotes_the_report():
    t1 = load("safety_table1")
    text = readings.depth_prioritization(t1)
    assert not unquoted(text, corpus(["safety_table1"]))
    claims = {c["id"]: c for c in load("report")["claims"]}
    for cid in (readings.DP_ACCURACY, readings.DP_COLLISIONS):
        assert f"**{claims[cid]['verdict']}**" in text
    # each interval of the report's evidence is the reading's
    for iv in re.findall(r"[+-]\d+\.\d pts \[[^]]+\]", claims[readings.DP_ACCURACY]["evidence"]):
        assert iv in text


def test_banana_quotes_only_table5_trials():
    from adapgrasp_lite.core import catalogue

    t5 = load("table5")
    banana = catalogue.category("banana")["id"]
    trials = [r for r in t5["trials"] if r["label"] == "with" and r["target_category"] == banana]
    text = readings.banana(trials)
    assert f"Of {len(trials)} trials" in text
    assert not unquoted(text, corpus(["table5"], skip={"provenance"}))


# ----------------------------------------------------------------------------------------------
# Hand-made results: the sentences flip with the numbers
# ----------------------------------------------------------------------------------------------
def _row(success, unstable, damaged, n=220):
    assert success + unstable + damaged == n
    return {"success": success, "unstable": unstable, "damaged": damaged, "no_grasp": 0, "trials": n,
            "accuracy": 100.0 * success / n}


SAME = {"profile": "book", "preset": "cpu", "epochs": 150, "dn": True, "dataset": {"seed": 0}}


def t5_of(with_, without, info=None, **more):
    rows = {"with": with_, "without": without, **more}
    return {"rows": rows, "model_info": info or {k: {**SAME, "fgw_gaw": k == "with"} for k in rows}}


def test_table5_direction_and_interval_flip():
    up = readings.table5(t5_of(_row(200, 15, 5), _row(120, 40, 60)))
    down = readings.table5(t5_of(_row(120, 40, 60), _row(200, 15, 5)))
    flat = readings.table5(t5_of(_row(130, 60, 30), _row(128, 62, 30)))
    assert "more successes with them" in up and "excludes zero" in up and "verdict: supported" in up
    assert "fewer successes with them" in down and "excludes zero" in down and "verdict: contradicted" in down
    assert "holds zero" in flat and "verdict: inconclusive" in flat
    assert "damaged 5 with against 60 without (fewer" in up and "damaged 60 with against 5 without (more" in down


def test_table5_recipe_and_the_arm_at_fault():
    info = {"with": {**SAME, "fgw_gaw": True}, "without": {**SAME, "epochs": 70, "fgw_gaw": False}}
    mixed = readings.table5(t5_of(_row(130, 60, 30), _row(128, 62, 30), info))
    same = readings.table5(t5_of(_row(130, 60, 30), _row(128, 62, 30)))
    assert "not trained alike (epochs 150 vs 70)" in mixed and "share the recipe" in same
    good = {"rows": {"with": _row(216, 4, 0), "without": _row(122, 55, 43)}}
    bad = {"rows": {"with": _row(122, 55, 43), "without": _row(216, 4, 0)}}
    model = t5_of(_row(130, 60, 30), _row(128, 62, 30))
    assert "the detector is at fault" in readings.table5(model, good)
    assert "not the detector alone" in readings.table5(model, bad)
    assert "reproduces what the control shows" in readings.table5(t5_of(_row(200, 15, 5), _row(120, 40, 60)), good)


def test_table5_reads_an_added_arm_of_the_same_recipe():
    info = {"with": {**SAME, "fgw_gaw": True}, "without": {**SAME, "epochs": 70, "fgw_gaw": False},
            "without-gated": {**SAME, "fgw_gaw": False}}
    t5 = t5_of(_row(144, 75, 1), _row(130, 38, 52), info, **{"without-gated": _row(100, 70, 50)})
    text = readings.table5(t5)
    first, second = text.split("\n\n")[:2]
    assert "130/220" in first and "not trained alike" in first
    assert "without FGW & GAW (without-gated) in 45.5 % (100/220)" in second and "share the recipe" in second
    assert "excludes zero" in second


def _fig(outcomes, peaks):
    """A Fig. 6 results dict: {column: [outcome per object]}, {column: [peak force per object]}."""
    objs = ["eggplant", "banana"]
    trials = [{"label": f"{o}|{c}", "outcome": outcomes[c][i],
               "sim": {"peak_force": peaks[c][i], "damage_force": 30.0}}
              for c in outcomes for i, o in enumerate(objs) for _ in range(3)]
    return {"objects": objs, "columns": list(outcomes), "trials": trials}


def test_fig6_flips():
    good = {"without GAW": ["unstable", "unstable"], "GAW ignored": ["unstable", "unstable"],
            "with GAW": ["success", "success"]}
    bad = {"without GAW": ["success", "success"], "GAW ignored": ["success", "success"],
           "with GAW": ["unstable", "unstable"]}
    soft = {"without GAW": [8.0, 4.0], "GAW ignored": [6.0, 2.0], "with GAW": [5.0, 1.5]}
    hard = {"without GAW": [5.0, 1.5], "GAW ignored": [6.0, 2.0], "with GAW": [8.0, 4.0]}
    up, down = readings.fig6(_fig(good, hard)), readings.fig6(_fig(bad, soft))
    assert "6/6 with GAW against 0/6 without" in up and "excludes zero" in up and "the ordering helps" in up
    assert "the ordering hurts" in down and "verdict: contradicted" in down
    assert "below the force-closing one on 0 of 2" in up and "on 2 of 2 objects (eggplant 5.0 N against 8.0 N" in down
    control = _fig(good, hard)
    assert "the detector's" in readings.fig6(_fig(bad, soft), control)
    assert "the physics or the annotation is at fault" in readings.fig6(_fig(bad, soft), _fig(bad, soft))


def test_reproduce_gaps_follow_the_numbers():
    tables = {t: load(t) for t in ("table1", "table2", "table3")}
    text = readings.reproduce_gaps(tables, n=1)
    first = readings.gaps(tables)[0]
    assert f"{first['method']}, {first['quantity']}" in text
    # make the largest gap's model beat the paper: it leaves the list and the next one leads
    better = copy.deepcopy(tables)
    name, m, q = first["table_name"], first["method"], first["quantity"]
    key = next(k for k in ("gp", "fw_mre", "fw_mae") if q.startswith({"gp": "GP", "fw_mre": "FW-MRE",
                                                                     "fw_mae": "FW-MAE"}[k]))
    row = next(r for r in better[name]["rows"] if r["method"] == m)
    row["ours"][key]["mean"] = row["paper"][key] * (1.5 if key == "gp" else 0.5)
    assert all((g["method"], g["quantity"]) != (m, q) for g in readings.gaps(better))
    # most kept predictions wrong -> fewer than half wrong
    gp = copy.deepcopy(tables)
    g = next(g for g in readings.gaps(gp) if g["quantity"].startswith("GP") and g["table_name"] == "table2")
    row = next(r for r in gp["table2"]["rows"] if r["method"] == g["method"])
    counts = row["runs"][0]["counts"]
    before = readings.reproduce_gaps(gp, n=10)
    counts["n_correct"] = counts["n_kept"] - 1
    after = readings.reproduce_gaps(gp, n=10)
    assert "most of what it keeps misses" in before and "fewer than half of what it keeps misses" in after
    none = {"table2": {**tables["table2"], "rows": []}}
    assert "No number of ours is worse" in readings.reproduce_gaps(none)


def _safety_model(gc, g, dpgc, dpg, detector="runs/book/x.pt"):
    """A Safety Table I entry of 10 scenes x 10 attempts / 10 objects with these totals per column."""
    def spread(total):
        return [total // 10 + (1 if i < total % 10 else 0) for i in range(10)]
    m = {"attempts": 10, "objects": [10] * 10, "gc_r": spread(gc), "g_acc": spread(g), "dpgc_r": spread(dpgc),
         "dpg_acc": spread(dpg), "detector": detector}
    m["overall"] = {"gc_r": float(gc), "g_acc": float(g), "dpgc_r": float(dpgc), "dpg_acc": float(dpg)}
    return m


def test_depth_prioritization_flips():
    up = {"models": {"A": _safety_model(60, 30, 30, 70), "reference": _safety_model(40, 60, 20, 80, REFERENCE)}}
    down = {"models": {"A": _safety_model(30, 70, 60, 30), "reference": _safety_model(20, 30, 40, 20, REFERENCE)}}
    a, b = readings.depth_prioritization(up), readings.depth_prioritization(down)
    assert "A: collisions 60.0 % → 30.0 %, fewer" in a and "objects grasped 30.0 % → 70.0 %, more" in a
    assert "raises grasp accuracy\" **supported**" in a and "did not buy" not in a
    assert "A: collisions 30.0 % → 60.0 %, more" in b and "objects grasped 70.0 % → 30.0 %, fewer" in b
    assert "raises grasp accuracy\" **contradicted**" in b
    assert "the learned detectors' grasps fail on their own" in a       # A 30 % below the reference's 60 %
    assert "at least as well as the geometric reference" in b           # A 70 % above its 30 %
    mixed = {"models": {"A": _safety_model(60, 30, 30, 32)}}
    text = readings.depth_prioritization(mixed)
    assert "holds zero" in text and "did not buy grasped objects" in text


def _trial(seed, outcome, hold, reason="lifted and held intact"):
    return {"seed": seed, "outcome": outcome, "sim": {"hold_force": hold, "reason": reason}}


def test_banana_blames_the_squeeze_only_below_the_held_range():
    held = [_trial(1, "success", 3.0), _trial(2, "success", 4.0)]
    loose = readings.banana(held + [_trial(3, "unstable", 1.0, "slipped 5.9 cm")])
    placed = readings.banana(held + [_trial(3, "unstable", 3.5, "slipped 5.9 cm")])
    assert "Of 3 trials, 2 lifted and held" in loose
    assert "too little squeeze" in loose and "not the squeeze" not in loose
    assert "does not explain it" in placed and "too little squeeze" not in placed
    edge = readings.banana(held + [_trial(3, "unstable", 2.9, "slipped 5.9 cm")])   # just under the weakest hold
    assert "at the edge of" in edge and "too little squeeze" not in edge
    above = readings.banana(held + [_trial(3, "unstable", 5.0, "turned 15 deg")])
    assert "above every trial that held: not the squeeze" in above
    walk = {"outcome": "damaged", "reason": "peak force", "peak_force": 13.6, "damage_force": 12.0, "slip": 0.02,
            "rotation": 3.0}
    text = readings.banana([], walk)
    assert "13.60 N, is above the damage limit of 12.00 N" in text and "20.0 mm, above the limit of 15 mm" in text
    walk.update(peak_force=3.2, slip=0.0001)
    assert "is below the damage limit" in readings.banana([], walk)
