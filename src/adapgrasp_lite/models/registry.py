"""The detectors this project trains, by name: their display names, how each is built from its
config dict, and how a preset name or JSON file becomes that dict.

    build_detector("adapgrasp", config)  # an nn.Module with .config, .loss(...), .predict(...)

`DETECTORS` maps a name to its builder; tests add small detectors with monkeypatch.setitem.
"""
from __future__ import annotations

import json
from pathlib import Path

from adapgrasp_lite.util import fileio
from adapgrasp_lite.models.schedule import SCHEDULE_KEYS, schedule_error

MODELS = ("adapgrasp", "ggcnn", "grcnn", "tfgrasp")
# How tables, figures and pages name each model (the paper's names; -M: with FGW and GAW heads).
DISPLAY = {"ggcnn": "GG-CNN-M", "grcnn": "GR-CNN-M", "tfgrasp": "TF-Grasp-M", "adapgrasp": "AdapGraspNet"}


def _build_adapgrasp(config: dict):
    """AdapGraspNet from its config dict; the schedule keys and "preset" a recipe dict may carry
    (read by `schedule_for` / `resolve_config`) are not model fields and are left out."""
    from adapgrasp_lite.models import adapgrasp as _model

    cfg = {k: v for k, v in config.items() if k not in SCHEDULE_KEYS and k != "preset"}
    return _model.AdapGraspNet(_model.ModelConfig.from_dict(cfg))


def _build_baseline(name: str):
    def build(config: dict):
        from adapgrasp_lite.models import baselines

        return baselines.build(name, config)

    return build


# name -> builder(config dict) -> detector. Tests add small detectors with monkeypatch.setitem.
DETECTORS = {"adapgrasp": _build_adapgrasp, **{n: _build_baseline(n) for n in MODELS[1:]}}


def build_detector(name: str, config: dict):
    """The detector `name` built from its config dict (as stored in `detector.config`)."""
    if name not in DETECTORS:
        raise ValueError(f"unknown model {name!r}; choose one of {', '.join(DETECTORS)}")
    return DETECTORS[name](dict(config))


def resolve_config(model: str, config) -> tuple[str, dict]:
    """(preset name, config dict) from a preset name, a dict, or a path to a JSON file.

    For AdapGraspNet the presets are `model.PRESETS` ("cpu", "paper"); a baseline has one
    default (`baselines.default_config(name)`), used for any preset name.
    """
    if isinstance(config, dict):
        return str(config.get("preset", "custom")), checked_config(model, dict(config), "the config")
    config = str(config)
    if config.endswith(".json"):
        p = Path(config)
        if not p.exists():
            raise FileNotFoundError(f"config file {p} does not exist")
        try:
            d = fileio.loads_strict(fileio.read_text(p), f"config file {p}")
        except fileio.DuplicateKeyError:
            raise
        except (OSError, UnicodeDecodeError) as e:
            raise ValueError(f"config file {p} cannot be read ({e})") from None
        except (ValueError, RecursionError) as e:
            raise ValueError(f"config file {p} is not valid JSON: {e}") from None
        if not isinstance(d, dict):
            raise ValueError(f"config file {p} must hold a JSON object")
        return str(d.get("preset", p.stem)), checked_config(model, d, f"config file {p}")
    if model == "adapgrasp":
        from adapgrasp_lite.models import adapgrasp as _model

        if config not in _model.PRESETS:
            raise ValueError(f"unknown AdapGraspNet preset {config!r}; choose one of {', '.join(_model.PRESETS)}")
        return config, _model.ModelConfig.preset(config).to_dict()
    if model in MODELS:
        from adapgrasp_lite.models import baselines
        from adapgrasp_lite.models import adapgrasp as _model

        if config not in _model.PRESETS:  # a baseline has one size; a preset name other than these is a typo
            raise ValueError(f"unknown preset {config!r} for {model} (field --config); choose one of "
                             f"{', '.join(_model.PRESETS)} or a .json config file")
        return config, dict(baselines.default_config(model))
    # test detectors registered in DETECTORS carry their own default
    return config, {}


def allowed_keys(model: str) -> tuple[str, ...] | None:
    """The keys a config of `model` may hold: its model fields, the recipe (schedule) keys it uses
    and "preset"; None for a detector without a schema (tests' detectors). A baseline has no
    `backbone.*` parameters, so `lr_backbone` is not one of its keys."""
    if model == "adapgrasp":
        from dataclasses import fields

        from adapgrasp_lite.models.adapgrasp.config import ModelConfig

        return tuple(sorted({f.name for f in fields(ModelConfig)} | set(SCHEDULE_KEYS) | {"preset"}))
    if model in MODELS:
        from adapgrasp_lite.models import baselines

        recipe = {k for k in SCHEDULE_KEYS if k != "lr_backbone"}
        return tuple(sorted(set(baselines.default_config(model)) | recipe | {"preset"}))
    return None


_ANY_LENGTH = ("feature_strides",)   # list fields whose length may differ from the default's
_POSITIVE = ("lr", "lr_backbone", "max_width", "gamma")   # float fields that must be > 0 (others >= 0)


def _defaults(model: str) -> dict:
    """Every key of `model`'s config with its default value (model fields and recipe keys)."""
    import dataclasses

    from adapgrasp_lite.models.schedule import Schedule

    recipe = {f.name: f.default for f in dataclasses.fields(Schedule)}
    if model == "adapgrasp":
        from adapgrasp_lite.models.adapgrasp.config import ModelConfig

        return {**recipe, **{f.name: f.default for f in dataclasses.fields(ModelConfig)}}
    from adapgrasp_lite.models import baselines

    return {**recipe, **baselines.default_config(model)}


def _kind_error(value, default, key: str = ""):
    """What `value` must be, judged by the default's kind (None when it is fine): a number of
    the default's type, an integer > 0 where the default is > 0, a float >= 0 (> 0 for the
    _POSITIVE ones), a list like the
    default's; true/false; a string (the model checks its choices itself)."""
    num = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)
    if isinstance(default, bool):
        return None if isinstance(value, bool) else "true or false"
    if num(default):
        integer = isinstance(default, int)
        positive = default > 0 and (integer or key in _POSITIVE)   # a float weight or sigma may be 0
        sign = "positive" if positive else "non-negative"
        ok = (isinstance(value, int) if integer else num(value)) and not isinstance(value, bool)
        if ok and value == value and abs(value) != float("inf") and (value > 0 if positive else value >= 0):
            return None
        return f"a {sign} {'integer' if integer else 'number'}"
    if isinstance(default, (list, tuple)):
        return None if isinstance(value, list) and value and all(num(v) and v > 0 for v in value) else \
            f"a list of {len(default)} positive numbers"
    if isinstance(default, str):
        return None if isinstance(value, str) else "a string"
    return None


def _check_values(model: str, config: dict, source) -> None:
    """ValueError naming `source` and the field for a value of the wrong kind or sign (a string
    lr, filters [0, ...], a batch size 0), before any of it reaches Python's or OpenCV's own
    error text; a list field of a fixed length (all but feature_strides) must keep it."""
    base = _defaults(model)
    for k, v in config.items():
        if k not in base or k in ("preset", "name"):
            continue
        what = _kind_error(v, base[k], k)
        if what is None and isinstance(base[k], (list, tuple)) and k not in _ANY_LENGTH and len(v) != len(base[k]):
            what = f"a list of {len(base[k])} positive numbers"
        if what is not None:
            raise ValueError(f"{source}: the field {k!r} must be {what}, got {str(v)[:40]}")
    bad = schedule_error(config)   # the warm-up and EMA keys' ranges (ema_decay in [0, 1), ...)
    if bad is not None:
        raise ValueError(f"{source}: {bad}")


def checked_config(model: str, config: dict, source: str = "the config") -> dict:
    """`config` checked against the schema of `model` (`allowed_keys`); for a baseline, completed
    with its defaults (`baselines.default_config`), so that the recipe keys a file leaves out keep
    the baseline's values (no weight decay, no clipping) instead of the generic ones.

    ValueError naming `source` and the key: a key the model does not have (with the keys allowed),
    a recipe key it does not use, or a config written for another model (named first)."""
    allowed = allowed_keys(model)
    if allowed is None:
        return config
    unknown = [k for k in config if k not in allowed]
    if unknown:
        others = [m for m in MODELS if m != model and not [k for k in config if k not in allowed_keys(m)]]
        if config.get("name") in MODELS and config.get("name") != model:
            others = [config["name"]]
        listed = f"{', '.join(repr(k) for k in unknown[:6])}{f' and {len(unknown) - 6} more' if len(unknown) > 6 else ''}"
        if unknown == ["lr_backbone"]:
            what = f"{source}: the recipe key 'lr_backbone' is not used by {model} (it has no backbone parameters)"
        elif others:
            what = f"{source} is a config of {others[0]}, not of {model} ({len(unknown)} key(s) {model} does not have: {listed})"
        else:
            what = f"{source}: unknown key(s) {listed} for {model}"
        raise ValueError(f"{what}; allowed keys: {', '.join(allowed)}")
    _check_values(model, config, source)
    if model in MODELS[1:]:
        from adapgrasp_lite.models import baselines

        if config.get("name", model) != model:
            raise ValueError(f"{source} is a config of {config['name']!r}, not of {model} (field 'name')")
        config = {**baselines.default_config(model), **config}
    return config


def with_dn(model: str, config: dict, dn: bool) -> dict:
    """The config with grasp noise queries switched off when `dn` is False (AdapGraspNet only)."""
    if dn:
        return config
    if model != "adapgrasp":
        raise ValueError(f"--no-dn applies to AdapGraspNet only, not to {model!r}")
    out = dict(config)
    out["use_dn"] = False
    return out
