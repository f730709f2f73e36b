"""The warm-up and weight-EMA levers of the recipe (`Schedule.warmup_steps`, `Schedule.ema_decay`,
`training.ema`) and the clip counter of the log: hand-computed lr and EMA sequences, the EMA in the
checkpoints and validation, a resumed run equal to an uninterrupted one, and one clear line for a
bad value. The runs train the tiny detector on the tiny dataset (seconds).
"""
from __future__ import annotations

import json
import math

import pytest
import torch
from torch.optim.optimizer import register_optimizer_step_post_hook

import tiny_detector
from adapgrasp_lite import cli
from adapgrasp_lite.models import checkpoint, registry, schedule
from adapgrasp_lite.training import ema as ema_mod, train

# 6 train images at batch 2: 3 optimiser steps an epoch
RECIPE = {"batch_size": 2, "warmup_steps": 4, "ema_decay": 0.9, "ema_ramp_steps": 3}


@pytest.fixture
def tiny(monkeypatch, tmp_path):
    built = []

    def build(config):
        det = tiny_detector.build(config)
        built.append(det)
        return det

    monkeypatch.setitem(registry.DETECTORS, "tiny", build)
    data = tiny_detector.write_dataset(tmp_path / "data")
    return data, built


@pytest.fixture
def steps():
    """Records, after every optimiser step of any optimiser, each group's lr."""
    rows = []
    handle = register_optimizer_step_post_hook(
        lambda opt, args, kwargs: rows.append([g["lr"] for g in opt.param_groups]))
    yield rows
    handle.remove()


# --- the schedule -----------------------------------------------------------------------------

def test_defaults_are_off_and_leave_the_recorded_settings_as_before():
    s = schedule.SCHEDULES["cpu"]
    assert (s.warmup_steps, s.ema_decay) == (0, 0.0)
    assert [s.warmup_factor(t) for t in range(3)] == [1.0, 1.0, 1.0]
    # the settings a run records keep exactly the seven keys they had before the levers existed
    assert set(s.recorded()) == {"lr", "lr_backbone", "weight_decay", "clip", "batch_size", "drop_at", "gamma"}
    on = schedule.schedule_for("adapgrasp", "cpu", {"ema_decay": 0.999, "warmup_steps": 400})
    assert on.recorded()["ema_decay"] == 0.999 and on.recorded()["warmup_steps"] == 400
    assert "ema_ramp_steps" not in on.recorded()


def test_warmup_lr_of_the_first_steps_is_the_hand_computed_sequence(tiny, tmp_path, steps):
    data, _ = tiny
    train.train("tiny", data, tmp_path / "run", config=RECIPE, epochs=5, seed=0, progress=False, eval_every=0)
    base = schedule.SCHEDULES["baseline"].lr          # 1e-3, both groups (the tiny model's recipe)
    drop = max(1, round(0.4 * 5))                       # epochs 0, 1 at the full lr, then x 0.1
    want = []
    for t in range(15):                                 # 5 epochs of 3 steps
        f = 1.0 if t // 3 < drop else 0.1
        want.append(base * f * min(1.0, (t + 1) / 4))
    assert len(steps) == 15
    for got, w in zip(steps, want):
        assert got == [pytest.approx(w, rel=1e-12)] * 2
    assert steps[0][0] == pytest.approx(0.25e-3) and steps[3][0] == pytest.approx(1e-3)


def test_weight_ema_of_a_tiny_model_is_the_hand_computed_average():
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(3, 2), torch.nn.BatchNorm1d(2))
    sched = schedule.Schedule(ema_decay=0.8, ema_ramp_steps=2)
    e = ema_mod.WeightEMA(net, sched)
    hand = {k: v.double().clone() for k, v in net.state_dict().items()}
    for t in range(1, 6):
        with torch.no_grad():
            for p in net.parameters():
                p.add_(torch.randn_like(p))
        net.train()
        net(torch.randn(4, 3))                          # moves BatchNorm's running stats and counter
        d = e.update(net)
        assert d == pytest.approx(0.8 * (1 - math.exp(-t / 2)))
        for k, v in net.state_dict().items():
            if v.is_floating_point():
                hand[k] = d * hand[k] + (1 - d) * v.double()
            else:
                hand[k] = v.clone()                     # integer buffers are copied
    got = e.weights()
    assert got.keys() == hand.keys()
    for k in got:
        if got[k].is_floating_point():
            assert torch.allclose(got[k].double(), hand[k], rtol=1e-6, atol=1e-7), k
        else:
            assert torch.equal(got[k], hand[k]), k
    assert not torch.allclose(got["0.weight"], net.state_dict()["0.weight"])   # it is an average


def test_checkpoints_and_validation_carry_the_ema_of_the_raw_weights(tiny, tmp_path, monkeypatch):
    """The EMA of every raw step, computed by hand, is the final checkpoint's "model"; the raw
    weights are "model_raw"; the snapshots and the val metrics are the EMA's."""
    data, built = tiny
    raw_steps = []
    handle = register_optimizer_step_post_hook(
        lambda opt, args, kwargs: raw_steps.append({k: v.detach().clone() for k, v in built[0].state_dict().items()}))
    seen = []
    real_val = train._val_metrics
    monkeypatch.setattr(train, "_val_metrics", lambda det, *a: (
        seen.append({k: v.detach().clone() for k, v in det.state_dict().items()}), real_val(det, *a))[1])
    initial = {}
    real_build = registry.DETECTORS["tiny"]

    def build(config):
        det = real_build(config)
        initial.update({k: v.detach().clone() for k, v in det.state_dict().items()})
        return det

    monkeypatch.setitem(registry.DETECTORS, "tiny", build)
    try:
        final = train.train("tiny", data, tmp_path / "run", config=RECIPE, epochs=2, seed=0, progress=False)
    finally:
        handle.remove()
    assert len(raw_steps) == 6
    hand = {k: v.double() for k, v in initial.items()}
    for t, w in enumerate(raw_steps, 1):
        d = 0.9 * (1 - math.exp(-t / 3))
        hand = {k: (d * hand[k] + (1 - d) * w[k].double()) if w[k].is_floating_point() else w[k] for k in w}
    ck = checkpoint.load_checkpoint(final)                 # weights_only=True
    assert ck["ema"] == {"updates": 6, "decay": 0.9, "ramp_steps": 3}
    for k, v in ck["model"].items():
        assert torch.allclose(v.double(), hand[k].double(), rtol=1e-6, atol=1e-7), k
        assert torch.equal(ck["model_raw"][k], raw_steps[-1][k]), k
    assert any(not torch.equal(ck["model"][k], ck["model_raw"][k]) for k in ck["model"])
    snap = checkpoint.load_checkpoint(tmp_path / "run" / "checkpoint_epoch02.pt")
    assert "model_raw" not in snap and all(torch.equal(snap["model"][k], ck["model"][k]) for k in ck["model"])
    assert len(seen) == 2 and all(torch.equal(seen[-1][k], ck["model"][k]) for k in ck["model"])
    # what evaluate / ship load: the EMA's weights
    det = checkpoint.detector_from_checkpoint(ck, final)
    assert all(torch.equal(det.state_dict()[k], ck["model"][k]) for k in ck["model"])


def test_resumed_run_with_warmup_and_ema_equals_an_uninterrupted_one(tiny, tmp_path, monkeypatch):
    data, _ = tiny
    straight = train.train("tiny", data, tmp_path / "a", config=RECIPE, epochs=3, seed=0, progress=False)
    real_write = train.fileio.write_text
    calls = []

    def die_second(*a, **k):   # the process dies right after epoch 2's checkpoint is on disk
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt("killed")
        return real_write(*a, **k)

    monkeypatch.setattr(train.fileio, "write_text", die_second)
    with pytest.raises(KeyboardInterrupt):
        train.train("tiny", data, tmp_path / "b", config=RECIPE, epochs=3, seed=0, progress=False)
    monkeypatch.setattr(train.fileio, "write_text", real_write)
    assert checkpoint.load_checkpoint(tmp_path / "b" / "checkpoint.pt")["epoch"] == 2
    resumed = train.train("tiny", data, tmp_path / "b", config=RECIPE, epochs=3, seed=0, resume=True, progress=False)
    a, b = checkpoint.load_checkpoint(straight), checkpoint.load_checkpoint(resumed)
    assert a["epoch"] == b["epoch"] == 3 and a["ema"] == b["ema"]
    for part in ("model", "model_raw"):
        assert a[part].keys() == b[part].keys()
        for k in a[part]:
            assert torch.equal(a[part][k], b[part][k]), (part, k)
    for k, st in a["optimizer"]["state"].items():
        for name in ("exp_avg", "exp_avg_sq"):
            assert torch.equal(st[name], b["optimizer"]["state"][k][name])
    la, lb = train.read_log(tmp_path / "a"), train.read_log(tmp_path / "b")
    assert [(r["loss"], r["lr"], r["val"]) for r in la] == [(r["loss"], r["lr"], r["val"]) for r in lb]


def test_log_records_the_share_of_clipped_steps(tiny, tmp_path):
    data, _ = tiny
    # clip 1e-9: every step's gradient norm exceeds it; clip 1e9: none does; clip 0: not counted
    for clip, want in ((1e-9, 1.0), (1e9, 0.0), (0.0, None)):
        run = tmp_path / f"clip{clip}"
        train.train("tiny", data, run, config={"batch_size": 2, "clip": clip}, epochs=1, seed=0, progress=False,
                    eval_every=0)
        assert train.read_log(run)[0].get("clip_share") == want


# --- bad values: one clear line naming the field ------------------------------------------------

@pytest.mark.parametrize("field,value", [("ema_decay", 1.0), ("ema_decay", -0.1), ("ema_decay", "0.9"),
                                         ("warmup_steps", -1), ("warmup_steps", 2.5), ("ema_ramp_steps", 0)])
def test_bad_values_are_refused_with_one_line_naming_the_field(field, value, tiny, tmp_path, capsys):
    with pytest.raises(ValueError, match=rf"the field '{field}' must be"):
        registry.checked_config("adapgrasp", {field: value}, "the config")
    with pytest.raises(ValueError, match=rf"the field '{field}' must be"):
        schedule.Schedule(**{field: value})
    cfg = tmp_path / "bad.json"
    cfg.write_text(json.dumps({field: value}))
    capsys.readouterr()
    rc = cli.main(["train", "--model", "adapgrasp", "--data", str(tiny[0]), "--config", str(cfg),
                   "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc != 0 and len(err) == 1 and f"'{field}'" in err[0] and str(cfg) in err[0], err
    assert not (tmp_path / "run").exists()


def test_good_values_are_accepted():
    cfg = registry.checked_config("adapgrasp", {"ema_decay": 0.999, "warmup_steps": 400, "ema_ramp_steps": 500})
    s = schedule.schedule_for("adapgrasp", "cpu", cfg)
    assert (s.ema_decay, s.warmup_steps, s.ema_ramp_steps) == (0.999, 400, 500)
