"""`adapgrasp reproduce` (`adapgrasp_lite.experiments.reproduce`): tables, seeds, provenance, reuse of checkpoints.

The real baselines train for one epoch on a tiny dataset; AdapGraspNet is replaced by the test
detector of `tiny_detector` (the same contract) so that the file runs in seconds. The expected
figures are recomputed here from the per-run metrics stored beside them.
"""
from __future__ import annotations

import json
import types

import numpy as np
import pytest
import torch

import tiny_detector
from adapgrasp_lite.training import artifacts, results, reuse, train
from adapgrasp_lite.models import checkpoint, registry
from adapgrasp_lite.experiments import reproduce
from adapgrasp_lite.sim import fingerprint


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture
def home(tmp_path, monkeypatch):
    """A project home in tmp with a tiny dataset as the smoke profile's, AdapGraspNet -> tiny detector."""
    monkeypatch.setenv("ADAPGRASP_HOME", str(tmp_path))
    data = tiny_detector.write_dataset(tmp_path / "tiny", counts={"train": 4, "val": 2, "test": 2})
    monkeypatch.setattr(artifacts, "ensure_dataset", lambda profile, workers=None, progress=True: data)
    monkeypatch.setitem(registry.DETECTORS, "adapgrasp", tiny_detector.build)
    return tmp_path


def test_paper_numbers_are_the_papers_tables():
    # adapgrasp.txt, Tables I-III
    assert reproduce.PAPER["table1"]["grcnn"] == {"fw_mae": 11.02, "fw_mre": 25.36}
    assert reproduce.PAPER["table1"]["adapgrasp"] == {"fw_mae": 2.72, "fw_mre": 7.07}
    assert [reproduce.PAPER["table2"][m]["gp"] for m in reproduce.TABLE_ORDER] == [63.19, 87.29, 91.36, 98.04]
    assert reproduce.PAPER["table3"][10]["no_dn"] == {"fw_mre": 10.71, "gp": 89.47}
    assert reproduce.PAPER["table3"][50]["dn"]["gp"] == reproduce.PAPER["table2"]["adapgrasp"]["gp"]


def test_summarize_mean_and_sample_std():
    s = reproduce.summarize([1.0, 2.0, 4.0, float("nan")])
    assert s["mean"] == pytest.approx(7 / 3) and s["n"] == 3
    assert s["std"] == pytest.approx(np.sqrt(((1 - 7 / 3) ** 2 + (2 - 7 / 3) ** 2 + (4 - 7 / 3) ** 2) / 2))
    assert s["values"][3] is None
    one = reproduce.summarize([5.0])
    assert one["mean"] == 5.0 and one["std"] is None
    assert reproduce.summarize([float("nan")])["mean"] is None


def test_snapshot_rows_follow_the_paper_fractions():
    assert reproduce.snapshot_rows(50) == [(0.2, 10), (0.4, 20), (0.6, 30), (0.8, 40), (1.0, 50)]
    assert [e for _, e in reproduce.snapshot_rows(12)] == train.snapshot_epochs(12)
    assert reproduce.snapshot_rows(1) == [(1.0, 1)]


def test_results_of_profiles_never_overwrite_each_other(home):
    assert reproduce.results_dir("book") == home / "results" / "book"
    assert reproduce.results_dir("paper") == home / "results" / "paper"
    assert reproduce.results_dir("smoke") == home / "runs" / "smoke" / "results"
    with pytest.raises(ValueError, match="unknown profile"):
        reproduce.results_dir("huge")


@pytest.mark.slow  # over 5 s on 2 cores
def test_all_tables_two_seeds_then_rerun_only_evaluates(home):
    res = reproduce.run("all", "smoke", seeds=2, progress=False)
    assert set(res) == {"table1", "table2", "table3"}
    for t in res:
        on_disk = json.loads((home / "runs" / "smoke" / "results" / f"{t}.json").read_text())
        # what was returned, as results.write stores it: paths relative to the project, checkpoint digests
        written = results.portable(json.loads(json.dumps(res[t])))
        written["provenance"]["checkpoints"] = results.checkpoint_digests(written)
        written["provenance"]["fingerprint"] = fingerprint.fingerprint()   # this machine's, as written
        prov = written["provenance"]                                         # and what decides it (reuse)
        prov["inputs"] = reuse.record(prov["profile"], prov["command"], prov["checkpoints"],
                                      source=prov.pop("source_digest", None))
        assert on_disk == written and on_disk["provenance"]["checkpoints"]
        md = (home / "runs" / "smoke" / "results" / f"{t}.md").read_text()
        assert "profile `smoke`" in md and f"adapgrasp reproduce {t} --profile smoke --seeds 2" in md
        p = on_disk["provenance"]
        assert p["profile"] == "smoke" and p["seeds"] == [0, 1] and p["git_commit"] and p["wall_time_s"] >= 0

    t1 = res["table1"]
    assert [r["model"] for r in t1["rows"]] == list(reproduce.TABLE_ORDER)
    for r in t1["rows"]:
        assert [x["seed"] for x in r["runs"]] == [0, 1]
        for k, f in (("fw_mae", 1.0), ("fw_mre", 100.0)):
            vals = [np.nan if x["metrics"][k] is None else x["metrics"][k] * f for x in r["runs"]]
            ok = [v for v in vals if np.isfinite(v)]
            assert r["ours"][k]["mean"] == (pytest.approx(np.mean(ok)) if ok else None)
        assert r["paper"] == reproduce.PAPER["table1"][r["model"]]
    gp = res["table2"]["rows"][0]
    vals = [x["metrics"]["gp"] for x in gp["runs"]]
    if all(v is not None for v in vals):
        assert gp["ours"]["gp"]["std"] == pytest.approx(np.std(np.array(vals) * 100, ddof=1))

    t3 = res["table3"]
    assert len(t3["rows"]) == 1 and t3["rows"][0]["paper_epoch"] == 50 and t3["rows"][0]["epoch"] == 1
    assert t3["rows"][0]["dn"]["paper"] == reproduce.PAPER["table3"][50]["dn"]
    # the last row is the final checkpoint itself
    assert t3["rows"][0]["no_dn"]["runs"][1]["checkpoint"].endswith("adapgrasp_nodn_seed1/checkpoint.pt")
    # the no-DN arm is a separate run trained with dn=False
    ck = checkpoint.load_checkpoint(home / "runs" / "smoke" / "adapgrasp_nodn" / "checkpoint.pt")
    assert ck["settings"]["dn"] is False and ck["settings"]["config"]["use_dn"] is False

    # second run: the checkpoints exist, nothing is trained again, the figures are the same
    finals = sorted((home / "runs" / "smoke").glob("*/checkpoint.pt"))
    assert len(finals) == 2 * 4 + 2  # 4 models x 2 seeds + the no-DN arm x 2 seeds
    stamps = {p: p.stat().st_mtime_ns for p in finals}
    again = reproduce.run(["table1", "table3"], "smoke", seeds=2, progress=False)
    assert {p: p.stat().st_mtime_ns for p in finals} == stamps
    assert [r["ours"] for r in again["table1"]["rows"]] == [r["ours"] for r in t1["rows"]]
    assert again["table3"]["rows"][0]["dn"]["ours"] == t3["rows"][0]["dn"]["ours"]


def test_markdown_puts_the_paper_beside_ours():
    res = {"table": "table2", "title": "T", "profile": "book", "seeds": [0, 1],
           "rows": [{"method": "GG-CNN-M", "paper": {"gp": 63.19, "recall": None},
                     "ours": {"gp": {"mean": 50.0, "std": 2.5}, "recall": {"mean": None, "std": None}}}],
           "provenance": {"command": "adapgrasp reproduce table2 --profile book --seeds 2", "git_commit": "abc",
                          "date": "d", "wall_time_s": 1.0}}
    md = reproduce.to_markdown(res)
    assert "| GG-CNN-M | 63.19 | 50.00 ± 2.50 | – | n/a |" in md
    assert "`adapgrasp reproduce table2 --profile book --seeds 2`" in md
    assert "GAW ceiling" not in md                    # no ceiling measured (a dataset without scene files)
    res["gaw_ceiling"] = {"gp": 0.8947, "n_grasps": 655}
    assert "reaches GP 89.5 % on these labels (655 grasps" in reproduce.to_markdown(res)


@pytest.mark.parametrize("argv, msg", [(["table9"], "unknown table 'table9'"),
                                       (["all", "--profile", "huge"], "unknown profile 'huge'"),
                                       (["table1", "--seeds", "0"], "--seeds must be >= 1")])
def test_cli_errors_are_one_line(argv, msg, capsys):
    from adapgrasp_lite import cli

    assert cli.main(["reproduce", *argv]) == 2
    err = capsys.readouterr().err
    assert msg in err and err.count("\n") == 1


def test_missing_snapshot_is_a_clear_error(home, monkeypatch):
    from adapgrasp_lite.core import profiles

    monkeypatch.setitem(profiles.PROFILES, "smoke", profiles.Profile("smoke", images=24, epochs=2, sim_trials=1))
    reproduce.run("table3", "smoke", seeds=1, progress=False)
    (home / "runs" / "smoke" / "adapgrasp_nodn" / "checkpoint_epoch01.pt").unlink()
    with pytest.raises(FileNotFoundError, match="checkpoint_epoch01.pt is missing"):
        reproduce.run("table3", "smoke", seeds=1, progress=False)
    args = types.SimpleNamespace(table="table3", profile="smoke", seeds=1)
    assert reproduce.main(args) == 1


def test_table2_keeps_the_precision_recall_curve(home):
    res = reproduce.run("table2", "smoke", seeds=1, progress=False)["table2"]
    pr = res["rows"][0]["runs"][0]["pr_curve"]
    assert len(pr["thresholds"]) == len(pr["precision"]) == len(pr["recall"]) > 10
    # the recall at threshold 0.5 is the table's recall
    i = min(range(len(pr["thresholds"])), key=lambda j: abs(pr["thresholds"][j] - 0.5))
    assert pr["recall"][i] * 100 == pytest.approx(res["rows"][0]["ours"]["recall"]["mean"])
    ax = reproduce.plot_pr_curves(res)
    assert len(ax.get_lines()) == 2 * len(res["rows"])  # a curve and its 0.5 dot per model


def test_sim_experiments_are_reachable_from_reproduce(monkeypatch):
    """`adapgrasp reproduce table5 --profile smoke` hands over to `adapgrasp sim table5` unchanged."""
    from adapgrasp_lite import cli
    from adapgrasp_lite.experiments import adapgrasp_sim as experiments

    calls = []
    monkeypatch.setattr(experiments, "main", lambda a: calls.append((a.experiment, a.profile, a.model)) or 0)
    for name in reproduce.SIM_EXPERIMENTS:
        assert cli.main(["reproduce", name, "--profile", "smoke"]) == 0
    assert calls == [(n, "smoke", None) for n in reproduce.SIM_EXPERIMENTS]
    assert set(reproduce.SIM_EXPERIMENTS) <= set(experiments.EXPERIMENTS)
