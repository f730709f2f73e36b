"""The book profile's results, as the last book build made them, equal the committed `results/book/`
where the machine simulates as the one that made them, and agree within their noise elsewhere.

CI builds the book (every chapter regenerates its tables and sim experiments from the shipped
checkpoints) before it runs the tests, so this compares what this code makes now with what the
repository says it makes (`book.citing.compare`):

- exact where the regenerated file's physics fingerprint (`sim.fingerprint`, in its provenance)
  equals the committed file's: every value equal (floats to 1e-9 relative, which only absorbs the
  last bits of a JSON round trip), provenance, per-trial timings and file paths left out;
- statistical on another fingerprint, or where the committed file records none ("unknown"): each
  cited rate differs from the committed one by less than the 95 % interval of the difference of two
  proportions with those counts (Newcombe), another cited number by less than the interval built
  the same way from its two intervals; no verdict flips between supported and contradicted; no
  cited number is lost; the test prints how many values moved.
"""
from __future__ import annotations

import json
import subprocess

import pytest

from adapgrasp_lite.book import citing
from adapgrasp_lite.book.report import report_of
from conftest import ROOT, skip_or_fail

differences = citing.differences


def _committed(rel: str):
    try:
        out = subprocess.run(["git", "show", f"HEAD:{rel}"], cwd=ROOT, capture_output=True, text=True)
    except OSError:
        return None
    return json.loads(out.stdout) if out.returncode == 0 else None


def _tracked_results() -> list[str]:
    try:
        out = subprocess.run(["git", "ls-files", "results/book/*.json"], cwd=ROOT, capture_output=True, text=True)
    except OSError:
        return []
    return sorted(out.stdout.split()) if out.returncode == 0 else []


def test_differences_sees_numbers_and_ignores_provenance():
    a = {"provenance": {"date": 1}, "rows": [{"gp": 0.5, "wall_s": 3.0}], "n": 2}
    assert differences(a, {"provenance": {"date": 2}, "rows": [{"gp": 0.5, "wall_s": 9.0}], "n": 2}) == []
    assert differences(a, {"provenance": {}, "rows": [{"gp": 0.51, "wall_s": 3.0}], "n": 2}) == [
        ".rows[0].gp: 0.5 != 0.51"]
    assert differences(a, {"rows": [], "n": 2}) == [".rows: 1 entries != 0"]
    assert differences({"x": float("nan")}, {"x": float("nan")}) == []
    assert differences({"m": "/a/clone/runs/book/x.pt"}, {"m": "/other/runs/book/x.pt"}) == []
    assert differences({"m": "/a/runs/book/x.pt"}, {"m": "/a/runs/book/y.pt"}) != []


def check_rebuild(rel: str, now: dict, committed: dict) -> dict:
    """Fail unless `now` (regenerated) may stand for `committed`: equal on the same fingerprint,
    within the intervals on another; print how many values moved. Returns the comparison."""
    c = citing.compare(rel, now, committed, report_of)
    assert c["status"] != citing.STALE or not c["same_fingerprint"], (
        f"{rel} made by this code differs from the committed one on the same physics fingerprint "
        f"({c['moved']} values, first: {'; '.join(c['differences'][:3])}); rebuild with `bash scripts/book` "
        f"and commit results/book/")
    assert c["status"] != citing.STALE, f"{rel}: {c['line']}; rebuild with `bash scripts/book` and commit results/book/"
    if c["same_fingerprint"] or c["status"] == citing.EXACT:
        assert c["status"] == citing.EXACT, (
            f"{rel} made by this code differs from the committed one on the same physics fingerprint "
            f"({c['moved']} values, first: {'; '.join(c['differences'][:3])}); rebuild with `bash scripts/book` "
            f"and commit results/book/")
        return c
    print(f"{rel}: {c['line']}")
    assert c["status"] == citing.WITHIN, (
        f"{rel} regenerated on fingerprint {citing.fp.describe(c['fingerprint'])} is not the committed one "
        f"(fingerprint {citing.fp.describe(c['committed_fingerprint'])}) within its noise: "
        f"{'; '.join((c['outside'] + c['flips'] + c['missing'])[:3]) or 'nothing cited to judge'}; the committed "
        f"results are stale: rebuild with `bash scripts/book` and commit results/book/")
    return c


@pytest.mark.parametrize("rel", _tracked_results() or ["results/book/table1.json"])
def test_book_results_equal_the_committed_ones(rel):
    committed = _committed(rel)
    if committed is None:
        skip_or_fail(f"{rel} is not in git HEAD (no git checkout?)")
    check_rebuild(rel, json.loads((ROOT / rel).read_text()), committed)


# --- both branches, on small synthetic Table V files -------------------------------------------------
T5 = "results/book/table5.json"


def _table5(with_ok: int, without_ok: int, fingerprint, n: int = 200) -> dict:
    """A Table V results file of the shape `adapgrasp sim table5` writes (rows only: what the report reads)."""
    def row(k):
        return {"success": k, "trials": n, "accuracy": 100.0 * k / n, "unstable": (n - k) // 2,
                "damaged": n - k - (n - k) // 2}

    prov = {"git_commit": "0" * 40}
    if fingerprint is not None:
        prov["fingerprint"] = fingerprint
    return {"rows": {"with": row(with_ok), "without": row(without_ok)}, "provenance": prov}


@pytest.fixture(scope="module")
def here():
    return citing.fp.fingerprint()


@pytest.fixture(scope="module")
def elsewhere(here):
    """A fingerprint of another machine: other physics bits."""
    return {**here, "pybullet": "0123456789abcdef", "id": "fedcba9876543210"}


def test_same_fingerprint_is_exact_and_one_trial_more_is_stale(here):
    check_rebuild(T5, _table5(150, 100, here), _table5(150, 100, here))
    with pytest.raises(AssertionError, match="differs from the committed one on the same physics fingerprint"):
        check_rebuild(T5, _table5(151, 100, here), _table5(150, 100, here))


def test_another_fingerprint_accepts_moves_within_the_noise_and_prints_them(here, elsewhere, capsys):
    c = check_rebuild(T5, _table5(154, 97, elsewhere), _table5(150, 100, here))
    assert c["status"] == citing.WITHIN and c["judged"] == 2 and c["moved"] > 0
    assert f"regenerated here: {c['moved']} values moved, all within their intervals" in capsys.readouterr().out
    # the committed file records no fingerprint (made before there was one): statistical as well
    assert check_rebuild(T5, _table5(154, 97, here), _table5(150, 100, None))["status"] == citing.WITHIN


def test_stale_results_fail_on_another_fingerprint(here, elsewhere):
    """A code change that moves the success rate with FGW & GAW from 75 % to 62.5 % of 200 trials
    (beyond Newcombe's interval of the difference, about +-9 points) is not noise of another CPU."""
    committed = _table5(150, 100, here)
    regenerated = _table5(125, 100, elsewhere)
    d = citing.move_interval(*(next(r for r in citing._cited(T5, t, "book", report_of)[0].values()
                                    if r["method"] == "with FGW & GAW" and r["quantity"] == "success rate")
                               for t in (regenerated, committed)))
    assert d["hi"] < 0   # the independent expectation: the move is beyond its interval
    with pytest.raises(AssertionError, match="not the committed one .* within its noise"):
        check_rebuild(T5, regenerated, committed)


def test_other_checkpoints_make_the_committed_results_stale_on_any_fingerprint(here, elsewhere):
    committed, regenerated = _table5(150, 100, here), _table5(151, 100, elsewhere)
    committed["provenance"]["checkpoints"] = {"runs/book/adapgrasp/checkpoint.pt": "a" * 64}
    regenerated["provenance"]["checkpoints"] = {"runs/book/adapgrasp/checkpoint.pt": "b" * 64}
    with pytest.raises(AssertionError, match="made with other checkpoints: 3 values differ"):
        check_rebuild(T5, regenerated, committed)


def test_a_verdict_that_flips_is_named_and_fails(here, elsewhere):
    committed = _table5(150, 100, here)      # FGW & GAW raise success: supported
    flipped = _table5(100, 150, elsewhere)   # ... contradicted
    c = citing.compare(T5, flipped, committed, report_of)
    assert c["flips"] == ["adapgrasp/table5/fgw-gaw-raise-success: supported -> contradicted"]
    assert c["status"] == citing.BEYOND


def _report_file(table5: dict) -> dict:
    """A report.json of the numbers and claims the report reads from one Table V file."""
    r = report_of(T5, table5)
    r["sources"] = {T5: {"fingerprint": table5["provenance"].get("fingerprint")}}
    return r


def test_the_report_is_judged_by_its_numbers_and_a_lost_number_fails(here, elsewhere):
    committed = _report_file(_table5(150, 100, here))
    assert citing.file_fingerprint(committed) == here          # the report's: its sources'
    assert check_rebuild("results/book/report.json", _report_file(_table5(154, 97, elsewhere)), committed)[
        "status"] == citing.WITHIN
    lost = _report_file(_table5(154, 97, elsewhere))
    gone = lost["numbers"].pop(0)["id"]
    c = citing.compare("results/book/report.json", lost, committed, report_of)
    assert c["status"] == citing.BEYOND and c["missing"] == [f"{gone}: only in the committed file"]


def _strings(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _strings(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _strings(v)
    elif isinstance(obj, str):
        yield obj


@pytest.mark.parametrize("rel", _tracked_results() or ["results/book/table1.json"])
def test_results_name_no_folder_of_the_machine(rel):
    """Paths in a results file are relative to the project: nothing names the machine that made it."""
    f = ROOT / rel
    if not f.exists():
        skip_or_fail(f"{rel} is missing")
    absolute = [s for s in _strings(json.loads(f.read_text())) if s.startswith("/")]
    assert not absolute, f"{rel}: absolute paths {absolute[:3]}"
    md = f.with_suffix(".md")
    if md.exists():
        assert str(ROOT) not in md.read_text(), f"{md.name} names the clone's folder {ROOT}"


@pytest.mark.parametrize("rel", [r for r in _tracked_results() if not r.endswith("/report.json")]
                         or ["results/book/table1.json"])
def test_results_cite_the_exact_checkpoints(rel):
    """provenance.checkpoints holds the SHA-256 of every checkpoint the file names, and it matches the file."""
    from adapgrasp_lite.util import fileio
    from adapgrasp_lite.training import results

    f = ROOT / rel
    if not f.exists():
        skip_or_fail(f"{rel} is missing")
    data = json.loads(f.read_text())
    prov = data.get("provenance")
    assert isinstance(prov, dict), f"{rel}: no provenance block"
    named = set(results.checkpoint_files({k: v for k, v in data.items() if k != "provenance"}))
    assert set(prov.get("checkpoints", {})) == named, f"{rel}: digests for {sorted(prov.get('checkpoints', {}))}, " \
                                                      f"names {sorted(named)}"
    for path, digest in prov.get("checkpoints", {}).items():
        assert fileio.sha256_file(ROOT / path) == digest, f"{rel}: {path} is not the checkpoint that made it"


def test_committed_reads_git_head_and_nothing_outside_the_project():
    rel = (_tracked_results() or [None])[0]
    if rel is None:
        skip_or_fail("no tracked results/book/*.json (no git checkout?)")
    assert citing.committed(rel) == _committed(rel)
    assert citing.committed("results/book/no-such-file.json") is None
    assert citing.committed("../outside.json") is None and citing.committed("/etc/passwd") is None
