"""Reproduction of AdapGrasp Tables I, II and III: `adapgrasp reproduce table1|table2|table3|all`.

    Table I    FW-MAE and FW-MRE of GG-CNN-M, GR-CNN-M, TF-Grasp-M and AdapGraspNet
    Table II   GP of the same four models
    Table III  AdapGraspNet with vs without grasp noise queries at 20/40/60/80/100% of the epochs
               (the paper's 10, 20, 30, 40, 50 of 50), FW-MRE and GP

Each model is trained once per seed into `runs/<profile>/<model><tag>/` (`artifacts.ensure_checkpoint`:
a finished run is reused, an interrupted one resumed, so re-running only evaluates) and evaluated on
the test split with `evaluate.evaluate` (`metrics.evaluate`, threshold 0.5). Table III evaluates the
epoch snapshots `checkpoint_epochNN.pt` the training loop keeps for it.

Results go to `results/<profile>/<table>.json` and `.md` (`book` and `paper` never overwrite each
other; the `smoke` profile of the tests writes to `runs/smoke/results/`, which git ignores). Every
figure is stored in the table's units (percent, FW-MAE in pixels) beside the paper's, with the
values of each seed, their mean and sample standard deviation, the checkpoint it came from, and a
`provenance` block (command, profile, seeds, git commit, dataset settings, wall time).

Kept as one module (about 470 lines): the three tables share the evaluation of a checkpoint, the
seeds' summary, the Markdown and the results file; splitting them would repeat that plumbing three
times.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from adapgrasp_lite.training import artifacts, results
from adapgrasp_lite.core import intervals, profiles
from adapgrasp_lite.models import registry
from adapgrasp_lite.data import formats
from adapgrasp_lite.util import cpu_dispatch

TABLES = ("table1", "table2", "table3")
# The rows of the paper's Tables I and II, in its order (the baselines first).
TABLE_ORDER = ("ggcnn", "grcnn", "tfgrasp", "adapgrasp")
# metric key -> (column title, factor from the metrics' units to the table's, unit)
# The counts and spreads of `metrics.evaluate` each run keeps, from which the report computes
# 95 % intervals (a Wilson interval for GP and recall, a t interval for FW-MAE and FW-MRE).
COUNTS = ("n_kept", "n_correct", "n_gt", "n_covered", "fw_mae_std", "fw_mre_std")
COLUMNS = {"fw_mae": ("FW-MAE (pixel)", 1.0, "px"), "fw_mre": ("FW-MRE (%)", 100.0, "%"),
           "gp": ("GP (%)", 100.0, "%"), "recall": ("recall (%)", 100.0, "%"), "top1": ("top-1 (%)", 100.0, "%")}
TABLE_METRICS = {"table1": ("fw_mae", "fw_mre"), "table2": ("gp", "recall"), "table3": ("fw_mre", "gp")}
TITLES = {"table1": "Table I. FW-MAE and FW-MRE comparison", "table2": "Table II. GP comparison",
          "table3": "Table III. Ablation: with vs without grasp noise queries"}

# The paper's numbers (adapgrasp.txt, Sec. IV; real AdapGraspDataset, paper-size models, 50 epochs).
# The paper reports no recall: None.
PAPER = {
    "table1": {"ggcnn": {"fw_mae": 18.79, "fw_mre": 47.14}, "grcnn": {"fw_mae": 11.02, "fw_mre": 25.36},
               "tfgrasp": {"fw_mae": 12.96, "fw_mre": 35.92}, "adapgrasp": {"fw_mae": 2.72, "fw_mre": 7.07}},
    "table2": {"ggcnn": {"gp": 63.19}, "grcnn": {"gp": 87.29}, "tfgrasp": {"gp": 91.36},
               "adapgrasp": {"gp": 98.04}},
    # paper epoch -> arm -> metrics
    "table3": {10: {"no_dn": {"fw_mre": 10.71, "gp": 89.47}, "dn": {"fw_mre": 9.29, "gp": 91.56}},
               20: {"no_dn": {"fw_mre": 9.79, "gp": 93.05}, "dn": {"fw_mre": 8.79, "gp": 95.52}},
               30: {"no_dn": {"fw_mre": 8.09, "gp": 96.31}, "dn": {"fw_mre": 7.37, "gp": 97.84}},
               40: {"no_dn": {"fw_mre": 7.92, "gp": 96.53}, "dn": {"fw_mre": 7.25, "gp": 97.73}},
               50: {"no_dn": {"fw_mre": 7.57, "gp": 96.71}, "dn": {"fw_mre": 7.07, "gp": 98.04}}},
}
PAPER_EPOCHS = 50
ARMS = {"dn": True, "no_dn": False}


# --------------------------------------------------------------------------------------------
# Where things live
# --------------------------------------------------------------------------------------------

def results_dir(profile: str) -> Path:
    """`results/<profile>/` for book and paper; `runs/smoke/results/` (git-ignored) for smoke."""
    profiles.get(profile)
    if profile == "smoke":
        return artifacts.home() / "runs" / "smoke" / "results"
    return artifacts.home() / "results" / profile


def run_tag(seed: int = 0, dn: bool = True) -> str:
    """Run-folder suffix: '' for seed 0 with noise queries (the run chapter 07 shares), '_nodn', '_seedN'."""
    return ("" if dn else artifacts.NO_DN_TAG) + ("" if seed == 0 else f"_seed{seed}")


def checkpoint(model: str, profile: str, seed: int = 0, dn: bool = True, progress: bool = True) -> Path:
    """The final checkpoint of `model` (trained now if missing or unfinished)."""
    if model not in TABLE_ORDER:
        raise ValueError(f"unknown model {model!r}; choose one of {', '.join(TABLE_ORDER)}")
    opts = {"seed": seed}
    if not dn:
        opts["dn"] = False
    return artifacts.ensure_checkpoint(model, profile, tag=run_tag(seed, dn), progress=progress, **opts)


def _rel(path) -> str:
    p = Path(path).resolve()
    try:
        return str(p.relative_to(artifacts.home()))
    except ValueError:
        return str(p)


# --------------------------------------------------------------------------------------------
# Evaluation
# --------------------------------------------------------------------------------------------

def evaluate_checkpoint(path, data, pr_curve: bool = False, per_image: bool = False) -> dict:
    """Test-split metrics of one checkpoint (`evaluate.evaluate`, threshold 0.5) plus where they came
    from; with `per_image`, each image's counts at the PR thresholds (for the bootstrap of Table III)."""
    from adapgrasp_lite.training import evaluate

    det = evaluate.load_detector(path)
    res = evaluate.evaluate(det, data, "test", pr_curve=pr_curve, per_image=per_image)
    info = det.checkpoint_info
    res["checkpoint"] = _rel(path)
    res["epoch"] = int(info["epoch"])
    res["seed"] = int(info["settings"].get("seed", 0))
    res["epochs"] = int(info["settings"].get("epochs", info["epoch"]))
    return res


# metric -> (counts of a run: numerator, denominator) for the rates of Tables I-III
RATE_COUNTS = {"gp": ("n_correct", "n_kept"), "recall": ("n_covered", "n_gt")}
# metric -> (its spread key, the count it is a mean over, unit factor) for the mean errors
MEAN_COUNTS = {"fw_mae": ("fw_mae_std", "n_correct", 1.0), "fw_mre": ("fw_mre_std", "n_correct", 100.0)}


def metric_interval(runs: list, key: str, summary: dict) -> tuple[tuple | None, int | None]:
    """((lo, hi), counted) of a Table I-III number, always inside the quantity's range: over seeds
    when there are two or more (a t interval of the seed means on the logit scale for a rate, on the
    log scale for FW-MAE / FW-MRE: `intervals.rate_mean_interval`, `positive_mean_interval`), else
    from the one run's counts (Wilson for GP / recall; the log-scale t interval for FW-MAE / FW-MRE
    over the correct predictions). A t interval needs `intervals.MIN_T_N` values: below that it is
    ((nan, nan), counted) (`intervals.too_few(counted)`: "n too small"); (None, None) where the run
    kept no counts."""
    if summary.get("n", 0) >= 2:
        f = intervals.rate_mean_interval if key in RATE_COUNTS or key == "gp_at_recall50" else \
            intervals.positive_mean_interval
        return f(summary["mean"], summary["std"], summary["n"]), summary["n"]
    counts = (runs[0].get("counts") or {}) if runs else {}
    if key in RATE_COUNTS:
        k, n = (counts.get(c) for c in RATE_COUNTS[key])
        if k is None or not n:
            return None, None
        return intervals.wilson(k, n), int(n)
    if key in MEAN_COUNTS:
        sk, nk, f = MEAN_COUNTS[key]
        sd, n = counts.get(sk), counts.get(nk)
        if sd is None or not n or summary.get("mean") is None:
            return None, None
        return intervals.positive_mean_interval(summary["mean"], sd * f, int(n)), int(n)
    return None, None


# ----------------------------------------------------------------------------------------------
# Numbers, table by table
# ----------------------------------------------------------------------------------------------
def summarize(values) -> dict:
    """{"values", "mean", "std" (sample, ddof=1; None for one value), "n"} over the finite values.

    A metric with nothing to count (no kept or no correct prediction) is nan: stored as None in
    "values" and left out of the mean; "n" says how many seeds counted.
    """
    vals = [float(v) for v in values]
    ok = [v for v in vals if v is not None and np.isfinite(v)]
    return {"values": [None if not np.isfinite(v) else v for v in vals],
            "mean": float(np.mean(ok)) if ok else None,
            "std": float(np.std(ok, ddof=1)) if len(ok) > 1 else None, "n": len(ok)}


def _in_units(res: dict, key: str):
    v = res.get(key)
    return float("nan") if v is None else float(v) * COLUMNS[key][1]


def model_metrics(profile: str, seeds=(0,), models=TABLE_ORDER, progress: bool = True) -> dict:
    """model -> list (one per seed) of test metrics of its final checkpoint (trains what is missing)."""
    data = artifacts.ensure_dataset(profile, progress=progress)
    out = {}
    for m in models:
        out[m] = []
        for s in seeds:
            ck = checkpoint(m, profile, seed=s, progress=progress)
            out[m].append(evaluate_checkpoint(ck, data, pr_curve=True))
    return out


def snapshot_rows(epochs: int) -> list[tuple[float, int]]:
    """(fraction of the run, our epoch) of each Table III row for a run of `epochs` epochs.

    Our epoch is `train.snapshot_epochs`' round(fraction * epochs); when a short run maps
    several fractions to one epoch (smoke), that epoch appears once, under the largest fraction.
    """
    from adapgrasp_lite.training import train

    by_epoch = {max(1, int(round(f * epochs))): f for f in train.SNAPSHOT_FRACTIONS}
    return [(f, e) for e, f in sorted(by_epoch.items())]


def ablation_metrics(profile: str, seeds=(0,), progress: bool = True) -> dict:
    """arm ("dn" | "no_dn") -> rows {fraction, paper_epoch, epoch, epochs, per_seed: [metrics]}."""
    from adapgrasp_lite.models.checkpoint import load_checkpoint

    data = artifacts.ensure_dataset(profile, progress=progress)
    out = {}
    for arm, dn in ARMS.items():
        rows = {}
        for s in seeds:
            final = checkpoint("adapgrasp", profile, seed=s, dn=dn, progress=progress)
            epochs = int(load_checkpoint(final)["settings"]["epochs"])
            for f, e in snapshot_rows(epochs):
                # the last row is the final checkpoint itself (shipped runs keep no copy of it)
                snap = final if e == epochs else final.parent / f"checkpoint_epoch{e:02d}.pt"
                row = rows.setdefault(e, {"fraction": f, "paper_epoch": int(round(f * PAPER_EPOCHS)), "epoch": e,
                                          "epochs": epochs, "per_seed": []})
                if snap.exists():
                    row["per_seed"].append(evaluate_checkpoint(snap, data, per_image=True))
                elif profile in artifacts.SHIPPED_PROFILES:
                    # a shipped run trained across sessions may lack early snapshots (runs/long/README.md):
                    # its cells read "n/a" and the row says which file was not kept
                    row.setdefault("not_kept", []).append(_rel(snap))
                else:
                    raise FileNotFoundError(f"{snap} is missing: the run in {final.parent} kept no snapshot of "
                                            f"epoch {e}; delete the folder to retrain it")
        out[arm] = [rows[e] for e in sorted(rows)]
    return out


# --------------------------------------------------------------------------------------------
# Tables
# --------------------------------------------------------------------------------------------

def _provenance(table: str, profile: str, seeds, started: float) -> dict:
    """`artifacts.provenance` plus the hardware the evaluation ran on (training may have run elsewhere:
    each run's checkpoint records its own settings)."""
    import platform

    import torch

    cmd = f"adapgrasp reproduce {table} --profile {profile} --seeds {len(seeds)}"
    p = results.provenance(cmd, profile, list(seeds), data_dir=artifacts.dataset_dir(profile), started=started)
    p["hardware"] = {"device": torch.cuda.get_device_name(0) if torch.cuda.is_available() else "cpu",
                     "machine": platform.machine(), "cpus": os.cpu_count(), "torch_threads": torch.get_num_threads()}
    return p


def _cell(s: dict | None, digits: int = 2) -> str:
    if s is None or s.get("mean") is None:
        return "n/a"
    txt = f"{s['mean']:.{digits}f}"
    return txt + (f" ± {s['std']:.{digits}f}" if s.get("std") is not None else "")


def _cell_interval(row: dict, key: str) -> str:
    """'31.75 [27.6, 36.2]': our number with its 95 % interval (`metric_interval`) where it has one."""
    iv, counted = metric_interval(row.get("runs", []), key, row["ours"][key])
    text = _cell(row["ours"][key])
    if iv is not None and intervals.too_few(counted) and row["ours"][key].get("mean") is not None:
        return f"{text} [n too small: {counted}]"
    if iv is None or not all(np.isfinite(iv)):
        return text
    return f"{text} [{iv[0]:.1f}, {iv[1]:.1f}]"


def _paper(v) -> str:
    return "–" if v is None else f"{v:.2f}"


def build_table12(table: str, metrics: dict, profile: str, seeds, started: float) -> dict:
    """The Table I or II result dict from `model_metrics` output."""
    from adapgrasp_lite.core import metrics as _metrics

    keys = TABLE_METRICS[table]
    rows = []
    for m, per_seed in metrics.items():
        ours = {k: summarize([_in_units(r, k) for r in per_seed]) for k in keys}
        if table == "table2":  # GP where each model's own recall reaches 50 % (fair to low scorers)
            ours["gp_at_recall50"] = summarize([
                100.0 * _metrics.precision_at_recall(r["pr_curve"], 0.5) if "pr_curve" in r else float("nan")
                for r in per_seed])
        rows.append({"model": m, "method": registry.DISPLAY[m],
                     "ours": ours,
                     "paper": {k: PAPER[table].get(m, {}).get(k) for k in keys},
                     "runs": [{"seed": r["seed"], "checkpoint": r["checkpoint"], "epoch": r["epoch"],
                               "images": r.get("images"), "metrics": {k: r.get(k) for k in COLUMNS},
                               "counts": {k: r.get(k) for k in COUNTS},
                               **({"pr_curve": r["pr_curve"]} if table == "table2" and "pr_curve" in r else {})}
                              for r in per_seed]})
    out = {"table": table, "title": TITLES[table], "profile": profile, "seeds": list(seeds),
           "units": {k: COLUMNS[k][2] for k in keys}, "split": "test", "threshold": 0.5,
           "rows": rows, "provenance": _provenance(table, profile, seeds, started)}
    if table == "table2":
        out["gaw_ceiling"] = gaw_ceiling(profile)
    return out


def gaw_ceiling(profile: str) -> dict | None:
    """GP of an oracle with the exact rectangles and the noise-free GAW levels on the profile's test
    split (`data.synth.ceiling`): the most any detector can reach on these labels. None for a
    dataset without the generator's scene files (the real AdapGrasp dataset)."""
    from adapgrasp_lite.data.synth import ceiling

    try:
        return ceiling.gaw_ceiling(artifacts.dataset_dir(profile), "test")
    except FileNotFoundError:
        return None


def build_table3(ablation: dict, profile: str, seeds, started: float) -> dict:
    """The Table III result dict from `ablation_metrics` output."""
    keys = TABLE_METRICS["table3"]
    rows = []
    for i, dn_row in enumerate(ablation["dn"]):
        nd_row = ablation["no_dn"][i]
        pe = dn_row["paper_epoch"]
        row = {"paper_epoch": pe, "epoch": dn_row["epoch"], "epochs": dn_row["epochs"],
               "fraction": dn_row["fraction"]}
        not_kept = dn_row.get("not_kept", []) + nd_row.get("not_kept", [])
        if not_kept:
            row["not_kept"] = not_kept
        for arm, r in (("no_dn", nd_row), ("dn", dn_row)):
            row[arm] = {"ours": {k: summarize([_in_units(x, k) for x in r["per_seed"]]) for k in keys},
                        "paper": dict(PAPER["table3"].get(pe, {}).get(arm, {})),
                        "runs": [{"seed": x["seed"], "checkpoint": x["checkpoint"], "epoch": x["epoch"],
                                  "metrics": {k: x.get(k) for k in COLUMNS},
                                  "counts": {k: x.get(k) for k in COUNTS},
                                  **({"per_image": x["per_image"]} if "per_image" in x else {})}
                                 for x in r["per_seed"]]}
        row["dn_vs_no_dn"] = arm_comparison(row)
        rows.append(row)
    return {"table": "table3", "title": TITLES["table3"], "profile": profile, "seeds": list(seeds),
            "units": {k: COLUMNS[k][2] for k in keys}, "split": "test", "threshold": 0.5,
            "rows": rows, "provenance": _provenance("table3", profile, seeds, started)}


REGENERATE_TABLE3 = "adapgrasp reproduce table3 --profile {profile}"


def arm_comparison(row: dict, resamples: int | None = None, seed: int | None = None) -> dict:
    """DN minus no-DN at one Table III snapshot on the threshold-free scores (`core.bootstrap`: GP at
    50 % recall and best F1), paired over the test images, from the runs' per-image counts.

    Returns {"computed": False} where a run kept no per-image counts (results written before they
    were: regenerate with REGENERATE_TABLE3); {"computed": True, "predicts_nothing": {arm: bool}}
    where an arm keeps no prediction at any threshold (no score to compare: "not comparable");
    else that plus `bootstrap.paired_difference`'s fields (a = DN, b = no-DN)."""
    from adapgrasp_lite.core import bootstrap, metrics

    runs = {arm: row[arm].get("runs") or [] for arm in ARMS}
    if not all(runs.values()) or any("per_image" not in r for rr in runs.values() for r in rr):
        return {"computed": False}
    counts = {arm: [metrics.decode_image_counts(r["per_image"]) for r in rr] for arm, rr in runs.items()}
    out = {"computed": True, "predicts_nothing": {arm: bootstrap.predicts_nothing(c) for arm, c in counts.items()}}
    if any(out["predicts_nothing"].values()):
        return out
    out.update(bootstrap.paired_difference(counts["dn"], counts["no_dn"],
                                           bootstrap.RESAMPLES if resamples is None else resamples,
                                           bootstrap.SEED if seed is None else seed))
    return out


SCORE_NAMES = {"gp_at_recall50": "GP at 50 % recall", "best_f1": "best F1"}


def comparison_score(rows: list) -> str:
    """The one threshold-free score the Table III claim is judged on, for every snapshot alike:
    "gp_at_recall50" where both arms reach 50 % recall in every bootstrap resample of every compared
    snapshot, else "best_f1" (defined wherever an arm keeps a prediction)."""
    for r in rows:
        c = r.get("dn_vs_no_dn") or {}
        if c.get("computed") and "scores" in c:
            s = c["scores"]["gp_at_recall50"]
            if s["undefined"] or s["value"] is None:
                return "best_f1"
    return "gp_at_recall50"


def _comparison_cell(c: dict | None, score: str) -> str:
    """'+3.1 [-2.0, +8.4]' (points): DN minus no-DN on `score` with its bootstrap interval."""
    if not c or not c.get("computed"):
        return "not computed"
    if any(c["predicts_nothing"].values()):
        return "not comparable (" + " and ".join(a.replace("_", "-").upper() for a, v in c["predicts_nothing"].items()
                                                 if v) + " predicts nothing)"
    s = c["scores"][score]
    if s["value"] is None or s["lo"] is None:
        return "n/a"
    return f"{100 * s['value']:+.1f} [{100 * s['lo']:+.1f}, {100 * s['hi']:+.1f}]"


def to_markdown(res: dict) -> str:
    """A Markdown table of a result dict, the paper's numbers beside ours, and a provenance line."""
    keys = TABLE_METRICS[res["table"]]
    lines = [f"**{res['title']}** (ours: profile `{res['profile']}`, seeds {res['seeds']}, test split)", ""]
    if res["table"] in ("table1", "table2"):
        head = ["Method"] + [f"{COLUMNS[k][0]} {w}" for k in keys for w in ("paper", "ours")]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        extra = res["table"] == "table2"
        if extra:
            head.append("GP (%) at 50 % recall, ours")
            lines[-2:] = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in res["rows"]:
            cells = [r["method"]] + [c for k in keys for c in (_paper(r["paper"][k]), _cell_interval(r, k))]
            if extra:
                cells.append(_cell(r["ours"].get("gp_at_recall50")))
            lines.append("| " + " | ".join(cells) + " |")
        c = res.get("gaw_ceiling")
        if extra and c:
            lines += ["", f"GAW ceiling: an oracle that predicts every ground-truth rectangle with its noise-free "
                          f"GAW level reaches GP {100 * c['gp']:.1f} % on these labels ({c['n_grasps']} grasps; "
                          f"the annotators' noise moved the level of the rest): the most any detector can reach."]
    else:
        head = ["Epochs (paper)", "ours: epoch"] + [f"{arm} {COLUMNS[k][0]} {w}" for arm in ("no-DN", "DN")
                                                    for k in keys for w in ("paper", "ours")] + \
               ["DN − no-DN, threshold-free (points)"]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        score = comparison_score(res["rows"])
        head[-1] = f"DN − no-DN, {SCORE_NAMES[score]} (points)"
        lines[-2] = "| " + " | ".join(head) + " |"
        for r in res["rows"]:
            cells = [str(r["paper_epoch"]), f"{r['epoch']} of {r['epochs']}"]
            for arm in ("no_dn", "dn"):
                cells += [c for k in keys for c in (_paper(r[arm]["paper"].get(k)), _cell_interval(r[arm], k))]
            cells.append(_comparison_cell(r.get("dn_vs_no_dn"), score))
            lines.append("| " + " | ".join(cells) + " |")
        gaps = [f"epoch {r['epoch']} ({', '.join(r['not_kept'])})" for r in res["rows"] if r.get("not_kept")]
        if gaps:
            lines += ["", "n/a where the run kept no snapshot: " + "; ".join(gaps) + " (a run trained across "
                      "sessions; runs/long/README.md)."]
    p = res["provenance"]
    lines += ["", f"Made by `{p['command']}` at commit `{p['git_commit']}` on {p['date']} "
                  f"({p['wall_time_s']} s). Mean ± sample standard deviation over seeds where there are several; "
                  f"in brackets the 95 % interval (one seed: Wilson for GP and recall over the predictions, a t "
                  f"interval on the log scale for FW-MAE and FW-MRE over the correct ones; several seeds: t over the "
                  f"seeds, on the logit scale for a rate and the log scale for an error; no t interval over fewer "
                  f"than {intervals.MIN_T_N} values: 'n too small')."]
    if res["table"] == "table3":
        from adapgrasp_lite.core import bootstrap

        lines += ["", f"DN − no-DN: GP at 50 % recall (best F1 where an arm's recall does not reach 50 % in every "
                      f"resample of some snapshot) over the PR thresholds, with a paired percentile bootstrap over the test images "
                      f"({bootstrap.RESAMPLES} resamples, seed {bootstrap.SEED}); 'not computed': the results predate "
                      f"per-image counts, regenerate with `{REGENERATE_TABLE3.format(profile=res['profile'])}`."]
    return "\n".join(lines) + "\n"


def write(res: dict) -> tuple[Path, Path]:
    """Write `results_dir(profile)/<table>.json` and `.md` atomically; return the two paths."""
    d = results_dir(res["profile"])
    j = results.write(d / f"{res['table']}.json", res, to_markdown(res))
    return j, j.with_suffix(".md")


def load(table: str, profile: str) -> dict | None:
    """A written result dict, or None if that table was not reproduced for `profile`."""
    import json

    p = results_dir(profile) / f"{table}.json"
    return json.loads(p.read_text()) if p.exists() else None


def run(tables=TABLES, profile: str = "book", seeds: int = 1, progress: bool = True) -> dict:
    """Reproduce `tables` for `profile` with seeds 0..seeds-1; write and return {table: result dict}."""
    profiles.get(profile)
    tables = list(TABLES if tables in ("all", None) else ([tables] if isinstance(tables, str) else tables))
    bad = [t for t in tables if t not in TABLES]
    if bad:
        raise ValueError(f"unknown table {bad[0]!r}; choose one of {', '.join(TABLES)} or all")
    if int(seeds) < 1:
        raise ValueError(f"--seeds must be >= 1, got {seeds}")
    cpu_dispatch.require_portable("adapgrasp reproduce")
    seed_list = list(range(int(seeds)))
    out = {}
    if "table1" in tables or "table2" in tables:
        started = time.time()
        mm = model_metrics(profile, seed_list, progress=progress)
        for t in ("table1", "table2"):
            if t in tables:
                out[t] = build_table12(t, mm, profile, seed_list, started)
                write(out[t])
    if "table3" in tables:
        started = time.time()
        out["table3"] = build_table3(ablation_metrics(profile, seed_list, progress=progress), profile, seed_list,
                                     started)
        write(out["table3"])
    return out


# The simulated robot experiments, reachable from `reproduce` too: `adapgrasp reproduce table5`
# is `adapgrasp sim table5` with the profile's checkpoints (not part of `all`, which is Tables I-III).
SIM_EXPERIMENTS = ("table4", "table5", "fig5", "fig6", "safety-table1", "safety-table2")


def main(args) -> int:
    """`adapgrasp reproduce TABLE --profile P --seeds N`; TABLE may also name a simulated experiment."""
    from adapgrasp_lite.training.train import CheckpointError

    table = args.table
    if table in SIM_EXPERIMENTS:
        import argparse

        from adapgrasp_lite.experiments import adapgrasp_sim as experiments

        return experiments.main(argparse.Namespace(experiment=table, model=None, profile=args.profile,
                                                   trials=None, workers=2))
    from adapgrasp_lite.util import errors

    if table != "all" and table not in TABLES:
        return errors.fail("reproduce", f"unknown table {table!r}; choose one of "
                                        f"{', '.join((*TABLES, 'all', *SIM_EXPERIMENTS))}", 2)
    if args.profile not in profiles.PROFILES:
        return errors.fail("reproduce", f"unknown profile {args.profile!r}; choose one of "
                                        f"{', '.join(profiles.NAMES)}", 2)
    if args.seeds < 1:
        return errors.fail("reproduce", f"--seeds must be >= 1, got {args.seeds}", 2)
    try:
        res = run(table, args.profile, args.seeds, progress=True)
    except (FileNotFoundError, CheckpointError, ValueError) as e:
        return errors.fail("reproduce", e)
    for t, r in res.items():
        print(to_markdown(r))
        print(f"wrote {results_dir(args.profile) / (t + '.json')} and .md\n")
    return 0


# --------------------------------------------------------------------------------------------
# Figures for chapter 08
# --------------------------------------------------------------------------------------------

def plot_table3(res: dict, axes=None):
    """GP and FW-MRE against the (paper-scale) epoch, with and without noise queries, ours and the paper's."""
    import matplotlib.pyplot as plt

    if axes is None:
        _, axes = plt.subplots(1, 2, figsize=(6.8, 3.2))   # util.plotting.PAGE_WIDTH
    x = [r["paper_epoch"] for r in res["rows"]]
    for ax, k in zip(axes, ("gp", "fw_mre")):
        for arm, col, name in (("dn", "tab:green", "with noise queries"), ("no_dn", "tab:red", "without")):
            m = np.array([np.nan if r[arm]["ours"][k]["mean"] is None else r[arm]["ours"][k]["mean"]
                          for r in res["rows"]])
            sd = np.array([0.0 if r[arm]["ours"][k]["std"] is None else r[arm]["ours"][k]["std"] for r in res["rows"]])
            ax.errorbar(x, m, yerr=sd, color=col, marker="o", capsize=3, label=f"ours, {name}")
            pe = sorted(PAPER["table3"])
            ax.plot(pe, [PAPER["table3"][e][arm][k] for e in pe], color=col, ls="--", alpha=0.6,
                    label=f"paper, {name}")
        ax.set_xlabel(f"epoch, paper scale (ours: {res['rows'][-1]['epochs']} epochs in all)")
        ax.set_ylabel(COLUMNS[k][0])
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=9)
    return axes


def plot_pr_curves(res: dict, ax=None):
    """Grasp precision against grasp recall as the score threshold varies (Table II runs, seed 0)."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6.8, 4.4))   # util.plotting.PAGE_WIDTH
    for r in res["rows"]:
        pr = r["runs"][0].get("pr_curve")
        if not pr:
            continue
        t, p, rc = (np.array([np.nan if v is None else v for v in pr[k]], dtype=float)
                    for k in ("thresholds", "precision", "recall"))
        line, = ax.plot(rc * 100, p * 100, label=r["method"])
        at = np.argmin(np.abs(t - res.get("threshold", 0.5)))
        ax.plot(rc[at] * 100, p[at] * 100, "o", color=line.get_color())
    ax.set_xlabel("grasp recall (%)")
    ax.set_ylabel("GP (%)")
    ax.set_title("score threshold 0 -> 1 (dot: 0.5)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=9)
    return ax


def quality_fit(profile: str, n_images: int = 16, seed: int = 0) -> dict:
    """baseline -> `PixelwiseDetector.map_statistics` on the first `n_images` test images (trains what is missing)."""
    from adapgrasp_lite.models import baselines
    from adapgrasp_lite.data import datasets
    from adapgrasp_lite.training import evaluate

    data = artifacts.ensure_dataset(profile, progress=False)
    out = {}
    for m in baselines.NAMES:
        det = evaluate.load_detector(checkpoint(m, profile, seed=seed, progress=False))
        ds = datasets.AdapGraspDataset(data, "test", input_size=tuple(det.config["input_size"]))
        images, targets = datasets.collate([ds[i] for i in range(min(n_images, len(ds)))])
        out[m] = det.map_statistics(images, targets)
    return out


def example_predictions(profile: str, n_images: int = 3, seed: int = 0, threshold: float = 0.5, topk: int = 10):
    """The first `n_images` test images, their labels and each model's predictions (trains what is missing).

    Returns (images [RGB uint8], ground truths [(K, 7)], {model: [prediction dicts]}).
    """
    from adapgrasp_lite.training import evaluate

    data = artifacts.ensure_dataset(profile, progress=False)
    files = sorted((Path(data) / "test_img").glob("*.png"))[:n_images]
    if not files:
        raise FileNotFoundError(f"{data}/test_img holds no images")
    images = [evaluate.read_image(f) for f in files]
    gts = [formats.load_adapgrasp_label(Path(data) / "test_label" / f"{f.stem}.json")[0] for f in files]
    preds = {}
    for m in TABLE_ORDER:
        det = evaluate.load_detector(checkpoint(m, profile, seed=seed, progress=False))
        preds[m] = [evaluate.predict_image(det, im, threshold=threshold, topk=topk) for im in images]
    return images, gts, preds


def plot_predictions(images, gts, preds: dict):
    """A grid: one row per source (the labels, then each model), one column per image (at most three).

    Each panel draws the grasps in GAW colours with FGW jaws; the row's name is in each title.
    The grid is `plotting.PAGE_WIDTH` wide, each panel 4:3 like the 640 x 480 images.
    """
    import matplotlib.pyplot as plt

    from adapgrasp_lite.core import grasp
    from adapgrasp_lite.util import plotting

    images = list(images)[:plotting.MAX_COLUMNS]
    rows = ["labels"] + list(preds)
    fig, axes = plt.subplots(len(rows), len(images), squeeze=False,
                             figsize=plotting.panels_figsize(len(rows) * len(images), len(images), (4, 3)))
    for j, im in enumerate(images):
        for i, c in enumerate(rows):
            ax = axes[i, j]
            ax.imshow(im)
            g = gts[j] if c == "labels" else preds[c][j]["grasps"]
            if len(g):
                grasp.plot_grasps(ax, g, linewidth=0.8)
            ax.set_axis_off()
            ax.set_title(f"{'labels' if c == 'labels' else registry.DISPLAY[c]}, image {j + 1}", fontsize=9)
    fig.tight_layout()
    return fig
