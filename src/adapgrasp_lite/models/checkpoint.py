"""The checkpoint format: what a `checkpoint.pt` holds, how it is written and how it is read back.

A checkpoint is a dict of tensors and plain data (`torch.load(..., weights_only=True)`):
format tag, version, model_name, config, model (the state dict), epoch, settings, and
`weights_sha256` (the digest of the state dict, checked on load). `load_checkpoint` turns every
way a file can be wrong into one CheckpointError naming the file; `detector_from_checkpoint`
rebuilds the detector through the registry.
"""
from __future__ import annotations

import json
import pickle
import re
import zipfile
from pathlib import Path

import torch

from adapgrasp_lite.util import fileio
from adapgrasp_lite.models.registry import build_detector

CHECKPOINT_FORMAT = "adapgrasp-lite-checkpoint"
CHECKPOINT_VERSION = 1


class CheckpointError(ValueError):
    """A file that is not one of our checkpoints, or one of another configuration."""


DIGEST_KEY = "weights_sha256"
# The paper-scale AdapGraspNet with its AdamW state is well under 1 GiB; a larger file is refused
# before it is read into memory.
MAX_CHECKPOINT_BYTES = 4 << 30


def weights_sha256(state: dict) -> str:
    """Hex SHA-256 of a state dict: per key in sorted order its name, dtype, shape and the raw
    bytes of the tensor. It depends on the weights only, not on how torch.save laid out the file,
    so it identifies the numbers a checkpoint holds."""
    import hashlib

    h = hashlib.sha256()
    for k in sorted(state):
        t = state[k]
        if not torch.is_tensor(t):
            raise CheckpointError(f"weight {k!r} is not a tensor")
        flat = t.detach().cpu().contiguous().reshape(-1)
        data = flat.view(torch.uint8).numpy().tobytes()
        h.update(f"{k}\0{t.dtype}\0{tuple(t.shape)}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()


def with_digest(obj: dict) -> dict:
    """`obj` with DIGEST_KEY set to the SHA-256 of its "model" state dict (`weights_sha256`)."""
    return {**obj, DIGEST_KEY: weights_sha256(obj["model"])}


def save_checkpoint(path, obj: dict) -> None:
    """Write a checkpoint dict atomically (a failure leaves the previous file intact).

    A dict with a "model" state dict is written with its DIGEST_KEY set to the SHA-256 of those
    weights (`with_digest`), so the digest always describes the weights in the file and
    `load_checkpoint` detects any later damage. A failure to write (a full disk makes torch report "basic_ios::clear: iostream error") is
    an OSError naming the file."""
    if isinstance(obj.get("model"), dict):
        obj = with_digest(obj)
    try:
        with fileio.atomic_path(path) as tmp:
            torch.save(obj, tmp)
    except RuntimeError as e:
        import shutil

        why = str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__
        try:
            full = shutil.disk_usage(Path(path).parent).free < (1 << 20)
        except OSError:
            full = False
        raise OSError(0, "cannot write the checkpoint: no space left on device" if full else
                      f"cannot write the checkpoint ({why}; disk full?)", str(path)) from None


def resolve_checkpoint(path) -> Path:
    """A checkpoint path as the user may write it: RUN/checkpoint.pt, RUN/checkpoint, or RUN."""
    path = Path(path)
    if path.is_dir():
        path = path / "checkpoint.pt"
    elif not path.exists() and path.suffix != ".pt" and path.with_name(path.name + ".pt").exists():
        path = path.with_name(path.name + ".pt")
    if not path.exists():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    return path


def load_checkpoint(path) -> dict:
    """Load one of our checkpoints with `weights_only=True`; a clear CheckpointError otherwise."""
    import io
    import os

    path = resolve_checkpoint(path)
    if not fileio.is_regular(path):   # a FIFO would block the reader forever, a device never end
        raise CheckpointError(f"{path} is not a regular file (a checkpoint is a torch.save archive)")
    if os.stat(path).st_size > MAX_CHECKPOINT_BYTES:
        raise CheckpointError(f"{path} is {os.stat(path).st_size / 2**30:.1f} GiB, larger than any "
                              f"checkpoint of ours ({MAX_CHECKPOINT_BYTES >> 30} GiB at most)")
    try:
        data = io.BytesIO(fileio.read_bytes(path))   # the bytes of the regular file, never blocking
    except OSError as e:
        raise CheckpointError(f"{path} cannot be read ({e.strerror or e})") from None
    if not zipfile.is_zipfile(data):  # torch.save writes a zip archive
        raise CheckpointError(f"{path} is not a readable torch checkpoint (not a torch.save archive)")
    try:
        data.seek(0)
        ck = torch.load(data, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        why = re.search(r"Unsupported global: GLOBAL (\S+)", str(e))
        raise CheckpointError(f"{path} is not an adapgrasp-lite checkpoint: it holds Python objects that "
                              f"safe (weights_only) loading refuses"
                              + (f" ({why.group(1)})" if why else "")) from None
    except (RuntimeError, EOFError, OSError, ValueError) as e:
        raise CheckpointError(f"{path} is not a readable torch checkpoint ({type(e).__name__}: "
                              f"{str(e).strip().splitlines()[0] if str(e).strip() else ''})") from None
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path} is not an adapgrasp-lite checkpoint (no '{CHECKPOINT_FORMAT}' format tag)")
    if ck.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{path} has checkpoint version {ck.get('version')}, this code reads {CHECKPOINT_VERSION}")
    for key in ("model_name", "config", "model", "epoch", "settings"):
        if key not in ck:
            raise CheckpointError(f"{path} lacks the field {key!r}")
    if not isinstance(ck["model"], dict) or not all(torch.is_tensor(v) for v in ck["model"].values()):
        raise CheckpointError(f"{path}: the field 'model' is not a state dict of tensors")
    _verify_digest(ck, path)
    return ck


def recorded_digest(path):
    """The weights' SHA-256 recorded for the checkpoint file `path`: its own DIGEST_KEY, else the
    entry `files[<name>].weights_sha256` of the `run.json` beside it (how the shipped checkpoints
    committed before checkpoints carried a digest are covered without rewriting them), else None.
    An unreadable run.json records nothing."""
    path = Path(path)
    meta = path.parent / "run.json"
    if not fileio.is_regular(meta):
        return None
    try:
        rec = json.loads(fileio.read_text(meta)).get("files", {}).get(path.name, {})
    except (OSError, ValueError, AttributeError, RecursionError):
        return None
    return rec.get(DIGEST_KEY) if isinstance(rec, dict) else None


def _verify_digest(ck: dict, path) -> None:
    """CheckpointError when the weights do not hash to their recorded SHA-256 (a damaged file)."""
    want = ck.get(DIGEST_KEY) or recorded_digest(path)
    if want is None:
        return
    if weights_sha256(ck["model"]) != want:
        raise CheckpointError(f"{path}: the weights do not match their recorded SHA-256 (the file is damaged); "
                              f"restore it or train it again")


def detector_from_checkpoint(ck: dict, path="checkpoint"):
    """Rebuild the detector of a loaded checkpoint dict and load its weights (CPU, train mode)."""
    try:
        det = build_detector(ck["model_name"], ck["config"])
    except (TypeError, ValueError, KeyError) as e:
        raise CheckpointError(f"{path} was written for another model configuration: cannot build "
                              f"{ck['model_name']!r} from its config ({e})") from None
    bad = next((k for k, v in ck["model"].items() if v.is_floating_point() and torch.isnan(v).any()), None)
    if bad is not None:
        raise CheckpointError(f"{path}: the weight {bad!r} holds NaN; the model cannot predict (retrain it)")
    missing, unexpected = _state_mismatch(det, ck["model"])
    if missing or unexpected:
        raise CheckpointError(f"{path} was written for another model configuration: "
                              f"missing weights {missing[:3]}, unexpected weights {unexpected[:3]}")
    try:
        det.load_state_dict(ck["model"])
    except RuntimeError as e:
        raise CheckpointError(f"{path} was written for another model configuration: "
                              f"{str(e).splitlines()[0]} ...") from None
    return det


def _state_mismatch(module, state: dict):
    own = set(module.state_dict().keys())
    got = set(state.keys())
    return sorted(own - got), sorted(got - own)
