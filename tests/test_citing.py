"""The book cites the committed results (`book.citing`): the report page and chapter 08's tables show
the committed numbers with their commit and physics fingerprint, one line per table says how this
build's rebuild compares, and a rebuild beyond the intervals on another fingerprint fails the page.

Everything runs on a temporary copy of the committed results/book/ (ADAPGRASP_HOME), never on the
project's own results folder."""
from __future__ import annotations

import json
import shutil

import pytest

from adapgrasp_lite.book import citing
from adapgrasp_lite.book.report import report_of
from conftest import ROOT, skip_or_fail

ELSEWHERE = {"id": "fedcba9876543210", "pybullet": "0123456789abcdef", "render": "0123456789abcdef",
             "numpy": "0123456789abcdef", "numpy_kernels": "X86_V3", "openblas_core": "Haswell"}
T1 = "results/book/safety_table1.json"


@pytest.fixture
def home(tmp_path, monkeypatch):
    """A project whose results/book/ is the committed one (git HEAD), as $ADAPGRASP_HOME."""
    src = ROOT / "results" / "book"
    if citing.committed(T1) is None or not src.is_dir():
        skip_or_fail(f"{T1} is not in git HEAD (no git checkout?)")
    (tmp_path / "pyproject.toml").write_text("")
    dst = tmp_path / "results" / "book"
    dst.mkdir(parents=True)
    for f in src.glob("*.json"):
        rel = f"results/book/{f.name}"
        data = citing.committed(rel)
        if data is not None:
            (dst / f.name).write_text(json.dumps(data))
    monkeypatch.setenv("ADAPGRASP_HOME", str(tmp_path))
    return tmp_path


def _rebuild_table1(home, extra_collisions: int):
    """Safety Table I as if rebuilt on another CPU, with `extra_collisions` more collisions (scene by
    scene, each within its attempt budget) for the first detector, its overall rate recomputed as
    the experiment does."""
    f = home / T1
    t = json.loads(f.read_text())
    t["provenance"]["fingerprint"] = ELSEWHERE
    name, m = next(iter(t["models"].items()))
    for i, c in enumerate(m["gc_r"]):
        add = min(extra_collisions, m["attempts"] - c)
        m["gc_r"][i], extra_collisions = c + add, extra_collisions - add
    assert extra_collisions == 0
    committed = citing.committed(T1)["models"][name]
    rate = lambda mm: 100.0 * sum(mm["gc_r"]) / (mm["attempts"] * len(mm["gc_r"]))
    assert abs(rate(committed) - committed["overall"]["gc_r"]) < 1e-9   # how the file states its rate
    m["overall"]["gc_r"] = rate(m)
    f.write_text(json.dumps(t))
    return name, committed["overall"]["gc_r"], m["overall"]["gc_r"]


def test_the_report_page_shows_the_committed_report_and_one_line_per_table(home):
    from adapgrasp_lite.book import report

    name, was, now = _rebuild_table1(home, 1)
    assert was != now
    r = report.write("book")
    ids = {n["id"]: n for n in r["numbers"]}
    shown = ids[f"Safety Table I/{name}/GC-R (collision rate)"]["ours"]
    assert shown == pytest.approx(was) and shown != pytest.approx(now)   # the committed number
    written = json.loads((home / "results" / "book" / "report.json").read_text())
    assert next(n for n in written["numbers"] if n["method"] == name and n["quantity"].startswith("GC-R"))[
        "ours"] == pytest.approx(now)   # ... while report.json holds this build's
    md = report.numbers_markdown(r, "Safety Table I")
    assert "Regenerated here: " in md and "values moved, all within their intervals" in md
    assert md.count("egenerated here") == 1   # one line for the one file of the table
    assert "the same numbers" in report.numbers_markdown(r, "AdapGrasp Table IV")
    claims = report.claims_markdown(r)
    assert claims.startswith("A reader cites `results/book/report.csv` at commit ")
    assert "physics fingerprint" in report.sources_markdown(r)


def test_a_rebuild_beyond_its_intervals_fails_the_report_page(home):
    from adapgrasp_lite.book import report

    t = json.loads((home / T1).read_text())
    m = next(iter(t["models"].values()))
    _rebuild_table1(home, m["attempts"] * len(m["gc_r"]) // 4)   # a quarter of all attempts more: not noise
    with pytest.raises(citing.CitationError, match=r"results/book/safety_table1.json: regenerated here: .* not within their intervals: 1 beyond"):
        report.write("book")
    assert report.write("book", cite=False)["numbers"]   # the command itself still writes the report


def test_chapter_08_tables_end_with_their_citation_line(home):
    from adapgrasp_lite.book import experiment_figures as figures

    res = json.loads((home / "results" / "book" / "table1.json").read_text())
    parts = figures.reproduce_tables(res)
    commit = (res["provenance"]["git_commit"] or "unknown")[:12]
    assert parts[-1].startswith(f"Cited: `results/book/table1.json`: commit {commit}, physics fingerprint ")
    assert "the same numbers" in parts[-1]
    shutil.rmtree(home / "results" / "book")   # a profile nothing committed: this build's numbers
    res["profile"] = "smoke"
    assert figures.reproduce_tables(res)[-1] == "`results/smoke/table1.json` is not committed: this build's numbers"


def test_a_chapter_result_is_shown_as_cited_with_its_line(home):
    from adapgrasp_lite.experiments import adapgrasp_tables

    rel = "results/book/table5.json"
    t5 = json.loads((home / rel).read_text())
    t5["provenance"]["fingerprint"] = ELSEWHERE
    t5["rows"]["with"]["unstable"] += 1          # a physics move that no rate sees
    t5["results_file"] = rel
    (home / rel).write_text(json.dumps(t5))
    shown = citing.cited(t5, report_of, markdown=adapgrasp_tables.table5_markdown)
    committed = citing.committed(rel)
    assert shown["rows"] == committed["rows"] and shown["markdown"] == adapgrasp_tables.table5_markdown(committed)
    assert shown["citation"].startswith(f"Cited: `{rel}`: commit ") and "values moved, all within" in shown["citation"]
    assert citing.cited({"rows": {}}, report_of)["citation"] == "not written: this build's numbers"
