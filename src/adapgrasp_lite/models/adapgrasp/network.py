"""AdapGraspNet: backbone, encoder, query filter, decoder with grasp noise queries, heads.

Data flow for images (B, 3, H, W) in [0, 1]:

    backbone          L feature maps, strides `feature_strides`
    input_proj        1x1 conv + GroupNorm to hidden C per level; + sine position + level embedding
    encoder           S = sum(H_l W_l) tokens (B, S, C)
    query filter      each token proposes a grasp around an anchor at its centre
                      (w = h = 0.05 * 2^l, fgw = w / 2, angle 0.5, gaw 0.5), refined by the
                      encoder heads; the Q top-scoring proposals (max class sigmoid) give the
                      initial references (detached), the content queries are learned (DINO's
                      mixed query selection); the selected proposals are supervised as `enc`
    decoder           [DN queries ; Q matching queries] with the DN attention mask, iterative
                      refinement of the 7-value reference per layer
    heads             class logits (23) and [cx, cy, w, h, fgw, angle, gaw] per layer; with
                      gaw_head="levels" also 4 GAW logits over GAW_LEVELS per layer (and for the
                      encoder proposals), the output GAW being the argmax level (`GraspHeads.refine`)

The detector contract (shared with the baselines): `config` (plain dict), `loss(images,
targets)`, `predict(images, orig_sizes, threshold, topk)`. Parameters whose name starts
with "backbone." are the backbone (the paper trains them at lr 1e-5).
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

from adapgrasp_lite.models import denoising, numerics
from adapgrasp_lite.core import grasp as grasp_mod
from adapgrasp_lite.models.losses import SetCriterion
from adapgrasp_lite.models.adapgrasp.backbone import Backbone
from adapgrasp_lite.models.adapgrasp.config import ModelConfig
from adapgrasp_lite.models.adapgrasp.heads import GraspHeads
from adapgrasp_lite.models.adapgrasp.layers import PositionEmbeddingSine, inverse_sigmoid, refine
from adapgrasp_lite.models.adapgrasp.transformer import Decoder, Encoder, token_centres


def _as_config(config) -> ModelConfig:
    if config is None:
        return ModelConfig.preset("cpu")
    if isinstance(config, ModelConfig):
        return config
    if isinstance(config, str):
        return ModelConfig.preset(config)
    return ModelConfig.from_dict(dict(config))


def normalize_targets(targets, device=None, dtype=torch.float32):
    """Dataset targets (pixel grasps, `orig_size` (H0, W0)) -> model targets.

    Returns a list of {labels (K,) int64, grasps (K, 7) `dtype` (float32) normalised by the
    ORIGINAL size with `grasp.to_normalized`}, so the resize to input_size does not
    change them. A bad target raises a ValueError naming the index and field.
    """
    out = []
    for i, t in enumerate(targets):
        for key in ("grasps", "labels", "orig_size"):
            if key not in t:
                raise ValueError(f"target {i}: missing field {key!r}")
        g = torch.as_tensor(t["grasps"]).detach().cpu().double().numpy()
        lab = torch.as_tensor(t["labels"]).long()
        if g.ndim != 2 or g.shape[1] != 7:
            raise ValueError(f"target {i}: grasps must have shape (K, 7), got {tuple(g.shape)}")
        if lab.shape != (g.shape[0],):
            raise ValueError(f"target {i}: labels must have shape ({g.shape[0]},), got {tuple(lab.shape)}")
        h0, w0 = (int(v) for v in torch.as_tensor(t["orig_size"]).tolist())
        n = grasp_mod.to_normalized(g, w0, h0) if len(g) else np.zeros((0, 7))
        if not np.isfinite(n).all():
            raise ValueError(f"target {i}: grasps hold NaN or inf")
        out.append({"labels": lab.to(device),
                    "grasps": torch.as_tensor(np.clip(n, 0.0, 1.0), dtype=dtype, device=device)})
    return out


def _scored(net, images):
    """The outputs `predict` reads: class probabilities (B, Q, C) and grasps (B, Q, 7)."""
    out = net.forward(images)
    return {"prob": out["logits"].sigmoid(), "grasps": out["grasps"]}


class AdapGraspNet(nn.Module):
    """AdapGraspNet(config: ModelConfig | dict | preset name)."""

    def __init__(self, config=None):
        super().__init__()
        cfg = _as_config(config)
        self.cfg = cfg
        self.config = cfg.to_dict()
        d = cfg.hidden_dim
        self.backbone = Backbone(cfg.backbone, cfg.backbone_layers, cfg.backbone_widths, cfg.feature_strides)
        self.input_proj = nn.ModuleList(
            nn.Sequential(nn.Conv2d(c, d, 1), nn.GroupNorm(32 if d % 32 == 0 else 8, d))
            for c in self.backbone.num_channels)
        self.position = PositionEmbeddingSine(d)
        self.level_embed = nn.Parameter(torch.randn(cfg.num_levels, d) * 0.02)
        self.encoder = Encoder(cfg)
        self.enc_proj = nn.Linear(d, d)
        self.enc_norm = nn.LayerNorm(d)
        self.enc_heads = GraspHeads(d, cfg.num_classes, cfg.gaw_head)
        self.heads = GraspHeads(d, cfg.num_classes, cfg.gaw_head)
        self.decoder = Decoder(cfg, self.heads)
        self.tgt_embed = nn.Embedding(cfg.num_queries, d)
        # DN content queries embed the (noised) label; index num_classes = padding
        self.label_enc = nn.Embedding(cfg.num_classes + 1, d) if cfg.use_dn else None
        self.criterion = SetCriterion(cfg)

    # ----------------------------------------------------------------- forward
    def _proposals(self, shapes, batch, device, dtype=torch.float32):
        """Anchor 7-vectors of every token, (B, S, 7)."""
        xy = token_centres(shapes, batch, device, dtype)
        wh = torch.cat([torch.full((h * w,), 0.05 * 2 ** lvl, device=device, dtype=dtype)
                        for lvl, (h, w) in enumerate(shapes)])
        wh = wh[None, :, None].expand(batch, -1, 1)
        half = torch.full_like(wh, 0.5)
        return torch.cat([xy, wh, wh, wh * 0.5, half, half], dim=-1)

    def forward(self, images, targets=None):
        """images (B, 3, H, W); targets: normalised targets (see `normalize_targets`) to
        build DN queries, or None. Returns the dict documented in `losses.SetCriterion`."""
        cfg = self.cfg
        feats = self.backbone(images)
        srcs, poss, shapes = [], [], []
        for lvl, f in enumerate(feats):
            s = self.input_proj[lvl](f)
            p = self.position(s) + self.level_embed[lvl][None, :, None, None]
            shapes.append((s.shape[2], s.shape[3]))
            srcs.append(s.flatten(2).transpose(1, 2))
            poss.append(p.flatten(2).transpose(1, 2))
        src, pos = torch.cat(srcs, 1), torch.cat(poss, 1)
        b = src.shape[0]
        memory = self.encoder(src, pos, token_centres(shapes, b, src.device, src.dtype), shapes)

        # query filter (two-stage selection)
        om = self.enc_norm(self.enc_proj(memory))
        enc_logits = self.enc_heads.logits(om)
        q = min(cfg.num_queries, enc_logits.shape[1])
        top = enc_logits.max(-1)[0].topk(q, dim=1)[1]
        sel_logits = torch.gather(enc_logits, 1, top[..., None].expand(-1, -1, enc_logits.shape[-1]))
        # the grasp heads only on the selected tokens: the same values as on all, at Q / S of the cost
        sel_om = torch.gather(om, 1, top[..., None].expand(-1, -1, om.shape[-1]))
        sel_anchor = torch.gather(self._proposals(shapes, b, src.device, src.dtype), 1, top[..., None].expand(-1, -1, 7))
        sel_grasps, reference, sel_gaw = self.enc_heads.refine(sel_anchor, sel_om)
        tgt = self.tgt_embed.weight[:q][None].expand(b, -1, -1)

        dn = None
        if self.training and cfg.use_dn and targets is not None:
            dn = denoising.build_dn_queries(
                targets, q, cfg.num_classes, cfg.dn_number, cfg.dn_label_noise_ratio, cfg.dn_box_noise_scale,
                cfg.dn_angle_deg, cfg.dn_gaw_noise)
        mask, pad = None, 0
        if dn is not None:
            pad = dn.meta["pad_size"]
            tgt = torch.cat([self.label_enc(dn.labels), tgt], 1)
            reference = torch.cat([dn.references, reference], 1)
            mask = dn.attn_mask

        hs, grasps, gaw = self.decoder(tgt, reference, memory, pos, shapes, mask, return_gaw_logits=True)
        logits = [self.heads.logits(h) for h in hs]
        def part(lo, g, gl):   # with gaw_head="levels" every part also carries its GAW logits (B, Q, 4)
            return {"logits": lo, "grasps": g, **({"gaw_logits": gl} if gl is not None else {})}

        cut = (lambda x, s: None if x is None else x[:, s])
        layers = [part(lo[:, pad:], g[:, pad:], cut(gl, slice(pad, None))) for lo, g, gl in zip(logits, grasps, gaw)]
        out = dict(layers[-1])
        out["aux"] = layers[:-1]
        out["enc"] = part(sel_logits, sel_grasps, sel_gaw)
        if dn is not None:
            out["dn"] = [part(lo[:, :pad], g[:, :pad], cut(gl, slice(None, pad)))
                         for lo, g, gl in zip(logits, grasps, gaw)]
            out["dn_meta"] = dn.meta
        return out

    # --------------------------------------------------------- detector contract
    def loss(self, images, targets):
        """images (B, 3, H, W) in [0, 1]; dataset targets -> dict of scalar losses, total "loss"."""
        norm_targets = normalize_targets(targets, images.device, images.dtype)
        out = self.forward(images, norm_targets)
        losses = self.criterion(out, norm_targets)
        if self.label_enc is not None and "dn" not in out:
            # keep every parameter in the graph (DistributedDataParallel) when a batch has no grasps
            losses["loss"] = losses["loss"] + 0.0 * self.label_enc.weight.sum()
        return losses

    @torch.inference_mode()
    def predict(self, images, orig_sizes, threshold: float = 0.0, topk=None):
        """Top-k queries by score (max class sigmoid), no NMS, in original-image pixels.

        images (B, 3, H, W); orig_sizes: B pairs (H0, W0). Returns per image
        {grasps (K, 7) float64, scores (K,) float64 descending, labels (K,) int64}.
        The forward and the sigmoid run by the inference rule (`numerics.portable_forward`): in
        float64, rounded to float32, so that every x86 CPU gives the same bits.
        """
        out = numerics.portable_forward(self, images, _scored)
        prob = out["prob"]
        scores, labels = prob.max(-1)
        results = []
        for b in range(images.shape[0]):
            s, order = scores[b].sort(descending=True)
            keep = s >= threshold
            if topk is not None:
                keep[int(topk):] = False
            order = order[keep]
            h0, w0 = (int(v) for v in torch.as_tensor(orig_sizes[b]).tolist())
            g = out["grasps"][b, order].double().cpu().numpy()
            results.append({
                "grasps": grasp_mod.from_normalized(g, w0, h0) if len(g) else grasp_mod.empty(),
                "scores": s[keep].double().cpu().numpy(),
                "labels": labels[b, order].cpu().numpy().astype(np.int64),
            })
        return results
