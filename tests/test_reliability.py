"""Issue 21: nothing lost, nothing hung, nothing wasted.

Every case of the issue, in tmp folders: outputs that would destroy inputs, unbounded resources,
late failures, silent acceptance, tracebacks and unclear lines, and the small ones. Commands run
through `cli.main` in-process, or in child processes (`cli_runner`, or a real `python -m
adapgrasp_lite.cli` where a signal or a closed stream is the point).
"""
from __future__ import annotations

import hashlib
import json
import os
import random
import shutil
import signal
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import pytest

from conftest import sigint_default

import cli_runner
import tiny_detector
from adapgrasp_lite import cli
from adapgrasp_lite.data import dataset_json
from adapgrasp_lite.data.synth import generator
from adapgrasp_lite.util import fileio, outputs, workers
# the GG-CNN-M config, train command line and one-epoch run of issue 12's tests (`run` uses the
# `tiny` of this module, which carries a manifest)
from test_bad_input import _train, cfg, run  # noqa: F401

SRC = str(Path(__file__).resolve().parents[1] / "src")


def _err(capsys) -> str:
    """The last stderr line, which must be one clean `adapgrasp ...` line."""
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err, err
    last = err.splitlines()[-1]
    assert last.startswith("adapgrasp "), err
    return last


def _digest(root: Path) -> dict:
    """{relative path: SHA-256} of every file under `root` (symlinks as their targets' names)."""
    out = {}
    for p in sorted(Path(root).rglob("*")):
        rel = str(p.relative_to(root))
        if p.is_symlink():
            out[rel] = "-> " + os.readlink(p)
        elif p.is_file():
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _with_manifest(root: Path) -> Path:
    """Give a tiny dataset the `dataset.json` of a generated one (settings, complete, files)."""
    fileio.write_json(root / "dataset.json", {"settings": {"generator": "tests"}, "complete": True,
                                              "files": generator.manifest(root)})
    return root


@pytest.fixture
def tiny(tmp_path):
    return _with_manifest(tiny_detector.write_dataset(tmp_path / "data", counts={"train": 3, "val": 1, "test": 2}))


# ---- 1. outputs never destroy inputs -----------------------------------------------------------

def test_an_output_that_is_an_input_or_inside_the_dataset_is_refused_and_nothing_changes(
        tiny, run, cfg, tmp_path, capsys):
    ck, img = run / "checkpoint.pt", tiny / "test_img" / "0000.png"
    before = {**_digest(tiny), **{f"run/{k}": v for k, v in _digest(run).items()}}
    cases = [
        (["predict", ck, img, "--out", ck], "is the input CHECKPOINT"),
        (["evaluate", ck, "--data", tiny, "--out", ck], "is the input CHECKPOINT"),
        (["predict", ck, img, "--draw", img], "is the input IMAGE"),
        (["evaluate", ck, "--data", tiny, "--out", tiny / "test_label" / "0000.json"], "inside the dataset folder"),
        (["predict", ck, img, "--out", tiny / "dataset.json"], "inside the dataset folder"),
        (["predict", ck, img, "--out", tiny / "new.json"], "inside the dataset folder"),
        (["data", "stats", tiny, "--plot", tiny / "test_img" / "0001.png"], "inside the dataset folder"),
        (["data", "stats", tiny, "--plot", tiny / "stats.png"], "inside the dataset folder"),
        (_train(tiny, tiny / "train_label", cfg), "inside the dataset folder"),
        (_train(tiny, tiny, cfg), "is the input --data"),
        (["notebooks", "--profile", "smoke", "--out", tiny / "nb", "--only", "01"], "inside the dataset folder"),
        (["evaluate", ck, "--data", tiny, "--out", run / "log.jsonl"], "was not written by `adapgrasp evaluate`"),
    ]
    for argv, needle in cases:
        assert cli.main([str(a) for a in argv]) == 1, argv
        line = _err(capsys)
        assert needle in line, (argv, line)
    after = {**_digest(tiny), **{f"run/{k}": v for k, v in _digest(run).items()}}
    assert after == before                       # not one byte of any input changed
    assert not (tiny / "stats.png").exists() and not (tiny / "new.json").exists() and not (tiny / "nb").exists()


def test_symlinks_and_hard_links_to_inputs_are_seen_through(tiny, run, tmp_path, capsys):
    ck, img = run / "checkpoint.pt", tiny / "test_img" / "0000.png"
    (tmp_path / "ck_link.json").symlink_to(ck)
    os.link(img, tmp_path / "hard.png")
    (tmp_path / "ds_link").symlink_to(tiny)
    before = _digest(tiny), ck.read_bytes()
    for argv, needle in [(["predict", ck, img, "--out", tmp_path / "ck_link.json"], "is the input CHECKPOINT"),
                         (["predict", ck, img, "--draw", tmp_path / "hard.png"], "is the input IMAGE"),
                         (["predict", ck, img, "--out", tmp_path / "ds_link" / "x.json"], "inside the dataset")]:
        assert cli.main([str(a) for a in argv]) == 1, argv
        assert needle in _err(capsys)
    assert (_digest(tiny), ck.read_bytes()) == before


def test_existing_files_are_replaced_only_when_ours_or_forced(tiny, run, tmp_path, capsys):
    ck, img = run / "checkpoint.pt", tiny / "test_img" / "0000.png"
    notes = tmp_path / "notes.json"
    notes.write_text('{"mine": true}\n')
    photo = tmp_path / "photo.png"
    shutil.copy(img, photo)
    # someone's files: refused, untouched
    for argv in (["predict", ck, img, "--out", notes], ["predict", ck, img, "--draw", photo],
                 ["evaluate", ck, "--data", tiny, "--out", notes],
                 ["data", "stats", tiny, "--plot", photo]):
        assert cli.main([str(a) for a in argv]) == 1, argv
        assert "pass --force to replace it" in _err(capsys)
    assert notes.read_text() == '{"mine": true}\n' and photo.read_bytes() == img.read_bytes()
    # our own outputs are rewritten by a second run; --force replaces someone's file
    for argv in (["predict", ck, img, "--out", tmp_path / "g.json", "--draw", tmp_path / "g.png"],
                 ["predict", ck, img, "--out", tmp_path / "g.json", "--draw", tmp_path / "g.png"],
                 ["predict", ck, img, "--draw", tmp_path / "g.jpg"], ["predict", ck, img, "--draw", tmp_path / "g.jpg"],
                 ["evaluate", ck, "--data", tiny, "--out", tmp_path / "m.json"],
                 ["evaluate", ck, "--data", tiny, "--out", tmp_path / "m.json"],
                 ["data", "stats", tiny, "--plot", tmp_path / "s.pdf"], ["data", "stats", tiny, "--plot", tmp_path / "s.pdf"],
                 ["predict", ck, img, "--out", notes, "--force"]):
        assert cli.main([str(a) for a in argv]) == 0, argv
    assert json.loads(notes.read_text())["written_by"] == "adapgrasp-lite predict"
    assert outputs.made_by(tmp_path / "g.png", outputs.marker("predict --draw"))
    assert outputs.made_by(tmp_path / "s.pdf", outputs.marker("data stats --plot"))
    capsys.readouterr()


def test_out_dash_is_stdout(tiny, run, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ck, img = run / "checkpoint.pt", tiny / "test_img" / "0000.png"
    assert cli.main(["predict", str(ck), str(img), "--out", "-"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["written_by"] == "adapgrasp-lite predict" and "grasps" in doc
    assert cli.main(["evaluate", str(ck), "--data", str(tiny), "--out", "-"]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["split"] == "test" and "GP (%)" in out.err
    assert not (tmp_path / "-").exists() and not (run / "metrics_test.json").exists()


def _inputs(tiny: Path, run: Path) -> list[Path]:
    return [run / "checkpoint.pt", run / "log.jsonl", tiny / "dataset.json", *sorted(tiny.rglob("*.png")),
            *sorted(tiny.rglob("*.json"))]


def test_random_output_paths_that_point_at_inputs_never_change_them(tiny, run, tmp_path):
    """The property-style extension: (output flag) x (an input, reached directly, through a symlink,
    a hard link or a detour in the path) -> a clean refusal, and every input keeps its bytes."""
    rng = random.Random(21)
    ck, img = run / "checkpoint.pt", tiny / "test_img" / "0000.png"
    flags = [(["predict", ck, img], "--out", ".json"), (["predict", ck, img], "--draw", ".png"),
             (["evaluate", ck, "--data", tiny], "--out", ".json"), (["data", "stats", tiny], "--plot", ".png")]
    before = {p: p.read_bytes() for p in _inputs(tiny, run)}
    cases = []
    for i in range(24):
        base, flag, suffix = rng.choice(flags)
        target = rng.choice(sorted(before))
        how = rng.choice(["direct", "symlink", "hardlink", "detour"])
        if how == "direct":
            path = target
        elif how == "symlink":
            path = tmp_path / f"link{i}{suffix}"
            path.symlink_to(target)
        elif how == "hardlink":
            path = tmp_path / f"hard{i}{suffix}"
            os.link(target, path)
        else:
            path = Path(str(target.parent)) / ".." / target.parent.name / "." / target.name
        cases.append({"argv": [str(a) for a in [*base, flag, path]], "timeout": 60})
    # two at a time: every case must be refused, and any write into an input shows in the end anyway
    for res in cli_runner.run(cases, jobs=2):
        cli_runner.assert_clean(res, rcs=(1, 2))
    assert {p: p.read_bytes() for p in before} == before


# ---- 2. hangs and unbounded resources -----------------------------------------------------------

def test_a_fifo_as_checkpoint_is_refused_without_hanging(tiny, run, cfg, tmp_path):
    fifo = tmp_path / "pipe.pt"
    os.mkfifo(fifo)
    resume = tmp_path / "resume"
    resume.mkdir()
    os.mkfifo(resume / "checkpoint.pt")
    cases = [["predict", fifo, tiny / "test_img" / "0000.png"], ["evaluate", fifo, "--data", tiny, "--out",
                                                                tmp_path / "m.json"],
             _train(tiny, resume, cfg, "--resume")]
    for res in cli_runner.run([{"argv": [str(a) for a in c], "timeout": 20} for c in cases]):
        cli_runner.assert_clean(res, rcs=(1,))
        assert "not a regular file" in res["stderr"], res["stderr"]


def test_generate_refuses_unbounded_requests_before_writing(tmp_path, capsys, monkeypatch):
    out = tmp_path / "g"
    assert cli.main(["data", "generate", "--out", str(out), "--images", "1000000000"]) == 2
    assert "--images must be at most 100,000, got 1,000,000,000" in _err(capsys)
    assert not out.exists()
    started = []
    real_pool = workers.pool
    monkeypatch.setattr(workers, "pool", lambda n, **kw: started.append(n) or real_pool(n, **kw))
    assert cli.main(["data", "generate", "--out", str(out), "--images", "12", "--workers", "1000"]) == 0
    assert f"--workers 1000 is more than the {workers.cores()} CPU core(s) of this machine" in capsys.readouterr().err
    assert started == [min(2, workers.cores())] or workers.cores() == 1
    out = tmp_path / "g2"
    import shutil as _shutil

    real = _shutil.disk_usage
    monkeypatch.setattr(_shutil, "disk_usage", lambda p: real(p)._replace(free=10_000_000))
    assert cli.main(["data", "generate", "--out", str(out), "--images", "50"]) == 1
    line = _err(capsys)
    assert "50 images need about 0.1 GB" in line and "0.0 GB free" in line
    assert not out.exists() or not any(p for p in out.iterdir() if p.name != generator.LOCK_NAME)


def _png_header_only(path: Path, w: int, h: int) -> None:
    """A small PNG whose header declares w x h pixels (its data is cut short)."""
    def chunk(t, b):
        return struct.pack(">I", len(b)) + t + b + struct.pack(">I", zlib.crc32(t + b) & 0xFFFFFFFF)

    body = zlib.compress(b"\0" * (w * 3 + 1) * 4)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
                     + chunk(b"IDAT", body) + chunk(b"IEND", b""))


def test_a_pixel_bomb_is_refused_before_decoding(run, tmp_path):
    bomb = tmp_path / "bomb.png"
    _png_header_only(bomb, 30000, 30000)
    assert bomb.stat().st_size < 200_000
    res = cli_runner.run([{"argv": ["predict", str(run / "checkpoint.pt"), str(bomb)], "timeout": 30}])[0]
    cli_runner.assert_clean(res, rcs=(1,))
    assert "30000x30000 pixels, more than the limit" in res["stderr"] and str(bomb) in res["stderr"]
    with pytest.raises(fileio.ImageTooLarge):
        fileio.imread(bomb)


# ---- 3. late failures become early ones, or successes ---------------------------------------------

def test_a_generated_dataset_without_val_trains(tmp_path, cfg, capsys):
    ds = tmp_path / "g3"
    assert cli.main(["data", "generate", "--out", str(ds), "--images", "3", "--workers", "1"]) == 0
    assert not (ds / "val_img").exists()
    assert cli.main(["data", "check", str(ds)]) == 0
    capsys.readouterr()
    assert cli.main(_train(ds, tmp_path / "r", cfg)) == 0
    assert "has no val split" in capsys.readouterr().err
    row = json.loads((tmp_path / "r" / "log.jsonl").read_text().splitlines()[-1])
    assert row["epoch"] == 1 and row["val"] == {}


def test_a_path_too_long_for_the_system_is_refused_before_training(tiny, cfg, run, tmp_path, capsys):
    deep = tmp_path.joinpath(*(["d" * 200] * 21))      # every name fits; the whole path does not
    assert len(os.fsencode(str(deep))) > 4096
    ck = run / "checkpoint.pt"
    for argv in (_train(tiny, deep, cfg), ["predict", ck, tiny / "test_img" / "0000.png", "--out",
                                           deep / "g.json"]):
        rc = cli.main([str(a) for a in argv])
        line = _err(capsys)
        assert rc == 1 and "the path is too long" in line, line
    assert not (tmp_path / ("d" * 200)).exists()
    name = "n" * 250 + ".json"                         # fits NAME_MAX, its temporary twin does not
    assert cli.main(["evaluate", str(ck), "--data", str(tiny), "--out", str(tmp_path / name)]) == 1
    assert "with its temporary twin" in _err(capsys)


# ---- 4. the validation of `data check` before train and evaluate --------------------------------

def _damage(ds: Path, how: str) -> str:
    """Damage `ds` in one way; returns the needle of the expected line."""
    import cv2
    import numpy as np

    lab = ds / "train_label" / "0001.json"
    if how == "hash":
        obj = json.loads(lab.read_text())
        obj["0"][0][0] += 1.0
        text = json.dumps(obj)
        lab.write_text(text + " " * (lab.stat().st_size - len(text)) if len(text) < lab.stat().st_size else text)
        meta = json.loads((ds / "dataset.json").read_text())
        meta["files"]["train_label/0001.json"][0] = lab.stat().st_size   # same size, other bytes
        fileio.write_json(ds / "dataset.json", meta)
        return "content differs from its recorded SHA-256"
    if how == "tiny image":
        cv2.imwrite(str(ds / "train_img" / "0001.png"), np.zeros((1, 1, 3), np.uint8))
        _with_manifest(ds)
        return "image is 1x1, the others are 64x48"
    if how == "outside":
        obj = json.loads(lab.read_text())
        obj["0"][0][0] = 500.0
        lab.write_text(json.dumps(obj))
        _with_manifest(ds)
        return "outside the 64x48 image"
    if how == "unlisted":
        shutil.copy(ds / "train_img" / "0000.png", ds / "train_img" / "0009.png")
        shutil.copy(ds / "train_label" / "0000.json", ds / "train_label" / "0009.json")
        return "not in the manifest dataset.json"
    if how == "malformed manifest":
        (ds / "dataset.json").write_text('{"complete": "yes", "files": 5}')
        return "not a dataset manifest"
    if how == "val label broken":
        (ds / "val_label" / "0000.json").write_text('{"0": [[1, 2]]}')
        _with_manifest(ds)
        return "a grasp needs 7 values"
    raise ValueError(how)


@pytest.mark.parametrize("how", ["hash", "tiny image", "outside", "unlisted", "malformed manifest",
                                 "val label broken"])
def test_train_and_evaluate_refuse_what_data_check_rejects(how, tiny, run, cfg, tmp_path, capsys):
    ds = tmp_path / "bad"
    shutil.copytree(tiny, ds)
    needle = _damage(ds, how)
    assert cli.main(["data", "check", str(ds)]) == 1
    assert needle in capsys.readouterr().out
    assert cli.main(_train(ds, tmp_path / "r", cfg)) == 1
    assert needle in _err(capsys)
    assert not (tmp_path / "r" / "checkpoint.pt").exists()
    split = "val" if how == "val label broken" else "train"
    assert cli.main(["evaluate", str(run / "checkpoint.pt"), "--data", str(ds), "--split", split,
                     "--out", str(tmp_path / "m.json")]) == 1
    assert needle in _err(capsys)
    assert not (tmp_path / "m.json").exists()


def test_the_manifest_schema_names_the_field():
    for obj, field in [({"complete": "yes", "files": 5}, "settings"),
                       ({"settings": {}, "complete": "yes"}, "complete"),
                       ({"settings": {}, "complete": True, "files": 5}, "files"),
                       ({"settings": {}, "complete": True, "files": {"../x": [1, "0" * 64]}}, "files['../x']"),
                       ({"settings": {}, "complete": True, "files": {"a/b": [1, "zz"]}}, "files['a/b']")]:
        with pytest.raises(ValueError, match=f"{field}.*not a dataset manifest" if "[" not in field else
                           "not a dataset manifest"):
            dataset_json.validate_meta(obj, "dataset.json")
    dataset_json.validate_meta({"settings": {}, "complete": False}, "dataset.json")   # a generation under way


# ---- 5. signals: no worker tracebacks, no orphans, no temporary files ---------------------------

def _generate_proc(out: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": SRC, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, "-m", "adapgrasp_lite.cli", "data", "generate", "--out", str(out),
                             "--images", "400", "--workers", "2"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env, start_new_session=True,
                            preexec_fn=sigint_default)


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for t in os.listdir(f"/proc/{pid}/task")
                for c in Path(f"/proc/{pid}/task/{t}/children").read_text().split()]
    except OSError:
        return []


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux") or workers.cores() < 2, reason="Linux, 2 cores")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_a_signal_to_generate_leaves_no_tracebacks_orphans_or_temporaries(sig, tmp_path):
    out = tmp_path / "g"
    p = _generate_proc(out)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list((out / "train_label").glob("*.json"))
                                              if (out / "train_label").is_dir() else []) < 2:
        time.sleep(0.2)
    kids = _children(p.pid)
    assert kids, "the pool did not start"
    if sig == signal.SIGINT:
        os.killpg(p.pid, sig)           # Ctrl-C reaches the whole process group
    else:
        os.kill(p.pid, sig)
    _, err = p.communicate(timeout=60)   # EOF on stderr: every worker has closed it, i.e. ended
    err = err.decode(errors="replace")
    time.sleep(0.5)
    assert not [k for k in kids if _alive(k)], "orphaned workers"
    assert "Traceback" not in err and "BrokenPipeError" not in err, err[-3000:]
    if sig != signal.SIGKILL:
        assert p.returncode == {signal.SIGTERM: 143, signal.SIGINT: 130}[sig], err[-2000:]
        assert err.strip().splitlines()[-1].startswith("adapgrasp data generate: ")
    left = [f for f in out.rglob(".*") if f.name != generator.LOCK_NAME]
    assert not left, left
    r = subprocess.run([sys.executable, "-m", "adapgrasp_lite.cli", "data", "check", str(out)],
                       capture_output=True, text=True, env={**os.environ, "PYTHONPATH": SRC})
    assert "incomplete dataset" in r.stdout   # and a rerun of generate completes it (test_synth)


def test_sigterm_during_train_leaves_no_temporary_and_a_rerun_removes_old_ones(tiny, cfg, tmp_path):
    out = tmp_path / "r"
    out.mkdir()
    (out / fileio.temporary_name("checkpoint.pt", "k9x2ab1c")).write_bytes(b"")   # what an earlier SIGKILL left
    env = {**os.environ, "PYTHONPATH": SRC, "OMP_NUM_THREADS": "1"}
    argv = [sys.executable, "-m", "adapgrasp_lite.cli", *_train(tiny, out, cfg)[:-2], "--epochs", "400"]
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (out / "log.jsonl").exists():
        time.sleep(0.1)
    time.sleep(0.3)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    err = err.decode(errors="replace")
    assert p.returncode == 143, err[-2000:]
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith("adapgrasp train: terminated")
    assert not [f.name for f in out.iterdir() if f.name.startswith(".")]


# ---- 6. lines that name the file, field or variable ---------------------------------------------

def test_report_on_a_results_file_of_the_wrong_shape_names_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ADAPGRASP_HOME", str(tmp_path))
    res = tmp_path / "runs" / "smoke" / "results"
    res.mkdir(parents=True)
    (res / "table1.json").write_text("[1, 2]")
    assert cli.main(["report", "--profile", "smoke"]) == 1
    line = _err(capsys)
    assert "runs/smoke/results/table1.json" in line and "not a results file" in line
    (res / "table1.json").write_text('{"rows": 5}')
    assert cli.main(["report", "--profile", "smoke"]) == 1
    line = _err(capsys)
    assert "runs/smoke/results/table1.json" in line and "expected shape" in line


def test_env_stdout_settings_and_choices_are_named(tiny, cfg, run, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("WORLD_SIZE", "abc")
    assert cli.main(_train(tiny, tmp_path / "w", cfg)) == 2
    assert "environment variable WORLD_SIZE must be a non-negative integer, got 'abc'" in _err(capsys)
    monkeypatch.delenv("WORLD_SIZE")
    # a run of other settings: the differing fields, in a short line
    other = {**json.loads(Path(cfg).read_text()), "input_size": [32, 48]}
    cfg2 = tmp_path / "other.json"
    cfg2.write_text(json.dumps(other))
    assert cli.main(_train(tiny, run, cfg2)[:-2] + ["--epochs", "3"]) == 1
    line = _err(capsys)
    assert "config.input_size: [48, 64] != [32, 48]" in line and "epochs: 1 != 3" in line
    assert len(line) < 200 + len(str(run)) * 3 + 150, line
    assert cli.main(["reproduce", "bogus"]) == 2
    line = _err(capsys)
    assert line.startswith("adapgrasp reproduce: unknown table 'bogus'")
    assert all(n in line for n in ("table1", "table3", "all", "table4", "fig6", "safety-table2"))
    for argv, needle in [(["prepare", "--jobs", "0"], "--jobs must be >= 1"),
                         (["prepare", "--jobs", "-5"], "--jobs must be >= 1"),
                         (["evaluate", run, "--data", tiny, "--split", "../x"],
                          "--split must be one of train, val, test, unseen, got '../x'")]:
        assert cli.main([str(a) for a in argv]) == 2, argv
        assert needle in _err(capsys)
    assert not list(run.glob("metrics_*"))


def test_a_closed_stdout_is_one_line(tiny):
    r = subprocess.run(["bash", "-c", f'"{sys.executable}" -m adapgrasp_lite.cli data check "{tiny}" >&-'],
                       capture_output=True, text=True, env={**os.environ, "PYTHONPATH": SRC}, timeout=60)
    assert r.returncode == 1
    assert r.stderr.strip() == "adapgrasp data check: standard output is closed; redirect it (e.g. > /dev/null) " \
                               "to run the command"


def _square(x):
    return x * x


def _import_torch():
    import torch  # noqa: F401  (its exit hooks are what a SystemExit-raising handler broke)


def test_a_pool_that_ends_normally_prints_nothing(tmp_path):
    """`Pool.terminate` at the end of `workers.pool` signals idle workers, which may be running
    torch's exit hooks: they end silently (a SystemExit raised there printed 'Exception ignored
    in atexit callback' tracebacks into chapter 11)."""
    code = ("import sys; sys.path.insert(0, %r)\n"
            "from adapgrasp_lite.util import workers\n"
            "import test_reliability as t\n"
            "for _ in range(2):\n"
            "    with workers.pool(2, initializer=t._import_torch) as p:\n"
            "        print(sum(p.map(t._square, range(50))))\n") % str(Path(__file__).parent)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": SRC})
    assert r.returncode == 0 and r.stdout.split() == [str(sum(i * i for i in range(50)))] * 2
    assert r.stderr == "", r.stderr


def test_a_terminated_worker_removes_the_file_it_was_writing(tmp_path):
    code = ("import os, signal, time\n"
            "from adapgrasp_lite.util import fileio, workers\n"
            "workers.quiet_worker()\n"
            "with fileio.atomic_path(%r) as tmp:\n"
            "    print(tmp, flush=True)\n"
            "    time.sleep(60)\n") % str(tmp_path / "out.json")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env={**os.environ, "PYTHONPATH": SRC})
    tmp = Path(p.stdout.readline().strip())
    assert tmp.exists()
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 143 and err == "" and not tmp.exists() and not list(tmp_path.iterdir())


def test_workers_outlive_the_thread_that_started_the_pool():
    """A Jupyter kernel starts pools from threads that end: the workers must stay (Linux's
    parent-death signal follows the thread and killed one mid-pool, which hung chapter 11)."""
    code = ("import sys, threading; sys.path.insert(0, %r)\n"
            "from adapgrasp_lite.util import workers\n"
            "import test_reliability as t\n"
            "box = {}\n"
            "def start():\n"
            "    box['cm'] = workers.pool(2)\n"
            "    box['p'] = box['cm'].__enter__()\n"
            "    box['p'].map(t._square, range(8), chunksize=1)  # both workers are up\n"
            "th = threading.Thread(target=start); th.start(); th.join()\n"
            "import time; time.sleep(1.0)\n"
            "print(sum(box['p'].map(t._square, range(40))))\n"
            "box['cm'].__exit__(None, None, None)\n") % str(Path(__file__).parent)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": SRC})
    assert r.returncode == 0 and r.stdout.strip() == str(sum(i * i for i in range(40))), r.stderr[-2000:]
