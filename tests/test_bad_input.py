"""Issue 12: bad input, bad paths and interrupted work give one clear line before the work.

Each case builds its input in a tmp folder. The commands run through `cli.main` in-process
where a crash cannot kill the test, and in child processes (`cli_runner`) where it could: a
file name that is not UTF-8 (OpenCV crashed on it), a FIFO (reading it blocked forever) and the
random corruptions of the last test.
"""
from __future__ import annotations

import json
import os
import random
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

import cli_runner
import tiny_detector
from adapgrasp_lite.models import checkpoint
from adapgrasp_lite import cli
from adapgrasp_lite.data import datasets
from adapgrasp_lite.data import formats
from adapgrasp_lite.util import errors, fileio
from adapgrasp_lite.experiments import adapgrasp_sim as experiments
from adapgrasp_lite.training import train
from adapgrasp_lite.data.synth import generator

# GG-CNN-M at the tiny dataset's own size: a real `adapgrasp train` model that trains in a second
GGCNN_TINY = {"input_size": [48, 64], "filters": [4, 4, 4, 4, 4, 4], "batch_size": 4}


def _last_err(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err, err
    last = err.splitlines()[-1]
    assert last.startswith("adapgrasp "), err
    return last


@pytest.fixture
def tiny(tmp_path):
    return tiny_detector.write_dataset(tmp_path / "data", counts={"train": 3, "val": 1, "test": 2})


@pytest.fixture
def cfg(tmp_path):
    p = tmp_path / "ggcnn_tiny.json"
    p.write_text(json.dumps({**__import__("adapgrasp_lite.models.baselines", fromlist=["x"]).default_config("ggcnn"),
                             **GGCNN_TINY}))
    return p


def _train(data, out, cfg, *extra):
    return ["train", "--model", "ggcnn", "--config", str(cfg), "--data", str(data), "--out", str(out),
            "--epochs", "1", *map(str, extra)]


@pytest.fixture
def run(tiny, cfg, tmp_path):
    """A finished one-epoch GG-CNN-M run on the tiny dataset."""
    assert cli.main(_train(tiny, tmp_path / "run", cfg)) == 0
    return tmp_path / "run"


# ---- 1. crashes: names that are not UTF-8, FIFOs ---------------------------------------------

@pytest.mark.slow  # over 5 s on 2 cores
def test_non_utf8_names_and_fifos_are_clean_lines_not_crashes_or_hangs(tiny, run, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(tiny, bad)
    img = tiny / "test_img" / "0000.png"
    weird = os.fsdecode(os.fsencode(str(bad / "train_img")) + b"/\xff\xfe.png")
    shutil.copy(img, weird)
    fifo_dir = tmp_path / "fifo"
    shutil.copytree(tiny, fifo_dir)
    os.unlink(fifo_dir / "test_img" / "0001.png")
    os.mkfifo(fifo_dir / "test_img" / "0001.png")
    os.unlink(fifo_dir / "train_label" / "0001.json")
    os.mkfifo(fifo_dir / "train_label" / "0001.json")
    fifo_img = tmp_path / "pipe.png"
    os.mkfifo(fifo_img)
    ck = run / "checkpoint.pt"
    cases = [["data", "check", bad], ["train", "--model", "ggcnn", "--data", bad, "--out", tmp_path / "r2",
                                      "--epochs", "1"],
             ["evaluate", ck, "--data", bad, "--out", tmp_path / "m.json"],
             ["predict", ck, weird],
             ["data", "check", fifo_dir], ["predict", ck, fifo_img],
             ["evaluate", ck, "--data", fifo_dir, "--out", tmp_path / "m2.json"]]
    res = cli_runner.run([{"argv": [str(a) for a in c], "timeout": 20} for c in cases])
    for r in res:
        cli_runner.assert_clean(r)
    check_bad, _, _, predict_weird, check_fifo, predict_fifo, eval_fifo = res
    assert check_bad["rc"] == 1 and "no label" in check_bad["stdout"]          # the odd image is reported
    assert predict_weird["rc"] == 0                                             # and readable by its name
    assert check_fifo["rc"] == 1 and "FIFO" in check_fifo["stdout"]
    assert predict_fifo["rc"] == 1 and "FIFO" in predict_fifo["stderr"]
    assert eval_fifo["rc"] == 1 and "not a regular file" in eval_fifo["stderr"]


@pytest.mark.slow  # over 5 s on 2 cores
def test_predict_takes_a_non_utf8_image_path_from_the_real_command_line(run, tiny, tmp_path):
    weird = os.fsencode(str(tmp_path)) + b"/\xff.png"
    shutil.copy(tiny / "test_img" / "0000.png", weird)
    r = subprocess.run([sys.executable, "-m", "adapgrasp_lite.cli", "predict", str(run / "checkpoint.pt"), weird],
                       capture_output=True, timeout=60)
    assert r.returncode == 0, r.stderr.decode(errors="replace")[-2000:]
    assert b"grasps with score" in r.stderr and b"\\udcff" in r.stdout  # the name printed, escaped


# ---- 2. run folders: other settings, --force, the lock ---------------------------------------

def test_train_into_a_run_of_other_settings_is_an_error_and_force_clears_it(tiny, cfg, tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(_train(tiny, out, cfg)[:-2] + ["--epochs", "5"]) == 0
    snaps = sorted(p.name for p in out.glob("checkpoint_epoch*.pt"))
    before = (out / "checkpoint.pt").read_bytes()
    capsys.readouterr()
    assert cli.main(_train(tiny, out, cfg, "--seed", "1")) == 1
    line = _last_err(capsys)
    assert "finished run with other settings" in line and "epochs: 5 != 1" in line and "--force" in line
    assert (out / "checkpoint.pt").read_bytes() == before            # nothing lost
    assert cli.main(_train(tiny, out, cfg, "--seed", "1", "--force")) == 0
    assert sorted(p.name for p in out.glob("checkpoint_epoch*.pt")) == ["checkpoint_epoch01.pt"]
    assert snaps == [f"checkpoint_epoch0{i}.pt" for i in range(1, 6)]
    assert len(train.read_log(out)) == 1 and checkpoint.load_checkpoint(out / "checkpoint.pt")["settings"]["seed"] == 1
    assert cli.main(_train(tiny, out, cfg, "--resume", "--force")) == 2


def test_a_second_writer_of_a_run_folder_is_refused(tiny, cfg, tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    with fileio.folder_lock(out / train.LOCK_NAME, wait=False):
        assert cli.main(_train(tiny, out, cfg)) == 1
        assert "being written by another training" in _last_err(capsys)
        assert not (out / "checkpoint.pt").exists()
    assert not (out / train.LOCK_NAME).exists()
    assert cli.main(_train(tiny, out, cfg)) == 0 and not (out / train.LOCK_NAME).exists()


# ---- 3. output locations checked before the work ----------------------------------------------

def test_output_locations_are_checked_before_any_work(run, tiny, cfg, tmp_path, capsys, monkeypatch):
    from adapgrasp_lite.training import evaluate as ev

    afile = tmp_path / "afile"
    afile.write_text("x")
    long = tmp_path / ("n" * 300 + ".json")
    # nothing expensive may start: training and evaluation raise if they are reached
    monkeypatch.setattr(train, "_train", lambda *a, **k: pytest.fail("training started"))
    monkeypatch.setattr(ev, "evaluate", lambda *a, **k: pytest.fail("evaluation started"))
    ck, img = run / "checkpoint.pt", tiny / "test_img" / "0000.png"
    cases = [
        (_train(tiny, afile / "run", cfg), 1, "a path component is a file"),
        (_train(tiny, tmp_path / ("r" * 300), cfg), 1, "longer than 255 bytes"),
        (["evaluate", ck, "--data", tiny, "--out", afile / "m.json"], 1, "a path component is a file"),
        (["evaluate", ck, "--data", tiny, "--out", long], 1, "longer than 255 bytes"),
        (["evaluate", ck, "--data", tiny, "--out", tmp_path], 1, "is a folder"),
        (["predict", ck, img, "--draw", tmp_path / "out.xyz"], 2, "extension '.xyz'"),
        (["predict", ck, img, "--out", afile / "g.json"], 1, "a path component is a file"),
        (["data", "stats", tiny, "--plot", tmp_path], 2, "--plot needs a file name"),
        (["data", "stats", tiny, "--plot", afile / "p.png"], 1, "a path component is a file"),
        (["data", "generate", "--out", afile, "--images", "2"], 1, "exists and is not a folder"),
        (["data", "generate", "--out", tmp_path / ("g" * 300), "--images", "2"], 1, "longer than 255 bytes"),
    ]
    for argv, rc, needle in cases:
        assert cli.main([str(a) for a in argv]) == rc, argv
        assert needle in _last_err(capsys), argv


def test_a_full_disk_is_one_line(tiny, cfg, tmp_path, capsys, monkeypatch):
    def full(*a, **k):
        raise RuntimeError("[enforce fail at inline_container.cc:626] . unexpected pos 128 vs 64\n"
                           "basic_ios::clear: iostream error")

    monkeypatch.setattr(torch, "save", full)
    assert cli.main(_train(tiny, tmp_path / "run", cfg)) == 1
    line = _last_err(capsys)
    assert "cannot write the checkpoint" in line and "disk full?" in line and "checkpoint" in line

    # any OSError a command lets escape (here ENOSPC) is one line naming the file
    def nospace(args):
        raise OSError(28, "No space left on device", "/x/y.json")

    monkeypatch.setattr(cli, "_call", lambda target: nospace)
    assert cli.main(["data", "check", str(tiny)]) == 1
    assert _last_err(capsys) == "adapgrasp data check: No space left on device (/x/y.json)"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_out_is_refused_before_training(tiny, cfg, tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert cli.main(_train(tiny, ro / "run", cfg)) == 1
        assert "cannot write there" in _last_err(capsys)
    finally:
        ro.chmod(0o755)


# ---- 4. integrity --------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def gen(tmp_path_factory):
    root = tmp_path_factory.mktemp("gen") / "ds"
    generator.generate(root, images=3, seed=5, workers=1, progress=False)
    return root


def _tree(root: Path) -> dict:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_incomplete_dataset_is_reported_and_refused(gen, tmp_path, run, cfg, capsys):
    ds = tmp_path / "ds"
    shutil.copytree(gen, ds)
    meta = json.loads((ds / "dataset.json").read_text())
    fileio.write_json(ds / "dataset.json", {"settings": meta["settings"], "complete": False, "regenerating": False})
    want = f"adapgrasp data generate --out {ds} --images 3 --seed 5"
    assert cli.main(["data", "check", str(ds)]) == 1
    out = capsys.readouterr()
    assert "incomplete dataset" in out.out and want in out.out
    assert cli.main(_train(ds, tmp_path / "r", cfg)) == 1
    line = _last_err(capsys)
    assert "dataset.json" in line and "incomplete" in line and want in line
    assert cli.main(["evaluate", str(run / "checkpoint.pt"), "--data", str(ds), "--split", "train"]) == 1
    assert want in _last_err(capsys)
    (ds / "dataset.json").write_text("{not json")
    assert cli.main(_train(ds, tmp_path / "r", cfg)) == 1
    assert f"{ds / 'dataset.json'}: not valid JSON" in _last_err(capsys)


def test_generate_repairs_exactly_the_missing_and_damaged_files(gen, tmp_path, capsys):
    ds = tmp_path / "ds"
    shutil.copytree(gen, ds)
    want = _tree(ds)
    assert "files" in json.loads((ds / "dataset.json").read_text())
    (ds / "train_img" / "0001.png").unlink()
    zeroed = ds / "train_depth" / "0002.npy"
    zeroed.write_bytes(bytes(zeroed.stat().st_size))           # same size, other bytes
    assert cli.main(["data", "check", str(ds)]) == 1
    out = capsys.readouterr().out
    assert "0001.png: missing" in out and "0002.npy: content differs" in out and "adapgrasp data generate" in out
    mtime = (ds / "train_img" / "0000.png").stat().st_mtime_ns
    assert cli.main(["data", "generate", "--out", str(ds), "--images", "3", "--seed", "5", "--workers", "1"]) == 0
    assert _tree(ds) == want                                     # byte-identical again
    assert (ds / "train_img" / "0000.png").stat().st_mtime_ns == mtime   # the intact image was not redone
    assert cli.main(["data", "check", str(ds)]) == 0


def _flip_weight_byte(path: Path) -> None:
    """Flip one byte inside the largest tensor record of a torch.save zip (the archive stays readable)."""
    with zipfile.ZipFile(path) as z:
        info = max((i for i in z.infolist() if "/data/" in i.filename), key=lambda i: i.file_size)
    raw = bytearray(path.read_bytes())
    name_len, extra_len = int.from_bytes(raw[info.header_offset + 26:info.header_offset + 28], "little"), \
        int.from_bytes(raw[info.header_offset + 28:info.header_offset + 30], "little")
    at = info.header_offset + 30 + name_len + extra_len + info.file_size // 2
    raw[at] ^= 0x40
    path.write_bytes(bytes(raw))


def test_flipped_weight_bytes_are_a_named_error(run, tmp_path, capsys):
    ck = tmp_path / "ck.pt"
    shutil.copy(run / "checkpoint.pt", ck)
    assert checkpoint.DIGEST_KEY in checkpoint.load_checkpoint(ck)
    _flip_weight_byte(ck)
    with pytest.raises(checkpoint.CheckpointError, match="SHA-256"):
        checkpoint.load_checkpoint(ck)
    assert cli.main(["predict", str(ck), str(tmp_path / "data" / "test_img" / "0000.png")]) == 1
    assert "do not match their recorded SHA-256" in _last_err(capsys)


def test_shipped_checkpoints_are_covered_by_the_digest_in_run_json(tmp_path):
    from conftest import ROOT

    src = ROOT / "runs" / "book" / "ggcnn"
    run = tmp_path / "ggcnn"
    run.mkdir()
    for f in ("checkpoint.pt", "run.json"):
        shutil.copy(src / f, run / f)
    ck = torch.load(run / "checkpoint.pt", weights_only=True)
    assert checkpoint.DIGEST_KEY not in ck                                # committed before checkpoints held one
    assert checkpoint.recorded_digest(run / "checkpoint.pt") == checkpoint.weights_sha256(ck["model"])
    checkpoint.load_checkpoint(run / "checkpoint.pt")
    _flip_weight_byte(run / "checkpoint.pt")
    with pytest.raises(checkpoint.CheckpointError, match="SHA-256"):
        checkpoint.load_checkpoint(run / "checkpoint.pt")


def test_nan_weights_are_an_error_not_zero_grasps(run, tiny, tmp_path, capsys):
    ck = checkpoint.load_checkpoint(run / "checkpoint.pt")
    ck["model"] = {k: (torch.full_like(v, float("nan")) if v.is_floating_point() else v) for k, v in ck["model"].items()}
    checkpoint.save_checkpoint(tmp_path / "nan.pt", ck)
    assert cli.main(["predict", str(tmp_path / "nan.pt"), str(tiny / "test_img" / "0000.png")]) == 1
    assert "holds NaN" in _last_err(capsys)
    from adapgrasp_lite.training import evaluate as ev

    with pytest.raises(ev.NonFiniteOutput, match="non-finite scores"):
        ev.check_finite({"scores": np.array([0.5, np.nan]), "grasps": np.zeros((2, 7))}, "image 3")


def test_huge_numbers_and_deep_nesting_in_a_label_are_clean_problems(tiny, capsys):
    lab = tiny / "train_label"
    (lab / "0000.json").write_text('{"0": [[1' + "0" * 400 + ', 10, 14, 9, 6, 90, 1]]}')
    (lab / "0001.json").write_text('{"0": ' + "[" * 100000 + "]" * 100000 + "}")
    (lab / "0002.json").write_text('{"0": [[2' + "0" * 5000 + ', 10, 14, 9, 6, 90, 1]]}')
    assert cli.main(["data", "check", str(tiny)]) == 1
    out = capsys.readouterr().out
    assert "0000.json: 0[0]: x is too large" in out
    assert "0001.json: not valid JSON here: nested too deeply" in out
    assert "0002.json: not valid JSON here" in out
    with pytest.raises(formats.DatasetError, match="too large"):
        formats.load_adapgrasp_label(lab / "0000.json")


# ---- 5. the small ones -------------------------------------------------------------------------

def test_generate_lock_lives_inside_out_and_out_dot_works(tmp_path, capsys, monkeypatch):
    d = tmp_path / "here"
    d.mkdir()
    monkeypatch.chdir(d)
    assert cli.main(["data", "generate", "--out", ".", "--images", "1", "--workers", "1"]) == 0
    assert not list(tmp_path.glob(".*lock")) and not (d / generator.LOCK_NAME).exists()
    assert (d / "dataset.json").exists()


def test_generate_usage_errors_name_the_flag_and_write_nothing(tmp_path, capsys):
    for flag, value in (("--seed", "-1"), ("--images", "0"), ("--workers", "0")):
        out = tmp_path / f"o{flag}"
        assert cli.main(["data", "generate", "--out", str(out), "--images", "2", flag, value]) == 2
        assert f"{flag} must be" in _last_err(capsys) and not out.exists()


def test_stats_shares_the_validation_of_check(tiny, capsys):
    (tiny / "val_label" / "0000.json").write_text('{"0": [[NaN, 1, 14, 9, 6, 90, 1]], "99": []}')
    assert cli.main(["data", "stats", str(tiny)]) == 1
    line = _last_err(capsys)
    assert "0000.json" in line and "more problem(s)" in line


def test_small_flag_checks(run, tiny, tmp_path, capsys):
    img = tiny / "test_img" / "0000.png"
    assert cli.main(["predict", str(run / "checkpoint.pt"), str(img), "--threshold", "nan"]) == 2
    assert "--threshold must be a number in [0, 1]" in _last_err(capsys)
    assert cli.main(["train", "--model", "ggcnn", "--config", "bogus", "--data", str(tiny), "--out",
                     str(tmp_path / "r")]) == 1
    assert "unknown preset 'bogus' for ggcnn (field --config)" in _last_err(capsys)
    assert cli.main(["sim", "safety-table1", "--model", "oracle"]) == 2
    assert "annotation control exists for table4" in _last_err(capsys)


def test_sim_results_are_named_by_experiment_and_model(tmp_path):
    a, b = tmp_path / "a" / "checkpoint.pt", tmp_path / "b" / "checkpoint.pt"
    assert experiments.model_suffix(None) == "" and experiments.model_suffix("oracle") == "-oracle"
    sa, sb = experiments.model_suffix(a), experiments.model_suffix(b)
    assert sa.startswith("-a-checkpoint-") and sb.startswith("-b-checkpoint-") and sa != sb
    assert experiments.model_suffix(a) == sa


def test_errors_fail_is_one_line(capsys):
    assert errors.fail("x", "two\nlines  here", 2) == 2
    assert capsys.readouterr().err == "adapgrasp x: two; lines here\n"


# ---- the property test: random corruptions of a label file and an image ----------------------

def _corruptions(label: bytes, image: bytes, rng: random.Random):
    """(name, file kind, new bytes): truncation, byte flips, type swaps, huge numbers, nesting."""
    obj = json.loads(label)
    key = next(iter(obj))
    swaps = [obj[key][0][:3] + ["x"] + obj[key][0][4:], {"a": 1}, None, True, [[]], "0"]
    out = [("label truncated", "label", label[:rng.randrange(1, len(label))]),
           ("label byte flips", "label", bytes(b ^ (1 << rng.randrange(8)) if rng.random() < 0.05 else b
                                               for b in label)),
           ("label type swap", "label", json.dumps({key: [rng.choice(swaps)]}).encode()),
           ("label top-level swap", "label", json.dumps([obj]).encode()),
           ("label huge number", "label", json.dumps({key: [[10 ** 400] + obj[key][0][1:]]}).encode()),
           ("label nesting", "label", (b'{"0": ' + b"[" * 50000 + b"]" * 50000 + b"}")),
           ("image truncated", "image", image[:rng.randrange(1, len(image))]),
           ("image byte flips", "image", bytes(b ^ 0xFF if rng.random() < 0.02 else b for b in image)),
           ("image empty", "image", b""),
           ("image is json", "image", label)]
    return out


@pytest.mark.slow  # over 5 s on 2 cores
def test_random_corruptions_give_one_line_or_success(tiny, run, cfg, tmp_path):
    rng = random.Random(12)
    label_path, image_path = "test_label/0000.json", "test_img/0000.png"
    cases, names = [], []
    for i, (name, kind, data) in enumerate(_corruptions((tiny / label_path).read_bytes(),
                                                        (tiny / image_path).read_bytes(), rng)):
        ds = tmp_path / f"c{i}"
        shutil.copytree(tiny, ds)
        for split in ("train", "test"):   # the same damage where train and evaluate read it
            (ds / (label_path if kind == "label" else image_path).replace("test_", f"{split}_")).write_bytes(data)
        for argv in (["data", "check", ds], _train(ds, tmp_path / f"r{i}", cfg),
                     ["evaluate", run / "checkpoint.pt", "--data", ds, "--out", tmp_path / f"m{i}.json"]):
            cases.append({"argv": [str(a) for a in argv], "timeout": 30})
            names.append(name)
    # two at a time: each case reads only its own copy c<i> (and the fixture's run) and writes r<i> / m<i>
    for name, res in zip(names, cli_runner.run(cases, jobs=2)):
        try:
            cli_runner.assert_clean(res)
        except AssertionError as e:
            raise AssertionError(f"{name}: {e}") from None
