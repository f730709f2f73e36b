"""Grasp noise queries: DINO's contrastive denoising (CDN) for the 7-value grasp.

During training the decoder gets, besides its matching queries, noised copies of the
ground truth; it learns to give back the clean grasp from a *positive* copy (small
noise) and "no grasp" from a *negative* copy (large noise). AdapGrasp (Sec. III.C,
Fig. 3b-f) noises five things:

    label  a share of the copies gets a random class (DINO: probability ratio / 2)
    box    cx, cy by up to lambda * (w, h) / 2, w, h by up to lambda * (w, h) / 2,
           lambda = box_noise_scale; positive |noise| < bound, negative in [bound, 2 bound)
           (DINO's code; the paper's "half the size" is the bound at lambda = 1)
    angle  positive |d theta| < angle_deg (30 deg, the paper; the official code 22.5),
           negative angle_deg <= |d theta| <= 90 deg (the largest distinct turn, as theta
           has period 180 deg); the normalised angle wraps modulo 1
    fgw    like w: the interval of length fgw centred on the (noised) box centre
           changes its length by up to lambda * fgw / 2 (negative beyond)
    gaw    positive |d gaw| < gaw_noise (0.125, one level apart), negative in
           [gaw_noise, 3 gaw_noise), signed to stay inside [0, 1]

Layout (DINO): with M = the most grasps of an image in the batch, there are
G = max(1, dn_number // (2 M)) groups, each of 2 M queries: M positive slots then
M negative slots; image b fills the first K_b slots of each half, the rest are padding
(label `num_classes`, reference 0.5). The attention mask lets a DN query see only its
own group, and the matching queries see no DN query.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

ANGLE = 5  # index of the angle in [cx, cy, w, h, fgw, angle, gaw]


@dataclass
class DNQueries:
    """labels (B, N) int64 (num_classes = padding); references (B, N, 7) in [0, 1];
    attn_mask (N + Q, N + Q) bool, True = may not attend; meta: see `dn_meta`."""

    labels: torch.Tensor
    references: torch.Tensor
    attn_mask: torch.Tensor
    meta: dict


def dn_layout(counts, dn_number: int) -> tuple[int, int]:
    """(num_groups, max_gt) for per-image grasp counts; max_gt = 0 means no DN queries."""
    max_gt = max([int(c) for c in counts], default=0)
    if max_gt == 0:
        return 0, 0
    return max(1, dn_number // (2 * max_gt)), max_gt


def attention_mask(pad_size: int, num_groups: int, num_queries: int, device=None) -> torch.Tensor:
    """DINO's mask (pad_size + Q, pad_size + Q), True = blocked.

    DN group g (rows g * S .. (g + 1) * S - 1, S = pad_size / num_groups) sees only its
    own columns and the matching queries; matching queries (the last Q rows) see no DN
    query.
    """
    n = pad_size + num_queries
    mask = torch.zeros(n, n, dtype=torch.bool, device=device)
    mask[pad_size:, :pad_size] = True
    if num_groups:
        s = pad_size // num_groups
        for g in range(num_groups):
            mask[g * s:(g + 1) * s, :pad_size] = True
            mask[g * s:(g + 1) * s, g * s:(g + 1) * s] = False
    return mask


def _uniform(shape, lo, hi, generator, device):
    return lo + (hi - lo) * torch.rand(shape, generator=generator, device=device)


def _sign(shape, generator, device, dtype=torch.float32):
    return torch.randint(0, 2, shape, generator=generator, device=device).to(dtype) * 2 - 1


def noise_grasps(grasps, negative, box_noise_scale=0.4, angle_deg=30.0, gaw_noise=0.125, generator=None):
    """Noised copies of normalised grasps.

    grasps: (N, 7) [cx, cy, w, h, fgw, angle, gaw] in [0, 1]; negative: (N,) bool.
    Returns (N, 7) in [0, 1] with the bounds of the module docstring (before the final
    clamp of cx, cy, w, h, fgw into [0, 1]).
    """
    g = grasps
    n, dev = g.shape[0], g.device
    neg = negative.to(dev)[:, None].to(g.dtype)
    out = g.clone()
    # box and fgw: |noise| / bound in [0, 1) for positives, [1, 2) for negatives
    r = _uniform((n, 5), 0.0, 1.0, generator, dev) + neg
    bound = box_noise_scale * 0.5 * torch.stack([g[:, 2], g[:, 3], g[:, 2], g[:, 3], g[:, 4]], 1)
    out[:, :5] = g[:, :5] + _sign((n, 5), generator, dev, g.dtype) * r * bound
    out[:, :5] = out[:, :5].clamp(1e-4, 1.0)
    # angle, normalised (1 = 180 deg): positive |d| in [0, a), negative in [a, 0.5]
    a = angle_deg / 180.0
    isneg = neg[:, 0]
    lo, hi = isneg * a, a + isneg * (0.5 - a)
    mag = lo + (hi - lo) * _uniform((n,), 0.0, 1.0, generator, dev)
    out[:, ANGLE] = torch.remainder(g[:, ANGLE] + _sign((n,), generator, dev, g.dtype) * mag, 1.0)
    # gaw: positive |d| in [0, q), negative in [q, 3 q), signed so as to stay inside [0, 1]
    q = gaw_noise
    mag = q * (1 + isneg) * _uniform((n,), 0.0, 1.0, generator, dev) + isneg * q
    s = _sign((n,), generator, dev, g.dtype)
    s = torch.where(g[:, 6] + mag > 1.0, -torch.ones_like(s), torch.where(g[:, 6] - mag < 0.0, torch.ones_like(s), s))
    out[:, 6] = (g[:, 6] + s * mag).clamp(0.0, 1.0)
    return out


def noise_labels(labels, num_classes: int, ratio: float = 0.5, generator=None):
    """Replace each label by a random class with probability ratio / 2 (DINO's label noise)."""
    p = torch.rand(labels.shape, generator=generator, device=labels.device)
    rnd = torch.randint(0, num_classes, labels.shape, generator=generator, device=labels.device)
    return torch.where(p < ratio * 0.5, rnd, labels)


def build_dn_queries(targets, num_queries: int, num_classes: int, dn_number: int = 100,
                     label_noise_ratio: float = 0.5, box_noise_scale: float = 0.4, angle_deg: float = 30.0,
                     gaw_noise: float = 0.125, generator=None):
    """Grasp noise queries for a batch, or None if no image has a grasp.

    targets: list of B dicts with `labels` (K_b,) int64 and `grasps` (K_b, 7) normalised.
    Returns `DNQueries` with N = 2 * G * M queries per image.
    """
    counts = [int(t["labels"].shape[0]) for t in targets]
    groups, max_gt = dn_layout(counts, dn_number)
    if groups == 0:
        return None
    b = len(targets)
    dev = targets[0]["grasps"].device
    pad = 2 * groups * max_gt
    labels = torch.full((b, pad), num_classes, dtype=torch.int64, device=dev)
    refs = torch.full((b, pad, 7), 0.5, dtype=targets[0]["grasps"].dtype, device=dev)
    pos_idx, neg_idx = [], []
    for i, t in enumerate(targets):
        k = counts[i]
        slots = torch.arange(k, device=dev)
        pos = torch.cat([g * 2 * max_gt + slots for g in range(groups)])
        neg = pos + max_gt
        pos_idx.append((pos, slots.repeat(groups)))
        neg_idx.append(neg)
        if k == 0:
            continue
        gt = t["grasps"].to(refs.dtype).repeat(groups, 1)
        lab = t["labels"].long().repeat(groups)
        both = torch.cat([gt, gt])
        negative = torch.cat([torch.zeros(len(gt), dtype=torch.bool, device=dev),
                              torch.ones(len(gt), dtype=torch.bool, device=dev)])
        noised = noise_grasps(both, negative, box_noise_scale, angle_deg, gaw_noise, generator)
        nl = noise_labels(torch.cat([lab, lab]), num_classes, label_noise_ratio, generator)
        idx = torch.cat([pos, neg])
        refs[i, idx] = noised
        labels[i, idx] = nl
    meta = {"pad_size": pad, "num_groups": groups, "max_gt": max_gt, "pos_idx": pos_idx, "neg_idx": neg_idx}
    return DNQueries(labels, refs, attention_mask(pad, groups, num_queries, dev), meta)


def split_outputs(x, pad_size: int):
    """Split decoder outputs (B, pad_size + Q, ...) into (DN part, matching part)."""
    return x[:, :pad_size], x[:, pad_size:]
