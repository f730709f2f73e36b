"""Issue 27, items 7-17: bounded by what they cost, finite means finite, the config's schema,
strict JSON, quiet endings, and one line for each unclear case.

Fixtures come from the earlier rounds: `tiny` (a tiny dataset with its manifest) from
test_reliability, `cfg` (GG-CNN-M at the tiny size), `run` (its finished one-epoch run) and
`_train` (the train command line) from test_bad_input. Commands run through `cli.main` in-process,
or as real processes where a signal, a timeout or the environment is the point.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import sigint_default
import torch

from adapgrasp_lite import cli
from adapgrasp_lite.book import notebooks
from adapgrasp_lite.data import formats
from adapgrasp_lite.models import baselines, checkpoint
from adapgrasp_lite.models.adapgrasp.config import ModelConfig
from adapgrasp_lite.training import train
from adapgrasp_lite.util import fileio
from test_bad_input import _train, cfg, run  # noqa: F401
from test_reliability import SRC, _err, _with_manifest, tiny  # noqa: F401


def _label(ds: Path, split="train", stem="0000") -> Path:
    return ds / f"{split}_label" / f"{stem}.json"


def _copy(tiny: Path, tmp_path: Path, name="bad") -> Path:
    ds = tmp_path / name
    shutil.copytree(tiny, ds)
    return ds


# ---- 12. strict JSON ------------------------------------------------------------------------------

def test_a_duplicate_key_is_an_error_naming_file_and_key(tiny, cfg, tmp_path, capsys):
    ds = _copy(tiny, tmp_path)
    lab = _label(ds)
    obj = json.loads(lab.read_text())
    key, rows = next(iter(obj.items()))
    # the same key twice: Python's json kept the second list only, and data check passed
    lab.write_text("{" + f'"{key}": {json.dumps(rows)}, "{key}": {json.dumps(rows[:1])}' + "}")
    _with_manifest(ds)
    assert cli.main(["data", "check", str(ds)]) == 1
    out = capsys.readouterr().out
    assert f"{lab}: the key '{key}' appears twice" in out
    assert cli.main(_train(ds, tmp_path / "r", cfg)) == 1
    assert f"{lab}: the key '{key}' appears twice" in _err(capsys)
    conf = tmp_path / "dup.json"
    conf.write_text('{"lr": 0.001, "lr": 0.1}')
    assert cli.main(_train(tiny, tmp_path / "r2", conf)) == 1
    assert f"config file {conf}: the key 'lr' appears twice" in _err(capsys)
    m = tmp_path / "m"
    shutil.copytree(tiny, m)
    (m / "dataset.json").write_text('{"settings": {}, "complete": true, "complete": false, "files": {}}')
    assert cli.main(["data", "check", str(m)]) == 1
    assert "dataset.json: the key 'complete' appears twice" in capsys.readouterr().out
    with pytest.raises(fileio.DuplicateKeyError, match="x.json: the key 'a' appears twice"):
        fileio.loads_strict('{"b": {"a": 1, "a": 2}}', "x.json")     # nested objects too


# ---- 8, 10, 14. label bounds, finite labels, widths within the image -----------------------------

def test_label_files_are_bounded_before_parsing(tiny, tmp_path, capsys):
    ds = _copy(tiny, tmp_path)
    big, many = _label(ds, stem="0000"), _label(ds, stem="0001")
    big.write_text('{"0": [' + ", ".join(["[10, 10, 5, 4, 3, 0, 1]"] * 50000) + "]}")   # ~1.25 MB
    many.write_text('{"0": [' + ", ".join(["[1,1,2,1,1,0,1]"] * (formats.MAX_LABEL_GRASPS + 1)) + "]}")
    assert big.stat().st_size > formats.MAX_LABEL_BYTES > many.stat().st_size
    _with_manifest(ds)
    t0 = time.monotonic()
    assert cli.main(["data", "check", str(ds)]) == 1
    out = capsys.readouterr().out
    assert f"{big}: {big.stat().st_size / 2**20:.1f} MiB, larger than the limit of 1 MiB" in out
    assert f"{many}: {formats.MAX_LABEL_GRASPS + 1} grasps, more than the limit of {formats.MAX_LABEL_GRASPS}" in out
    assert time.monotonic() - t0 < 30
    with pytest.raises(formats.DatasetError, match="larger than the limit"):   # every loader, not only check
        formats.load_adapgrasp_label(big)


@pytest.mark.parametrize("value, field, needle", [
    ("1e39", 2, "width_i 1e+39 is beyond any image"),
    ("1e308", 3, "width_e (FGW) 1e+308 exceeds width_i"),
    ("Infinity", 4, "height is not finite: inf"),
    ("1e400", 2, "width_i is not finite: inf"),
    ("200", 2, "width_i 200 is longer than the diagonal of the 64x48 image (80 px)"),
])
def test_absurd_or_infinite_widths_are_refused_by_data_check_with_file_and_field(
        value, field, needle, tiny, cfg, tmp_path, capsys):
    ds = _copy(tiny, tmp_path)
    lab = _label(ds)
    obj = json.loads(lab.read_text())
    key = next(iter(obj))
    row = [json.dumps(v) for v in obj[key][0]]
    row[field] = value
    if field == 2 and value == "200":
        row[3] = "1"                       # keep FGW below the width
    obj_text = json.dumps(obj).replace(json.dumps(obj[key][0]), "[" + ", ".join(row) + "]", 1)
    lab.write_text(obj_text)
    _with_manifest(ds)
    assert cli.main(["data", "check", str(ds)]) == 1
    out = capsys.readouterr().out
    assert f"{lab}: {key}[0]: {needle}" in out, out
    assert cli.main(_train(ds, tmp_path / "r", cfg)) == 1   # before any epoch, naming the file
    assert str(lab) in _err(capsys)
    assert not (tmp_path / "r" / "checkpoint.pt").exists()


def test_a_dataset_without_grasps_is_refused_for_training(tiny, cfg, tmp_path, capsys):
    ds = _copy(tiny, tmp_path)
    for lab in (ds / "train_label").glob("*.json"):
        lab.write_text("{}")
    _with_manifest(ds)
    assert cli.main(["data", "check", str(ds)]) == 0          # valid, only empty
    capsys.readouterr()
    assert cli.main(_train(ds, tmp_path / "r", cfg)) == 1
    assert f"{ds / 'train_label'}: its 3 label file(s) hold no grasp; there is nothing to train on" in _err(capsys)


# ---- 11. the config's schema --------------------------------------------------------------------

def test_a_config_is_checked_against_its_model_schema(tiny, tmp_path, capsys):
    bogus = tmp_path / "bogus.json"
    bogus.write_text('{"bogus_key": 1}')
    assert cli.main(_train(tiny, tmp_path / "r", bogus)) == 1
    line = _err(capsys)
    assert f"config file {bogus}: unknown key(s) 'bogus_key' for ggcnn; allowed keys: " in line
    assert "weight_decay" in line and "filters" in line
    whole = tmp_path / "adapgrasp.json"
    whole.write_text(json.dumps(ModelConfig.preset("cpu").to_dict()))
    assert cli.main(_train(tiny, tmp_path / "r", whole)) == 1
    assert f"config file {whole} is a config of adapgrasp, not of ggcnn" in _err(capsys)
    unused = tmp_path / "lrb.json"
    unused.write_text('{"lr_backbone": 0.1}')
    assert cli.main(_train(tiny, tmp_path / "r", unused)) == 1
    assert "the recipe key 'lr_backbone' is not used by ggcnn" in _err(capsys)
    other = tmp_path / "grcnn.json"
    other.write_text(json.dumps(baselines.default_config("grcnn")))
    assert cli.main(_train(tiny, tmp_path / "r", other)) == 1
    assert f"config file {other} is a config of grcnn, not of ggcnn" in _err(capsys)
    assert not (tmp_path / "r" / "checkpoint.pt").exists()
    # a partial baseline config keeps the baseline's recipe (Adam: no weight decay, no clipping)
    part = tmp_path / "part.json"
    part.write_text('{"filters": [4, 4, 4, 4, 4, 4]}')
    s = train.run_settings("ggcnn", tiny, config=str(part), epochs=1)
    want = baselines.default_config("ggcnn")
    assert (s["schedule"]["weight_decay"], s["schedule"]["clip"]) == (want["weight_decay"], want["clip"]) == (0.0, 0.0)
    assert s["config"]["weight_decay"] == 0.0 and s["config"]["filters"] == [4] * 6


# ---- 9, 10. a checkpoint's config and weights ----------------------------------------------------

def _edited(run: Path, tmp_path: Path, name: str, edit) -> Path:
    ck = torch.load(run / "checkpoint.pt", weights_only=True)
    edit(ck)
    out = tmp_path / name / "checkpoint.pt"
    checkpoint.save_checkpoint(out, ck)
    return out


@pytest.mark.parametrize("field, value, needle", [
    ("input_size", [30000, 40000], "the field 'input_size' must be [H, W] of integers 1..4096"),
    ("filters", [4096] * 6, "the field 'filters' ([4096, 4096, 4096, 4096, 4096, 4096]) implies 2501 million "
                            "parameters (at most 300 million)"),
])
def test_a_checkpoint_config_beyond_the_memory_bound_is_refused_before_building(
        field, value, needle, run, tiny, tmp_path, capsys):
    ck = _edited(run, tmp_path, field, lambda c: c["config"].__setitem__(field, value))
    t0 = time.monotonic()
    assert cli.main(["predict", str(ck), str(tiny / "test_img" / "0000.png"), "--out", str(tmp_path / "g.json")]) == 1
    line = _err(capsys)
    assert f"{ck}: config: {needle}; refused before building the model" in line or f"{ck}: config: {needle}" in line
    assert time.monotonic() - t0 < 60            # the 3.1 GB model was never built


def test_the_memory_estimate_grows_with_the_sizes_and_passes_the_presets():
    cfg0 = baselines.default_config("ggcnn")
    p0, b0 = checkpoint.memory_estimate("ggcnn", cfg0)
    p1, b1 = checkpoint.memory_estimate("ggcnn", {**cfg0, "input_size": [240, 320]})
    assert p1 == p0 and b1 > b0                  # same weights, four times the pixels
    det = baselines.build("ggcnn", cfg0)
    assert p0 == sum(p.numel() for p in det.parameters())   # the meta build counts the real weights
    for preset in ("cpu", "paper"):
        checkpoint.check_budget("adapgrasp", ModelConfig.preset(preset).to_dict(), "preset")
    with pytest.raises(checkpoint.CheckpointError, match="the field 'num_queries'"):
        checkpoint.check_budget("adapgrasp", {**ModelConfig.preset("cpu").to_dict(), "num_queries": 10 ** 6}, "x")


@pytest.mark.parametrize("value, word", [(float("inf"), "Inf"), (float("-inf"), "Inf"), (float("nan"), "NaN")])
def test_a_non_finite_weight_is_named(value, word, run, tiny, tmp_path, capsys):
    def poison(c):
        name = next(k for k, v in c["model"].items() if v.is_floating_point())
        c["model"][name].view(-1)[0] = value
    ck = _edited(run, tmp_path, "w", poison)
    assert cli.main(["predict", str(ck), str(tiny / "test_img" / "0000.png"), "--out", str(tmp_path / "g.json")]) == 1
    line = _err(capsys)
    assert f"{ck}: the weight " in line and f"holds {word}" in line


# ---- damaged resume state -------------------------------------------------------------------------

def _unfinished(c):
    c["epoch"] = 0          # the run of 1 epoch is then unfinished: train continues it


@pytest.mark.parametrize("damage, needle", [
    (lambda c: (_unfinished(c), c.pop("optimizer")), "holds no optimizer state, so the run cannot continue"),
    (lambda c: (_unfinished(c), c.pop("rng")), "holds no rng state, so the run cannot continue"),
    (lambda c: (_unfinished(c), c.pop("optimizer"), c.pop("rng")), "holds no optimizer or rng state"),
    (lambda c: (_unfinished(c), next(iter(c["optimizer"]["state"].values()))["exp_avg"].view(-1).__setitem__(
        0, float("nan"))), "exp_avg holds NaN (the file is damaged)"),
    (lambda c: (_unfinished(c), c["optimizer"]["param_groups"][0]["params"].pop()),
     "its optimiser or RNG state does not fit this run (ValueError"),
    (lambda c: (_unfinished(c), c["rng"].__setitem__("python", torch.zeros(3, dtype=torch.int64))),
     "its optimiser or RNG state does not fit this run"),
])
def test_damaged_resume_state_is_one_line_naming_the_file(damage, needle, run, tiny, cfg, tmp_path, capsys):
    out = tmp_path / "resume"
    shutil.copytree(run, out)
    ck = _edited(run, tmp_path, "resume", damage)
    assert ck == out / "checkpoint.pt"
    assert cli.main(_train(tiny, out, cfg)) == 1
    line = _err(capsys)
    assert line.startswith(f"adapgrasp train: {ck}") and needle in line, line
    assert "KeyError" not in line and "lower the lr" not in line


def test_a_snapshot_copied_to_checkpoint_pt_is_named_as_such(tiny, cfg, tmp_path, capsys):
    out = tmp_path / "snap"
    assert cli.main(_train(tiny, out, cfg)[:-2] + ["--epochs", "5"]) == 0
    shutil.copy(out / "checkpoint_epoch01.pt", out / "checkpoint.pt")   # the natural move (issue 27)
    (out / "log.jsonl").unlink()   # else the log guard (items 1-6) refuses first: the log is not this history
    capsys.readouterr()
    assert cli.main(_train(tiny, out, cfg)[:-2] + ["--epochs", "5"]) == 1
    line = _err(capsys)
    assert f"{out / 'checkpoint.pt'} holds no optimizer or rng state" in line and "checkpoint_epochNN.pt" in line


def test_another_model_is_named_first_among_the_differences(run, tiny, tmp_path, capsys):
    assert cli.main(["train", "--model", "adapgrasp", "--data", str(tiny), "--out", str(run), "--epochs", "1"]) == 1
    line = _err(capsys)
    assert "(model: 'ggcnn' != 'adapgrasp';" in line, line


# ---- 13, 15, --epochs, --trials -----------------------------------------------------------------

@pytest.mark.parametrize("argv", [["notebooks", "--only"], ["prepare", "--train", "--only"]])
def test_only_without_names_is_an_error(argv, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(argv)
    assert e.value.code == 2
    assert "argument --only: expected at least one argument" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["checkpoint_epoch01.pt", "log.jsonl", "checkpoint.pt"])
def test_a_folder_named_like_a_run_file_fails_before_the_first_epoch(name, tiny, cfg, tmp_path, capsys):
    out = tmp_path / "r"
    (out / name).mkdir(parents=True)
    t0 = time.monotonic()
    assert cli.main(_train(tiny, out, cfg)) == 1
    assert _err(capsys) == (f"adapgrasp train: {out / name} is a folder, and train writes a file of that name "
                            f"there; move it away or choose another --out")
    assert sorted(p.name for p in out.iterdir()) == [name]   # nothing trained, nothing written
    assert time.monotonic() - t0 < 30


def test_epochs_and_trials_are_bounded_through_an_estimate_of_time(tiny, cfg, tmp_path, capsys):
    assert cli.main(_train(tiny, tmp_path / "r", cfg)[:-2] + ["--epochs", str(10 ** 12)]) == 2
    line = _err(capsys)
    assert f"--epochs {10 ** 12}: {10 ** 12} epochs of 3 train image(s) would take at least 47.5 years" in line
    assert "the cap is 30 days" in line
    assert not (tmp_path / "r").exists()
    assert cli.main(["sim", "table4", "--model", "oracle", "--profile", "smoke", "--trials", str(10 ** 12),
                     "--workers", "1"]) == 2
    line = _err(capsys)
    assert f"--trials {10 ** 12} would take at least 317 years" in line and "the cap is 30 days" in line


# ---- 7. a rank alone --------------------------------------------------------------------------------

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rank0(tiny, cfg, out, timeout_s) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": SRC, "OMP_NUM_THREADS": "1", "WORLD_SIZE": "2", "RANK": "0",
           "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(_free_port()), "ADAPGRASP_DIST_TIMEOUT_S": str(timeout_s)}
    return subprocess.Popen([sys.executable, "-m", "adapgrasp_lite.cli", *_train(tiny, out, cfg)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, preexec_fn=sigint_default)


def test_a_rank_alone_gives_up_after_the_timeout_with_one_line(tiny, cfg, tmp_path):
    t0 = time.monotonic()
    p = _rank0(tiny, cfg, tmp_path / "r", 3)
    _, err = p.communicate(timeout=120)
    err = err.decode(errors="replace").strip()
    assert p.returncode == 1, err
    assert "Traceback" not in err
    assert err.splitlines()[-1].startswith("adapgrasp train: the 2 processes of WORLD_SIZE=2 did not all join at "
                                           "127.0.0.1:"), err
    assert "within 3 s" in err and "ADAPGRASP_DIST_TIMEOUT_S sets the wait" in err
    assert time.monotonic() - t0 < 90


@pytest.mark.parametrize("sig, rc", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_ends_the_rendezvous_wait(sig, rc, tiny, cfg, tmp_path):
    out = tmp_path / "r"
    p = _rank0(tiny, cfg, out, 600)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and not (out / train.LOCK_NAME).exists():   # the lock: checks done
        time.sleep(0.1)
    time.sleep(3)                                                                 # now in the rendezvous
    t0 = time.monotonic()
    p.send_signal(sig)
    _, err = p.communicate(timeout=30)
    err = err.decode(errors="replace").strip()
    assert p.returncode == rc, err
    assert time.monotonic() - t0 < 15
    assert "Traceback" not in err and err.splitlines()[-1].startswith("adapgrasp train: "), err


# ---- 16. the notebooks' kernel ----------------------------------------------------------------------

def test_the_kernel_runs_over_ipc_and_is_stopped_at_once():
    opts = notebooks.kernel_options()
    assert opts["shutdown_kernel"] == "immediate"
    km = opts["kernel_manager_class"](kernel_name=notebooks.KERNEL)
    try:
        assert km.transport == "ipc"
        assert Path(km.ip).parent.is_dir() and oct(Path(km.ip).parent.stat().st_mode & 0o777) == "0o700"
    finally:
        shutil.rmtree(Path(km.ip).parent, ignore_errors=True)


def _nb_proc(out: Path, tmp: Path) -> subprocess.Popen:
    """`notebooks --only 03` into `out`, with its temporary folder (the kernel's sockets) `tmp`."""
    env = {**os.environ, "PYTHONPATH": SRC, "TMPDIR": str(tmp)}
    return subprocess.Popen([sys.executable, "-m", "adapgrasp_lite.cli", "notebooks", "--profile", "smoke",
                             "--out", str(out), "--only", "03"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=env, start_new_session=True,
                            preexec_fn=sigint_default)


STOPPED = {signal.SIGTERM: (143, "terminated (SIGTERM)"), signal.SIGINT: (130, "interrupted")}


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("jupyter") is None and not (Path(sys.prefix) / "share/jupyter/kernels").is_dir(),
                    reason="needs the python3 kernel")
def test_stopping_notebooks_ends_with_the_tools_line_and_sigkill_leftovers_go(tmp_path):
    out, tmp = tmp_path / "nb", tmp_path / "tmp"
    tmp.mkdir()
    # the signal lands as the chapter starts, and 3 s and 6 s into it (Ctrl-C): papermill being imported,
    # the kernel starting or a cell running, as the machine's speed has it
    for sig, wait in ((signal.SIGTERM, 0.0), (signal.SIGTERM, 3.0), (signal.SIGINT, 6.0)):
        p = _nb_proc(out, tmp)
        assert p.stdout.readline().startswith(b"[1/1] 03_dataset")   # the chapter is starting
        time.sleep(wait)
        p.send_signal(sig)
        _, err = p.communicate(timeout=60)
        rc, what = STOPPED[sig]
        # exactly the tool's line: no "Kernel died", no DeadKernelError, no ZMQError, no kernel warning
        assert (p.returncode, err.decode(errors="replace")) == (
            rc, f"adapgrasp notebooks: {what}; nothing half-written is left: run it again to go on\n"), (sig, wait)
        assert sorted(f.name for f in out.iterdir()) == ["timings.json"]   # no copy, no temporary, no lock
        assert not list(tmp.iterdir())                                     # the kernel's sockets went too
    p = _nb_proc(out, tmp)
    assert p.stdout.readline().startswith(b"[1/1] 03_dataset")
    deadline = time.monotonic() + 120
    while not list(tmp.glob(f"{notebooks.KERNEL_DIR_PREFIX}{p.pid}-*/kernel.json")) and time.monotonic() < deadline:
        time.sleep(0.2)                # until its kernel is starting
    time.sleep(2)
    p.kill()                           # SIGKILL: the copy under way stays as a hidden temporary
    p.communicate(timeout=60)
    left = [f.name for f in out.iterdir() if f.name.startswith(".adapgrasp-tmp.")]
    assert left, "expected the temporary of the copy under way"
    assert [d.name.split("-")[2] for d in tmp.iterdir()] == [str(p.pid)]   # and its kernel's socket folder
    left_by = p.pid
    p = _nb_proc(out, tmp)               # the rerun removes both before its first chapter starts
    assert p.stdout.readline().startswith(b"[1/1] 03_dataset")
    assert not [n for n in left if (out / n).exists()]
    assert not [d for d in tmp.iterdir() if d.name.startswith(f"{notebooks.KERNEL_DIR_PREFIX}{left_by}-")]
    p.send_signal(signal.SIGTERM)        # (the whole chapter runs in tests/test_notebooks.py)
    _, err = p.communicate(timeout=60)
    assert (p.returncode, err.decode(errors="replace")) == (143, "adapgrasp notebooks: terminated (SIGTERM); "
                                                                 "nothing half-written is left: run it again to go on\n")
    assert sorted(f.name for f in out.iterdir()) == ["timings.json"] and not list(tmp.iterdir())


def test_only_dead_runs_kernel_folders_are_removed(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    gone = tmp_path / f"{notebooks.KERNEL_DIR_PREFIX}{int(dead.stdout)}-ab_c1"
    live = tmp_path / f"{notebooks.KERNEL_DIR_PREFIX}{os.getpid()}-xyz"
    other = tmp_path / "adapgrasp-kernel-old"             # no pid in the name: not provably ours
    target = tmp_path / "elsewhere"
    for d in (gone, live, other, target):
        d.mkdir()
    (gone / "k-1").write_text("")
    (target / "keep").write_text("")
    link = tmp_path / f"{notebooks.KERNEL_DIR_PREFIX}{int(dead.stdout)}-link"
    link.symlink_to(target)
    assert notebooks.remove_stale_kernel_dirs(tmp_path) == [gone]
    assert sorted(d.name for d in tmp_path.iterdir()) == sorted(d.name for d in (live, other, target, link))
    assert (target / "keep").exists()


# ---- a full stdout names standard output -------------------------------------------------------

@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_stdout_is_named(run, tiny):
    env = {**os.environ, "PYTHONPATH": SRC}
    for argv in (["predict", str(run / "checkpoint.pt"), str(tiny / "test_img" / "0000.png")],
                 ["data", "check", str(tiny)]):
        with open("/dev/full", "w") as full:
            r = subprocess.run([sys.executable, "-m", "adapgrasp_lite.cli", *argv], stdout=full,
                               stderr=subprocess.PIPE, text=True, env=env)
        assert r.returncode == 1, r.stderr
        assert r.stderr.strip().splitlines() == [f"adapgrasp {' '.join(argv[:2]) if argv[0] == 'data' else argv[0]}: "
                                                 f"No space left on device (standard output)"], r.stderr


def test_a_full_disk_names_the_file(tmp_path, monkeypatch):
    def full(self, *a, **k):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(Path, "write_text", full)
    with pytest.raises(OSError) as e:
        fileio.write_text(tmp_path / "log.jsonl", "x")
    assert (e.value.errno, e.value.filename) == (28, str(tmp_path / "log.jsonl"))
    assert not list(tmp_path.iterdir())            # the temporary went too


@pytest.mark.parametrize("value, needle", [
    ({"filters": "abc"}, "the field 'filters' must be a list of 6 positive numbers, got abc"),
    ({"filters": [0, 0, 0, 0, 0, 0]}, "the field 'filters' must be a list of 6 positive numbers, got [0, 0, 0, 0, 0, 0]"),
    ({"filters": [4, 4]}, "the field 'filters' must be a list of 6 positive numbers, got [4, 4]"),
    ({"lr": "fast"}, "the field 'lr' must be a positive number, got fast"),
    ({"batch_size": 0}, "the field 'batch_size' must be a positive integer, got 0"),
    ({"weight_decay": -1}, "the field 'weight_decay' must be a non-negative number, got -1"),
    ({"max_width": 0}, "the field 'max_width' must be a positive number, got 0"),
])
def test_config_values_of_the_wrong_kind_name_the_field(value, needle, tiny, tmp_path, capsys):
    conf = tmp_path / "v.json"
    conf.write_text(json.dumps(value))
    assert cli.main(_train(tiny, tmp_path / "r", conf)) == 1
    assert _err(capsys) == f"adapgrasp train: config file {conf}: {needle}"
    assert not (tmp_path / "r").exists()


def test_the_shipped_configs_pass_the_value_check():
    from adapgrasp_lite.models import registry

    for name in ("cpu", "paper"):
        registry.checked_config("adapgrasp", ModelConfig.preset(name).to_dict())
    for name in baselines.NAMES:
        registry.checked_config(name, baselines.default_config(name))
    for f in sorted((Path(__file__).resolve().parents[1] / "configs").glob("*.json")):
        registry.resolve_config("adapgrasp", str(f))
