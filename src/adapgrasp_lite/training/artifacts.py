"""Shared artifacts: the generated dataset and trained checkpoints of a profile, and provenance.

Chapters and commands call `ensure_dataset(profile)` and `ensure_checkpoint(model, profile)`;
the first caller builds, later callers reuse. Everything lives under the repository root
(or $ADAPGRASP_HOME): `data/generated/<profile>/`, `runs/<profile>/<model><tag>/`.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

from adapgrasp_lite.core import profiles
# The project root and the code's commit live in `project` (the lowest layer); chapters and
# commands reach them as `artifacts.home()` etc., as they reach every other shared artifact.
from adapgrasp_lite.util.project import git_commit, home, project_relative  # noqa: F401
from adapgrasp_lite.util import errors


def dataset_dir(profile: str) -> Path:
    profiles.get(profile)
    return home() / "data" / "generated" / profile


def ensure_dataset(profile: str, workers: int | None = None, progress: bool = True) -> Path:
    """Generate the profile's simulated dataset unless a complete one with the same settings exists."""
    from adapgrasp_lite.data import synth

    p = profiles.get(profile)
    return Path(synth.generate(dataset_dir(profile), images=p.images, seed=p.seed, workers=workers,
                               progress=progress))


def run_dir(model: str, profile: str, tag: str = "") -> Path:
    profiles.get(profile)
    return home() / "runs" / profile / f"{model}{tag}"


# Profiles whose checkpoints are trained once and committed under runs/<profile>/ (model weights,
# log.jsonl, run.json): the chapters and CI evaluate them and never train them.
SHIPPED_PROFILES = ("book",)
# Shipped weights are stored in half precision when evaluating them moves no val metric by more
# than this (`ship_run` measures it and keeps full precision otherwise).
HALF_TOLERANCE = 1e-3


class ShippedCheckpointError(RuntimeError):
    """A shipped checkpoint is missing or was trained with other settings than the code would use."""


# The recipe of a shipped run where it is not the profile's default (`cpu` preset, profile epochs):
# {profile: {run name: train options}}. The book's AdapGraspNet and its no-DN arm are the long runs
# of the gated recipe (runs/long/README.md, results/search/): three times the GP at 50 % recall of
# the 70-epoch `cpu` recipe on images of a seed no recipe was chosen on.
GATED_RECIPE = {"config": "configs/adapgrasp-qfl-o2m-enc3.json", "epochs": 150}
RECIPES = {"book": {"adapgrasp": GATED_RECIPE, "adapgrasp_nodn": GATED_RECIPE}}


def recipe(model: str, profile: str, tag: str = "") -> dict:
    """The train options of the run `model + tag` of `profile` beyond the defaults (a config file
    path resolved under the project home)."""
    opts = dict(RECIPES.get(profile, {}).get(model + tag, {}))
    if isinstance(opts.get("config"), str) and opts["config"].endswith(".json"):
        opts["config"] = str(home() / opts["config"])
    return opts


def retrain_command(profile: str) -> str:
    return f"adapgrasp prepare --profile {profile} --train"


def verify_shipped(model: str, profile: str, tag: str = "", **train_options) -> Path:
    """The shipped `runs/<profile>/<model><tag>/checkpoint.pt`, checked against what this code would train.

    Raises ShippedCheckpointError naming the file, the first differing settings and the command
    that retrains it, before any expensive work. Needs the profile's dataset (its settings are
    part of a run's settings).
    """
    from adapgrasp_lite.models import checkpoint
    from adapgrasp_lite.training import train

    train_options = {**recipe(model, profile, tag), **train_options}
    path = run_dir(model, profile, tag) / "checkpoint.pt"
    if not path.exists():
        raise ShippedCheckpointError(f"{path} is missing: the {profile!r} profile's checkpoints are shipped with "
                                     f"the repository; restore runs/{profile}/ from git or retrain with "
                                     f"`{retrain_command(profile)}`")
    ck = checkpoint.load_checkpoint(path)
    want = train.run_settings(model, dataset_dir(profile), profile=profile, **train_options)
    diff = errors.diff_fields(ck["settings"], want)
    if diff:
        raise ShippedCheckpointError(f"{path} was trained with other settings than this code would use "
                                     f"({errors.diff_line(diff)}); retrain with `{retrain_command(profile)}` "
                                     f"and commit runs/{profile}/")
    if ck["epoch"] < want["epochs"]:
        raise ShippedCheckpointError(f"{path} holds epoch {ck['epoch']} of {want['epochs']}: an unfinished run; "
                                     f"finish it with `{retrain_command(profile)}`")
    return path


def ensure_checkpoint(model: str, profile: str, tag: str = "", progress: bool = True, train_missing=None,
                      **train_options) -> Path:
    """The finished run `runs/<profile>/<model><tag>/checkpoint.pt` of `model` on the profile's dataset.

    A shipped profile's run (`SHIPPED_PROFILES`, one of `PROFILE_RUNS`) is verified, not trained
    (`verify_shipped`); any other run (another profile, an extra seed) is trained unless a
    finished one with the same settings exists.
    `train_missing=True` trains a shipped profile's run too (`adapgrasp prepare --train`).
    """
    from adapgrasp_lite.training import train

    data = ensure_dataset(profile, progress=progress)
    train_options = {**recipe(model, profile, tag), **train_options}
    if train_missing is None:  # extra seeds (reproduce --seeds N) are not shipped: they train
        train_missing = profile not in SHIPPED_PROFILES or model + tag not in run_names()
    if not train_missing:
        return verify_shipped(model, profile, tag, **train_options)
    # replace_other: a run folder here is a cache of this code's runs; one of other settings
    # (the code or a preset changed) is replaced, never continued
    return Path(train.train(model=model, data=data, out=run_dir(model, profile, tag), profile=profile,
                            progress=progress, replace_other=True, **train_options))


def _half(state: dict) -> dict:
    """float32 tensors -> float16; every other tensor (int counters, float64 sums) unchanged."""
    import torch

    return {k: (v.half() if v.dtype == torch.float32 else v) for k, v in state.items()}


def _val_metrics_of(ck: dict, data) -> dict:
    from adapgrasp_lite.models import checkpoint
    from adapgrasp_lite.training import evaluate

    det = checkpoint.detector_from_checkpoint(ck).eval()
    res = evaluate.evaluate(det, data, "val", pr_curve=False)
    from adapgrasp_lite.training.evaluate import METRIC_KEYS

    return {k: res[k] for k in METRIC_KEYS if k in res}


def _metric_gap(a: dict, b: dict) -> float:
    import math

    gaps = [abs(a[k] - b[k]) for k in a if k in b and isinstance(a[k], (int, float)) and isinstance(b[k], (int, float))
            and not (math.isnan(a[k]) and math.isnan(b[k]))]
    return max(gaps, default=0.0)


# --- the proof that a shipped run comes from this code, on any CPU ----------------------------
#
# A run's first optimiser steps are recorded twice: in float32 as trained (the first log row's
# "step_losses"), which another CPU cannot repeat bit for bit, and as a float64 replay of the same
# steps (same seed, data order, flips and noise; initial weights by `numerics.portable_init`), which
# every x86 CPU repeats to ~1e-15 (measured under the emulated second kernel set). `run.json` keeps
# the replay and the kernel fingerprint of the machine that trained (`numerics.kernel_fingerprint`).
REPLAY_STEPS = 8         # steps replayed: float64 convolutions are slow (a baseline's 8 cost ~1 CPU-min)
REPLAY_RTOL = 1e-10      # a replay on any CPU against the recorded one (measured: <= 4e-15)
LINK_STEP0_RTOL = 1e-6   # the replay's first loss against the float32 run's (float32 resolution)
LINK_RTOL = 0.01         # its losses against the float32 ones (measured: <= 0.52 % over 8 steps)
# With IoU-quality targets (`cls_target: "iou"`, the gated recipe) the loss itself is float32-sensitive:
# its targets are rotated IoUs by polygon clipping, and the first float32 step of the same run gave
# 22.36113 on an AVX2 EPYC and 22.36084 on an AVX-512 one (1.3e-5 apart). Measured float64 replay
# against float32 run: step 0 5.1e-5 (AdapGraspNet) and 1.2e-4 (no-DN arm); steps 1-7 up to 2.0 %.
# A changed loss weight or data order moves step 0 by 1e-3 and more, so 5e-4 still tells them apart.
LINK_STEP0_RTOL_IOU, LINK_RTOL_IOU = 5e-4, 0.03


def link_tolerances(config: dict) -> tuple[float, float]:
    """(step-0, later-step) relative tolerances of a run's float64 replay against its float32 losses."""
    if config.get("cls_target") == "iou":
        return LINK_STEP0_RTOL_IOU, LINK_RTOL_IOU
    return LINK_STEP0_RTOL, LINK_RTOL


def replay_float64(run, data=None) -> list[float]:
    """The float64 replay of the first REPLAY_STEPS steps of the run folder `run`, from the
    settings its checkpoint records; the loss of each step. `data` is the dataset folder the run
    trained on (default: its profile's, `dataset_dir`, which is where every prepared run trains)."""
    import torch

    from adapgrasp_lite.models import checkpoint
    from adapgrasp_lite.training import train

    s = checkpoint.load_checkpoint(Path(run) / "checkpoint.pt")["settings"]
    steps = REPLAY_STEPS
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        row = train.train(s["model"], dataset_dir(s["profile"]) if data is None else data, Path(run) / ".replay",
                          config={**s["config"], "preset": s["preset"]},
                          profile=s["profile"], epochs=s["epochs"], seed=s["seed"], dn=s["dn"], fgw_gaw=s["fgw_gaw"],
                          progress=False, max_steps=steps, replay_dtype="float64")
    finally:
        torch.set_num_threads(before)
    return row["step_losses"]


def record_replay(run, trained_on: dict | None = None, data=None) -> dict:
    """Add the float64 replay (`replay_float64`, on the dataset folder `data`, default the
    profile's) and the training machine's kernel fingerprint to `run/run.json`; returns the
    record. `trained_on` is the fingerprint of the machine that trained (default: this one);
    fields it lacks are None (not recorded)."""
    import json

    from adapgrasp_lite.models import numerics
    from adapgrasp_lite.util import fileio

    run = Path(run)
    record = json.loads((run / "run.json").read_text())
    here = numerics.kernel_fingerprint()
    trained = {k: (trained_on or here).get(k) for k in here}
    record["kernels"] = trained
    record["replay_float64"] = {"losses": replay_float64(run, data), "recorded_on": here, "git_commit": git_commit()}
    fileio.write_json(run / "run.json", record)
    return record


def same_kernels(recorded: dict) -> tuple[bool, str]:
    """(True, "") when this machine's kernel fingerprint equals `recorded` (a run's "kernels") in
    every field it records, else (False, the first difference). A fingerprint recording no CPU
    never matches."""
    from adapgrasp_lite.models import numerics

    here = numerics.kernel_fingerprint()
    if not recorded or not recorded.get("cpu"):
        return False, "the run records no CPU"
    for k, v in recorded.items():
        if v is not None and here.get(k) != v:
            return False, f"{k}: trained on {v!r}, this machine {here.get(k)!r}"
    return True, ""


def ship_run(run: Path, data, threads: int = 1, wall_s: float | None = None, keep_snapshots=None,
             trained_on: dict | None = None, machines: list | None = None) -> dict:
    """Turn a finished run folder into what the repository ships; returns its run.json record.

    Every `checkpoint*.pt` is rewritten model-only (no optimiser or RNG state). The final
    checkpoint is stored in half precision when that keeps every val metric within HALF_TOLERANCE
    of full precision (measured here), else in full precision; epoch snapshots always in half
    precision, with the measured gap recorded. `trained_on` is the kernel fingerprint of the machine
    that trained the first steps (default: this one; `record_replay`); `machines`, for a run trained
    across sessions, lists {"epochs", "kernels"} of each stretch (recorded as is).
    Snapshots are kept only when `keep_snapshots`
    (default: the run folder's name is one of SNAPSHOT_RUNS), and never the last one, which holds
    the final weights again. `run.json` records the machine, threads, training time,
    the commit, the kernel fingerprint and the float64 replay of the first steps (`record_replay`)
    and, per file, the precision, the measured metric gap and the weights' SHA-256
    (`checkpoint.weights_sha256`; `checkpoint.load_checkpoint` checks it, which covers the checkpoints
    shipped before checkpoints carried their own digest).
    """
    import json
    import platform

    import torch

    from adapgrasp_lite.models import checkpoint

    run = Path(run)
    final = checkpoint.load_checkpoint(run / "checkpoint.pt")
    history = final.get("history", [])
    files = {}
    before = {}
    if (run / "run.json").exists():
        before = json.loads((run / "run.json").read_text()).get("files", {})
    if keep_snapshots is None:
        keep_snapshots = run.name in SNAPSHOT_RUNS
    last = run / f"checkpoint_epoch{int(final['epoch']):02d}.pt"
    for f in run.glob("checkpoint_epoch*.pt"):
        # the last snapshot holds the final weights again (`reproduce` reads checkpoint.pt for it)
        if not keep_snapshots or f == last:
            f.unlink()
    for f in sorted(run.glob("checkpoint*.pt")):
        ck = checkpoint.load_checkpoint(f)
        if ck["epoch"] < final["settings"]["epochs"] and f.name == "checkpoint.pt":
            raise ShippedCheckpointError(f"{f}: epoch {ck['epoch']} of {final['settings']['epochs']}; "
                                         f"only finished runs are shipped")
        slim = {k: ck[k] for k in ("format", "version", "model_name", "config", "settings", "epoch", "model")}
        slim["history"] = ck.get("history", [])
        if any(v.dtype == torch.float16 for v in ck["model"].values()):  # shipped before: keep its record
            files[f.name] = {**before.get(f.name, {"precision": "float16", "metric_gap": None}),
                             checkpoint.DIGEST_KEY: checkpoint.weights_sha256(ck["model"])}
            continue
        full = _val_metrics_of(slim, data)
        half = {**slim, "model": _half(slim["model"])}
        gap = _metric_gap(full, _val_metrics_of(half, data))
        # Snapshots go to half precision whatever the gap (recorded): at full precision Table III's
        # eight snapshots alone would take 50 of the 60 MB budget. Final checkpoints, which every
        # chapter evaluates, keep full precision unless half precision is within HALF_TOLERANCE.
        snapshot = f.name != "checkpoint.pt"
        keep = half if (snapshot or gap <= HALF_TOLERANCE) else slim
        checkpoint.save_checkpoint(f, keep)
        files[f.name] = {"precision": "float16" if keep is half else "float32", "metric_gap": gap,
                         checkpoint.DIGEST_KEY: checkpoint.weights_sha256(keep["model"])}
    from adapgrasp_lite.models import numerics

    cpu = numerics.kernel_fingerprint()["cpu"]
    train_s = sum(float(r.get("epoch_time_s", 0.0)) for r in history)
    record = {
        "run": str(run.relative_to(home())) if run.is_relative_to(home()) else str(run),
        "machine": {"cpu": cpu, "cores": os.cpu_count(), "platform": platform.platform()},
        "threads": threads, "epochs": final["epoch"],
        "train_time_s": round(train_s, 1), "wall_time_s": None if wall_s is None else round(wall_s, 1),
        "cpu_hours": round(train_s * threads / 3600.0, 3),
        "git_commit": git_commit(), "files": files,
    }
    if machines:
        record["machines"] = machines
    from adapgrasp_lite.util import fileio

    fileio.write_json(run / "run.json", record)
    return record_replay(run, trained_on=trained_on, data=data)   # replayed on the data it trained on


# Run-folder tags of the ablation arms, shared by `reproduce`, `experiments` and `prepare`.
NO_DN_TAG = "_nodn"          # AdapGraspNet without grasp noise queries (Table III)
NO_FGW_GAW_TAG = "-nofgwgaw"  # AdapGraspNet trained on rectangles only (Table V baseline)
# The runs whose epoch snapshots a chapter reads (Table III's two arms); other runs ship their
# final checkpoint only (`ship_run`).
SNAPSHOT_RUNS = ("adapgrasp", "adapgrasp" + NO_DN_TAG)

# Every checkpoint a profile's chapters ask for: (model, run-folder tag, train options). The tags
# and options are the ones `reproduce.checkpoint`, `experiments.resolve_models` and
# `clutter.profile_checkpoints` pass, so a prepared run is found again by them.
PROFILE_RUNS = (
    ("adapgrasp", "", {}),
    ("adapgrasp", NO_DN_TAG, {"dn": False}),
    ("adapgrasp", NO_FGW_GAW_TAG, {"fgw_gaw": False}),
    ("ggcnn", "", {}),
    ("grcnn", "", {}),
    ("tfgrasp", "", {}),
)


def _prepare_one(job) -> str:
    """Worker: train one run with one torch thread (two single-thread runs beat one two-thread
    run on two cores: the small convolutions don't scale and threads spin under load), then, for a
    shipped profile, slim it into what the repository ships (`ship_run`)."""
    import torch

    torch.set_num_threads(1)
    profile, model, tag, opts = job
    t = time.time()
    ensure_checkpoint(model, profile, tag=tag, progress=False, train_missing=True, **opts)
    if profile in SHIPPED_PROFILES:
        ship_run(run_dir(model, profile, tag), dataset_dir(profile), threads=1, wall_s=time.time() - t)
    return f"{model}{tag}: ready in {time.time() - t:.0f} s"


def run_names() -> list[str]:
    """The run-folder names of `PROFILE_RUNS` (adapgrasp, adapgrasp_nodn, ...)."""
    return [m + tag for m, tag, _ in PROFILE_RUNS]


def prepare(profile: str, jobs: int = 2, train: bool = False, only=None) -> None:
    """Generate the profile's dataset, then make every run of `PROFILE_RUNS` ready.

    A shipped profile's runs are verified against what the code would train (seconds; an error
    names the retraining command); with `train=True`, or for any other profile, missing runs are
    trained in `jobs` single-thread processes and finished runs reused. Runs the longest jobs
    (AdapGraspNet) first so the pool ends together. `only` restricts to these run names.
    """
    names = run_names()
    bad = sorted(set(only or ()) - set(names))
    if bad:
        raise ValueError(f"unknown run name(s) {', '.join(bad)}; choose from {', '.join(names)}")
    ensure_dataset(profile, progress=False)
    todo = [(profile, m, tag, opts) for m, tag, opts in PROFILE_RUNS if not only or m + tag in only]
    if profile in SHIPPED_PROFILES and not train:
        for _, m, tag, opts in todo:
            path = verify_shipped(m, profile, tag, **opts)
            print(f"{m}{tag}: shipped checkpoint {path.relative_to(home())} matches the code", flush=True)
        return
    if jobs <= 1:
        for job in todo:
            print(_prepare_one(job), flush=True)
        return
    from adapgrasp_lite.util import workers

    with workers.pool(jobs, maxtasksperchild=1) as pool:
        for line in pool.imap_unordered(_prepare_one, todo):
            print(line, flush=True)


def prepare_main(args) -> int:
    """`adapgrasp prepare --profile P [--jobs N] [--train] [--only ...]`; one line on failure."""
    from adapgrasp_lite.util import workers

    t = time.time()
    try:
        args.jobs = workers.cap(args.jobs, "--jobs")
    except errors.UsageError as e:
        return errors.fail("prepare", e, 2)
    try:
        prepare(args.profile, jobs=args.jobs, train=args.train, only=args.only)
    except (ShippedCheckpointError, ValueError) as e:
        return errors.fail("prepare", e)
    print(f"prepare ({args.profile}): all checkpoints ready in {time.time() - t:.0f} s")
    return 0
