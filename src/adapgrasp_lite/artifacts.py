"""Shared artifacts: the generated dataset and trained checkpoints of a profile, and provenance.

Chapters and commands call `ensure_dataset(profile)` and `ensure_checkpoint(model, profile)`;
the first caller builds, later callers reuse. Everything lives under the repository root
(or $ADAPGRASP_HOME): `data/generated/<profile>/`, `runs/<profile>/<model><tag>/`.
"""
from __future__ import annotations

import datetime as _dt
import os
import subprocess
import time
from pathlib import Path

from . import profiles


def home() -> Path:
    """The project root: $ADAPGRASP_HOME, else the nearest parent holding pyproject.toml, else the cwd."""
    env = os.environ.get("ADAPGRASP_HOME")
    if env:
        return Path(env).resolve()
    for p in [Path.cwd(), *Path.cwd().parents]:
        if (p / "pyproject.toml").exists() and (p / "src" / "adapgrasp_lite").exists():
            return p
    here = Path(__file__).resolve()
    for p in here.parents:
        if (p / "pyproject.toml").exists():
            return p
    return Path.cwd()


def dataset_dir(profile: str) -> Path:
    profiles.get(profile)
    return home() / "data" / "generated" / profile


def ensure_dataset(profile: str, workers: int | None = None, progress: bool = True) -> Path:
    """Generate the profile's simulated dataset unless a complete one with the same settings exists."""
    from . import synth

    p = profiles.get(profile)
    return Path(synth.generate(dataset_dir(profile), images=p.images, seed=p.seed, workers=workers,
                               progress=progress))


def run_dir(model: str, profile: str, tag: str = "") -> Path:
    profiles.get(profile)
    return home() / "runs" / profile / f"{model}{tag}"


def ensure_checkpoint(model: str, profile: str, tag: str = "", progress: bool = True, **train_options) -> Path:
    """Train `model` on the profile's dataset unless `runs/<profile>/<model><tag>/` holds a finished run."""
    from . import train

    data = ensure_dataset(profile, progress=progress)
    return Path(train.train(model=model, data=data, out=run_dir(model, profile, tag), profile=profile,
                            progress=progress, **train_options))


def git_commit() -> str:
    """The current git commit (with '-dirty' if the tree has changes), or 'unknown'."""
    try:
        root = home()
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                             check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True).stdout.strip()
        return sha + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def dataset_settings(data_dir) -> dict:
    """The generator settings stored in a dataset's `dataset.json` ({} if absent)."""
    import json

    f = Path(data_dir) / "dataset.json"
    return json.loads(f.read_text()) if f.exists() else {}


def provenance(command: str, profile: str, seeds, data_dir=None, started: float | None = None) -> dict:
    """The block every results/*.json carries: how to regenerate each figure in it."""
    return {
        "command": command,
        "profile": profile,
        "seeds": list(seeds) if not isinstance(seeds, int) else [seeds],
        "git_commit": git_commit(),
        "dataset": dataset_settings(data_dir) if data_dir is not None else {},
        "wall_time_s": None if started is None else round(time.time() - started, 1),
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }


# Run-folder tags of the ablation arms, shared by `reproduce`, `experiments` and `prepare`.
NO_DN_TAG = "_nodn"          # AdapGraspNet without grasp noise queries (Table III)
NO_FGW_GAW_TAG = "-nofgwgaw"  # AdapGraspNet trained on rectangles only (Table V baseline)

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
    run on two cores: the small convolutions don't scale and threads spin under load)."""
    import torch

    torch.set_num_threads(1)
    profile, model, tag, opts = job
    t = time.time()
    ensure_checkpoint(model, profile, tag=tag, progress=False, **opts)
    return f"{model}{tag}: ready in {time.time() - t:.0f} s"


def prepare(profile: str, jobs: int = 2) -> None:
    """Generate the profile's dataset, then train all of `PROFILE_RUNS` in `jobs` processes.

    Finished runs are reused, so this is cheap when everything exists; the chapters then only
    evaluate. Runs the longest jobs (AdapGraspNet) first so the pool ends together.
    """
    import multiprocessing as mp

    ensure_dataset(profile, progress=False)
    todo = [(profile, m, tag, opts) for m, tag, opts in PROFILE_RUNS]
    if jobs <= 1:
        for job in todo:
            print(_prepare_one(job), flush=True)
        return
    with mp.get_context("spawn").Pool(jobs, maxtasksperchild=1) as pool:
        for line in pool.imap_unordered(_prepare_one, todo):
            print(line, flush=True)


def prepare_main(args) -> int:
    t = time.time()
    prepare(args.profile, jobs=args.jobs)
    print(f"prepare ({args.profile}): all checkpoints ready in {time.time() - t:.0f} s")
    return 0
