"""The optimiser recipe of a run: AdamW with one step decay of the learning rate.

`Schedule` holds the numbers, `SCHEDULES` the paper's and this project's CPU recipes,
`schedule_for(model, preset, config)` the one a run uses (schedule keys in a config override it).
"""
from __future__ import annotations

import dataclasses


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
    """

    lr: float = 1e-4
    lr_backbone: float = 1e-5
    weight_decay: float = 1e-4
    clip: float = 0.1
    batch_size: int = 16
    drop_at: float = 0.4
    gamma: float = 0.1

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
