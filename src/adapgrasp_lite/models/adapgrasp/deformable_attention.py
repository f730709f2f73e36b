"""Multi-scale deformable attention (Zhu et al., Deformable DETR) in pure PyTorch.

The official AdapGrasp/DINO code calls a CUDA-only kernel; this module computes the
same sum with `torch.nn.functional.grid_sample`, so it runs on any device. It is the
reference "pytorch core" of Deformable DETR, written out here because no maintained
library we can install provides it.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def ms_deform_attn_core(value, shapes, sampling_locations, attention_weights):
    """Weighted sum of bilinear samples of each level.

    value: (B, S, M, D) with S = sum(H_l * W_l) tokens, M heads, D dims per head;
    shapes: list of (H_l, W_l); sampling_locations: (B, Q, M, L, P, 2) in [0, 1] (x, y);
    attention_weights: (B, Q, M, L, P), summing to 1 over (L, P). Returns (B, Q, M * D).
    """
    b, _, m, d = value.shape
    _, q, _, nl, p, _ = sampling_locations.shape
    values = value.split([h * w for h, w in shapes], dim=1)
    grids = 2 * sampling_locations - 1
    samples = []
    for lvl, (h, w) in enumerate(shapes):
        v = values[lvl].flatten(2).transpose(1, 2).reshape(b * m, d, h, w)
        g = grids[:, :, :, lvl].transpose(1, 2).flatten(0, 1)          # (B*M, Q, P, 2)
        samples.append(F.grid_sample(v, g, mode="bilinear", padding_mode="zeros", align_corners=False))
    s = torch.stack(samples, dim=-2).flatten(-2)                       # (B*M, D, Q, L*P)
    a = attention_weights.transpose(1, 2).reshape(b * m, 1, q, nl * p)
    return (s * a).sum(-1).view(b, m * d, q).transpose(1, 2)


class MSDeformAttn(nn.Module):
    """Deformable attention over L feature levels, M heads, P points per head and level.

    forward(query (B, Q, C), reference (B, Q, 2 or 4) in [0, 1] (cx, cy[, w, h]),
            value (B, S, C), shapes [(H_l, W_l)]) -> (B, Q, C).
    With a 4-value reference the offsets are scaled by the box size (w, h) / (2 P), as
    Deformable DETR's two-stage decoder; with 2 values by the level size.
    """

    def __init__(self, dim: int, n_levels: int, n_heads: int, n_points: int):
        super().__init__()
        self.dim, self.n_levels, self.n_heads, self.n_points = dim, n_levels, n_heads, n_points
        self.sampling_offsets = nn.Linear(dim, n_heads * n_levels * n_points * 2)
        self.attention_weights = nn.Linear(dim, n_heads * n_levels * n_points)
        self.value_proj = nn.Linear(dim, dim)
        self.output_proj = nn.Linear(dim, dim)
        self._reset_parameters()

    def _reset_parameters(self):
        nn.init.zeros_(self.sampling_offsets.weight)
        theta = torch.arange(self.n_heads, dtype=torch.float32) * (2 * math.pi / self.n_heads)
        grid = torch.stack([theta.cos(), theta.sin()], -1)
        grid = (grid / grid.abs().max(-1, keepdim=True)[0]).view(self.n_heads, 1, 1, 2)
        grid = grid.repeat(1, self.n_levels, self.n_points, 1)
        for i in range(self.n_points):
            grid[:, :, i, :] *= i + 1
        with torch.no_grad():
            self.sampling_offsets.bias.copy_(grid.view(-1))
        nn.init.zeros_(self.attention_weights.weight)
        nn.init.zeros_(self.attention_weights.bias)
        nn.init.xavier_uniform_(self.value_proj.weight)
        nn.init.zeros_(self.value_proj.bias)
        nn.init.xavier_uniform_(self.output_proj.weight)
        nn.init.zeros_(self.output_proj.bias)

    def forward(self, query, reference, value, shapes):
        b, q, _ = query.shape
        m, nl, p = self.n_heads, self.n_levels, self.n_points
        v = self.value_proj(value).view(b, value.shape[1], m, self.dim // m)
        off = self.sampling_offsets(query).view(b, q, m, nl, p, 2)
        att = self.attention_weights(query).view(b, q, m, nl * p).softmax(-1).view(b, q, m, nl, p)
        if reference.shape[-1] == 2:
            norm = torch.tensor([[w, h] for h, w in shapes], dtype=query.dtype, device=query.device)
            loc = reference[:, :, None, None, None, :] + off / norm[None, None, None, :, None, :]
        elif reference.shape[-1] == 4:
            loc = (reference[:, :, None, None, None, :2]
                   + off / p * reference[:, :, None, None, None, 2:] * 0.5)
        else:
            raise ValueError(f"reference must have 2 or 4 values, got {reference.shape[-1]}")
        return self.output_proj(ms_deform_attn_core(v, shapes, loc, att))
