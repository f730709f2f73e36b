"""Transformer encoder and decoder of AdapGraspNet (post-norm layers, as DETR / DINO).

Tokens are the flattened multi-level feature maps, S = sum(H_l * W_l). Attention is
either dense (`nn.MultiheadAttention`, every token sees every token) or deformable
(`MSDeformAttn`, a few sampled points around a reference); the choice is one flag,
the rest of the code path is shared.
"""
from __future__ import annotations

import torch
from torch import nn

from adapgrasp_lite.models.adapgrasp.deformable_attention import MSDeformAttn
from adapgrasp_lite.models.adapgrasp.layers import MLP, sine_embed


def _attention(dense: bool, dim: int, nheads: int, dropout: float, n_levels: int, n_points: int) -> nn.Module:
    """Dense multi-head attention (batch first) or multi-scale deformable attention."""
    if dense:
        return nn.MultiheadAttention(dim, nheads, dropout=dropout, batch_first=True)
    return MSDeformAttn(dim, n_levels, nheads, n_points)


class FFN(nn.Module):
    def __init__(self, dim: int, hidden: int, dropout: float):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(dim, hidden), nn.ReLU(inplace=True), nn.Dropout(dropout),
                                 nn.Linear(hidden, dim))
        self.drop = nn.Dropout(dropout)
        self.norm = nn.LayerNorm(dim)

    def forward(self, x):
        return self.norm(x + self.drop(self.net(x)))


class EncoderLayer(nn.Module):
    """Self-attention over all tokens + FFN. src, pos: (B, S, C); ref: (B, S, 2) token centres."""

    def __init__(self, dim, nheads, ffn, dropout, attention, n_levels, n_points):
        super().__init__()
        self.dense = attention == "dense"
        self.attn = _attention(self.dense, dim, nheads, dropout, n_levels, n_points)
        self.drop = nn.Dropout(dropout)
        self.norm = nn.LayerNorm(dim)
        self.ffn = FFN(dim, ffn, dropout)

    def forward(self, src, pos, ref, shapes):
        q = src + pos
        if self.dense:
            a = self.attn(q, q, src, need_weights=False)[0]
        else:
            a = self.attn(q, ref, src, shapes)
        return self.ffn(self.norm(src + self.drop(a)))


class DecoderLayer(nn.Module):
    """Query self-attention (with the DN attention mask) + cross-attention to memory + FFN.

    tgt, query_pos: (B, N, C); reference: (B, N, 7); memory, mem_pos: (B, S, C);
    self_mask: (N, N) bool, True = may not attend (or None). Deformable cross-attention
    samples around the reference's (cx, cy) within its (w, h), read as an axis-aligned box
    (the rotation is left to the learned offsets).
    """

    def __init__(self, dim, nheads, ffn, dropout, attention, n_levels, n_points):
        super().__init__()
        self.dense = attention == "dense"
        self.self_attn = nn.MultiheadAttention(dim, nheads, dropout=dropout, batch_first=True)
        self.norm1 = nn.LayerNorm(dim)
        self.cross_attn = _attention(self.dense, dim, nheads, dropout, n_levels, n_points)
        self.norm2 = nn.LayerNorm(dim)
        self.drop = nn.Dropout(dropout)
        self.ffn = FFN(dim, ffn, dropout)

    def forward(self, tgt, query_pos, reference, memory, mem_pos, shapes, self_mask=None):
        q = tgt + query_pos
        a = self.self_attn(q, q, tgt, attn_mask=self_mask, need_weights=False)[0]
        tgt = self.norm1(tgt + self.drop(a))
        q = tgt + query_pos
        if self.dense:
            a = self.cross_attn(q, memory + mem_pos, memory, need_weights=False)[0]
        else:
            a = self.cross_attn(q, reference[..., :4], memory, shapes)
        tgt = self.norm2(tgt + self.drop(a))
        return self.ffn(tgt)


class Encoder(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        self.layers = nn.ModuleList(
            EncoderLayer(cfg.hidden_dim, cfg.nheads, cfg.dim_feedforward, cfg.dropout, cfg.attention,
                         cfg.num_levels, cfg.n_points) for _ in range(cfg.enc_layers))

    def forward(self, src, pos, ref, shapes):
        for layer in self.layers:
            src = layer(src, pos, ref, shapes)
        return src


class Decoder(nn.Module):
    """Decoder layers with iterative refinement of the 7-value reference.

    Each layer's query position is an MLP of the sine embedding of its reference; after
    the layer, `heads.refine` predicts a correction and applies it (`layers.refine`). The
    refined reference is that layer's prediction and, detached, the next layer's
    reference (Deformable DETR / DINO box refinement; with `gaw_head="levels"` the two
    differ in the GAW, see `GraspHeads.refine`).
    Returns hs: list of (B, N, C) per layer (normed) and grasps: list of (B, N, 7); with
    `return_gaw_logits`, also the list of (B, N, 4) GAW logits per layer (None per layer
    for "regress").
    """

    def __init__(self, cfg, heads):
        super().__init__()
        d = cfg.hidden_dim
        self.layers = nn.ModuleList(
            DecoderLayer(d, cfg.nheads, cfg.dim_feedforward, cfg.dropout, cfg.attention, cfg.num_levels,
                         cfg.n_points) for _ in range(cfg.dec_layers))
        self.ref_point_head = MLP(7 * (d // 2), d, d, 2)
        self.norm = nn.LayerNorm(d)
        self.heads = heads
        self.pos_dim = d // 2

    def forward(self, tgt, reference, memory, mem_pos, shapes, self_mask=None, return_gaw_logits=False):
        hs, grasps, gaw_logits = [], [], []
        for layer in self.layers:
            query_pos = self.ref_point_head(sine_embed(reference, self.pos_dim))
            tgt = layer(tgt, query_pos, reference, memory, mem_pos, shapes, self_mask)
            h = self.norm(tgt)
            new_ref, reference, gl = self.heads.refine(reference, h)
            hs.append(h)
            grasps.append(new_ref)
            gaw_logits.append(gl)
        return (hs, grasps, gaw_logits) if return_gaw_logits else (hs, grasps)


def token_centres(shapes, batch: int, device, dtype=torch.float32) -> torch.Tensor:
    """Normalised (x, y) centres of every token, (B, S, 2)."""
    refs = []
    for h, w in shapes:
        ys, xs = torch.meshgrid((torch.arange(h, device=device, dtype=dtype) + 0.5) / h,
                                (torch.arange(w, device=device, dtype=dtype) + 0.5) / w, indexing="ij")
        refs.append(torch.stack([xs.flatten(), ys.flatten()], -1))
    return torch.cat(refs, 0)[None].expand(batch, -1, -1)
