"""The recipe search's rule (training/search.py) on hand-made curves: reading a curve at a CPU
budget, and the verdict of an arm against two control seeds."""
from __future__ import annotations

import pytest

from adapgrasp_lite.training import search


def curve(*pts):
    """(cpu_s, eval GP@50%R, eval F1, train GP@50%R) -> points as bench_convergence writes them."""
    return [{"epoch": i + 1, "cpu_s": c, "eval": {"gp_at_recall50": g, "best_f1": f, "top1": 0.5},
             "train": {"gp_at_recall50": t, "best_f1": f, "top1": 0.5}} for i, (c, g, f, t) in enumerate(pts)]


CONTROLS = [curve((100, 0.10, 0.20, 0.15), (200, 0.20, 0.30, 0.25)),
            curve((110, 0.12, 0.22, 0.16), (210, 0.24, 0.32, 0.30))]


def test_value_at_interpolates_between_snapshots_and_never_extrapolates():
    c = curve((100, 0.10, 0.2, 0.1), (200, 0.30, 0.4, 0.3))
    assert search.value_at(c, 150) == pytest.approx(0.20)      # halfway: (0.10 + 0.30) / 2
    assert search.value_at(c, 175, metric="best_f1") == pytest.approx(0.35)
    assert search.value_at(c, 500) == pytest.approx(0.30)      # past the end: the last snapshot
    assert search.value_at(c, 50) == pytest.approx(0.10)
    assert search.value_at([], 50) is None


def test_value_at_is_none_where_the_curve_has_no_value():
    c = curve((100, None, 0.2, 0.1), (200, 0.30, 0.4, 0.3))
    assert search.value_at(c, 150) is None
    assert search.value_at(c, 200) == pytest.approx(0.30)


def test_the_budget_is_the_shortest_control():
    assert search.budget(CONTROLS) == 200


def test_an_arm_beats_only_above_every_control_seed():
    # at 200 CPU-s the controls read 0.20 and 0.20 + (90/100) * 0.12 = 0.228
    assert search.judge(CONTROLS[1], CONTROLS)["control"] == pytest.approx([0.20, 0.228])
    above = curve((100, 0.15, 0.3, 0.3), (300, 0.35, 0.4, 0.4))   # 0.25 at 200 s
    between = curve((100, 0.15, 0.3, 0.3), (300, 0.27, 0.4, 0.4))  # 0.21 at 200 s
    below = curve((100, 0.05, 0.3, 0.3), (300, 0.25, 0.4, 0.4))    # 0.15 at 200 s
    assert search.judge(above, CONTROLS)["value"] == pytest.approx(0.25)
    assert search.judge(above, CONTROLS)["verdict"] == "beats"
    assert search.judge(between, CONTROLS)["verdict"] == "within the spread"
    assert search.judge(below, CONTROLS)["verdict"] == "loses"


def test_a_slower_arm_is_judged_at_the_controls_budget_not_at_its_own_end():
    # the same final value, reached with twice the CPU: at 200 s it is only halfway
    slow = curve((0, 0.0, 0.0, 0.0), (400, 0.40, 0.5, 0.5))
    r = search.judge(slow, CONTROLS)
    assert r["value"] == pytest.approx(0.20) and r["verdict"] == "within the spread"


def test_summarize_rows_gap_and_fallback_to_f1():
    never = curve((100, None, 0.35, None), (200, None, 0.45, None))  # never reaches 50 % recall
    rows = {r["arm"]: r for r in search.summarize({"c": CONTROLS, "n": [never],
                                                   "a": [curve((100, 0.2, 0.3, 0.5), (200, 0.3, 0.4, 0.6))]}, "c")}
    assert rows["c"]["verdict"] == "control"
    assert rows["a"]["verdict"] == "beats"
    assert rows["a"]["gap"] == [pytest.approx(0.3)]             # train 0.6 - eval 0.3
    assert rows["n"]["verdict"] == "beats (by best F1)"          # 0.45 > 0.30, 0.31
    md = search.markdown(list(rows.values()))
    assert md.count("\n") == 2 + 3 and "beats (by best F1)" in md


def test_mixed_seeds_and_missing_control():
    a1 = curve((100, 0.2, 0.3, 0.5), (200, 0.3, 0.4, 0.6))
    a2 = curve((100, 0.05, 0.3, 0.5), (200, 0.1, 0.4, 0.6))
    rows = {r["arm"]: r for r in search.summarize({"c": CONTROLS, "a": [a1, a2]}, "c")}
    assert rows["a"]["verdict"] == "mixed seeds"
    with pytest.raises(KeyError, match="control arm 'x'"):
        search.summarize({"c": CONTROLS}, "x")


def _run_summarize(tmp_path, *args):
    import os
    import subprocess
    import sys

    from conftest import ROOT

    return subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_convergence.py"), "--summarize", *args],
                          cwd=ROOT, env={**os.environ, "ADAPGRASP_HOME": str(tmp_path)}, capture_output=True, text=True)


@pytest.mark.slow
def test_bench_convergence_summarize_writes_the_table_and_refuses_bad_files(tmp_path):
    import json

    for i, c in enumerate(CONTROLS):
        (tmp_path / f"c{i}.json").write_text(json.dumps({"variants": {"ctl": {"scores": c}}}))
    (tmp_path / "a.json").write_text(json.dumps({"variants": {"arm": {"scores": curve((100, 0.2, 0.3, 0.5),
                                                                                      (200, 0.3, 0.4, 0.6))}}}))
    out = tmp_path / "sum.json"
    r = _run_summarize(tmp_path, str(tmp_path / "c0.json"), str(tmp_path / "c1.json"), str(tmp_path / "a.json"),
                       "--control", "ctl", "--out", str(out))
    assert r.returncode == 0, r.stderr
    rows = {row["arm"]: row for row in json.loads(out.read_text())["rows"]}
    assert rows["ctl"]["seeds"] == 2 and rows["arm"]["verdict"] == "beats"
    (tmp_path / "bad.json").write_text("{not json")
    r = _run_summarize(tmp_path, str(tmp_path / "bad.json"), "--control", "ctl", "--out", str(tmp_path / "x.json"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "bad.json" in r.stderr
    r = _run_summarize(tmp_path, str(tmp_path / "a.json"), "--control", "ctl", "--out", str(tmp_path / "x.json"))
    assert r.returncode == 2 and "--control ctl" in r.stderr


def test_the_chapter_reads_rounds_and_skips_summaries(tmp_path):
    import json

    from adapgrasp_lite.book import model_figures

    doc = {"provenance": {"seeds": [1]}, "variants": {"r3-control": {"scores": CONTROLS[0]}, "unscored": {}}}
    (tmp_path / "r2-x.json").write_text(json.dumps(doc))
    (tmp_path / "r3-r3-control-s1.json").write_text(json.dumps(doc))
    (tmp_path / "r3.json").write_text(json.dumps({"control": "r3-control", "rows": [], "markdown": ""}))
    assert list(model_figures.search_rounds(tmp_path, exclude="r3-*")) == ["r3-control (seed 1)"]
    assert list(model_figures.search_rounds(tmp_path, pattern="r3-*-s*.json")) == ["r3-control (seed 1)"]
    assert len(model_figures.search_rounds(tmp_path)) == 1      # the same label twice, the summary skipped
