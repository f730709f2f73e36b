"""The book profile's results, as the last book build made them, equal the committed `results/book/`.

CI builds the book (every chapter regenerates its tables and sim experiments from the shipped
checkpoints) before it runs the tests, so this compares what this code makes now with what the
repository says it makes. Provenance (date, commit, wall time) and per-trial timings and file
paths differ between machines and are left out; every other value must be equal (floats to
1e-9 relative, which only absorbs the last bits of a JSON round trip).
"""
from __future__ import annotations

import json
import math
import re
import subprocess

import pytest

from conftest import ROOT, skip_or_fail

IGNORED_KEYS = {"provenance", "wall_s", "stage_s", "path", "checkpoint", "date", "git_commit", "wall_time_s"}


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


def differences(a, b, path: str = "") -> list[str]:
    """Paths where `a` and `b` differ, IGNORED_KEYS left out."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k in IGNORED_KEYS:
                continue
            if k not in a or k not in b:
                out.append(f"{path}.{k}: only in {'new' if k in a else 'committed'}")
            else:
                out += differences(a[k], b[k], f"{path}.{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: {len(a)} entries != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in differences(x, y, f"{path}[{i}]")]
    if isinstance(a, float) and isinstance(b, (int, float)) or isinstance(b, float) and isinstance(a, (int, float)):
        if (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12):
            return []
        return [f"{path}: {a!r} != {b!r}"]
    if isinstance(a, str) and isinstance(b, str):  # an absolute path of the build machine: compare from the project on
        a, b = _project_relative(a), _project_relative(b)
    return [] if a == b else [f"{path}: {a!r} != {b!r}"]


def _project_relative(s: str) -> str:
    """'/any/clone/runs/book/x.pt' -> 'runs/book/x.pt' (the clone's folder differs between machines)."""
    m = re.match(r"^/.*?/((?:runs|data|results)/.*)$", s)
    return m.group(1) if m else s


def test_differences_sees_numbers_and_ignores_provenance():
    a = {"provenance": {"date": 1}, "rows": [{"gp": 0.5, "wall_s": 3.0}], "n": 2}
    assert differences(a, {"provenance": {"date": 2}, "rows": [{"gp": 0.5, "wall_s": 9.0}], "n": 2}) == []
    assert differences(a, {"provenance": {}, "rows": [{"gp": 0.51, "wall_s": 3.0}], "n": 2}) == [
        ".rows[0].gp: 0.5 != 0.51"]
    assert differences(a, {"rows": [], "n": 2}) == [".rows: 1 entries != 0"]
    assert differences({"x": float("nan")}, {"x": float("nan")}) == []
    assert differences({"m": "/a/clone/runs/book/x.pt"}, {"m": "/other/runs/book/x.pt"}) == []
    assert differences({"m": "/a/runs/book/x.pt"}, {"m": "/a/runs/book/y.pt"}) != []


@pytest.mark.parametrize("rel", _tracked_results() or ["results/book/table1.json"])
def test_book_results_equal_the_committed_ones(rel):
    committed = _committed(rel)
    if committed is None:
        skip_or_fail(f"{rel} is not in git HEAD (no git checkout?)")
    now = json.loads((ROOT / rel).read_text())
    diff = differences(now, committed)
    assert not diff, (f"{rel} made by this code differs from the committed one ({len(diff)} values, first: "
                      f"{'; '.join(diff[:3])}); rebuild with `bash scripts/book` and commit results/book/")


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
