"""The reuse rule (`training.reuse`): a chapter reuses a results file exactly when everything that
decides it is this tree's, and a change of any input (a byte of the library's source, a byte of a
checkpoint, the profile, the command, the numeric stack, the physics fingerprint) makes it rerun.

The files are written by `training.results.write`, as every experiment writes them, into a
temporary project (ADAPGRASP_HOME); the source checks hash a copy of the real package, so that a
byte can be changed without touching the checkout.
"""
from __future__ import annotations

import json
import shutil

import pytest

from adapgrasp_lite.book import citing
from adapgrasp_lite.book.report import report_of
from adapgrasp_lite.experiments import adapgrasp_sim, clutter
from adapgrasp_lite.sim import fingerprint
from adapgrasp_lite.training import results, reuse

CMD = "adapgrasp sim table4 --profile book --trials 3 --workers 2"


@pytest.fixture
def project(tmp_path, monkeypatch):
    """A temporary project with one checkpoint file; the package hashed is a copy of the real one."""
    home = tmp_path / "project"
    ckpt = home / "runs" / "book" / "adapgrasp" / "checkpoint.pt"
    ckpt.parent.mkdir(parents=True)
    ckpt.write_bytes(bytes(range(256)) * 4)
    package = tmp_path / "package"
    shutil.copytree(reuse.package_dir(), package, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    monkeypatch.setenv("ADAPGRASP_HOME", str(home))
    monkeypatch.setattr(reuse, "package_dir", lambda: package)
    return {"home": home, "ckpt": ckpt, "package": package}


def _write(project, command=CMD, profile="book") -> dict:
    payload = {"models": {"with": str(project["ckpt"])}, "rows": [{"success": 7, "trials": 10}],
               "provenance": results.provenance(command, profile, [0], source=reuse.source_digest())}
    out = results.write(project["home"] / "results" / profile / "table4.json", payload, "| a |\n")
    return json.loads(out.read_text())


def _flip(path, at=100):
    data = bytearray(path.read_bytes())
    data[at] ^= 0x01
    path.write_bytes(bytes(data))


def test_the_copy_hashes_as_the_package_and_any_byte_changes_it(project):
    here = reuse.source_digest(project["package"])
    # where the folder lies does not matter, only its files' paths inside it and their bytes
    assert here == reuse.source_digest(reuse.__file__.rsplit("/training/", 1)[0])
    f = project["package"] / "core" / "grasp.py"
    _flip(f)
    assert reuse.source_digest(project["package"]) != here
    _flip(f)   # back: the same bytes, the same digest
    assert reuse.source_digest(project["package"]) == here
    (project["package"] / "core" / "extra.py").write_text("")
    assert reuse.source_digest(project["package"]) != here
    (project["package"] / "core" / "extra.py").rename(project["package"] / "core" / "extra2.py")
    second = reuse.source_digest(project["package"])
    assert second != here
    (project["package"] / "core" / "extra2.py").unlink()
    assert reuse.source_digest(project["package"]) == here
    # the layers above the experiments (which no experiment imports) are not inputs
    for f in (project["package"] / "book" / "report.py", project["package"] / "cli.py"):
        _flip(f)
        assert reuse.source_digest(project["package"]) == here, f
        _flip(f)


def test_the_excluded_entries_are_the_layers_above_the_experiments():
    """What `source_digest` leaves out is exactly what tests/test_layers.py puts above
    `experiments`; that test fails on any import from a lower layer into them."""
    import test_layers

    above = test_layers.LAYERS[test_layers.LAYERS.index("experiments") + 1:]
    assert sorted(reuse.EXCLUDED) == sorted(n if (reuse.package_dir() / n).is_dir() else f"{n}.py" for n in above)
    lower = [m for m in test_layers.graph() if test_layers.layer(m) <= test_layers.LAYERS.index("experiments")]
    assert lower and not [(m, t) for m in lower for t in test_layers.graph()[m]
                          if test_layers.layer(t) > test_layers.LAYERS.index("experiments")]


def test_a_file_is_reused_exactly_while_every_input_is_this_trees(project, monkeypatch):
    data = _write(project)
    inputs = data["provenance"]["inputs"]
    assert set(inputs) == {"source", "checkpoints", "profile", "command", "runtime", "fingerprint", "digest"}
    assert inputs["checkpoints"] == {"runs/book/adapgrasp/checkpoint.pt": data["provenance"]["checkpoints"][
        "runs/book/adapgrasp/checkpoint.pt"]}
    assert "source_digest" not in data["provenance"]   # moved into the inputs
    assert reuse.refusal(data, "book", CMD, [project["ckpt"]]) is None

    # a checkpoint byte
    _flip(project["ckpt"])
    why = reuse.refusal(data, "book", CMD, [project["ckpt"]])
    assert why is not None and why.startswith("checkpoint runs/book/adapgrasp/checkpoint.pt:")
    _flip(project["ckpt"])
    assert reuse.refusal(data, "book", CMD, [project["ckpt"]]) is None

    # a source byte, in a module the run imports or one it does not, in any layer up to experiments
    for module in ("core/grasp.py", "data/dataset_json.py", "experiments/clutter.py", "__init__.py"):
        f = project["package"] / module
        _flip(f, at=10)
        why = reuse.refusal(data, "book", CMD, [project["ckpt"]])
        assert why is not None and why.startswith("the library's source differs"), (module, why)
        _flip(f, at=10)
    assert reuse.refusal(data, "book", CMD, [project["ckpt"]]) is None

    # what was asked: profile, command, another checkpoint set, a missing checkpoint
    assert reuse.refusal(data, "smoke", CMD, [project["ckpt"]]).startswith("profile: 'smoke' here")
    assert reuse.refusal(data, "book", CMD.replace("--trials 3", "--trials 4"), [project["ckpt"]]).startswith(
        "command:")
    other = project["home"] / "runs" / "book" / "grcnn" / "checkpoint.pt"
    other.parent.mkdir(parents=True)
    other.write_bytes(b"weights")
    assert reuse.refusal(data, "book", CMD, [project["ckpt"], other]).startswith(
        "checkpoint runs/book/grcnn/checkpoint.pt: ")
    other.unlink()
    assert reuse.refusal(data, "book", CMD, [project["ckpt"], other]) == (
        "checkpoint runs/book/grcnn/checkpoint.pt does not exist")

    # the machine: another numeric stack, another physics fingerprint
    real_runtime, real_fp = reuse.runtime(), fingerprint.fingerprint()
    monkeypatch.setattr(reuse, "runtime", lambda: {**real_runtime, "pybullet": "0.0.1"})
    assert reuse.refusal(data, "book", CMD, [project["ckpt"]]).startswith("runtime pybullet: 0.0.1 here")
    monkeypatch.setattr(reuse, "runtime", lambda: real_runtime)
    monkeypatch.setattr(fingerprint, "fingerprint", lambda: {**real_fp, "render": "0123456789abcdef"})
    assert reuse.refusal(data, "book", CMD, [project["ckpt"]]).startswith("fingerprint render: 0123456789abcdef")
    monkeypatch.setattr(fingerprint, "fingerprint", lambda: real_fp)
    assert reuse.refusal(data, "book", CMD, [project["ckpt"]]) is None


def test_files_without_or_with_edited_inputs_are_not_reused(project):
    data = _write(project)
    old = json.loads(json.dumps(data))
    del old["provenance"]["inputs"]
    assert reuse.refusal(old, "book", CMD, [project["ckpt"]]).startswith("it records no inputs digest")
    assert reuse.refusal({"rows": []}, "book", CMD, [project["ckpt"]]).startswith("it records no inputs digest")
    edited = json.loads(json.dumps(data))
    edited["provenance"]["inputs"]["profile"] = "paper"   # the digest no longer hashes its inputs
    assert reuse.refusal(edited, "book", CMD, [project["ckpt"]]) is not None


def test_source_recorded_at_the_start_of_a_run(project):
    """Code edited while a run computes is not recorded as the code that made it: the digest taken
    at the start is, so the edited tree refuses the file."""
    started = reuse.source_digest()
    _flip(project["package"] / "core" / "grasp.py")   # edited during the run
    payload = {"rows": [], "provenance": results.provenance(CMD, "book", [0], source=started)}
    data = json.loads(results.write(project["home"] / "results" / "book" / "t.json", payload, "x\n").read_text())
    assert data["provenance"]["inputs"]["source"] == started
    assert reuse.refusal(data, "book", CMD, []).startswith("the library's source differs")


def test_safety_tables_rerun_unless_the_stored_file_may_stand_for_it(project, monkeypatch):
    """`clutter.load_or_run`, as chapter 11 calls it: run, then reuse, then rerun after a checkpoint
    byte changed (the run is replaced by a stand-in that writes as run_table1 does)."""
    runs = []

    def fake_run(profile, checkpoints=None, scenes=None, workers=1, progress=True, command=None, suffix=""):
        runs.append(command)
        source = reuse.source_digest()
        t = {"models": {"AdapGraspNet": {"ckpt": str(project["ckpt"])}}, "seeds": [7000]}
        clutter._write("safety_table1", profile, t, "| t |", command, [7000], 0.0, source)
        return json.loads(clutter.results_path("safety_table1", profile).read_text())

    monkeypatch.setattr(clutter, "run_table1", fake_run)
    monkeypatch.setattr(clutter, "profile_checkpoints", lambda profile: {"AdapGraspNet": project["ckpt"]})
    first = clutter.load_or_run("safety_table1", "book", workers=2, progress=False)
    assert runs == ["adapgrasp sim safety-table1 --profile book"] and "reused" not in first
    assert first["not_reused"] == "safety_table1.json does not exist"
    second = clutter.load_or_run("safety_table1", "book", workers=2, progress=False)
    assert len(runs) == 1 and second["reused"].startswith("not regenerated here")
    assert second["provenance"] == first["provenance"]
    _flip(project["ckpt"])
    third = clutter.load_or_run("safety_table1", "book", workers=2, progress=False)
    assert len(runs) == 2 and third["not_reused"].startswith("checkpoint runs/book/adapgrasp/checkpoint.pt")
    # a run with other detectors or fewer scenes is never answered by the default file
    clutter.load_or_run("safety_table1", "book", scenes=2, progress=False)
    assert len(runs) == 3


def test_run_named_reuses_only_with_reuse_and_matching_inputs(project, monkeypatch):
    """`adapgrasp_sim.run_named(..., reuse=True)`, as chapter 10 calls it (the trials replaced by a
    stand-in that counts its calls); the CLI's call (reuse False) always runs."""
    calls = []
    monkeypatch.setattr(adapgrasp_sim, "resolve_models",
                        lambda profile, model=None, need_without=True, progress=True: {
                            "with": str(project["ckpt"]), "without": None})
    monkeypatch.setattr(adapgrasp_sim, "checkpoint_info", lambda path: {"path": str(path)})
    monkeypatch.setattr(adapgrasp_sim, "table4", lambda *a, **k: calls.append(1) or {
        "rows": {"seen": {"success": 3, "trials": 4}}, "trials": []})
    monkeypatch.setattr(adapgrasp_sim, "table4_markdown", lambda p: "| t4 |")
    first = adapgrasp_sim.run_named("table4", "book", trials=3, workers=2, progress=False, reuse=True)
    assert len(calls) == 1 and first["not_reused"] == "table4.json does not exist"
    second = adapgrasp_sim.run_named("table4", "book", trials=3, workers=2, progress=False, reuse=True)
    assert len(calls) == 1 and second["reused"].startswith("not regenerated here")
    assert second["results_file"] == "results/book/table4.json" and second["markdown"] == "| t4 |"
    adapgrasp_sim.run_named("table4", "book", trials=4, workers=2, progress=False, reuse=True)   # other command
    assert len(calls) == 2
    adapgrasp_sim.run_named("table4", "book", trials=4, workers=2, progress=False)   # reuse off: runs
    assert len(calls) == 3
    _flip(project["ckpt"])
    again = adapgrasp_sim.run_named("table4", "book", trials=4, workers=2, progress=False, reuse=True)
    assert len(calls) == 4 and again["not_reused"].startswith("checkpoint runs/book/adapgrasp/checkpoint.pt")


def test_a_reused_file_is_cited_as_reused_not_as_regenerated(project):
    data = _write(project)
    rel = "results/book/table4.json"
    regenerated = json.loads(json.dumps(data))
    regenerated["provenance"]["date"] = "2000-01-01T00:00:00+00:00"   # a rerun: its own date
    _, plain = citing.cite(rel, regenerated, report_of, old=data)
    assert "Regenerated here (fingerprint" in plain
    # the committed file itself, cited without a reason (the report's lines): not "regenerated" either
    _, same = citing.cite(rel, data, report_of, old=data)
    assert same.endswith("Not regenerated here: this build's file is the committed one itself (the same numbers, "
                         "provenance and date).")
    line = reuse.describe(data)
    shown, cited = citing.cite(rel, data, report_of, old=data, reused=line)
    assert shown == data
    assert "Regenerated here" not in cited and cited.endswith(f"Not regenerated here: {line[len('not regenerated here: '):]}.")
    assert data["provenance"]["inputs"]["digest"][:12] in cited
