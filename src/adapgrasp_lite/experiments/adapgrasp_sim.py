"""The simulated robot experiments: AdapGrasp Tables IV and V, Figs. 5 and 6 (and the safety tables' entry).

`adapgrasp sim table4|table5|fig5|fig6|safety-table1|safety-table2 --model CKPT --profile P
[--trials N] [--workers W]` dispatches through `EXPERIMENTS`. Each AdapGrasp experiment is a
list of `TrialSpec`s run by `run_trials` in parallel worker processes (one detector per worker);
a trial is one fresh scene: render, detect, Algorithm 1 (`execution.adapgrasp_execution`),
execute with the simulated gripper, and the outcome the dynamics gave (`run_trial`).
Results go to `results/<profile>/<name>.json` (with `artifacts.provenance`) and a Markdown
table beside it; `run_named` is the same run for the chapters.

`--model oracle` replaces the detector by the scene's own annotation (`oracle_prediction`): a
control that separates the physics and the annotation from the model (files `<name>-oracle`).

Executor conventions (`run_trial`): the robot frame is the simulation's world frame, so
T_c^r = cam_to_world; the first executed grasp of a trial decides its outcome (a damaged or
dropped object is not retried); the strategy without FGW closes to `force_threshold()`.

Seeds: trial i of cell c uses seed `base_seed + 1000 * c + i`; the with/without variants of
an experiment see the same scenes.

The paper's numbers and the Markdown tables are `experiments.adapgrasp_tables`, why a trial
failed `experiments.adapgrasp_failures`; the trial itself is `experiments.adapgrasp_trials`.
"""
from __future__ import annotations

import hashlib
import importlib
import json
import re
import time
from pathlib import Path

from adapgrasp_lite.training import artifacts, results
from adapgrasp_lite.training import reuse as results_reuse
from adapgrasp_lite.core import catalogue as synth
from adapgrasp_lite.core import profiles
from adapgrasp_lite.util import cpu_dispatch, errors, workers as worker_pool
from adapgrasp_lite.policy.execution import DEFAULT_THRESHOLD, RELATIVE, TOP_K, force_threshold
from adapgrasp_lite.experiments.adapgrasp_trials import ORACLE, TrialSpec, count_outcomes, run_trials
from adapgrasp_lite.experiments.adapgrasp_tables import figure_markdown, table4_markdown, table5_markdown

# name -> "module:function(args) -> int"
EXPERIMENTS = {
    "table4": "experiments.adapgrasp_sim:table4_main",
    "table5": "experiments.adapgrasp_sim:table5_main",
    "fig5": "experiments.adapgrasp_sim:fig5_main",
    "fig6": "experiments.adapgrasp_sim:fig6_main",
    "safety-table1": "experiments.clutter:table1_main",
    "safety-table2": "experiments.clutter:table2_main",
}

FIG5_OBJECTS = ("apple", "plastic_cup", "toothpaste")
FIG6_OBJECTS = ("eggplant", "banana", "screwdriver", "spoon")


# --------------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------------
def results_dir(profile: str) -> Path:
    profiles.get(profile)
    return artifacts.home() / "results" / profile


def write_results(name: str, profile: str, payload: dict, markdown: str) -> Path:
    """Write results/<profile>/<name>.json and .md atomically; returns the JSON path."""
    return results.write(results_dir(profile) / f"{name}.json", payload, markdown)


def load_results(name: str, profile: str) -> dict:
    """The JSON a previous `adapgrasp sim <name>` wrote for `profile`."""
    f = results_dir(profile) / f"{name}.json"
    if not f.exists():
        raise FileNotFoundError(f"{f} does not exist: run `adapgrasp sim {name} --profile {profile}`")
    return json.loads(f.read_text())


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------
def model_suffix(model) -> str:
    """What a results file name adds for the detector that made it: "" for the profile's own
    model (no --model), "-oracle" for the annotation control, else "-<run folder>-<checkpoint
    stem>-<8 hex of the absolute path>", so that results of different models never overwrite
    each other (or the profile's)."""
    if model is None:
        return ""
    if model == ORACLE:
        return "-oracle"
    p = Path(model)
    slug = re.sub(r"[^A-Za-z0-9_.-]+", "_", f"{p.parent.name}-{p.stem}".strip("-"))[:60]
    digest = hashlib.sha256(str(p.resolve()).encode("utf-8", "surrogateescape")).hexdigest()[:8]
    return f"-{slug}-{digest}"


# `--trials` is bounded through the time it implies: trials x FASTEST_TRIAL_S per worker (a trial
# steps the physics of a whole grasp, well over 10 ms) is a lower bound, refused above MAX_SIM_S;
# 10**12 trials would otherwise start building a list of 10**12 trial specifications.
FASTEST_TRIAL_S = 0.01
MAX_SIM_S = 30 * 86400


def main(args) -> int:
    """`adapgrasp sim NAME ...`: look NAME up in EXPERIMENTS and call its `module:function(args)`."""
    name = args.experiment
    if name not in EXPERIMENTS:
        return errors.fail("sim", f"unknown experiment {name!r}; choose one of {', '.join(EXPERIMENTS)}", 2)
    try:
        profiles.get(args.profile)
    except ValueError as e:
        return errors.fail("sim", str(e), 2)
    if getattr(args, "trials", None) is not None and args.trials < 1:
        return errors.fail("sim", f"--trials must be >= 1, got {args.trials}", 2)
    if getattr(args, "trials", None) is not None:
        est = args.trials * FASTEST_TRIAL_S / max(1, int(getattr(args, "workers", 1) or 1))
        if est > MAX_SIM_S:
            years = est / (365.25 * 86400)
            shown = f"{years:.3g} years" if years >= 1 else f"{est / 86400:.0f} days"
            return errors.fail("sim", f"--trials {args.trials} would take at least {shown} ({FASTEST_TRIAL_S:g} s a "
                                      f"trial per worker, faster than any trial here runs); the cap is "
                                      f"{MAX_SIM_S // 86400} days", 2)
    if getattr(args, "workers", 2) is not None:
        try:
            args.workers = worker_pool.cap(args.workers)
        except errors.UsageError as e:
            return errors.fail("sim", e, 2)
    model = getattr(args, "model", None)
    if model is not None and model != ORACLE and not Path(model).is_file():
        return errors.fail("sim", f"--model {model}: no such checkpoint file (or '{ORACLE}' for the annotation control)", 2)
    mod, fn = EXPERIMENTS[name].split(":")
    try:
        func = getattr(importlib.import_module(f"adapgrasp_lite.{mod}"), fn)
    except (ImportError, AttributeError) as e:
        return errors.fail("sim", f"experiment {name!r} is not available ({mod}:{fn}: {e})", 1)
    try:
        return int(func(args) or 0)
    except (FileNotFoundError, ValueError) as e:
        return errors.fail("sim", str(e), 1)


# --------------------------------------------------------------------------------------------
# The experiments
# --------------------------------------------------------------------------------------------
def _seed(base: int, cell: int, i: int) -> int:
    return int(base + 1000 * cell + i)


def table5(models: dict, trials: int, workers: int = 2, seed: int = 0, categories=None,
           progress: bool = True) -> dict:
    """AdapGrasp Table V: each category x `trials`, the model with FGW & GAW vs the one without.

    models: {"with": ckpt, "without": ckpt}. "without" orders by score (its GAW is uniform) and
    closes to the force threshold; "with" orders by GAW and closes to FGW. Same scenes for both.
    Returns {"rows": {variant: counts}, "per_category": {variant: {name: counts}}, "trials": [...]}.
    """
    cats = list(range(len(synth.CATALOGUE))) if categories is None else list(categories)
    variants = {"without": dict(use_fgw=False, order="score"), "with": dict(use_fgw=True, order="gaw")}
    specs = [TrialSpec(model=models[v], categories=(c,), seed=_seed(seed, c, i), label=v, **kw)
             for v, kw in variants.items() for c in cats for i in range(trials)]
    res = run_trials(specs, workers, progress, desc="table5")
    out = {"rows": {}, "per_category": {}, "trials": [_slim(r) for r in res]}
    for v in variants:
        rv = [r for r in res if r["label"] == v]
        out["rows"][v] = count_outcomes(rv)
        out["per_category"][v] = {synth.CATEGORY_NAMES[c]: count_outcomes([r for r in rv if r["categories"] == [c]])
                                  for c in cats}
    return out


def table4(model: str, trials: int, workers: int = 2, seed: int = 0, progress: bool = True) -> dict:
    """AdapGrasp Table IV: unseen categories (`synth.UNSEEN_IDS`), single- and multi-object scenes.

    Single: `trials` scenes of one unseen object (cycling through the unseen categories).
    Multi: `trials` scenes of the unseen split's kind (`synth.scene.sample_scene(unseen=True)`) with
    2 or 3 objects; one grasp per scene, on whatever object Algorithm 1 picks.
    """
    unseen = list(synth.UNSEEN_IDS)
    single = [TrialSpec(model=model, categories=(unseen[i % len(unseen)],), seed=_seed(seed, 100, i), label="single")
              for i in range(trials)]
    multi = [TrialSpec(model=model, categories=(), seed=_seed(seed, 200, i), label="multi", scene="multi-unseen")
             for i in range(trials)]
    res = run_trials(single + multi, workers, progress, desc="table4")
    return {"rows": {k: count_outcomes([r for r in res if r["label"] == k]) for k in ("single", "multi")},
            "trials": [_slim(r) for r in res]}


def fig5(model: str, trials: int = 1, workers: int = 2, seed: int = 0, progress: bool = True) -> dict:
    """AdapGrasp Fig. 5: rigid without FGW, compliant without FGW, compliant with FGW on three objects.

    The same detection (the FGW model) and grasp position in every column; only the gripper and
    the closing rule change. Returns per object and column the trials (peak force, damage limit, outcome).
    Every trial records its force trace and image; only the trial each object's row shows keeps
    them (`fig5_shown`: the first whose fingers touched the object in every column), so the
    figure never draws a grasp that missed while another one touched.
    """
    cols = {"rigid, no FGW": dict(gripper="rigid", use_fgw=False),
            "compliant, no FGW": dict(gripper="compliant", use_fgw=False),
            "compliant, FGW": dict(gripper="compliant", use_fgw=True)}
    specs = [TrialSpec(model=model, categories=(synth.category(name)["id"],), seed=_seed(seed, 300 + j, i),
                       label=f"{name}|{col}", keep_frames=True, trace=True, **kw)
             for j, name in enumerate(FIG5_OBJECTS) for col, kw in cols.items() for i in range(trials)]
    res = run_trials(specs, workers, progress, desc="fig5")
    return {"columns": list(cols), "objects": list(FIG5_OBJECTS),
            "trials": keep_shown(res, fig5_shown(res, FIG5_OBJECTS, list(cols)))}


def touched(r: dict) -> bool:
    """Whether a trial's fingers pressed on the object at some step of its force trace (N > 0)."""
    return any(f > 0 for s in r.get("trace", ()) for f in s["force"])


def fig5_shown(trials: list, objects, columns) -> dict:
    """{object: the seed of the trial its Fig. 5 row shows}: the first trial (in run order) whose
    fingers touched the object (`touched`) in every column; where none did, the one that touched
    in the most columns (the first of those). Trials of a row share their seed across columns
    (`label` "object|column"); an object without trials is left out."""
    shown = {}
    for obj in objects:
        seeds = list(dict.fromkeys(r["seed"] for r in trials if r["label"].split("|")[0] == obj))
        if not seeds:
            continue
        hits = {sd: sum(touched(r) for r in trials if r["seed"] == sd and r["label"].split("|")[0] == obj
                        and r["label"].split("|", 1)[1] in columns) for sd in seeds}
        shown[obj] = max(seeds, key=lambda sd: (hits[sd], -seeds.index(sd)))
    return shown


def keep_shown(trials: list, shown: dict) -> list:
    """`trials` with the force trace, image and detection kept only on the trials that Fig. 5
    shows (`shown`: {object: seed}); the others keep their outcome and numbers."""
    out = []
    for r in trials:
        if shown.get(r["label"].split("|")[0]) != r["seed"]:
            r = {k: v for k, v in r.items() if k not in ("trace", "rgb", "prediction")}
        out.append(r)
    return out


def fig6(models: dict, trials: int = 1, workers: int = 2, seed: int = 0, progress: bool = True) -> dict:
    """AdapGrasp Fig. 6: where the grasp lands with and without GAW, on four elongated objects.

    Columns: "without GAW" (the model trained without FGW & GAW: score order, force closing),
    "with GAW" (the full model, GAW order, FGW), and "GAW ignored" (the full model in score
    order with FGW: isolates the ordering). Same scenes in every column.
    """
    cols = {"without GAW": dict(model=models["without"], use_fgw=False, order="score"),
            "GAW ignored": dict(model=models["with"], use_fgw=True, order="score"),
            "with GAW": dict(model=models["with"], use_fgw=True, order="gaw")}
    specs = [TrialSpec(categories=(synth.category(name)["id"],), seed=_seed(seed, 400 + j, i),
                       label=f"{name}|{col}", keep_frames=(i == 0), **kw)
             for j, name in enumerate(FIG6_OBJECTS) for col, kw in cols.items() for i in range(trials)]
    res = run_trials(specs, workers, progress, desc="fig6")
    return {"columns": list(cols), "objects": list(FIG6_OBJECTS), "trials": res}


def _slim(r: dict) -> dict:
    """A trial result without its image arrays (for JSON)."""
    return {k: v for k, v in r.items() if k not in ("rgb", "prediction")}


# --------------------------------------------------------------------------------------------
# CLI entries
# --------------------------------------------------------------------------------------------
def default_trials(name: str, profile: str) -> int:
    """Trials per cell of experiment `name` in `profile` (the profile's sim_trials, table4_trials, figure_trials)."""
    prof = profiles.get(profile)
    if name == "table5":
        return prof.sim_trials
    return prof.table4_trials if name == "table4" else prof.figure_trials


def resolve_models(profile: str, model: str | None = None, need_without: bool = True, progress: bool = True) -> dict:
    """{"with": ckpt, "without": ckpt or None}: `model` (or the profile's checkpoint) and the
    profile's model trained without FGW & GAW; ORACLE for both when model is ORACLE."""
    if model == ORACLE:
        return {"with": ORACLE, "without": ORACLE}
    if model is None:
        with_ = str(artifacts.ensure_checkpoint("adapgrasp", profile, progress=progress))
    else:
        with_ = str(model)
    without = None
    if need_without:
        without = str(artifacts.ensure_checkpoint("adapgrasp", profile, tag=artifacts.NO_FGW_GAW_TAG, fgw_gaw=False,
                                                  progress=progress))
    return {"with": with_, "without": without}


def checkpoint_info(path: str) -> dict:
    """What a results file records of a detector: its epoch and training settings (profile, epochs,
    FGW & GAW on or off, the dataset generator settings); {"oracle": True} for the control."""
    if path == ORACLE:
        return {"oracle": True}
    from adapgrasp_lite.models.checkpoint import load_checkpoint

    st = load_checkpoint(path)
    s = st["settings"]
    return {"path": str(path), "epoch": st["epoch"], "profile": s.get("profile"), "epochs": s.get("epochs"),
            "preset": s.get("preset"), "fgw_gaw": s.get("fgw_gaw"), "dn": s.get("dn"),
            "dataset": s.get("dataset", {}).get("settings")}


def run_named(name: str, profile: str, model: str | None = None, trials: int | None = None, workers: int = 2,
              progress: bool = True, categories=None, write: bool = True, baseline: str | None = None,
              tag: str = "", reuse: bool = False) -> dict:
    """Run experiment `name` (table4 | table5 | fig5 | fig6) as `adapgrasp sim NAME` does and
    return its payload; with `write`, also results/<profile>/<name>.json (provenance) and .md.

    `categories` restricts Table V to some category ids (the smoke profile's chapters use it; the
    payload records it). The files are named <name><model_suffix(model)><tag>: <name>-oracle for
    the control, a suffix naming the checkpoint for --model.
    `baseline` overrides the "without FGW & GAW" checkpoint of Table V and Fig. 6 (default: the
    profile's model trained without them); `tag` is appended to the results file name.
    `reuse` (with `write`, all categories): return the existing results file instead of running,
    where a rerun here would write the same bits (`training.reuse.refusal`: its recorded inputs
    are this build's), with "reused" (the line to show); a run then has "not_reused" (why not).
    """
    if name not in ("table4", "table5", "fig5", "fig6"):
        raise ValueError(f"unknown AdapGrasp experiment {name!r}; choose table4, table5, fig5 or fig6")
    cpu_dispatch.require_portable(f"adapgrasp sim {name}")
    t0 = time.time()
    prof = profiles.get(profile)
    n = default_trials(name, profile) if trials is None else int(trials)
    if n < 1:
        raise ValueError(f"trials must be >= 1, got {n}")
    need = name in ("table5", "fig6") and baseline is None
    models = resolve_models(profile, model, need_without=need, progress=progress)
    if baseline is not None:
        models["without"] = str(baseline)
    cmd = f"adapgrasp sim {name} --profile {profile} --trials {n} --workers {workers}"
    if model is not None:
        cmd += f" --model {model}"
    if baseline is not None:   # not a CLI option: name the library call that made the file
        cmd = (f"python -c \"from adapgrasp_lite.experiments import adapgrasp_sim as experiments; experiments.run_named({name!r}, {profile!r}, "
               f"model={model!r}, baseline={str(baseline)!r}, trials={n}, workers={workers}, tag={tag!r})\"")
    fname = name + model_suffix(model) + tag   # a run of another model never overwrites the profile's
    source, not_reused = results_reuse.source_digest(), None   # the code that runs: its digest now
    if reuse and write:
        stored = results_dir(profile) / f"{fname}.json"
        not_reused = f"{stored.name} does not exist" if categories is None else "a run of some categories only"
        if stored.exists() and categories is None:
            old = json.loads(stored.read_text())
            ckpts = [v for v in models.values() if v not in (None, ORACLE)]
            not_reused = ("it holds some categories only" if old.get("categories") is not None
                          else results_reuse.refusal(old, profile, cmd, ckpts))
            if not_reused is None:
                md = {"table5": table5_markdown, "table4": table4_markdown}.get(name, figure_markdown)(old)
                return {**old, "results_file": artifacts.project_relative(stored), "markdown": md,
                        "reused": results_reuse.describe(old)}
    if name == "table5":
        payload = table5(models, n, workers, seed=prof.seed, categories=categories, progress=progress)
        md = table5_markdown(payload)
    elif name == "table4":
        payload = table4(models["with"], n, workers, seed=prof.seed, progress=progress)
        md = table4_markdown(payload)
    else:
        f = (fig5(models["with"], n, workers, seed=prof.seed, progress=progress) if name == "fig5"
             else fig6(models, n, workers, seed=prof.seed, progress=progress))
        payload, md = f, figure_markdown(f)
    data = artifacts.dataset_dir(profile)
    meta = {"models": models, "model_info": {k: checkpoint_info(v) for k, v in models.items() if v is not None},
            "trials_per_cell": n, "categories": None if categories is None else list(categories),
            "force_threshold_N": force_threshold(), "threshold": DEFAULT_THRESHOLD, "relative": RELATIVE,
            "top_k": TOP_K,
            "provenance": results.provenance(cmd, profile, [prof.seed], data_dir=data if data.exists() else None,
                                               started=t0, source=source)}
    payload.update(meta)
    if not_reused is not None:
        payload["not_reused"] = not_reused
    if write:
        slim = {**payload, "trials": [_slim(r) for r in payload["trials"]]}
        payload["results_file"] = artifacts.project_relative(write_results(fname, profile, slim, md))
    payload["markdown"] = md
    return payload


def _cli(name: str):
    def entry(args) -> int:
        r = run_named(name, args.profile, model=args.model, trials=args.trials, workers=args.workers)
        print(r["markdown"])
        print(f"wrote {r['results_file']}")
        return 0

    entry.__name__ = f"{name}_main"
    entry.__doc__ = f"`adapgrasp sim {name}`: see `run_named`."
    return entry


table4_main, table5_main, fig5_main, fig6_main = (_cli(n) for n in ("table4", "table5", "fig5", "fig6"))


