"""Weight EMA of a detector during training: the `ema_decay` lever of `models.schedule.Schedule`.

    ema = WeightEMA(detector, sched)   # a frozen copy of the detector's current weights
    opt.step(); ema.update(detector)   # after every optimiser step
    ema.module                         # the averaged detector: validation, snapshots, "model"

Update t (1-based) with decay d_t = `sched.ema_decay_at(t)` = ema_decay * (1 - exp(-t / ema_ramp_steps))
(RT-DETR's `ModelEMA`, rtdetr_pytorch/src/optim/ema.py, decay 0.9999 with 2000 warm-up updates;
DEIM and D-FINE keep it): every floating tensor of the state dict, parameters and float buffers
alike (BatchNorm's running mean and variance are *averaged*, as RT-DETR does), becomes

    ema <- d_t * ema + (1 - d_t) * raw

and every integer buffer (BatchNorm's `num_batches_tracked`) is *copied* from the raw model. The
update runs in place under `no_grad`, so the float64 twin that `numerics.portable_forward` caches
for validation is rebuilt (its key holds the tensors' versions).

A resumable checkpoint keeps the EMA's weights as "model", the raw ones as "model_raw" and
`state_dict()` ({"updates", "decay", "ramp_steps"}) as "ema": plain tensors and numbers, which
`torch.load(weights_only=True)` reads.
"""
from __future__ import annotations

import copy

import torch

from adapgrasp_lite.models.schedule import Schedule


class WeightEMA:
    """The exponential moving average of a module's weights (see the module docstring)."""

    def __init__(self, module: torch.nn.Module, sched: Schedule, updates: int = 0):
        if not 0.0 < sched.ema_decay < 1.0:
            raise ValueError(f"WeightEMA needs 0 < ema_decay < 1, got {sched.ema_decay}")
        self.sched, self.updates = sched, int(updates)
        self.module = copy.deepcopy(module).eval()
        for p in self.module.parameters():
            p.requires_grad_(False)

    @torch.no_grad()
    def update(self, module: torch.nn.Module) -> float:
        """One update from the raw `module` (same architecture); returns the decay d_t it used."""
        self.updates += 1
        d = self.sched.ema_decay_at(self.updates)
        raw = module.state_dict()
        for k, v in self.module.state_dict().items():
            w = raw[k].detach()
            if v.is_floating_point():
                v.mul_(d).add_(w.to(v.dtype), alpha=1.0 - d)
            else:
                v.copy_(w)
        return d

    def weights(self) -> dict:
        """The averaged weights (name -> CPU tensor, detached copies)."""
        return {k: v.detach().cpu().clone() for k, v in self.module.state_dict().items()}

    def state_dict(self) -> dict:
        """What a resume needs besides the weights: the update count (the ramp's position) and the
        recipe it was made with."""
        return {"updates": self.updates, "decay": float(self.sched.ema_decay),
                "ramp_steps": int(self.sched.ema_ramp_steps)}

    def load(self, weights: dict, state: dict) -> None:
        """Restore from a checkpoint's "model" (the EMA's weights) and "ema" (`state_dict()`).
        ValueError when the state was made with another decay or ramp."""
        if (float(state["decay"]), int(state["ramp_steps"])) != (float(self.sched.ema_decay),
                                                                 int(self.sched.ema_ramp_steps)):
            raise ValueError(f"the EMA state was made with decay {state['decay']} and ramp {state['ramp_steps']}, "
                             f"not {self.sched.ema_decay} and {self.sched.ema_ramp_steps}")
        self.module.load_state_dict(weights)
        self.updates = int(state["updates"])
