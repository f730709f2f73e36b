"""Prediction heads for class, box, FGW, angle and GAW."""
from __future__ import annotations

import math

import torch
from torch import nn

from adapgrasp_lite.models.adapgrasp.layers import MLP


class GraspHeads(nn.Module):
    """Heads applied to query features h (..., C).

    `logits(h)` -> (..., num_classes) class logits (sigmoid, focal loss);
    `delta(h)` -> (..., 7) corrections to the reference [cx, cy, w, h, fgw, angle, gaw],
    from a box MLP (4 values) and one MLP each for FGW, angle and GAW. The last layers
    start at zero so that the first prediction is the reference itself, and the class
    bias starts at the focal-loss prior 0.01 (RetinaNet).
    """

    def __init__(self, dim: int, num_classes: int):
        super().__init__()
        self.cls = nn.Linear(dim, num_classes)
        self.box = MLP(dim, dim, 4, 3)
        self.fgw = MLP(dim, dim, 1, 3)
        self.angle = MLP(dim, dim, 1, 3)
        self.gaw = MLP(dim, dim, 1, 2)
        nn.init.constant_(self.cls.bias, -math.log((1 - 0.01) / 0.01))
        for mlp in (self.box, self.fgw, self.angle, self.gaw):
            nn.init.zeros_(mlp.layers[-1].weight)
            nn.init.zeros_(mlp.layers[-1].bias)

    def logits(self, h):
        return self.cls(h)

    def delta(self, h):
        return torch.cat([self.box(h), self.fgw(h), self.angle(h), self.gaw(h)], dim=-1)
