"""Prediction heads for class, box, FGW, angle and GAW."""
from __future__ import annotations

import math

import torch
from torch import nn

from adapgrasp_lite.models import gaw_levels as levels_mod
from adapgrasp_lite.models.adapgrasp.layers import MLP, refine

GAW = 6  # index of the GAW in the normalised 7-vector [cx, cy, w, h, fgw, angle, gaw]


class GraspHeads(nn.Module):
    """Heads applied to query features h (..., C).

    `logits(h)` -> (..., num_classes) class logits (sigmoid, focal loss);
    `delta(h)` -> (..., 7) corrections to the reference [cx, cy, w, h, fgw, angle, gaw],
    from a box MLP (4 values) and one MLP each for FGW, angle and GAW. The last layers
    start at zero so that the first prediction is the reference itself, and the class
    bias starts at the focal-loss prior 0.01 (RetinaNet).

    With `gaw_head="levels"` the GAW MLP `gaw` is replaced by `gaw_levels`, an MLP of the
    same depth with 4 outputs: `gaw_logits(h)` -> (..., 4) logits over `GAW_LEVELS`, and
    the GAW entry of `delta` is 0 (the GAW is not regressed). Its last layer starts at zero
    too: uniform probabilities, whose expectation 0.5 is the anchors' GAW.
    """

    def __init__(self, dim: int, num_classes: int, gaw_head: str = "regress"):
        super().__init__()
        if gaw_head not in ("regress", "levels"):
            raise ValueError(f"gaw_head must be 'regress' or 'levels', got {gaw_head!r}")
        self.levels = gaw_head == "levels"
        self.cls = nn.Linear(dim, num_classes)
        self.box = MLP(dim, dim, 4, 3)
        self.fgw = MLP(dim, dim, 1, 3)
        self.angle = MLP(dim, dim, 1, 3)
        if self.levels:
            self.gaw_levels = MLP(dim, dim, levels_mod.NUM_LEVELS, 2)
        else:
            self.gaw = MLP(dim, dim, 1, 2)
        nn.init.constant_(self.cls.bias, -math.log((1 - 0.01) / 0.01))
        for mlp in (self.box, self.fgw, self.angle, self.gaw_levels if self.levels else self.gaw):
            nn.init.zeros_(mlp.layers[-1].weight)
            nn.init.zeros_(mlp.layers[-1].bias)

    def logits(self, h):
        return self.cls(h)

    def delta(self, h):
        if self.levels:
            box = self.box(h)
            return torch.cat([box, self.fgw(h), self.angle(h), box.new_zeros(box.shape[:-1] + (1,))], dim=-1)
        return torch.cat([self.box(h), self.fgw(h), self.angle(h), self.gaw(h)], dim=-1)

    def gaw_logits(self, h):
        """(..., C) -> (..., 4) logits over `GAW_LEVELS` ("levels" only)."""
        return self.gaw_levels(h)

    def refine(self, reference, h):
        """One refinement step: reference (..., 7), features h (..., C) ->
        (grasps (..., 7), next reference (..., 7) detached, gaw logits (..., 4) or None).

        "regress": grasps = `layers.refine(reference, delta(h))`, next reference = grasps
        detached, logits None (exactly the computation without the lever).
        "levels": cx..angle as "regress"; the GAW of `grasps` (what the query predicts:
        matching reads the logits, evaluation and policies read this) is the level of the
        argmax, and the GAW of the next reference is the softmax expectation over the
        levels, detached like the other refined values, so that the next layer's query
        position sees a graded GAW rather than a hard jump between levels.
        """
        g = refine(reference, self.delta(h))
        if not self.levels:
            return g, g.detach(), None
        logits = self.gaw_logits(h)
        hard, expected = levels_mod.level_values(logits)
        return (torch.cat([g[..., :GAW], hard[..., None]], -1),
                torch.cat([g[..., :GAW], expected[..., None]], -1).detach(), logits)
