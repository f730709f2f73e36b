"""Shipped checkpoints (`artifacts.ship_run`, `verify_shipped`, `prepare`) and the book's own runs.

The first tests use the test-only tiny detector on a tiny dataset; the last ones check the
committed `runs/book/` runs: every one matches the settings this code would train, its first
optimiser steps retrain to the recorded losses (the proof that the weights come from this code),
half precision moved no val metric by more than 1e-3, and all of them fit the 60 MB budget.
"""
from __future__ import annotations

import json

import pytest
import torch

import tiny_detector
from adapgrasp_lite.training import artifacts, train
from adapgrasp_lite.models import checkpoint, registry
from adapgrasp_lite.core import profiles

from conftest import ROOT


@pytest.fixture
def tiny(monkeypatch, tmp_path):
    monkeypatch.setitem(registry.DETECTORS, "tiny", tiny_detector.build)
    return tiny_detector.write_dataset(tmp_path / "data")


# --- step losses and max_steps ----------------------------------------------------------------

def test_first_step_losses_are_logged_and_retrain_exactly(tiny, tmp_path):
    train.train("tiny", tiny, tmp_path / "run", epochs=2, seed=3, progress=False)
    rows = train.read_log(tmp_path / "run")
    steps = rows[0]["step_losses"]
    assert "step_losses" not in rows[1]            # only the first epoch's
    assert 1 <= len(steps) <= train.STEP_LOSSES
    again = train.train("tiny", tiny, tmp_path / "probe", epochs=2, seed=3, progress=False, max_steps=len(steps))
    assert again["step_losses"] == steps           # same seed, same code: the same numbers
    assert not (tmp_path / "probe").exists()       # max_steps writes nothing
    other = train.train("tiny", tiny, tmp_path / "probe", epochs=2, seed=4, progress=False, max_steps=len(steps))
    assert other["step_losses"] != steps


def test_run_settings_are_what_train_records(tiny, tmp_path):
    ck = train.train("tiny", tiny, tmp_path / "run", epochs=1, seed=2, progress=False)
    assert checkpoint.load_checkpoint(ck)["settings"] == train.run_settings("tiny", tiny, epochs=1, seed=2)
    assert train.run_settings("tiny", tiny, epochs=1, seed=2) != train.run_settings("tiny", tiny, epochs=1, seed=1)


# --- ship_run ---------------------------------------------------------------------------------

def test_ship_run_slims_to_model_only_half_precision_within_tolerance(tiny, tmp_path):
    ck_path = train.train("tiny", tiny, tmp_path / "run", epochs=2, seed=0, progress=False)
    full = checkpoint.load_checkpoint(ck_path)
    assert "optimizer" in full
    record = artifacts.ship_run(tmp_path / "run", tiny, threads=1, wall_s=1.0, keep_snapshots=True)
    # the last snapshot is the final weights again: dropped
    assert set(record["files"]) == {"checkpoint.pt", "checkpoint_epoch01.pt"}
    assert not (tmp_path / "run" / "checkpoint_epoch02.pt").exists()
    slim = checkpoint.load_checkpoint(ck_path)
    assert "optimizer" not in slim and "rng" not in slim
    assert slim["settings"] == full["settings"] and slim["history"] == full["history"]
    final = record["files"]["checkpoint.pt"]
    assert (final["precision"] == "float16") == (final["metric_gap"] <= artifacts.HALF_TOLERANCE)
    snap = record["files"]["checkpoint_epoch01.pt"]
    assert snap["precision"] == "float16" and snap["metric_gap"] >= 0.0
    assert {v.dtype for v in checkpoint.load_checkpoint(tmp_path / "run" / "checkpoint_epoch01.pt")["model"].values()
            if v.is_floating_point()} == {torch.float16}
    dtypes = {v.dtype for v in slim["model"].values()}
    want = torch.float16 if record["files"]["checkpoint.pt"]["precision"] == "float16" else torch.float32
    assert want in dtypes and (want == torch.float32 or torch.float32 not in dtypes)
    # the weights are the run's, rounded: loading casts them back to the model's float32
    det = checkpoint.detector_from_checkpoint(slim)
    for k, v in det.state_dict().items():
        assert torch.allclose(v.float(), full["model"][k].float(), rtol=1e-3, atol=1e-3), k
    assert json.loads((tmp_path / "run" / "run.json").read_text()) == record
    assert record["threads"] == 1 and record["epochs"] == 2 and record["cpu_hours"] >= 0
    # the float64 replay ran on the data the run trained on: its one step (the tiny set is one
    # batch) within float32's drift of the run's, where the book set's would give 8 steps, 11 % off
    assert record["replay_float64"]["losses"] == pytest.approx(
        full["history"][0]["step_losses"], rel=artifacts.LINK_RTOL)
    # a finished run is returned as it is, from the slim file
    assert train.train("tiny", tiny, tmp_path / "run", epochs=2, seed=0, progress=False) == ck_path


def test_ship_run_drops_the_snapshots_of_runs_no_chapter_reads(tiny, tmp_path):
    train.train("tiny", tiny, tmp_path / "ggcnn", epochs=2, seed=0, progress=False)
    record = artifacts.ship_run(tmp_path / "ggcnn", tiny)
    assert list(record["files"]) == ["checkpoint.pt"]
    assert sorted(p.name for p in (tmp_path / "ggcnn").glob("*.pt")) == ["checkpoint.pt"]
    assert "adapgrasp_nodn" in artifacts.SNAPSHOT_RUNS and "adapgrasp-nofgwgaw" not in artifacts.SNAPSHOT_RUNS


def test_ship_run_refuses_an_unfinished_run(tiny, tmp_path):
    train.train("tiny", tiny, tmp_path / "run", epochs=1, seed=0, progress=False)
    ck = checkpoint.load_checkpoint(tmp_path / "run" / "checkpoint.pt")
    ck["settings"] = {**ck["settings"], "epochs": 5}
    checkpoint.save_checkpoint(tmp_path / "run" / "checkpoint.pt", ck)
    with pytest.raises(artifacts.ShippedCheckpointError, match="epoch 1 of 5"):
        artifacts.ship_run(tmp_path / "run", tiny)


# --- verify_shipped / prepare on a shipped profile --------------------------------------------

@pytest.fixture
def shipped_home(tiny, tmp_path, monkeypatch):
    """A project home whose 'smoke' profile is shipped, its dataset the tiny one."""
    home = tmp_path / "home"
    (home / "data" / "generated").mkdir(parents=True)
    (home / "data" / "generated" / "smoke").symlink_to(tiny, target_is_directory=True)
    monkeypatch.setenv("ADAPGRASP_HOME", str(home))
    monkeypatch.setattr(artifacts, "SHIPPED_PROFILES", ("smoke",))
    monkeypatch.setattr(artifacts, "PROFILE_RUNS", (("tiny", "", {}),))
    monkeypatch.setattr(artifacts, "ensure_dataset", lambda profile, **kw: artifacts.dataset_dir(profile))
    return home


def test_missing_shipped_checkpoint_names_file_and_retrain_command(shipped_home):
    with pytest.raises(artifacts.ShippedCheckpointError,
                       match=r"runs/smoke/tiny/checkpoint.pt is missing.*adapgrasp prepare --profile smoke --train"):
        artifacts.ensure_checkpoint("tiny", "smoke")
    assert not (shipped_home / "runs").exists()     # nothing was trained
    # a run that is not one of the shipped ones (an extra seed) trains as in any profile
    path = artifacts.ensure_checkpoint("tiny", "smoke", tag="_seed1", seed=1, progress=False)
    assert checkpoint.load_checkpoint(path)["settings"]["seed"] == 1


def test_shipped_checkpoint_of_other_settings_is_refused_with_the_retrain_command(shipped_home, capsys):
    run = artifacts.run_dir("tiny", "smoke")
    train.train("tiny", artifacts.dataset_dir("smoke"), run, profile="smoke", progress=False)
    assert artifacts.ensure_checkpoint("tiny", "smoke") == run / "checkpoint.pt"
    ck = checkpoint.load_checkpoint(run / "checkpoint.pt")
    ck["settings"] = {**ck["settings"], "seed": 7}
    checkpoint.save_checkpoint(run / "checkpoint.pt", ck)
    with pytest.raises(artifacts.ShippedCheckpointError, match=r"other settings.*seed: 7 != 0.*--train"):
        artifacts.ensure_checkpoint("tiny", "smoke")
    class Args:
        profile, jobs, train, only = "smoke", 1, False, None
    assert artifacts.prepare_main(Args) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("adapgrasp prepare: ") and "adapgrasp prepare --profile smoke --train" in err[0]


def test_prepare_train_trains_and_ships_then_verifies(shipped_home, capsys):
    artifacts.prepare("smoke", jobs=1, train=True)
    run = artifacts.run_dir("tiny", "smoke")
    assert (run / "run.json").exists() and "optimizer" not in checkpoint.load_checkpoint(run / "checkpoint.pt")
    artifacts.prepare("smoke", jobs=1)
    assert "matches the code" in capsys.readouterr().out
    with pytest.raises(ValueError, match="unknown run name"):
        artifacts.prepare("smoke", jobs=1, only=["nope"])


# --- the committed book runs ------------------------------------------------------------------

BOOK_RUNS = artifacts.PROFILE_RUNS


@pytest.fixture
def book_data(book_dataset):
    """The book's dataset (conftest's session fixture: generated once when missing)."""
    return book_dataset


@pytest.mark.slow
@pytest.mark.parametrize("model,tag,opts", BOOK_RUNS, ids=[m + t for m, t, _ in BOOK_RUNS])
def test_book_run_matches_the_code(model, tag, opts, book_data):
    path = artifacts.verify_shipped(model, "book", tag, **opts)
    ck = checkpoint.load_checkpoint(path)
    assert ck["epoch"] == ck["settings"]["epochs"] == {**{"epochs": profiles.get("book").epochs},
                                                      **artifacts.recipe(model, "book", tag)}["epochs"]
    assert "optimizer" not in ck
    record = json.loads((path.parent / "run.json").read_text())
    final = record["files"]["checkpoint.pt"]
    assert final["precision"] == "float32" or final["metric_gap"] <= artifacts.HALF_TOLERANCE
    assert set(record["files"]) == {p.name for p in path.parent.glob("checkpoint*.pt")}
    for name, f in record["files"].items():
        assert f["metric_gap"] is not None, name
    assert record["threads"] >= 1 and record["train_time_s"] > 0


def _run_record(model, tag):
    return json.loads((artifacts.run_dir(model, "book", tag) / "run.json").read_text())


@pytest.fixture(scope="session")
def float64_replays(book_dataset):
    """{run folder: `artifacts.replay_float64` of it, or the exception it raised} for every shipped
    book run, computed once per session by two processes at once (each replay is single-threaded:
    about 95 s in a row on two idle cores, half of it side by side)."""
    import concurrent.futures
    import multiprocessing

    dirs = [str(artifacts.run_dir(m, "book", t)) for m, t, _ in BOOK_RUNS]
    out = {}
    with concurrent.futures.ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {d: pool.submit(artifacts.replay_float64, d) for d in dirs}
        for d, f in futures.items():
            try:
                out[d] = f.result()
            except Exception as e:   # raised again by that run's test, so each run fails alone
                out[d] = e
    return out


@pytest.mark.slow
@pytest.mark.parametrize("model,tag,opts", BOOK_RUNS, ids=[m + t for m, t, _ in BOOK_RUNS])
def test_book_run_float64_replay_repeats_on_any_cpu(model, tag, opts, float64_replays):
    """The proof that holds on every CPU: the first steps replayed in float64 give the recorded
    losses to REPLAY_RTOL (1e-10; two kernel sets measured 4e-15 apart, a changed loss weight or
    data order moves them by 1e-3 and more)."""
    recorded = _run_record(model, tag)["replay_float64"]["losses"]
    assert len(recorded) == artifacts.REPLAY_STEPS
    replayed = float64_replays[str(artifacts.run_dir(model, "book", tag))]
    if isinstance(replayed, Exception):
        raise replayed
    assert replayed == pytest.approx(recorded, rel=artifacts.REPLAY_RTOL)


@pytest.mark.parametrize("model,tag,opts", BOOK_RUNS, ids=[m + t for m, t, _ in BOOK_RUNS])
def test_book_run_float64_replay_is_the_float32_run(model, tag, opts):
    """The replay and the float32 training describe the same run: equal first losses to float32
    resolution (the gated recipe's IoU targets: 5e-4), and the later ones within the drift of float32
    round-off (measured <= 0.52 %; the gated recipe <= 2.0 %: `artifacts.link_tolerances`)."""
    rec = _run_record(model, tag)
    ck = checkpoint.load_checkpoint(artifacts.run_dir(model, "book", tag) / "checkpoint.pt")
    f32, f64 = ck["history"][0]["step_losses"], rec["replay_float64"]["losses"]
    step0, later = artifacts.link_tolerances(ck["settings"]["config"])
    assert f64[0] == pytest.approx(f32[0], rel=step0)
    assert f64 == pytest.approx(f32[:len(f64)], rel=later)
    assert rec["kernels"]["cpu"] == rec["machine"]["cpu"]


@pytest.mark.slow
@pytest.mark.parametrize("model,tag,opts", BOOK_RUNS, ids=[m + t for m, t, _ in BOOK_RUNS])
def test_book_run_first_steps_retrain_to_the_recorded_losses(model, tag, opts, book_data, tmp_path):
    """The exact float32 proof, on a machine with the kernels the run was trained with."""
    same, why = artifacts.same_kernels(_run_record(model, tag)["kernels"])
    if not same:
        pytest.skip(f"float32 steps repeat only on the training machine's kernels ({why}); "
                    f"the float64 replay test covers this machine")
    ck = checkpoint.load_checkpoint(artifacts.run_dir(model, "book", tag) / "checkpoint.pt")
    recorded = ck["history"][0]["step_losses"]
    assert len(recorded) == train.STEP_LOSSES
    threads = torch.get_num_threads()
    torch.set_num_threads(1)   # the shipped runs trained with one thread: the same reduction order
    try:
        row = train.train(model, book_data, tmp_path / "probe", profile="book", seed=ck["settings"]["seed"],
                          progress=False, max_steps=len(recorded), **{**artifacts.recipe(model, "book", tag), **opts})
    finally:
        torch.set_num_threads(threads)
    assert row["step_losses"] == pytest.approx(recorded, rel=1e-5)


def test_book_weights_fit_the_budget():
    files = list((ROOT / "runs" / "book").glob("*/*.pt"))
    assert files, "runs/book holds no shipped checkpoint"
    assert sum(f.stat().st_size for f in files) < 60e6
