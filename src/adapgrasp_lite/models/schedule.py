"""The optimiser recipe of a run: AdamW with one step decay of the learning rate.

`Schedule` holds the numbers, `SCHEDULES` the paper's and this project's CPU recipes,
`schedule_for(model, preset, config)` the one a run uses (schedule keys in a config override it).
"""
from __future__ import annotations

import dataclasses
import math


def schedule_error(values: dict) -> str | None:
    """What is wrong with the warm-up / EMA keys of `values` (a schedule or config dict), as
    "the field 'k' must be ..., got v", else None: warmup_steps an integer >= 0, ema_decay a
    number in [0, 1), ema_ramp_steps an integer >= 1."""
    def integer(v):
        return isinstance(v, int) and not isinstance(v, bool)

    def number(v):
        return (isinstance(v, (int, float)) and not isinstance(v, bool)) and v == v and abs(v) != float("inf")

    rules = {
        "warmup_steps": (lambda v: integer(v) and v >= 0, "a non-negative integer (0 = no warm-up)"),
        "ema_decay": (lambda v: number(v) and 0 <= v < 1, "a number in [0, 1) (0 = no EMA; e.g. 0.999)"),
        "ema_ramp_steps": (lambda v: integer(v) and v >= 1, "a positive integer (steps)"),
    }
    for k, (ok, what) in rules.items():
        if k in values and not ok(values[k]):
            return f"the field {k!r} must be {what}, got {str(values[k])[:40]}"
    return None


@dataclasses.dataclass(frozen=True)
class Schedule:
    """Optimiser and learning-rate schedule (AdamW, one step decay).

    lr, lr_backbone   learning rates of the head/transformer and of parameters named `backbone.*`
    weight_decay      AdamW weight decay
    clip              max gradient norm (0 disables clipping)
    batch_size        images per optimiser step, summed over all processes
    drop_at           fraction of the epochs after which lr is multiplied by `gamma`
                      (the paper: after epoch 20 of 50 = 0.4)
    gamma             the decay factor
    warmup_steps      linear lr warm-up: on optimiser step t (0-based, counted over the whole run)
                      every group's lr is multiplied by min(1, (t + 1) / warmup_steps), on top of
                      the step decay; 0 = off (the DEIM / RT-DETR recipes warm up for 300-2000 steps)
    ema_decay         weight EMA of the raw weights, updated after every optimiser step with the
                      ramped decay `ema_decay_at(t)`; validation, snapshots and the final "model"
                      weights are the EMA's. 0 = off; otherwise in (0, 1), e.g. 0.999
    ema_ramp_steps    the ramp's time constant (steps); RT-DETR's `ModelEMA(warmups=2000)`

    The three keys of the warm-up and the EMA (`OPTIONAL_KEYS`) are recorded in a run's settings
    only when they differ from these defaults (`recorded`), so that the settings of every run
    trained before they existed, and of every recipe that leaves them off, are unchanged.
    """

    lr: float = 1e-4
    lr_backbone: float = 1e-5
    weight_decay: float = 1e-4
    clip: float = 0.1
    batch_size: int = 16
    drop_at: float = 0.4
    gamma: float = 0.1
    warmup_steps: int = 0
    ema_decay: float = 0.0
    ema_ramp_steps: int = 2000

    def __post_init__(self):
        bad = schedule_error(dataclasses.asdict(self))
        if bad is not None:
            raise ValueError(f"the schedule: {bad}")

    def recorded(self) -> dict:
        """The schedule as a run's settings record it: every field, less the OPTIONAL_KEYS that
        hold their defaults (a recipe without warm-up or EMA records what it recorded before)."""
        d = dataclasses.asdict(self)
        return {k: v for k, v in d.items() if k not in OPTIONAL_KEYS or v != _DEFAULTS[k]}

    def warmup_factor(self, step: int) -> float:
        """Multiplier of the lr on 0-based optimiser step `step`: min(1, (step + 1) / warmup_steps)."""
        return 1.0 if self.warmup_steps <= 0 else min(1.0, (step + 1) / self.warmup_steps)

    def ema_decay_at(self, updates: int) -> float:
        """The EMA's decay at its `updates`-th update (1-based): ema_decay * (1 - exp(-updates /
        ema_ramp_steps)), the ramp of RT-DETR's `ModelEMA` (rtdetr_pytorch/src/optim/ema.py, after
        YOLOv5's): early updates follow the raw weights closely, so that the average does not keep
        the random initialisation for thousands of steps."""
        return self.ema_decay * (1.0 - math.exp(-updates / self.ema_ramp_steps))

    def drop_epoch(self, epochs: int) -> int:
        """Number of epochs run at the full lr: round(drop_at * epochs), at least 1."""
        return max(1, int(round(self.drop_at * epochs)))

    def lr_factor(self, epoch: int, epochs: int) -> float:
        """Multiplier of the base lr in 0-based `epoch` of `epochs`."""
        return 1.0 if epoch < self.drop_epoch(epochs) else self.gamma


SCHEDULES = {
    # The paper (Sec. IV.A and the official DINO configuration): a pretrained ResNet-50 backbone
    # fine-tuned at a tenth of the transformer's lr.
    "paper": Schedule(lr=1e-4, lr_backbone=1e-5, batch_size=16),
    # The small CPU model learns its backbone from scratch in minutes: the backbone needs the full
    # lr (a 1e-5 lr leaves a random backbone random), a few hundred steps need a higher lr, and
    # the decay comes late (75 % of the epochs) because a short run is still far from converged
    # at 40 %.
    # Batch 4 rather than 8: the convergence probes (chapter "Training on a CPU") show that
    # optimiser steps, not images, are what the small model is short of; batch 4 runs 2.65
    # steps/s against batch 8's 1.97 on one core (10.6 vs 15.8 img/s).
    "cpu": Schedule(lr=4e-4, lr_backbone=4e-4, batch_size=4, drop_at=0.75),
    # GG-CNN-M / GR-CNN-M / TF-Grasp-M: trained from scratch, same optimiser and decay rule.
    "baseline": Schedule(lr=1e-3, lr_backbone=1e-3, batch_size=8),
}


SCHEDULE_KEYS = tuple(f.name for f in dataclasses.fields(Schedule))
# Keys recorded in a run's settings only when they differ from their defaults (`Schedule.recorded`).
OPTIONAL_KEYS = ("warmup_steps", "ema_decay", "ema_ramp_steps")
_DEFAULTS = {f.name: f.default for f in dataclasses.fields(Schedule)}



def schedule_for(model: str, preset: str, config: dict | None = None) -> Schedule:
    """The schedule of `model` with preset `preset`; schedule keys in `config` override it.

    AdapGraspNet: `SCHEDULES["paper"]` or `SCHEDULES["cpu"]`. A baseline's default config carries
    its own `lr`, `batch_size`, `weight_decay` (`baselines.default_config`), which win over
    `SCHEDULES["baseline"]`.
    """
    if model == "adapgrasp":
        base = SCHEDULES["paper" if preset == "paper" else "cpu"]
    else:
        base = SCHEDULES["baseline"]
    over = {k: (config or {})[k] for k in SCHEDULE_KEYS if k in (config or {})}
    if "lr" in over and "lr_backbone" not in over:
        over["lr_backbone"] = over["lr"]
    return dataclasses.replace(base, **over)
