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


# ---- what a config costs, before the model is built -------------------------------------------
# The paper's AdapGraspNet has 81 M parameters and about 2 GB of activations at batch 1 (480 x 640);
# a config that implies far more is refused before anything is allocated: `input_size [30000,
# 40000]` in an 860 KB checkpoint made `predict` allocate 14.4 GB, `filters [4096]*6` built a 3.1 GB
# model before its weights were looked at.
MAX_PARAMS = 300_000_000
MAX_MEMORY_BYTES = 16 << 30     # parameters + activations of one image (float32)


def _default_config(model: str):
    if model == "adapgrasp":
        from adapgrasp_lite.models.adapgrasp.config import ModelConfig

        return ModelConfig().to_dict()
    from adapgrasp_lite.models import baselines

    return baselines.default_config(model) if model in baselines.NAMES else None


class _NoInit(torch.overrides.TorchFunctionMode):
    """In-place tensor methods (`normal_`, `fill_`, ... the weight initialisers) on meta tensors do
    nothing: their meta kernels are Python code whose first use imports seconds of torch._refs."""

    def __torch_function__(self, func, types, args=(), kwargs=None):
        name = getattr(func, "__name__", "")
        if name.endswith("_") and not name.endswith("__") and args and torch.is_tensor(args[0]) and args[0].is_meta:
            return args[0]
        return func(*args, **(kwargs or {}))


def memory_estimate(model: str, config: dict) -> tuple[int, int]:
    """(parameters, bytes of parameters and batch-1 activations) that `config` implies, without
    allocating: the detector is built on torch's "meta" device (shapes only) and its convolutional
    part run on a meta image of `input_size`, summing every layer's output; AdapGraspNet's
    transformer adds its tokens x hidden_dim per layer and, with dense attention, the tokens^2 x
    nheads attention maps of the encoder and the (queries + dn_number)^2 ones of the decoder."""
    with torch.device("meta"), _NoInit():
        det = build_detector(model, config)
    params = sum(p.numel() for p in det.parameters())
    acts = [0]
    hooks = [m.register_forward_hook(lambda m, i, o: acts.__setitem__(0, acts[0] + (o.numel() if torch.is_tensor(o)
                                                                                  else 0)))
             for m in det.modules() if not list(m.children())]
    h, w = (int(v) for v in det.config["input_size"])
    conv = getattr(det, "net", None) or getattr(det, "backbone", None)
    try:
        with torch.no_grad():
            conv(torch.empty(1, 3, h, w, device="meta"))
    finally:
        for hk in hooks:
            hk.remove()
    total = acts[0]
    if model == "adapgrasp":
        c = det.config
        tokens = sum(max(1, h // s) * max(1, w // s) for s in c["feature_strides"])
        queries = c["num_queries"] + (c["dn_number"] if c.get("use_dn", True) else 0)
        total += tokens * (c["hidden_dim"] * 8 + c["dim_feedforward"]) * c["enc_layers"]
        total += queries * (c["hidden_dim"] * 8 + c["dim_feedforward"]) * c["dec_layers"]
        if c.get("attention") == "dense":
            total += tokens * tokens * c["nheads"] * c["enc_layers"]
        total += queries * queries * c["nheads"] * c["dec_layers"] + queries * tokens * c["nheads"] * c["dec_layers"]
    return params, 4 * (params + total)


def _within_presets(model: str, config: dict, base: dict) -> bool:
    """Whether no size of `config` exceeds what the shipped configs use (each integer field, entry by
    entry, at most its largest value among the presets and the defaults; the feature strides at
    least their smallest): such a config costs at most what the paper preset costs."""
    refs = [base]
    if model == "adapgrasp":
        from adapgrasp_lite.models.adapgrasp.config import PRESETS

        refs += [p.to_dict() for p in PRESETS.values()]

    def ints(v):
        v = v if isinstance(v, (list, tuple)) else [v]
        return [x for x in v if isinstance(x, int) and not isinstance(x, bool)] if len(v) <= 16 else None

    for k, v in config.items():
        mine = ints(v)
        if mine is None:
            return False
        ref = [ints(r[k]) for r in refs if k in r and ints(r[k])]
        if not mine or not ref:
            continue
        if k == "feature_strides":
            if min(mine) < min(min(r) for r in ref):
                return False
            continue
        cap = max(max(r) for r in ref)
        if max(mine) > max(cap, 1) or (isinstance(v, (list, tuple)) and len(v) > max(len(r) for r in ref)):
            return False
    return True


def check_budget(model: str, config: dict, source) -> None:
    """CheckpointError naming `source` and the field when `config` implies more than MAX_PARAMS
    parameters or MAX_MEMORY_BYTES of memory (`memory_estimate`), or an input_size beyond the
    largest image read (fileio.MAX_SIDE); nothing is allocated. The field named is the one whose
    default value lowers the estimate most. Test detectors (no default config) are not checked."""
    base = _default_config(model)
    if base is None or not isinstance(config, dict):
        return
    size = config.get("input_size", base.get("input_size"))
    if (not isinstance(size, (list, tuple)) or len(size) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= fileio.MAX_SIDE for v in size)):
        raise CheckpointError(f"{source}: the field 'input_size' must be [H, W] of integers 1..{fileio.MAX_SIDE} "
                              f"(the largest image read), got {str(size)[:60]}")

    if _within_presets(model, config, base):
        return   # no size beyond the presets' (the meta estimate costs seconds: torch imports its decompositions)

    def cost(cfg):
        try:
            n, b = memory_estimate(model, cfg)
        except (TypeError, ValueError, KeyError, RuntimeError, OverflowError, AttributeError, ZeroDivisionError):
            return None, None
        return n, b

    n, b = cost(config)
    if n is None or (n <= MAX_PARAMS and b <= MAX_MEMORY_BYTES):
        return   # within bounds; a config that cannot be built is reported by the build itself
    field, best = None, b
    for k, v in config.items():
        if k in base and base[k] != v and isinstance(v, (int, list, tuple)) and not isinstance(v, bool):
            _, b2 = cost({**config, k: base[k]})
            if b2 is not None and b2 < best:
                field, best = k, b2
    what = (f"{n / 1e6:.0f} million parameters (at most {MAX_PARAMS / 1e6:.0f} million)" if n > MAX_PARAMS else
            f"about {b / 2**30:.1f} GiB of memory for one image (at most {MAX_MEMORY_BYTES >> 30} GiB)")
    named = f"the field {field!r} ({str(config[field])[:40]})" if field else "its sizes"
    raise CheckpointError(f"{source}: {named} implies {what}; refused before building the model")


def nonfinite_tensor(tensors: dict):
    """(name, 'NaN' | 'Inf') of the first floating tensor of `tensors` (name -> tensor) that is
    not finite, else None."""
    for k, v in tensors.items():
        if torch.is_tensor(v) and v.is_floating_point() and not torch.isfinite(v).all():
            return k, "NaN" if torch.isnan(v).any() else "Inf"
    return None


def check_resume_state(ck: dict, path) -> None:
    """CheckpointError naming `path` unless `ck` carries a usable resume state: the optimiser
    state and the RNG state (a model-only snapshot `checkpoint_epochNN.pt` has neither), every
    optimiser tensor finite (a NaN there would surface later as a non-finite loss)."""
    missing = [k for k in ("optimizer", "rng") if not isinstance(ck.get(k), dict)]
    if missing:
        raise CheckpointError(f"{path} holds no {' or '.join(missing)} state, so the run cannot continue from it "
                              f"(a model-only snapshot such as checkpoint_epochNN.pt?); restore the run's own "
                              f"checkpoint.pt, or train with --force to start anew")
    state = ck["optimizer"].get("state", {})
    flat = {f"optimizer.state[{p}].{k}": v for p, st in (state.items() if isinstance(state, dict) else ())
            if isinstance(st, dict) for k, v in st.items()}
    bad = nonfinite_tensor(flat)
    if bad is not None:
        raise CheckpointError(f"{path}: the optimiser state tensor {bad[0]} holds {bad[1]} (the file is damaged); "
                              f"restore it, or train with --force to start anew")


def damaged_resume_state(path, e: BaseException) -> CheckpointError:
    """The line for a resume state that does not fit the model (a KeyError, IndexError, ValueError
    from the optimiser's or RNG's load_state_dict)."""
    return CheckpointError(f"{path}: its optimiser or RNG state does not fit this run ({type(e).__name__}: "
                           f"{str(e).strip().splitlines()[0][:80] if str(e).strip() else ''}); the file is damaged: "
                           f"restore it, or train with --force to start anew")


def detector_from_checkpoint(ck: dict, path="checkpoint"):
    """Rebuild the detector of a loaded checkpoint dict and load its weights (CPU, train mode).
    The config's cost is bounded first (`check_budget`), every weight must be finite."""
    check_budget(ck["model_name"], ck["config"], f"{path}: config")
    try:
        det = build_detector(ck["model_name"], ck["config"])
    except (TypeError, ValueError, KeyError) as e:
        raise CheckpointError(f"{path} was written for another model configuration: cannot build "
                              f"{ck['model_name']!r} from its config ({e})") from None
    bad = nonfinite_tensor(ck["model"])
    if bad is not None:
        raise CheckpointError(f"{path}: the weight {bad[0]!r} holds {bad[1]}; the model cannot predict (retrain it)")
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
