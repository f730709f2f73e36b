"""Small building blocks shared by the transformer and the heads."""
from __future__ import annotations

import math

import torch
from torch import nn

ANGLE = 5  # index of the angle in the normalised 7-vector [cx, cy, w, h, fgw, angle, gaw]


class MLP(nn.Module):
    """A plain multi-layer perceptron with ReLU between layers (DETR's `MLP`)."""

    def __init__(self, din: int, dhidden: int, dout: int, num_layers: int):
        super().__init__()
        dims = [din] + [dhidden] * (num_layers - 1) + [dout]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:]))

    def forward(self, x):
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < len(self.layers) - 1:
                x = torch.relu(x)
        return x


def inverse_sigmoid(x, eps: float = 1e-3):
    """logit(x) with x clamped to [eps, 1 - eps] (Deformable DETR)."""
    x = x.clamp(min=0, max=1)
    return torch.log(x.clamp(min=eps) / (1 - x).clamp(min=eps))


def refine(reference, delta):
    """Iterative refinement of 7-value references.

    reference: (..., 7) in [0, 1]; delta: (..., 7) unbounded -> (..., 7) in [0, 1].
    cx, cy, w, h, fgw and gaw: sigmoid(inverse_sigmoid(reference) + delta), as DINO.
    The angle is periodic (0 and 1 are the same grasp), and a sigmoid cannot carry a
    reference across that seam: a grasp near -90 deg would have to travel through 0 deg
    to reach +89 deg. So the angle is refined on the circle instead,
    angle = (reference + delta) mod 1, whose gradient is 1 almost everywhere; the
    periodic loss of Eq. (6) makes both sides of the seam agree. This differs from
    the official code, which uses the sigmoid for all seven values.
    """
    out = torch.sigmoid(inverse_sigmoid(reference) + delta)
    angle = torch.remainder(reference[..., ANGLE] + delta[..., ANGLE], 1.0)
    return torch.cat([out[..., :ANGLE], angle[..., None], out[..., ANGLE + 1:]], dim=-1)


def sine_embed(reference, dim: int, temperature: float = 10000.0):
    """Positional embedding of 7-value references: (..., 7) -> (..., 7 * dim).

    Each value except the angle gets DETR's sine embedding with `dim` features
    (scale 2 pi); the angle gets Fourier features sin / cos(2 pi k a), k = 1..dim/2,
    which are periodic in a with period 1, so grasps either side of the seam embed alike.
    """
    half = dim // 2
    scale = 2 * math.pi
    i = torch.arange(half, dtype=reference.dtype, device=reference.device)
    freq = temperature ** (2 * i / dim)
    pos = reference[..., None] * scale / freq                      # (..., 7, half)
    emb = torch.stack([pos.sin(), pos.cos()], dim=-1).flatten(-2)  # (..., 7, dim)
    k = torch.arange(1, half + 1, dtype=reference.dtype, device=reference.device)
    ang = reference[..., ANGLE, None] * scale * k                  # (..., half)
    emb_a = torch.stack([ang.sin(), ang.cos()], dim=-1).flatten(-2)
    emb = torch.cat([emb[..., :ANGLE, :], emb_a[..., None, :], emb[..., ANGLE + 1:, :]], dim=-2)
    return emb.flatten(-2)


class PositionEmbeddingSine(nn.Module):
    """DETR's 2-D sine position encoding of a feature map, normalised to [0, 2 pi].

    forward(x (B, C, H, W)) -> (B, dim, H, W) with dim/2 features for y then x.
    """

    def __init__(self, dim: int, temperature: float = 10000.0):
        super().__init__()
        self.half, self.temperature = dim // 2, temperature

    def forward(self, x):
        b, _, h, w = x.shape
        y = (torch.arange(h, dtype=x.dtype, device=x.device) + 0.5) / h * 2 * math.pi
        xx = (torch.arange(w, dtype=x.dtype, device=x.device) + 0.5) / w * 2 * math.pi
        i = torch.arange(self.half, dtype=x.dtype, device=x.device)
        freq = self.temperature ** (2 * (i // 2) / self.half)
        py = y[:, None] / freq                                     # (h, half)
        px = xx[:, None] / freq                                    # (w, half)
        py = torch.stack([py[:, 0::2].sin(), py[:, 1::2].cos()], dim=2).flatten(1)
        px = torch.stack([px[:, 0::2].sin(), px[:, 1::2].cos()], dim=2).flatten(1)
        pos = torch.cat([py[:, None, :].expand(h, w, -1), px[None, :, :].expand(h, w, -1)], dim=2)
        return pos.permute(2, 0, 1)[None].expand(b, -1, -1, -1)
