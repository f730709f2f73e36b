"""Training loop, checkpoints, evaluation and prediction commands (`adapgrasp_lite.training.train`, `.evaluate`).

Most tests train `tiny_detector.TinyDetector` (the detector contract in a few thousand weights)
on a tiny dataset written in the official layout, so they run in seconds; the last ones train
the real AdapGraspNet for a few steps.
"""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import tiny_detector
from adapgrasp_lite.models import checkpoint, registry, schedule
from adapgrasp_lite import cli
from adapgrasp_lite.training import evaluate, train


@pytest.fixture
def tiny(monkeypatch, tmp_path):
    """Registers the tiny detector as model "tiny" and returns a tiny dataset folder."""
    monkeypatch.setitem(registry.DETECTORS, "tiny", tiny_detector.build)
    return tiny_detector.write_dataset(tmp_path / "data")


def _weights(path):
    return checkpoint.load_checkpoint(path)["model"]


def _assert_same_state(a: dict, b: dict):
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


# --- schedule ---------------------------------------------------------------------------------

def test_schedule_drops_lr_after_forty_percent():
    s = schedule.Schedule()
    # the paper: 1e-4 before epoch 20 of 50, 1e-5 after (epochs here 0-based)
    assert s.drop_epoch(50) == 20
    assert s.lr_factor(19, 50) == 1.0 and s.lr_factor(20, 50) == pytest.approx(0.1)
    assert s.drop_epoch(12) == 5 and s.drop_epoch(1) == 1
    assert schedule.SCHEDULES["paper"].lr == 1e-4 and schedule.SCHEDULES["paper"].lr_backbone == 1e-5
    assert schedule.SCHEDULES["paper"].batch_size == 16 and schedule.SCHEDULES["paper"].clip == 0.1


def test_snapshot_epochs_are_the_table3_fractions():
    assert train.snapshot_epochs(50) == [10, 20, 30, 40, 50]
    assert train.snapshot_epochs(12) == [2, 5, 7, 10, 12]
    assert train.snapshot_epochs(1) == [1]


def test_baseline_schedule_reads_its_config():
    s = schedule.schedule_for("ggcnn", "cpu", {"lr": 3e-3, "batch_size": 4, "input_size": [8, 8]})
    assert (s.lr, s.lr_backbone, s.batch_size) == (3e-3, 3e-3, 4)


# --- flips and target edits -------------------------------------------------------------------

def test_training_flips_mirror_images_and_grasps_per_epoch(tiny):
    from adapgrasp_lite.data import datasets

    plain = datasets.AdapGraspDataset(tiny, "train", input_size=(32, 48))
    ds = train.TrainTargets(train._dataset(tiny, "train", (32, 48), hflip=True, seed=0))
    flips = []
    for epoch in (0, 1, 0):
        ds.set_epoch(epoch)
        flips.append([ds.base.flipped(i) for i in range(len(ds))])
    assert flips[0] == flips[2] and flips[0] != flips[1]     # drawn per epoch, from the epoch only
    ds.set_epoch(0)
    i = flips[0].index(True)
    img, t = ds[i]
    img0, t0 = plain[i]
    assert torch.allclose(img, img0.flip(-1), atol=1 / 255 + 1e-6)
    g, g0 = t["grasps"].numpy(), t0["grasps"].numpy()
    np.testing.assert_allclose(g[:, 0], 64 - g0[:, 0], rtol=1e-6)      # x -> W0 - x (W0 = 64)
    np.testing.assert_allclose(np.abs(g[:, 4]), np.abs(g0[:, 4]), rtol=1e-6)
    np.testing.assert_allclose(g[:, [1, 2, 3, 5, 6]], g0[:, [1, 2, 3, 5, 6]], rtol=1e-6)


def test_without_fgw_gaw_targets_get_fgw_w_and_uniform_gaw(tiny):
    ds = train.TrainTargets(train._dataset(tiny, "train", (32, 48)), fgw_gaw=False)
    g = ds[0][1]["grasps"].numpy()
    assert len(g) and np.array_equal(g[:, 5], g[:, 2]) and np.all(g[:, 6] == 0.5)
    orig = train._dataset(tiny, "train", (32, 48))[0][1]["grasps"].numpy()
    assert not np.array_equal(orig[:, 5], orig[:, 2])          # the fixture's FGW differs from w


# --- the loop ---------------------------------------------------------------------------------

def test_resume_after_kill_equals_uninterrupted_run(tiny, tmp_path, monkeypatch):
    straight = train.train("tiny", tiny, tmp_path / "a", epochs=2, seed=0, progress=False)

    # simulated kill: the process dies right after epoch 1's checkpoint is on disk
    real_write = train.fileio.write_text

    def die(*a, **k):
        raise KeyboardInterrupt("killed")

    monkeypatch.setattr(train.fileio, "write_text", die)
    with pytest.raises(KeyboardInterrupt):
        train.train("tiny", tiny, tmp_path / "b", epochs=2, seed=0, progress=False)
    monkeypatch.setattr(train.fileio, "write_text", real_write)
    assert checkpoint.load_checkpoint(tmp_path / "b" / "checkpoint.pt")["epoch"] == 1

    resumed = train.train("tiny", tiny, tmp_path / "b", epochs=2, seed=0, resume=True, progress=False)
    a, b = checkpoint.load_checkpoint(straight), checkpoint.load_checkpoint(resumed)
    assert a["epoch"] == b["epoch"] == 2
    _assert_same_state(a["model"], b["model"])
    sa, sb = a["optimizer"]["state"], b["optimizer"]["state"]
    assert sa.keys() == sb.keys()
    for k in sa:
        for name in ("exp_avg", "exp_avg_sq"):
            assert torch.equal(sa[k][name], sb[k][name])
    la, lb = train.read_log(tmp_path / "a"), train.read_log(tmp_path / "b")
    assert [r["epoch"] for r in lb] == [1, 2]
    assert [r["loss"] for r in la] == [r["loss"] for r in lb]


def test_same_seed_same_numbers_other_seed_other_numbers(tiny, tmp_path):
    a = train.train("tiny", tiny, tmp_path / "a", epochs=1, seed=5, progress=False)
    b = train.train("tiny", tiny, tmp_path / "b", epochs=1, seed=5, progress=False)
    c = train.train("tiny", tiny, tmp_path / "c", epochs=1, seed=6, progress=False)
    _assert_same_state(_weights(a), _weights(b))
    assert train.read_log(a.parent)[0]["loss"] == train.read_log(b.parent)[0]["loss"]
    wa, wc = _weights(a), _weights(c)
    assert any(not torch.equal(wa[k], wc[k]) for k in wa)


def test_log_and_checkpoint_contents(tiny, tmp_path):
    ck_path = train.train("tiny", tiny, tmp_path / "run", epochs=3, seed=0, progress=False)
    rows = train.read_log(tmp_path / "run")
    assert [r["epoch"] for r in rows] == [1, 2, 3]
    for r in rows:
        for key in ("loss", "loss_l1", "loss_cls", "lr", "epoch_time_s", "cpu_time_s", "images_per_s", "val"):
            assert key in r, key
        assert set(evaluate.METRIC_KEYS) <= set(r["val"])
    # lr x0.1 after round(0.4 * 3) = 1 epoch
    assert rows[0]["lr"] == pytest.approx(1e-3) and rows[1]["lr"] == pytest.approx(1e-4)
    ck = checkpoint.load_checkpoint(ck_path)
    assert ck["model_name"] == "tiny" and ck["epoch"] == 3 and ck["settings"]["seed"] == 0
    assert ck["config"]["input_size"] == [32, 48]
    # snapshots at 20/40/60/80/100% of 3 epochs -> 1, 2, 3; model weights only
    snaps = sorted(p.name for p in (tmp_path / "run").glob("checkpoint_epoch*.pt"))
    assert snaps == ["checkpoint_epoch01.pt", "checkpoint_epoch02.pt", "checkpoint_epoch03.pt"]
    s1 = checkpoint.load_checkpoint(tmp_path / "run" / "checkpoint_epoch01.pt")
    assert s1["epoch"] == 1 and "optimizer" not in s1
    _assert_same_state(checkpoint.load_checkpoint(tmp_path / "run" / "checkpoint_epoch03.pt")["model"], ck["model"])


def test_finished_run_is_reused_and_other_settings_refuse_resume(tiny, tmp_path):
    ck = train.train("tiny", tiny, tmp_path / "run", epochs=1, seed=0, progress=False)
    stamp = ck.stat().st_mtime_ns
    assert train.train("tiny", tiny, tmp_path / "run", epochs=1, seed=0, progress=False) == ck
    assert ck.stat().st_mtime_ns == stamp     # nothing retrained
    with pytest.raises(checkpoint.CheckpointError, match="another configuration.*seed"):
        train.train("tiny", tiny, tmp_path / "run", epochs=1, seed=1, resume=True, progress=False)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        train.train("tiny", tiny, tmp_path / "nothing", epochs=1, resume=True, progress=False)


# --- checkpoints ------------------------------------------------------------------------------

class _Payload:
    """An object whose unpickling would create a file: it must never run."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (Path(self.marker),))


def test_checkpoint_with_python_object_is_refused(tmp_path):
    marker = tmp_path / "executed"
    bad = tmp_path / "bad.pt"
    torch.save({"format": checkpoint.CHECKPOINT_FORMAT, "version": checkpoint.CHECKPOINT_VERSION,
                "model": {"w": torch.zeros(2)}, "extra": _Payload(marker)}, bad)
    with pytest.raises(checkpoint.CheckpointError, match="Python objects"):
        checkpoint.load_checkpoint(bad)
    assert not marker.exists()


def test_foreign_and_broken_files_are_refused(tmp_path):
    foreign = tmp_path / "foreign.pt"
    torch.save({"state_dict": {"w": torch.zeros(2)}}, foreign)
    with pytest.raises(checkpoint.CheckpointError, match="not an adapgrasp-lite checkpoint"):
        checkpoint.load_checkpoint(foreign)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint at all")
    with pytest.raises(checkpoint.CheckpointError, match="not a readable torch checkpoint"):
        checkpoint.load_checkpoint(junk)
    with pytest.raises(FileNotFoundError):
        checkpoint.load_checkpoint(tmp_path / "missing.pt")


def test_failed_save_leaves_old_checkpoint_intact(tmp_path, monkeypatch):
    p = tmp_path / "checkpoint.pt"
    old = {"format": checkpoint.CHECKPOINT_FORMAT, "version": 1, "model_name": "tiny", "config": {},
           "model": {"w": torch.ones(3)}, "epoch": 1, "settings": {}}
    checkpoint.save_checkpoint(p, old)
    real_save = torch.save

    def crash(obj, f, *a, **k):
        Path(f).write_bytes(b"half a checkpoint")
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", crash)
    with pytest.raises(OSError, match="disk full"):
        checkpoint.save_checkpoint(p, {**old, "epoch": 2, "model": {"w": torch.zeros(3)}})
    monkeypatch.setattr(torch, "save", real_save)
    ck = checkpoint.load_checkpoint(p)
    assert ck["epoch"] == 1 and torch.equal(ck["model"]["w"], torch.ones(3))
    assert sorted(x.name for x in tmp_path.iterdir()) == ["checkpoint.pt"]   # no temp file left


# --- evaluate / predict commands -------------------------------------------------------------

def test_evaluate_and_predict_commands(tiny, tmp_path, capsys):
    import cv2

    ck = train.train("tiny", tiny, tmp_path / "run", epochs=1, seed=0, progress=False)
    out = tmp_path / "m.json"
    assert cli.main(["evaluate", str(ck), "--data", str(tiny), "--split", "test", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    for key in ("gp", "recall", "fw_mae", "fw_mre", "top1", "pr_curve", "provenance", "checkpoint"):
        assert key in res, key
    assert res["images"] == 2 and res["provenance"]["profile"] == "book"
    printed = capsys.readouterr().out
    assert "GP (%)" in printed and "FW-MAE (px)" in printed
    # RUN/checkpoint (the spelling) and the run folder name the same checkpoint
    for spelling in (ck.parent / "checkpoint", ck.parent):
        assert cli.main(["evaluate", str(spelling), "--data", str(tiny), "--out", str(tmp_path / "m2.json")]) == 0
        assert json.loads((tmp_path / "m2.json").read_text())["gp"] == res["gp"]

    img = tiny / "test_img" / "0000.png"
    gj, drawn = tmp_path / "g.json", tmp_path / "d.png"
    assert cli.main(["predict", str(ck), str(img), "--out", str(gj), "--draw", str(drawn), "--threshold", "0"]) == 0
    doc = json.loads(gj.read_text())
    assert len(doc["grasps"]) == 4 and doc["image_size"] == [48, 64]
    scores = [g["score"] for g in doc["grasps"]]
    assert scores == sorted(scores, reverse=True)
    assert sum(len(v) for v in doc["official"].values()) == 4
    assert len(doc["official"]["-1"][0]) == 7
    pic = cv2.imread(str(drawn))
    assert pic.shape == (48, 64, 3) and not np.array_equal(pic, cv2.imread(str(img)))


def _one_line_error(capsys, *needles):
    err = capsys.readouterr().err.strip()
    assert err.startswith("adapgrasp ") and "\n" not in err and "Traceback" not in err, err
    for n in needles:
        assert n in err, err


def test_command_errors_are_one_clear_line(tiny, tmp_path, capsys):
    ck = train.train("tiny", tiny, tmp_path / "run", epochs=1, seed=0, progress=False)
    img = tiny / "test_img" / "0000.png"

    assert cli.main(["predict", str(tmp_path / "none.pt"), str(img)]) == 1
    _one_line_error(capsys, "none.pt", "does not exist")

    not_image = tmp_path / "notes.png"
    not_image.write_text("hello")
    assert cli.main(["predict", str(ck), str(not_image)]) == 1
    _one_line_error(capsys, "notes.png", "cannot read image")

    assert cli.main(["predict", str(ck), str(tmp_path / "missing.png")]) == 1
    _one_line_error(capsys, "missing.png", "does not exist")

    # a checkpoint whose weights belong to another configuration (5 queries, config says 4)
    other = checkpoint.load_checkpoint(ck)
    other["model"] = tiny_detector.TinyDetector({"queries": 5}).state_dict()
    checkpoint.save_checkpoint(tmp_path / "other.pt", other)
    assert cli.main(["predict", str(tmp_path / "other.pt"), str(img)]) == 1
    _one_line_error(capsys, "other.pt", "another model configuration")

    pickled = tmp_path / "pickled.pt"
    torch.save({"x": _Payload(tmp_path / "m")}, pickled)
    assert cli.main(["evaluate", str(pickled), "--data", str(tiny)]) == 1
    _one_line_error(capsys, "pickled.pt", "Python objects")

    assert cli.main(["evaluate", str(ck), "--data", str(tmp_path / "nodata")]) == 1
    _one_line_error(capsys, "nodata", "does not exist")

    assert cli.main(["train", "--data", str(tmp_path / "nodata"), "--out", str(tmp_path / "r")]) == 1
    _one_line_error(capsys, "nodata", "does not exist")

    assert cli.main(["train", "--data", str(tiny), "--out", str(tmp_path / "r"), "--config", "huge"]) == 1
    _one_line_error(capsys, "huge")

    assert cli.main(["train", "--model", "ggcnn", "--no-dn", "--data", str(tiny), "--out", str(tmp_path / "r")]) == 1
    _one_line_error(capsys, "--no-dn")


# --- data-parallel training ------------------------------------------------------------------

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_ddp_two_gloo_processes(tiny, tmp_path):
    script = tmp_path / "ddp_train.py"
    script.write_text(_ddp_script(tiny, tmp_path / "run", tmp_path))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_addr", "127.0.0.1",
           "--master_port", str(_free_port()), str(script)]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    ck = checkpoint.load_checkpoint(tmp_path / "run" / "checkpoint.pt")
    assert ck["epoch"] == 2 and ck["settings"]["world_size"] == 2
    w0 = torch.load(tmp_path / "rank0.pt", weights_only=True)
    w1 = torch.load(tmp_path / "rank1.pt", weights_only=True)
    # gradients were averaged across the processes: the same parameters everywhere (BatchNorm's
    # running statistics are per process, as in any DDP run; rank 0's are saved)
    _assert_same_state(w0, w1)
    _assert_same_state(w0, {k: ck["model"][k] for k in w0})     # rank 0 wrote what it trained
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [
        "checkpoint.pt", "checkpoint_epoch01.pt", "checkpoint_epoch02.pt", "log.jsonl"]
    rows = train.read_log(tmp_path / "run")
    assert [r["epoch"] for r in rows] == [1, 2]


def _ddp_script(data, out, weights_dir) -> str:
    """A torchrun script: train the tiny detector 2 epochs, then each process saves its weights."""
    tests = str(Path(__file__).parent)
    return "\n".join([
        "import sys, torch",
        f"sys.path.insert(0, {tests!r})",
        "import tiny_detector",
        "from adapgrasp_lite.models import registry; from adapgrasp_lite.training import train",
        "built = []",
        "registry.DETECTORS['tiny'] = lambda cfg: built.append(tiny_detector.build(cfg)) or built[-1]",
        f"train.train('tiny', {str(data)!r}, {str(out)!r}, epochs=2, seed=0, progress=False)",
        "rank = torch.distributed.get_rank()",
        "params = {n: p.detach().clone() for n, p in built[-1].named_parameters()}",
        f"torch.save(params, {str(weights_dir)!r} + f'/rank{{rank}}.pt')",
        "torch.distributed.destroy_process_group()",
    ])


# --- AdapGraspNet through the same loop ----------------------------------------------------------

def _tiny_adapgrasp_config(tmp_path) -> Path:
    """A few-thousand-weight AdapGraspNet config (the cpu preset, shrunk) as a JSON file."""
    from adapgrasp_lite.models import adapgrasp as model

    cfg = model.ModelConfig.preset("cpu", input_size=(32, 48), backbone_widths=(8, 8, 16, 16), hidden_dim=16,
                                   nheads=2, enc_layers=1, dec_layers=2, dim_feedforward=32, num_queries=8,
                                   dn_number=8).to_dict()
    p = tmp_path / "tiny_adapgrasp.json"
    p.write_text(json.dumps(cfg))
    return p


@pytest.mark.slow
def test_adapgrasp_smoke_train_evaluate_and_no_dn(tiny, tmp_path):
    cfg = _tiny_adapgrasp_config(tmp_path)
    ck = train.train("adapgrasp", tiny, tmp_path / "run", config=str(cfg), epochs=2, progress=False)
    rows = train.read_log(tmp_path / "run")
    assert [r["epoch"] for r in rows] == [1, 2]
    assert all(np.isfinite(r["loss"]) for r in rows) and "loss_dn" in rows[0]
    det = evaluate.load_detector(ck)
    assert not det.training and det.config["use_dn"] is True
    res = evaluate.evaluate(det, tiny, "test")
    assert res["images"] == 2 and set(evaluate.METRIC_KEYS) <= set(res)
    assert len(det.predict(torch.rand(1, 3, 32, 48), [(48, 64)], topk=3)[0]["scores"]) == 3

    ck2 = train.train("adapgrasp", tiny, tmp_path / "nodn", config=str(cfg), epochs=1, dn=False, progress=False)
    assert checkpoint.load_checkpoint(ck2)["config"]["use_dn"] is False
    assert "loss_dn" not in train.read_log(tmp_path / "nodn")[0] or train.read_log(tmp_path / "nodn")[0]["loss_dn"] == 0


@pytest.mark.slow
def test_torchrun_cli_trains_adapgrasp_with_two_processes(tiny, tmp_path):
    cfg = _tiny_adapgrasp_config(tmp_path)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_addr", "127.0.0.1",
           "--master_port", str(_free_port()), "-m", "adapgrasp_lite.cli", "train", "--model", "adapgrasp",
           "--config", str(cfg), "--profile", "smoke", "--data", str(tiny), "--out", str(tmp_path / "run"),
           "--epochs", "1"]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    ck = checkpoint.load_checkpoint(tmp_path / "run" / "checkpoint.pt")
    assert ck["epoch"] == 1 and ck["settings"]["world_size"] == 2 and ck["model_name"] == "adapgrasp"
    assert r.stdout.count("checkpoint.pt") == 1          # only rank 0 reports (and writes)


def test_cached_training_items_equal_the_datasets(tiny):
    fresh = train.TrainTargets(train._dataset(tiny, "train", (32, 48), hflip=True, seed=1))
    cached = train.TrainTargets(train._dataset(tiny, "train", (32, 48), hflip=True, seed=1), cache=True)
    for epoch in (0, 1, 2):
        fresh.set_epoch(epoch)
        cached.set_epoch(epoch)
        for i in range(len(fresh)):
            (a, ta), (b, tb) = fresh[i], cached[i]
            assert torch.equal(a, b) and torch.equal(ta["grasps"], tb["grasps"])
    assert len(cached.cache) > len(fresh)      # both flip states of some images were kept


def test_learning_curve_counts_images_steps_and_cpu_time(tiny, tmp_path):
    train.train("tiny", tiny, tmp_path / "run", epochs=3, seed=0, progress=False)
    rows = train.read_log(tmp_path / "run")
    pts = train.learning_curve(tmp_path / "run", threads=2)
    n = len(train._dataset(tiny, "train", (32, 48)))
    batch = checkpoint.load_checkpoint(tmp_path / "run" / "checkpoint.pt")["settings"]["schedule"]["batch_size"]
    assert [p["epoch"] for p in pts] == [1, 2, 3]
    assert [p["images_seen"] for p in pts] == [n, 2 * n, 3 * n]
    assert pts[-1]["steps"] == 3 * -(-pts[0]["images_seen"] // batch)
    # CPU-seconds are the process's CPU time, not the wall time: at most the wall time x threads
    assert pts[-1]["cpu_s"] == pytest.approx(sum(r["cpu_time_s"] for r in rows), abs=0.11)
    assert all(r["cpu_time_s"] > 0 for r in rows)                # measured, not a default 0
    assert pts[-1]["cpu_s"] <= 2 * sum(r["epoch_time_s"] for r in rows) + 0.11
    legacy = [{k: v for k, v in r.items() if k != "cpu_time_s"} for r in rows]   # logs of earlier versions
    assert sum(train.epoch_cpu_s(r, threads=2) for r in legacy) == pytest.approx(2 * sum(r["epoch_time_s"] for r in rows))
    assert pts[0]["gp"] == rows[0]["val"]["gp"] and pts[2]["loss"] == rows[2]["loss"]
