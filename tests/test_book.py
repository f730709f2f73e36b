"""The book layer: tables as HTML, figure layout, the reproduction report, provenance of results."""
from __future__ import annotations

import hashlib
import json
import subprocess
import sys

import pytest
import yaml

from conftest import ROOT


# --- tables -------------------------------------------------------------------------------------
def test_markdown_table_renders_as_an_html_table():
    from adapgrasp_lite.training import results
    from adapgrasp_lite.book import tables

    md = results.markdown_table(["Method", "GP (%)", "a|b"], [["AdapGraspNet", 31.75, "x|y"]])
    assert md.splitlines()[1] == "|---|---|---|"
    assert "31.8" in md and "x\\|y" in md  # floats to one decimal, a pipe in a cell escaped
    html = tables.Table("**Table II**\n\n" + md)._repr_html_()
    assert "<strong>Table II</strong>" in html
    assert html.count("<table") == 1 and "<th>Method</th>" in html and "<th>a|b</th>" in html
    assert "<td>AdapGraspNet</td>" in html and "<td>x|y</td>" in html
    assert "|---" not in html
    assert tables.Table(md)._repr_markdown_() == md  # Jupyter keeps the Markdown


def test_prose_stays_prose():
    from adapgrasp_lite.book import tables

    html = tables.Table("GP is *low* here.")._repr_html_()
    assert html.strip() == "<p>GP is <em>low</em> here.</p>"


# --- figure layout ------------------------------------------------------------------------------
@pytest.mark.parametrize("n, shape", [(1, (1, 1)), (2, (1, 2)), (3, (1, 3)), (4, (2, 3)), (5, (2, 3)), (7, (3, 3)),
                                      (22, (8, 3))])
def test_grid_shape_never_exceeds_three_columns(n, shape):
    from adapgrasp_lite.util import plotting

    assert plotting.grid_shape(n) == shape
    rows, cols = shape
    assert cols <= plotting.MAX_COLUMNS and rows * cols >= n > (rows - 1) * cols


def test_panels_returns_n_axes_and_removes_the_rest():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from adapgrasp_lite.util import plotting

    fig, axes = plotting.panels(5, panel_size=(4.0, 3.0))
    assert len(axes) == 5 and len(fig.axes) == 5
    # PAGE_WIDTH (6.8 in) wide whatever the columns; each panel keeps panel_size's 4:3 aspect
    w, h = fig.get_size_inches()
    assert w == plotting.PAGE_WIDTH == 6.8 and h == pytest.approx(2 * (6.8 / 3) * 3 / 4)
    assert {ax.get_subplotspec().get_gridspec().ncols for ax in axes} == {3}
    plt.close(fig)
    with pytest.raises(ValueError):
        plotting.grid_shape(0)


# --- results files ------------------------------------------------------------------------------
@pytest.fixture
def project(tmp_path, monkeypatch):
    """An empty project folder as $ADAPGRASP_HOME."""
    (tmp_path / "pyproject.toml").write_text("")
    monkeypatch.setenv("ADAPGRASP_HOME", str(tmp_path))
    return tmp_path


def test_results_write_makes_paths_relative_and_hashes_checkpoints(project):
    from adapgrasp_lite.training import results

    ck = project / "runs" / "book" / "m" / "checkpoint.pt"
    ck.parent.mkdir(parents=True)
    ck.write_bytes(b"weights")
    payload = {"models": {"with": str(ck), "other": "/elsewhere/x.pt", "none": None},
               "rows": [{"checkpoint": "runs/book/m/checkpoint.pt"}], "provenance": {"command": "c"}}
    out = results.write(project / "results" / "book" / "t.json", payload, "| a |\n|---|\n| 1 |\n")
    data = json.loads(out.read_text())
    assert data["models"]["with"] == "runs/book/m/checkpoint.pt"
    assert data["models"]["other"] == "/elsewhere/x.pt"  # outside the project: left as it is
    assert data["provenance"]["checkpoints"] == {"runs/book/m/checkpoint.pt": hashlib.sha256(b"weights").hexdigest()}
    from adapgrasp_lite.sim import fingerprint

    assert data["provenance"]["fingerprint"] == fingerprint.fingerprint()  # the machine that made it
    assert out.with_suffix(".md").read_text().startswith("| a |")
    assert payload["models"]["with"] == str(ck)  # the caller's dict is not changed


def test_git_commit_ignores_what_the_build_writes(project, monkeypatch):
    from adapgrasp_lite.training import artifacts
    from adapgrasp_lite.util import project as _project

    # the commit is the package checkout's (never the current folder's): pretend it is `project`
    monkeypatch.setattr(_project, "package_root", lambda: project)
    git = lambda *a: subprocess.run(["git", *a], cwd=project, check=True, capture_output=True)
    git("init", "-q")
    (project / "code.py").write_text("x = 1\n")
    (project / "results").mkdir()
    (project / "results" / "t.json").write_text("{}\n")
    git("add", ".")
    git("-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "init")
    sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=project, capture_output=True, text=True).stdout.strip()
    assert artifacts.git_commit() == sha
    (project / "results" / "t.json").write_text('{"gp": 1}\n')  # the build rewrote a result
    assert artifacts.git_commit() == sha
    (project / "code.py").write_text("x = 2\n")                 # the code changed
    assert artifacts.git_commit() == sha + "-dirty"


# --- the reproduction report --------------------------------------------------------------------
def _table(name, rows):
    return {"table": name, "profile": "book", "units": {}, "rows": rows,
            "provenance": {"command": f"adapgrasp reproduce {name}", "git_commit": "abc", "checkpoints": {}}}


def _method(method, counts=None, **ours):
    return {"method": method, "paper": {k: 1.0 for k in ours},
            "ours": {k: {"mean": v, "std": None, "n": 1} for k, v in ours.items()},
            "runs": [{"metrics": {}, "counts": counts or {}}]}


def _write(project, name, data):
    f = project / "results" / "book" / f"{name}.json"
    f.parent.mkdir(parents=True, exist_ok=True)
    f.write_text(json.dumps(data))


def _verdicts(report):
    return {c["id"]: c["verdict"] for c in report["claims"]}


def test_report_verdicts_follow_the_intervals(project):
    from adapgrasp_lite.book import report, report_claims

    # FW-MAE 2.5 vs 6.5 px, sd 2 over 100 correct predictions each: Welch interval far below zero;
    # FW-MRE 50.0 vs 43.7 % with sd 30 % over 100: the difference holds zero
    tight = {"fw_mae_std": 2.0, "fw_mre_std": 0.3, "n_correct": 100}
    _write(project, "table1", _table("table1", [_method("GR-CNN-M", tight, fw_mae=6.5, fw_mre=43.7),
                                                _method("AdapGraspNet", tight, fw_mae=2.5, fw_mre=50.0)]))
    # GP 44/100 vs 32/100: Newcombe's interval of -12 points is [-25.1, +1.5], it holds zero
    _write(project, "table2", _table("table2", [
        _method("GR-CNN-M", {"n_correct": 44, "n_kept": 100}, gp=44.0),
        _method("AdapGraspNet", {"n_correct": 32, "n_kept": 100}, gp=32.0)]))
    _write(project, "table5", {"rows": {"with": {"accuracy": 60.0, "success": 60, "unstable": 1, "damaged": 2, "trials": 100},
                                        "without": {"accuracy": 40.0, "success": 40, "unstable": 3, "damaged": 2,
                                                    "trials": 100}},
                               "provenance": {}})
    r = report.build("book")
    v = _verdicts(r)
    assert v["adapgrasp/table1/lowest-fw-mae"] == "supported"
    assert v["adapgrasp/table1/lowest-fw-mre"] == "inconclusive"
    assert v["adapgrasp/table2/highest-gp"] == "inconclusive"
    assert v["adapgrasp/table5/fgw-gaw-raise-success"] == "supported"   # 60/100 vs 40/100: [+6.2, +32.6]
    assert v["adapgrasp/table4/success-level"] == "not comparable"  # no results file
    assert len(r["claims"]) == len(set(v)) and set(v.values()) <= set(report_claims.VERDICTS)
    gp = next(n for n in r["numbers"] if n["id"] == "AdapGrasp Table II/AdapGraspNet/GP (%)")
    assert gp["paper"] == 1.0 and gp["ours"] == 32.0 and gp["difference"] == pytest.approx(31.0)
    # the Wilson interval of 32/100 (by hand: (p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n))
    z, p, n = 1.959964, 0.32, 100
    c, h = (p + z * z / (2 * n)) / (1 + z * z / n), z * (p * (1 - p) / n + z * z / (4 * n * n)) ** 0.5 / (1 + z * z / n)
    assert (gp["ours_lo"], gp["ours_hi"]) == pytest.approx((100 * (c - h), 100 * (c + h)), abs=1e-4)
    assert gp["n_counted"] == 100
    assert "results/book/table4.json" in r["missing"]
    # a clear win the other way is a contradiction, not an absence of support
    _write(project, "table5", {"rows": {"with": {"accuracy": 20.0, "success": 20, "unstable": 0, "damaged": 0, "trials": 100},
                                        "without": {"accuracy": 60.0, "success": 60, "unstable": 0, "damaged": 0,
                                                    "trials": 100}}, "provenance": {}})
    assert _verdicts(report.build("book"))["adapgrasp/table5/fgw-gaw-raise-success"] == "contradicted"


# The Table III claim (threshold-free, paired bootstrap; an arm that predicts nothing is not
# comparable) is tested in tests/test_verdicts.py.


def test_report_command_writes_json_and_csv(project, capsys):
    import csv

    from adapgrasp_lite import cli

    _write(project, "table2", _table("table2", [_method("GR-CNN-M", {"n_correct": 44, "n_kept": 99}, gp=44.4),
                                                _method("AdapGraspNet", {"n_correct": 32, "n_kept": 101}, gp=31.7)]))
    assert cli.main(["report", "--profile", "book"]) == 0
    out = capsys.readouterr().out
    assert "claims" in out and "results/book/report.json" in out
    rows = list(csv.DictReader((project / "results" / "book" / "report.csv").open()))
    claims = [r for r in rows if r["kind"] == "claim"]
    data = json.loads((project / "results" / "book" / "report.json").read_text())
    assert len(claims) == len(data["claims"]) and all(r["verdict"] for r in claims)
    gp = next(r for r in rows if r["id"] == "AdapGrasp Table II/AdapGraspNet/GP (%)")
    assert float(gp["ours"]) == 31.7
    assert float(gp["ours_lo"]) < 31.7 < float(gp["ours_hi"]) and gp["n_counted"] == "101"
    assert all(r["evidence"] for r in claims)


def test_report_names_a_broken_results_file(project, capsys):
    from adapgrasp_lite import cli

    (project / "results" / "book").mkdir(parents=True)
    (project / "results" / "book" / "table1.json").write_text("{not json")
    assert cli.main(["report", "--profile", "book"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "results/book/table1.json" in err[0]


# --- pybullet's banner, CITATION.cff --------------------------------------------------------------
def test_importing_the_simulation_prints_nothing():
    r = subprocess.run([sys.executable, "-c", "import adapgrasp_lite.sim.physics, adapgrasp_lite.experiments.arm, adapgrasp_lite.experiments.clutter"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "pybullet build time" not in r.stdout + r.stderr
    assert r.stdout == ""


def test_citation_file_is_valid_and_matches_the_package():
    import tomllib

    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0"
    for key in ("message", "title", "authors", "version", "license"):
        assert cff.get(key), f"CITATION.cff: {key} missing"
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert str(cff["version"]) == project["version"]
    assert cff["license"] == project["license"]["text"]
    assert len(cff["references"]) == 2 and all(r["title"] and r["authors"] for r in cff["references"])
