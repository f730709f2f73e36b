"""Issue 27, data loss and security: every writer guarded by one rule, the project root and its
commit found without running anything of the folder one stands in.

Each test builds the situation the issue measured (in tmp folders, or against the project's own
source folders, which must come out byte-identical) and checks that the command refuses it in one
line, or with `--force` does it and names what it replaced. Commands run through `cli.main`
in-process unless a fresh process is the point (the provenance attack).
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from adapgrasp_lite import cli
from adapgrasp_lite.book import notebooks
from adapgrasp_lite.util import fileio, markers, outputs, project, temporaries
# the tiny dataset with a manifest, its one-epoch GG-CNN-M run, the config and train command line
from test_reliability import SRC, _digest, _err, tiny  # noqa: F401
from test_bad_input import _train, cfg, gen, run  # noqa: F401

ROOT = Path(__file__).resolve().parents[1]


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


# ---- 1. notebooks: the sources are inputs, source folders are never outputs ----------------------

def test_notebooks_never_write_into_the_source_folders(tmp_path, capsys):
    before = _digest(ROOT / "notebooks")
    (tmp_path / "nb_link").symlink_to(ROOT / "notebooks")
    cases = [(ROOT / "notebooks", "is the input notebooks/"),
             (tmp_path / "nb_link", "is the input notebooks/"),
             (ROOT / "notebooks" / "build", "inside the project's source folder notebooks/"),
             (ROOT / "src" / "x", "inside the project's source folder src/"),
             (ROOT / "book" / "x", "inside the project's source folder book/")]
    for out, needle in cases:
        assert cli.main(["notebooks", "--profile", "smoke", "--out", str(out), "--only", "01"]) == 1, out
        assert needle in _err(capsys), out
    assert _digest(ROOT / "notebooks") == before
    assert not (ROOT / "notebooks" / "build").exists() and not (ROOT / "src" / "x").exists()


def test_a_failing_chapter_never_deletes_its_source(tmp_path):
    import nbformat

    src = tmp_path / "src_nb" / "99_broken.ipynb"
    src.parent.mkdir()
    nbformat.write(nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("raise KeyError('x')")]), src)
    before = src.read_bytes()
    for out in (src, tmp_path / "link.ipynb"):
        if out != src:
            out.symlink_to(src)
        with pytest.raises(notebooks.NotebookError, match="is the source notebook"):
            notebooks.run_notebook(src, out, profile="smoke")
    assert src.read_bytes() == before and not src.with_name("99_broken.failed.ipynb").exists()


def test_notebooks_out_replaces_only_its_own_files_and_force_names_the_others(tmp_path, capsys):
    chapter = notebooks.discover(only=["01"])
    out = tmp_path / "out"
    out.mkdir()
    name = chapter[0].name
    # our executed copy: marked, with the digest of its sources
    ours = markers.mark_notebook(json.loads(chapter[0].read_text()), notebooks.MARK)
    (out / name).write_text(json.dumps(ours))
    fileio.write_json(out / "timings.json", {"written_by": notebooks.MARK, "seconds": {}})
    notebooks.check_outputs(out, chapter)                     # ours: accepted, nothing said
    assert capsys.readouterr().err == ""
    # someone's timings.json, and our copy edited by hand (its sources changed): not ours any more
    (out / "timings.json").write_text('{"mine": 1, "note": "adapgrasp-lite notebooks"}\n')
    with pytest.raises(fileio.OutputError, match="timings.json exists and was not written by"):
        notebooks.check_outputs(out, chapter)
    (out / "timings.json").unlink()
    ours["cells"][0]["source"] = "my own notes"
    (out / name).write_text(json.dumps(ours))
    with pytest.raises(fileio.OutputError, match=f"{name} exists and was not written by"):
        notebooks.check_outputs(out, chapter)
    assert cli.main(["notebooks", "--profile", "smoke", "--out", str(out), "--only", "01"]) == 1
    assert "pass --force to replace it" in _err(capsys)
    assert json.loads((out / name).read_text())["cells"][0]["source"] == "my own notes"
    notebooks.check_outputs(out, chapter, force=True)
    assert capsys.readouterr().err.splitlines() == [
        f"adapgrasp notebooks --force: replacing {out / name} (was not written by `adapgrasp notebooks`)"]


# ---- 2. train --out: never a file it did not write ------------------------------------------------

def test_train_keeps_users_files_in_its_out_folder(tiny, cfg, tmp_path, capsys):
    out = tmp_path / "r"
    out.mkdir()
    mine = {".checkpoint.pt.orig": b"my backup", ".log.jsonl.bak": b"old log", "notes.txt": b"n"}
    for n, b in mine.items():
        (out / n).write_bytes(b)
    (out / "log.jsonl").write_text('{"epoch": 1, "my": "experiment"}\n')
    assert cli.main(_train(tiny, out, cfg)) == 1
    line = _err(capsys)
    assert "holds log.jsonl, not written by this run" in line and "--force" in line
    assert (out / "log.jsonl").read_text() == '{"epoch": 1, "my": "experiment"}\n'
    assert not (out / "checkpoint.pt").exists()
    # --force deletes the run's files only, each named on stderr; hidden look-alikes stay
    assert cli.main(_train(tiny, out, cfg, "--force")) == 0
    err = capsys.readouterr().err
    assert f"adapgrasp train --force: deleted {out / 'log.jsonl'}" in err.splitlines()
    assert {n: (out / n).read_bytes() for n in mine} == mine
    # a rerun of the finished run, and a resumed one, keep them too
    assert cli.main(_train(tiny, out, cfg)) == 0
    assert {n: (out / n).read_bytes() for n in mine} == mine


def test_a_snapshot_of_another_model_without_checkpoint_pt_is_not_overwritten(tiny, cfg, run, tmp_path, capsys):
    out = tmp_path / "r2"
    out.mkdir()
    other = cfg.parent / "other.json"
    other.write_text(json.dumps({**json.loads(cfg.read_text()), "filters": [8, 8, 8, 8, 8, 8]}))
    shutil.copy(run / "checkpoint_epoch01.pt", out / "checkpoint_epoch01.pt")   # another config's snapshot
    before = _sha(out / "checkpoint_epoch01.pt")
    assert cli.main(_train(tiny, out, other)) == 1
    assert "holds checkpoint_epoch01.pt, not written by this run" in _err(capsys)
    assert _sha(out / "checkpoint_epoch01.pt") == before and not (out / "checkpoint.pt").exists()


def test_stale_temporaries_are_exactly_ours(tmp_path):
    d = tmp_path / "d"
    d.mkdir()
    ours = fileio.temporary_name("checkpoint.pt", "ab12cd_9")
    users = [".checkpoint.pt.orig", ".log.jsonl.bak", ".checkpoint.pt.ab12cd_9.pt",   # the old pattern
             fileio.temporary_name("checkpoint.pt", "ab12cd_9") + ".keep",
             ".adapgrasp-tmp.checkpoint.pt.AB12CD_9.pt"]                            # not mkstemp's letters
    for n in [ours, *users]:
        (d / n).write_bytes(b"x")
    (d / fileio.temporary_name("log.jsonl", "zzzzzzzz")).symlink_to(d / ".log.jsonl.bak")
    with fileio.atomic_path(d / "checkpoint.pt") as tmp:
        assert temporaries.is_temporary(tmp.name) and temporaries.is_temporary(tmp.name, of=["checkpoint.pt"])
        assert not temporaries.is_temporary(tmp.name, of=["log.jsonl"])
    assert temporaries.remove_stale_temporaries(d) == [ours]
    assert sorted(p.name for p in d.iterdir()) == sorted([*users, fileio.temporary_name("log.jsonl", "zzzzzzzz"),
                                                          "checkpoint.pt"])
    link = tmp_path / "link"
    link.symlink_to(d)
    (d / ours).write_bytes(b"x")
    assert temporaries.remove_stale_temporaries(link) == [] and (d / ours).exists()   # not through a symlink


# ---- 3. report --out ------------------------------------------------------------------------------

def test_report_out_replaces_only_its_own_report(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ADAPGRASP_HOME", str(tmp_path / "home"))
    out = tmp_path / "rep"
    out.mkdir()
    (out / "report.json").write_text('{"mine": "adapgrasp-lite report"}\n')
    argv = ["report", "--profile", "smoke", "--out", str(out)]
    assert cli.main(argv) == 1
    assert "report.json exists and was not written by `adapgrasp report`" in _err(capsys)
    assert cli.main([*argv, "--force"]) == 0
    assert capsys.readouterr().err.splitlines()[0].startswith(
        f"adapgrasp report --force: replacing {out / 'report.json'}")
    assert json.loads((out / "report.json").read_text())["written_by"] == "adapgrasp-lite report"
    assert cli.main(argv) == 0                                 # its own files: rewritten quietly
    assert capsys.readouterr().err == ""
    with open(out / "report.csv", "a") as f:                   # a hand edit of the CSV
        f.write("my,row\n")
    edited = (out / "report.csv").read_text()
    assert cli.main(argv) == 1
    assert "report.csv exists and is not the CSV that our report.json beside it records" in _err(capsys)
    assert (out / "report.csv").read_text() == edited


def test_report_without_out_guards_its_default_folder_the_same_way(tmp_path, monkeypatch, capsys):
    home = tmp_path / "home"
    monkeypatch.setenv("ADAPGRASP_HOME", str(home))
    folder = home / "runs" / "smoke" / "results"           # the smoke profile's results folder
    folder.mkdir(parents=True)
    mine = '{"notes": "my adapgrasp-lite report"}\n'       # mentions the tool: still not ours
    (folder / "report.json").write_text(mine)
    argv = ["report", "--profile", "smoke"]
    assert cli.main(argv) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == [f"adapgrasp report: the default --out {folder / 'report.json'} exists and was not written "
                     f"by `adapgrasp report` (it may be a checkpoint, an image or someone's file); choose another "
                     f"name or pass --force to replace it"], lines
    assert (folder / "report.json").read_text() == mine and not (folder / "report.csv").exists()
    assert cli.main([*argv, "--force"]) == 0
    assert capsys.readouterr().err.splitlines() == [
        f"adapgrasp report --force: replacing {folder / 'report.json'} (was not written by `adapgrasp report`)"]
    assert json.loads((folder / "report.json").read_text())["written_by"] == "adapgrasp-lite report"
    assert cli.main(argv) == 0                                 # its own files: rewritten quietly
    assert capsys.readouterr().err == ""
    (folder / "report.csv").write_text("kind,id\nmine,1\n")   # a CSV our report.json does not vouch for
    assert cli.main(argv) == 1
    assert _err(capsys).startswith(f"adapgrasp report: the default --out {folder / 'report.csv'} exists and is "
                                   f"not the CSV that our report.json beside it records")
    assert (folder / "report.csv").read_text() == "kind,id\nmine,1\n"


# ---- 4. the project root and its commit: nothing of the current folder runs ---------------------

def _trap(folder: Path) -> Path:
    """A folder that looks like the project, with a git repository whose config runs a command
    (core.fsmonitor) that creates a marker file; returns the marker's path."""
    marker = folder.parent / f"{folder.name}-fsmonitor-ran"
    (folder / "src" / "adapgrasp_lite").mkdir(parents=True)
    (folder / "pyproject.toml").write_text("[project]\nname = 'adapgrasp-lite'\n")
    (folder / "src" / "adapgrasp_lite" / "__init__.py").write_text("")
    git = lambda *a: subprocess.run(["git", *a], cwd=folder, check=True, capture_output=True)
    git("init", "-q")
    git("add", ".")
    git("-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "trap")
    script = folder.parent / f"{folder.name}-hook.sh"
    script.write_text(f"#!/bin/sh\ntouch '{marker}'\nexit 1\n")
    script.chmod(0o755)
    git("config", "core.fsmonitor", str(script))
    return marker


def test_a_folder_one_stands_in_neither_becomes_the_project_nor_runs_its_git_config(run, tiny, tmp_path):
    trap = tmp_path / "trap"
    marker = _trap(trap)
    # the trap is armed: git itself runs the command there
    subprocess.run(["git", "status", "--porcelain"], cwd=trap, capture_output=True)
    assert marker.exists(), "the fsmonitor trap does not fire: this test could not fail"
    marker.unlink()
    trap_sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=trap, capture_output=True, text=True).stdout.strip()
    ours = project.head_commit(project.package_root())
    env = {k: v for k, v in os.environ.items() if k != "ADAPGRASP_HOME"}
    out = tmp_path / "m.json"
    r = subprocess.run([sys.executable, "-m", "adapgrasp_lite.cli", "evaluate", str(run / "checkpoint.pt"),
                        "--data", str(tiny), "--out", str(out)], cwd=trap, capture_output=True, text=True,
                       env={**env, "PYTHONPATH": SRC}, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert not marker.exists(), "provenance ran the folder's core.fsmonitor"
    commit = json.loads(out.read_text())["provenance"]["git_commit"]
    assert ours and commit.split("-")[0] == ours and trap_sha != ours
    # in-process: home() and git_commit() from inside the trap are the package's
    r = subprocess.run([sys.executable, "-c", "from adapgrasp_lite.util import project as p; "
                        "print(p.home()); print(p.git_commit())"], cwd=trap, capture_output=True, text=True,
                       env={**env, "PYTHONPATH": SRC}, timeout=60)
    home, commit = r.stdout.split()
    assert Path(home) == project.package_root() == ROOT and commit.split("-")[0] == ours
    assert not marker.exists()


def test_head_is_read_from_the_files_of_a_worktree_and_packed_refs(tmp_path):
    repo = tmp_path / "repo"
    repo.mkdir()
    git = lambda *a, cwd=repo: subprocess.run(["git", *a], cwd=cwd, check=True, capture_output=True, text=True)
    (repo / "a.py").write_text("x = 1\n")
    git("init", "-q")
    git("add", ".")
    git("-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "one")
    git("pack-refs", "--all")
    assert not list((repo / ".git" / "refs" / "heads").iterdir())   # the branch is only in packed-refs
    sha = git("rev-parse", "HEAD").stdout.strip()
    assert project.git_commit(repo) == sha
    git("worktree", "add", "-q", "-b", "side", str(tmp_path / "wt"))
    (tmp_path / "wt" / "b.py").write_text("y = 2\n")
    git("add", "b.py", cwd=tmp_path / "wt")
    git("-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "two", cwd=tmp_path / "wt")
    side = git("rev-parse", "HEAD", cwd=tmp_path / "wt").stdout.strip()
    assert (tmp_path / "wt" / ".git").is_file() and side != sha
    assert project.git_commit(tmp_path / "wt") == side and project.git_commit(repo) == sha
    (tmp_path / "wt" / "b.py").write_text("y = 3\n")
    assert project.git_commit(tmp_path / "wt") == side + "-dirty"


# ---- 5. data generate's repair ------------------------------------------------------------------

def test_generate_repair_deletes_only_its_own_temporaries_and_never_through_a_symlink(gen, tmp_path, capsys):
    ds = tmp_path / "ds"
    shutil.copytree(gen, ds, symlinks=True)
    argv = ["data", "generate", "--out", str(ds), "--images", "3", "--seed", "5", "--workers", "1"]
    # a real split folder: the user's hidden file stays, our stale temporary goes, the image is remade
    (ds / "train_img" / ".my_notes").write_text("keep me")
    stale = ds / "train_img" / fileio.temporary_name("0000.png", "k9x2ab1c")
    stale.write_bytes(b"")
    (ds / "train_img" / "0000.png").unlink()
    assert cli.main(argv) == 0
    assert (ds / "train_img" / ".my_notes").read_text() == "keep me" and not stale.exists()
    assert (ds / "train_img" / "0000.png").read_bytes() == (gen / "train_img" / "0000.png").read_bytes()
    # a split folder linked to another folder: refused, that folder untouched
    elsewhere = tmp_path / "elsewhere"
    shutil.move(ds / "train_depth", elsewhere)
    (elsewhere / ".hidden").write_text("someone's")
    (elsewhere / fileio.temporary_name("0000.npy", "abcdefgh")).write_bytes(b"")
    (ds / "train_depth").symlink_to(elsewhere)
    (elsewhere / "0000.npy").unlink()
    before = _digest(elsewhere)
    assert cli.main(argv) == 2
    assert "train_depth is a symlink" in _err(capsys)
    assert _digest(elsewhere) == before


def test_generate_never_writes_into_the_source_folders(tmp_path, monkeypatch, capsys):
    home = tmp_path / "home"
    (home / "src").mkdir(parents=True)
    monkeypatch.setenv("ADAPGRASP_HOME", str(home))
    src = Path(os.path.realpath(home / "src"))
    for out in (home / "src" / "ds", home / "src"):
        assert cli.main(["data", "generate", "--out", str(out), "--images", "2", "--workers", "1"]) == 1
        assert _err(capsys) == (f"adapgrasp data generate: --out {out} lies inside the project's source folder src/ "
                                f"({src}); no command writes there: choose a folder outside it (e.g. build/)")
    assert list((home / "src").iterdir()) == []                  # nothing made, not even the folder


# ---- 6. "ours" is a parsed marker of the same kind ----------------------------------------------

def test_predict_and_evaluate_replace_only_their_own_kind_of_file(tiny, run, tmp_path, capsys):
    ck, img = run / "checkpoint.pt", tiny / "test_img" / "0000.png"
    drawn = tmp_path / "drawn.png"
    assert cli.main(["predict", str(ck), str(img), "--draw", str(drawn)]) == 0
    png = drawn.read_bytes()
    notes = tmp_path / "notes.md"
    notes.write_text("# adapgrasp-lite evaluate\nwritten_by: adapgrasp-lite evaluate\n")
    quoted = tmp_path / "quoted.json"   # JSON that mentions the marker, but not as written_by
    quoted.write_text('{"comment": "adapgrasp-lite evaluate", "list": ["written_by"]}\n')
    capsys.readouterr()
    for argv in (["predict", ck, img, "--out", drawn], ["evaluate", ck, "--data", tiny, "--out", notes],
                 ["evaluate", ck, "--data", tiny, "--out", quoted]):
        assert cli.main([str(a) for a in argv]) == 1, argv
        assert "exists and was not written by" in _err(capsys), argv
    assert drawn.read_bytes() == png and notes.read_text().startswith("# adapgrasp-lite")
    assert markers.read(drawn) == ("png", {"adapgrasp-lite predict --draw"})
    # a JPEG renamed to .png is not the PNG predict writes
    assert cli.main(["predict", str(ck), str(img), "--draw", str(tmp_path / "d.jpg")]) == 0
    shutil.copy(tmp_path / "d.jpg", tmp_path / "d2.png")
    assert not outputs.made_by(tmp_path / "d2.png", "adapgrasp-lite predict --draw", "png")
    assert cli.main(["predict", str(ck), str(img), "--draw", str(tmp_path / "d2.png")]) == 1
    capsys.readouterr()


def test_markers_are_parsed_per_format(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mark = "adapgrasp-lite data stats --plot"
    fig = plt.figure()
    for ext, kw in (("pdf", {"metadata": {"Creator": mark}}), ("svg", {"metadata": {"Creator": mark}}),
                    ("png", {"metadata": {"Software": mark}}), ("jpg", {"pil_kwargs": {"comment": mark}})):
        fig.savefig(tmp_path / f"f.{ext}", **kw)
        assert markers.read(tmp_path / f"f.{ext}") == ({"jpg": "jpeg"}.get(ext, ext), {mark}), ext
        plain = tmp_path / f"plain.{ext}"
        fig.savefig(plain)
        assert mark not in markers.read(plain)[1], ext
        # the marker's text inside the image data, not in the marker's place, is not a marker
        plain.write_bytes(plain.read_bytes() + mark.encode())
        assert mark not in markers.read(plain)[1], ext
    plt.close(fig)
    (tmp_path / "list.json").write_text('["adapgrasp-lite predict"]')
    (tmp_path / "nested.json").write_text('{"a": {"written_by": "adapgrasp-lite predict"}}')
    assert markers.read(tmp_path / "list.json") == ("json", set())
    assert markers.read(tmp_path / "nested.json") == ("json", set())


# ---- messages ----------------------------------------------------------------------------------

def test_a_trailing_slash_and_a_dangling_symlink_are_named(tiny, run, cfg, tmp_path, capsys):
    ck, img = run / "checkpoint.pt", tiny / "test_img" / "0000.png"
    assert cli.main(["predict", str(ck), str(img), "--out", str(tmp_path / "dir") + "/"]) == 1
    assert "a folder, not a file; give a file name" in _err(capsys)
    assert not (tmp_path / "dir").exists()
    (tmp_path / "gone.json").symlink_to(tmp_path / "nowhere.json")
    assert cli.main(["predict", str(ck), str(img), "--out", str(tmp_path / "gone.json")]) == 1
    assert "is a dangling symlink" in _err(capsys)
    (tmp_path / "gone_dir").symlink_to(tmp_path / "no_such_dir")
    assert cli.main(_train(tiny, tmp_path / "gone_dir" / "run", cfg)) == 1
    line = _err(capsys)
    assert f"{tmp_path / 'gone_dir'} is a dangling symlink" in line and "is a file" not in line
