"""Training of every detector (AdapGraspNet and the -M baselines): schedule, checkpoints, the loop.

A detector is a `torch.nn.Module` with a JSON-able `config` dict, `loss(images, targets) -> dict`
(total under "loss") and `predict(images, orig_sizes, threshold, topk) -> list[dict]`
(CONTRIBUTING.md). The loop here is generic over that contract:

    train(model="adapgrasp", data=DIR, out=RUN, config="cpu", profile="book") -> RUN/checkpoint.pt

writes `RUN/log.jsonl` (one line per epoch: each loss, lr, epoch time, images/s, the share of
steps whose gradient norm exceeded `clip` ("clip_share") and the
validation metrics of `evaluate.evaluate`), an atomic `RUN/checkpoint.pt` after every epoch and
model-only snapshots `RUN/checkpoint_epochNN.pt` at 20/40/60/80/100% of the epochs (the Table III
ablation). Checkpoints hold tensors and plain data only and load with `weights_only=True`.
With a weight EMA (`Schedule.ema_decay`, `training.ema`) validation, the snapshots and every
checkpoint's "model" are the EMA's weights; checkpoint.pt also keeps the raw ones ("model_raw").

Determinism: the data order (DistributedSampler, seeded by seed and epoch), the flips (the
dataset's, seeded by seed, epoch and index) and every RNG used inside an epoch are seeded from
(seed, epoch, rank), so a run resumed from the
checkpoint of epoch k ends bit-identical to an uninterrupted one.

Kept as one module (about 680 lines; torch.distributed's rendezvous is `training.distributed`): the loop and everything that makes a resumed run bit-identical
to an uninterrupted one (RNG state, seeded epochs, the run folder's lock and settings check) read in
one place; the checkpoint format is `models.checkpoint`, the recipe `models.schedule`.
"""
from __future__ import annotations

import json
import random
import re
import sys
import time
from pathlib import Path

import numpy as np
import torch

from adapgrasp_lite.util import errors, fileio, temporaries
from adapgrasp_lite.core import grasp, profiles
from adapgrasp_lite.models.checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    CheckpointError,
    check_budget,
    check_resume_state,
    damaged_resume_state,
    detector_from_checkpoint,
    load_checkpoint,
    save_checkpoint,
)
from adapgrasp_lite.models.registry import build_detector, resolve_config, with_dn
from adapgrasp_lite.models.schedule import Schedule, schedule_for
from adapgrasp_lite.data import dataset_json
from adapgrasp_lite.training import ema as _ema
from adapgrasp_lite.training.distributed import LossModule as _LossModule, barrier as _barrier, setup as _dist_setup

# The loss of each of the first STEP_LOSSES optimiser steps is kept in the first log row
# ("step_losses"): a test retrains those steps from the recorded seed and compares, the proof
# that a shipped checkpoint comes from this code.
STEP_LOSSES = 32
# The dtypes the first steps can be replayed in (`train(..., max_steps=N, replay_dtype=...)`).
REPLAY_DTYPES = {"float32": torch.float32, "float64": torch.float64}

# Snapshot epochs for the Table III ablation: the paper evaluates at 10, 20, 30, 40, 50 of 50.
SNAPSHOT_FRACTIONS = (0.2, 0.4, 0.6, 0.8, 1.0)
# Uniform GAW of the "without FGW & GAW" targets (AdapGrasp Table V baseline).
UNIFORM_GAW = 0.5


# --------------------------------------------------------------------------------------------
# Schedule
# --------------------------------------------------------------------------------------------

# --------------------------------------------------------------------------------------------
# Detectors
# --------------------------------------------------------------------------------------------

# --------------------------------------------------------------------------------------------
# Checkpoints
# --------------------------------------------------------------------------------------------

def _rng_state() -> dict:
    """The torch, numpy and python RNG states as tensors and plain data."""
    keys, pos, has_gauss, cached = np.random.get_state()[1:]
    py = random.getstate()
    state = {
        "torch": torch.get_rng_state(),
        "numpy_keys": torch.from_numpy(np.asarray(keys, dtype=np.int64)),
        "numpy_pos": int(pos), "numpy_has_gauss": int(has_gauss), "numpy_cached": float(cached),
        "python": torch.tensor(py[1], dtype=torch.int64), "python_version": int(py[0]),
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(("MT19937", state["numpy_keys"].numpy().astype(np.uint32), state["numpy_pos"],
                         state["numpy_has_gauss"], state["numpy_cached"]))
    random.setstate((state["python_version"], tuple(int(v) for v in state["python"].tolist()), None))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _seed_epoch(seed: int, epoch: int, rank: int) -> None:
    """Seed torch, numpy and python from (seed, epoch, rank): an epoch's randomness never depends
    on what ran before it, which makes resuming exact."""
    s = int(np.random.SeedSequence([seed, epoch, rank]).generate_state(1)[0])
    torch.manual_seed(s)
    np.random.seed(s)
    random.seed(s)


def _jsonable(obj):
    """`obj` round-tripped through JSON (tuples -> lists), so that settings compare equal after loading."""
    return json.loads(json.dumps(obj))


# --------------------------------------------------------------------------------------------
# Data
# --------------------------------------------------------------------------------------------

class TrainTargets(torch.utils.data.Dataset):
    """The training view of an AdapGraspDataset: its seeded flips, and the Table V target edit.

    With `fgw_gaw=False` every target gets FGW = w and the uniform GAW 0.5, so that the model
    learns rectangles only (AdapGrasp Table V, "without FGW & GAW"). `set_epoch` is passed on to
    the dataset, whose flips are drawn from (seed, epoch, index): the same in every process and
    after a resume.
    """

    def __init__(self, base, fgw_gaw: bool = True, cache: bool = False):
        self.base, self.fgw_gaw, self.cache = base, fgw_gaw, {} if cache else None

    def set_epoch(self, epoch: int) -> None:
        self.base.set_epoch(epoch)

    def __len__(self):
        return len(self.base)

    def _item(self, i):
        """The dataset's item; with `cache`, decoded and resized once per (index, flip).

        Decoding and resizing a 640 x 480 PNG is ~15 % of a CPU epoch of the `cpu` model. The
        dataset's images are 8-bit values / 255, so they are kept as uint8 (a quarter of the
        memory) and restored exactly."""
        if self.cache is None:
            return self.base[i]
        key = (i, bool(self.base.flipped(i)))
        if key not in self.cache:
            image, target = self.base[i]
            self.cache[key] = (torch.round(image * 255).to(torch.uint8), target)
        image, target = self.cache[key]
        return image.float().div_(255.0), target

    def __getitem__(self, i):
        image, target = self._item(i)
        if self.fgw_gaw or len(target["grasps"]) == 0:
            return image, target
        g = target["grasps"].clone()
        g[:, grasp.FGW] = g[:, grasp.W]
        g[:, grasp.GAW] = UNIFORM_GAW
        return image, {**target, "grasps": g}


def _dataset(data, split: str, input_size, hflip: bool = False, seed: int = 0):
    from adapgrasp_lite.data import datasets

    return datasets.AdapGraspDataset(data, split, input_size=tuple(input_size), hflip=hflip, seed=seed)


def _to_device(targets, device):
    return [{k: (v.to(device) if torch.is_tensor(v) else v) for k, v in t.items()} for t in targets]


# --------------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------------

def _param_groups(detector, sched: Schedule):
    backbone = [p for n, p in detector.named_parameters() if p.requires_grad and n.startswith("backbone.")]
    rest = [p for n, p in detector.named_parameters() if p.requires_grad and not n.startswith("backbone.")]
    groups = [{"params": rest, "lr": sched.lr, "name": "head"}]
    if backbone:
        groups.append({"params": backbone, "lr": sched.lr_backbone, "name": "backbone"})
    return groups


def _set_lr(opt, sched: Schedule, epoch: int, epochs: int, step: int = 0) -> None:
    """Set every group's lr for 0-based `epoch` and 0-based optimiser step `step` of the run:
    base lr x the step decay x the linear warm-up (`Schedule.warmup_factor`, 1 when it is off)."""
    # A hand-written step rule instead of MultiStepLR: its state holds a collections.Counter,
    # which weights_only loading refuses; the rule is one line and its state is the epoch (and
    # the step, start_epoch x steps per epoch on a resume).
    f = sched.lr_factor(epoch, epochs) * sched.warmup_factor(step)
    for g in opt.param_groups:
        g["lr"] = (sched.lr_backbone if g.get("name") == "backbone" else sched.lr) * f


def snapshot_epochs(epochs: int) -> list[int]:
    """1-based epochs that keep a model-only snapshot: 20/40/60/80/100% of the run."""
    return sorted({max(1, int(round(f * epochs))) for f in SNAPSHOT_FRACTIONS})


def run_settings(model: str, data, config="cpu", profile: str = "book", epochs: int | None = None, seed: int = 0,
                 dn: bool = True, fgw_gaw: bool = True, world: int = 1) -> dict:
    """The settings a run of `train` with these arguments records (plain JSON data).

    Two runs with equal settings train the same weights; a checkpoint whose recorded settings
    differ from these was made by other code or options (`artifacts.verify_shipped`).
    """
    prof = profiles.get(profile)
    epochs = int(prof.epochs if epochs is None else epochs)
    if epochs < 1:
        raise ValueError(f"epochs must be >= 1, got {epochs}")
    preset, cfg = resolve_config(model, config)
    check_budget(model, cfg, f"--config {config}" if not isinstance(config, dict) else "the config")
    cfg = with_dn(model, cfg, dn)
    if model == "adapgrasp" and not fgw_gaw and cfg.get("gaw_head") == "levels":
        raise ValueError("--no-fgw-gaw trains on the uniform GAW 0.5, which is no GAW level: gaw_head='levels' "
                         "cannot learn it (give that arm gaw_head='regress')")
    sched = schedule_for(model, preset, cfg)

    return _jsonable({
        "model": model, "config": cfg, "preset": preset, "profile": profile, "epochs": epochs,
        "seed": seed, "dn": dn, "fgw_gaw": fgw_gaw, "schedule": sched.recorded(),
        "dataset": dataset_json.dataset_settings(data), "world_size": world, "hflip": True,
    })


# Files of a run folder that `--force` (and `replace_other`) remove before training anew, and
# the atomic writes' temporary twins of what train writes (`temporaries.is_temporary`: only names of
# exactly that pattern, so a user's `.checkpoint.pt.orig` or `.log.jsonl.bak` is never one).
RUN_FILES = ("checkpoint.pt", "checkpoint_epoch*.pt", "log.jsonl", "run.json", "metrics_*.json")
LOCK_NAME = ".train.lock"


def _written_by_train(name: str) -> bool:
    return name in ("checkpoint.pt", "log.jsonl") or re.fullmatch(r"checkpoint_epoch\d+\.pt", name) is not None


def clear_run(out, stream=None) -> list[str]:
    """Remove the files of a run (RUN_FILES, and temporaries) from the folder `out`; returns
    their names, each also printed to `stream` when given (what `--force` deletes). Other files
    are left alone."""
    out, gone = Path(out), []
    for pattern in RUN_FILES:
        for f in sorted(out.glob(pattern)):
            if f.is_file() or f.is_symlink():
                f.unlink()
                gone.append(f.name)
    gone += clear_temporaries(out)
    for name in gone if stream is not None else ():
        print(f"adapgrasp train --force: deleted {out / name}", file=stream)
    return gone


def clear_temporaries(out) -> list[str]:
    """Remove the temporary files an interrupted run left in `out` (a SIGKILL leaves the twin of
    the checkpoint it was writing): only our temporaries of the files train writes, never
    through a symlink; called with the folder's lock held, so no writer owns them."""
    return temporaries.remove_stale_temporaries(out, of=_written_by_train)


def foreign_files(out: Path, settings: dict, ck: dict | None) -> list[str]:
    """The files in `out` that this run would replace and that are not its own: a log.jsonl
    that is not (a prefix of) the history recorded in the run's checkpoint.pt `ck` (any
    log.jsonl when there is no checkpoint.pt), a checkpoint_epochNN.pt still to be written that
    is not a checkpoint of these settings."""
    bad, log = [], out / "log.jsonl"
    if log.exists() or log.is_symlink():
        try:
            rows = read_log(log)
        except (OSError, ValueError):
            rows = None
        history = _jsonable(ck.get("history", [])) if ck is not None else None
        if rows is None or history is None or rows != history[:len(rows)]:
            bad.append(log.name)
    for e in snapshot_epochs(settings["epochs"]):
        f = out / f"checkpoint_epoch{e:02d}.pt"
        if e > (int(ck["epoch"]) if ck is not None else 0) and (f.exists() or f.is_symlink()):
            try:
                ours = load_checkpoint(f).get("settings") == settings
            except (CheckpointError, OSError):
                ours = False
            if not ours:
                bad.append(f.name)
    return bad


# `--epochs` is bounded through the time it implies: epochs x train images at FASTEST_IMAGES_PER_S
# (faster than any model here trains on any machine: the CPU model runs ~11 images/s, GG-CNN-M a few
# hundred) is a lower bound of the run's time, refused above MAX_TRAIN_S.
FASTEST_IMAGES_PER_S = 2000.0
MAX_TRAIN_S = 30 * 86400


def _check_duration(epochs: int, images: int) -> None:
    """UsageError (--epochs) when `epochs` over `images` train images would take more than
    MAX_TRAIN_S even at FASTEST_IMAGES_PER_S."""
    est = epochs * max(images, 1) / FASTEST_IMAGES_PER_S
    if est > MAX_TRAIN_S:
        years = est / (365.25 * 86400)
        shown = f"{years:.3g} years" if years >= 1 else f"{est / 86400:.0f} days"
        raise errors.UsageError(f"--epochs {epochs}: {epochs} epochs of {images} train image(s) would take at least "
                                f"{shown} (at {FASTEST_IMAGES_PER_S:g} images/s, faster than any model here trains); "
                                f"the cap is {MAX_TRAIN_S // 86400} days")


def _check_run_names(out: Path, epochs: int) -> None:
    """CheckpointError before any work when a name train writes in `out` (checkpoint.pt, log.jsonl,
    checkpoint_epochNN.pt) is taken by a folder or another non-file: the write would fail only
    after the first epoch."""
    for name in ("checkpoint.pt", "log.jsonl", *(f"checkpoint_epoch{e:02d}.pt" for e in snapshot_epochs(epochs))):
        p = out / name
        if (p.exists() or p.is_symlink()) and not fileio.is_regular(p):
            what = "a folder" if p.is_dir() else "not a regular file"
            raise CheckpointError(f"{p} is {what}, and train writes a file of that name there; move it away "
                                  f"or choose another --out")


def _has_split(data, split: str) -> bool:
    return (Path(data) / f"{split}_img").is_dir() and (Path(data) / f"{split}_label").is_dir()


def _other_run_error(out: Path, final: Path, what: str) -> CheckpointError:
    return CheckpointError(f"{out} holds {what}; train with --force to clear the folder and train anew, "
                           f"or choose another --out ({final})")


def train(model: str = "adapgrasp", data=None, out=None, config="cpu", profile: str = "book",
          epochs: int | None = None, seed: int = 0, resume: bool = False, dn: bool = True,
          fgw_gaw: bool = True, progress: bool = True, eval_every: int = 1, max_steps: int | None = None,
          force: bool = False, replace_other: bool = False, replay_dtype: str = "float32"):
    """Train `model` on the dataset folder `data` into the run folder `out`; return the final checkpoint.

    `config` is a preset name ("cpu" | "paper"), a config dict or a JSON file; `profile` sets the
    number of epochs (`profiles.get(profile).epochs`, overridden by `epochs`). If `out` holds a
    finished run with the same settings it is returned at once, an unfinished one is continued
    (`resume=True` insists on that). Under torchrun every process calls this; only rank 0 writes.

    A folder holding a run of other settings (or an unreadable checkpoint.pt) is never
    overwritten silently: CheckpointError names the differences, unless `force=True` (which
    first clears the run's files, `clear_run`, whatever they hold) or `replace_other=True` (which
    clears them only when they are another run's: the cache of `artifacts.ensure_checkpoint`).
    Rank 0 holds `out/.train.lock` while it trains: a second writer of the same folder is refused.
    Inputs (dataset folder, its completeness, the settings) and the output folder are checked
    before any work.

    `max_steps=N` (the reproducibility check of shipped runs) trains only the first N optimiser
    steps of epoch 1 in memory, writes nothing, and returns that epoch's log row, whose
    "step_losses" are the losses of those steps. With `replay_dtype="float64"` (only with
    `max_steps`) those steps run in float64, from the same initial weights, data and noise: the
    float64 replay that `artifacts.replay_float64` records and checks on any CPU.
    """
    if data is None or out is None:
        raise ValueError("train needs data= (dataset folder) and out= (run folder)")
    data, out = Path(data), Path(out)
    if not data.is_dir():
        raise FileNotFoundError(f"dataset folder {data} does not exist" if not data.exists()
                                else f"dataset folder {data} is not a folder")
    if max_steps is not None and max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    if replay_dtype not in REPLAY_DTYPES:
        raise ValueError(f"replay_dtype must be one of {', '.join(REPLAY_DTYPES)}, got {replay_dtype!r}")
    if replay_dtype != "float32" and max_steps is None:
        raise ValueError("replay_dtype='float64' replays the first steps only: it needs max_steps")
    from adapgrasp_lite.data import scan
    from adapgrasp_lite.util import outputs

    if max_steps is None:   # data check's scan of train and val, manifest hashes included
        counts = scan.require_valid(data, ("train", "val"), need_grasps="train")
    else:                   # a replay reads the first batches only
        dataset_json.require_complete(data)
    settings = run_settings(model, data, config=config, profile=profile, epochs=epochs, seed=seed, dn=dn,
                            fgw_gaw=fgw_gaw, world=errors.env_int("WORLD_SIZE", 1))
    if max_steps is None:
        _check_duration(settings["epochs"], counts["splits"].get("train", {}).get("images", 0))
    kw = dict(resume=resume, progress=progress, eval_every=eval_every, max_steps=max_steps, force=force,
              replace_other=replace_other, dtype=REPLAY_DTYPES[replay_dtype])
    if max_steps is not None or errors.env_int("RANK", 0) != 0:
        return _train(model, data, out, settings, **kw)
    outputs.Guard("train", inputs={"--data": data}).folder(
        "--out", out, longest_name=f"checkpoint_epoch{settings['epochs']:02d}.pt")
    _check_run_names(out, settings["epochs"])
    busy = (f"{out} is being written by another training (lock {out / LOCK_NAME} is held); "
            f"wait for it to end or choose another --out")
    with fileio.folder_lock(out / LOCK_NAME, wait=False, busy_message=busy):
        return _train(model, data, out, settings, **kw)


def _train(model, data: Path, out: Path, settings: dict, resume, progress, eval_every, max_steps, force,
           replace_other, dtype=torch.float32):
    """The body of `train` once the inputs are checked and the folder is locked."""
    from tqdm import tqdm

    epochs, preset, cfg = settings["epochs"], settings["preset"], settings["config"]
    seed, fgw_gaw = settings["seed"], settings["fgw_gaw"]
    sched = Schedule(**settings["schedule"])
    rank, world, device = _dist_setup()
    final = out / "checkpoint.pt"

    # A run with the same settings is finished (return it) or continued: continuing ends
    # bit-identical to a fresh run, so "trains what is missing" and --resume share one path.
    start_epoch, history, ck = 0, [], None
    if max_steps is None and force and rank == 0:
        clear_run(out, stream=sys.stderr)
    if max_steps is None and rank == 0:
        clear_temporaries(out)
    if max_steps is None and rank == 0 and not _has_split(data, "val"):
        print(f"note: {data} has no val split: the log records no val metrics", file=sys.stderr)
    if max_steps is not None:
        pass
    elif final.exists():
        try:
            ck = load_checkpoint(final)
        except CheckpointError as e:
            if not replace_other:
                raise _other_run_error(out, final, f"a checkpoint that cannot be used ({e})") from None
            ck = None
        diff = errors.diff_fields(ck["settings"], settings) if ck is not None else ["unreadable checkpoint"]
        if diff and resume:
            raise CheckpointError(f"{final} is a run of another configuration; cannot resume it with these "
                                  f"settings ({errors.diff_line(diff)})")
        if diff and not replace_other:
            state = "a finished run" if ck["epoch"] >= ck["settings"].get("epochs", 0) else "an unfinished run"
            raise _other_run_error(out, final, f"{state} with other settings ({errors.diff_line(diff)})")
        if diff:
            if rank == 0:
                print(f"note: {out} held another run ({errors.diff_line(diff, 120)}); cleared it to train anew",
                      file=sys.stderr)
                clear_run(out)
            ck = None
        elif ck["epoch"] >= epochs:
            return final
    elif resume:
        raise FileNotFoundError(f"--resume: {final} does not exist")
    foreign = foreign_files(out, settings, ck) if max_steps is None and rank == 0 else []
    if foreign and not replace_other:
        raise CheckpointError(f"{out} holds {', '.join(foreign)}, not written by this run (no checkpoint.pt of "
                              f"these settings records them); train with --force to delete them and train anew, "
                              f"or choose another --out")
    if foreign:
        print(f"note: {out} held {', '.join(foreign)} of another run; cleared the run's files to train anew",
              file=sys.stderr)
        clear_run(out)

    torch.manual_seed(seed)
    if dtype == torch.float64:   # the replay: initial weights that are the same bits on every CPU
        from adapgrasp_lite.models import numerics

        with numerics.portable_init():
            detector = build_detector(model, cfg)
    else:
        detector = build_detector(model, cfg)
    ema = None
    if ck is not None:
        check_resume_state(ck, final)
        if sched.ema_decay > 0:   # "model" holds the EMA's weights, "model_raw" the trained ones
            if not isinstance(ck.get("model_raw"), dict) or not isinstance(ck.get("ema"), dict):
                raise damaged_resume_state(final, KeyError("model_raw / ema (the run keeps a weight EMA)"))
            ema = _ema.WeightEMA(detector_from_checkpoint(ck, final), sched)
            try:
                ema.load(ema.module.state_dict(), ck["ema"])
            except (KeyError, ValueError, TypeError) as e:
                raise damaged_resume_state(final, e) from None
            detector = detector_from_checkpoint({**ck, "model": ck["model_raw"]}, final)
        else:
            detector = detector_from_checkpoint(ck, final)
    detector.to(device, dtype)
    if sched.ema_decay > 0:
        ema = _ema.WeightEMA(detector, sched) if ema is None else ema
        ema.module.to(device, dtype)
    opt = torch.optim.AdamW(_param_groups(detector, sched), lr=sched.lr, weight_decay=sched.weight_decay)
    if ck is not None:
        try:
            opt.load_state_dict(ck["optimizer"])
            start_epoch, history = int(ck["epoch"]), list(ck.get("history", []))
            _set_rng_state(ck["rng"])
        except (KeyError, IndexError, ValueError, TypeError, RuntimeError, AttributeError) as e:
            raise damaged_resume_state(final, e) from None

    input_size = tuple(cfg.get("input_size", detector.config["input_size"]))
    base = _dataset(data, "train", input_size, hflip=True, seed=seed)
    if len(base) == 0:
        raise ValueError(f"{data}: the train split holds no images")
    train_set = TrainTargets(base, fgw_gaw=fgw_gaw, cache=True)
    from adapgrasp_lite.data import datasets

    sampler = torch.utils.data.DistributedSampler(train_set, num_replicas=world, rank=rank, shuffle=True,
                                                  seed=seed, drop_last=False)
    per_proc = max(1, sched.batch_size // world)
    loader = torch.utils.data.DataLoader(train_set, batch_size=per_proc, sampler=sampler, num_workers=0,
                                         collate_fn=datasets.collate, drop_last=False)
    net = (torch.nn.parallel.DistributedDataParallel(_LossModule(detector), find_unused_parameters=True)
           if world > 1 else _LossModule(detector))

    bar = tqdm(total=(epochs - start_epoch) * len(loader), disable=not progress or rank != 0,
               desc=f"train {model}", unit="batch", file=sys.stderr, dynamic_ncols=True, mininterval=1.0)
    try:
        return _epochs(model, data, out, settings, detector, opt, sched, train_set, sampler, loader, net, bar,
                       start_epoch, history, input_size, rank, world, device, eval_every, max_steps, ema)
    finally:
        bar.close()   # before any error line, so that the line is not drawn over


def _epochs(model, data, out, settings, detector, opt, sched, train_set, sampler, loader, net, bar, start_epoch,
            history, input_size, rank, world, device, eval_every, max_steps, ema=None):
    """The epoch loop of `_train` (see `train`). With a weight EMA (`ema`, a `training.ema.WeightEMA`)
    validation, the snapshots and the checkpoint's "model" are the EMA's weights; checkpoint.pt
    also keeps the raw ones ("model_raw") and the EMA's state ("ema") for a resume."""
    epochs, seed = settings["epochs"], settings["seed"]
    final = out / "checkpoint.pt"
    snaps = snapshot_epochs(epochs)
    detector_dtype = next(detector.parameters()).dtype   # float32; float64 in a float64 replay
    global_step = start_epoch * len(loader)   # every epoch runs len(loader) steps: exact on a resume
    for epoch in range(start_epoch, epochs):
        _seed_epoch(seed, epoch, rank)
        sampler.set_epoch(epoch)
        train_set.set_epoch(epoch)
        _set_lr(opt, sched, epoch, epochs, global_step)
        detector.train()
        sums, n_seen, t0, c0 = {}, 0, time.perf_counter(), time.process_time()
        n_steps, n_clipped = 0, 0
        step_losses = [] if epoch == 0 else None
        for step, (images, targets) in enumerate(loader):
            if max_steps is not None and step >= max_steps:
                break
            images = images.to(device, detector_dtype)
            losses = net(images, _to_device(targets, device))
            loss = losses["loss"]
            if not torch.isfinite(loss):
                raise FloatingPointError(f"epoch {epoch + 1}: the loss is {loss.item()} (not finite); lower the lr")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if sched.warmup_steps > 0:
                _set_lr(opt, sched, epoch, epochs, global_step)
            if sched.clip > 0:   # the total norm before clipping: count the steps it clips
                n_clipped += int(float(torch.nn.utils.clip_grad_norm_(detector.parameters(), sched.clip)) > sched.clip)
            opt.step()
            if ema is not None:
                ema.update(detector)
            global_step += 1
            n_steps += 1
            if step_losses is not None and len(step_losses) < STEP_LOSSES:
                step_losses.append(float(loss.detach()))
            b = images.shape[0]
            n_seen += b
            for k, v in losses.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach()) * b
            bar.update(1)
            bar.set_postfix(epoch=f"{epoch + 1}/{epochs}", loss=f"{loss.item():.3f}")
        if world > 1:  # sum the logged losses and image counts over processes
            keys = sorted(sums)
            t = torch.tensor([sums[k] for k in keys] + [float(n_seen)], dtype=torch.float64, device=device)
            torch.distributed.all_reduce(t)
            sums, n_seen = dict(zip(keys, t[:-1].tolist())), int(t[-1].item())
        dt, cpu = time.perf_counter() - t0, time.process_time() - c0
        row = {"epoch": epoch + 1, "lr": opt.param_groups[0]["lr"],
               "lr_backbone": next((g["lr"] for g in opt.param_groups if g.get("name") == "backbone"), None),
               **{k: v / max(n_seen, 1) for k, v in sorted(sums.items())},
               "epoch_time_s": round(dt, 3), "cpu_time_s": round(cpu, 3),
               "images_per_s": round(n_seen / dt, 2) if dt > 0 else None, "images": n_seen}
        if sched.clip > 0:   # share of this epoch's steps whose gradient norm exceeded `clip`
            row["clip_share"] = round(n_clipped / max(n_steps, 1), 4)
        if step_losses is not None:
            row["step_losses"] = step_losses
        if max_steps is not None:
            return row
        if rank == 0:
            if eval_every and ((epoch + 1) % eval_every == 0 or epoch + 1 == epochs):
                row["val"] = _val_metrics(detector if ema is None else ema.module, data, input_size)
            history.append(_jsonable(row))
            rng = _rng_state()
            raw = {k: v.detach().cpu() for k, v in detector.state_dict().items()}
            state = raw if ema is None else ema.weights()
            extra = {} if ema is None else {"model_raw": raw, "ema": ema.state_dict()}
            if (epoch + 1) in snaps:
                save_checkpoint(out / f"checkpoint_epoch{epoch + 1:02d}.pt", {
                    "format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "model_name": model,
                    "config": _jsonable(detector.config), "settings": settings, "epoch": epoch + 1,
                    "model": state, "history": history})
            save_checkpoint(final, {
                "format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "model_name": model,
                "config": _jsonable(detector.config), "settings": settings, "epoch": epoch + 1,
                "model": state, **extra, "optimizer": opt.state_dict(),
                "scheduler": {"rule": "step", "drop_epoch": sched.drop_epoch(epochs), "gamma": sched.gamma,
                              "epoch": epoch + 1, "step": global_step, "warmup_steps": sched.warmup_steps},
                "rng": rng, "history": history})
            fileio.write_text(out / "log.jsonl", "".join(json.dumps(r, sort_keys=True) + "\n" for r in history))
        _barrier(world)
    return final


def _val_metrics(detector, data, input_size) -> dict:
    """GP, recall, FW-MAE, FW-MRE, top-1 on the val split (empty dict when it has no images)."""
    from adapgrasp_lite.training import evaluate as _evaluate

    if not _has_split(data, "val"):
        return {}
    val = _dataset(data, "val", input_size)
    if len(val) == 0:
        return {}
    res = _evaluate.evaluate(detector, data, "val", dataset=val, pr_curve=False)
    was = detector.training
    detector.train(was)
    return {k: res[k] for k in _evaluate.METRIC_KEYS if k in res}


def epoch_cpu_s(row: dict, threads: int = 1) -> float:
    """CPU-seconds one log row's epoch of training took in its process: "cpu_time_s" (the process's
    CPU time, which load from other work on the machine does not inflate), or, in logs written
    before it was recorded, the wall time "epoch_time_s" x `threads`."""
    if row.get("cpu_time_s") is not None:
        return float(row["cpu_time_s"])
    return float(row.get("epoch_time_s", 0.0)) * threads


def learning_curve(run, threads: int = 1) -> list[dict]:
    """The learning curve of a run folder: one point per epoch that has val metrics.

    Each point: epoch, images_seen (each row's "images", else the dataset's train count) and
    steps (optimiser steps, at the run's batch size) up to
    the end of that epoch, cpu_s (`epoch_cpu_s` summed: the val evaluation is not counted), loss,
    and the val gp, recall, fw_mae, top1 (fractions; FW-MAE in pixels).
    """
    run = Path(run)
    s = load_checkpoint(run / "checkpoint.pt")["settings"]
    batch = int(s["schedule"]["batch_size"])
    n_train = int(s["dataset"].get("counts", {}).get("splits", {}).get("train", {}).get("images", 0) or 0)
    points, cpu_s, seen, steps = [], 0.0, 0, 0
    for row in read_log(run):
        cpu_s += epoch_cpu_s(row, threads)
        per_epoch = int(row.get("images") or n_train)
        seen += per_epoch
        steps += -(-per_epoch // batch)
        if "val" in row:
            points.append({"epoch": row["epoch"], "images_seen": seen, "steps": steps, "cpu_s": round(cpu_s, 1),
                           "loss": row["loss"], **{k: row["val"].get(k) for k in ("gp", "recall", "fw_mae", "top1")}})
    return points


def read_log(run) -> list[dict]:
    """The per-epoch rows of `RUN/log.jsonl` (a run folder or the log file itself)."""
    p = Path(run)
    if p.is_dir():
        p = p / "log.jsonl"
    rows = []
    for i, line in enumerate(p.read_text().splitlines(), 1):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as e:
                raise ValueError(f"{p}:{i}: not a JSON line ({e})") from None
    return rows


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------

def main(args) -> int:
    """`adapgrasp train ...`: see `cli.py`. Every failure is one line (`errors.fail`)."""
    if args.epochs is not None and args.epochs < 1:
        return errors.fail("train", f"--epochs must be >= 1, got {args.epochs}", 2)
    if args.seed < 0:
        return errors.fail("train", f"--seed must be >= 0, got {args.seed}", 2)
    if args.resume and getattr(args, "force", False):
        return errors.fail("train", "--resume and --force exclude each other (--force clears the run)", 2)
    try:
        path = train(model=args.model, data=args.data, out=args.out, config=args.config, profile=args.profile,
                     epochs=args.epochs, seed=args.seed, resume=args.resume, dn=not args.no_dn,
                     fgw_gaw=not args.no_fgw_gaw, progress=True, force=getattr(args, "force", False))
    except errors.UsageError as e:
        return errors.fail("train", e, 2)
    except (FileNotFoundError, CheckpointError, ValueError, fileio.LockedError) as e:
        return errors.fail("train", e)
    if errors.env_int("RANK", 0) == 0:
        print(path)
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()
    return 0



