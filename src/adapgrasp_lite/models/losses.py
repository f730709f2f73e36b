"""The training loss of AdapGraspNet, Eqs. (2)-(6) of the paper.

For image i with P_i matched queries (Hungarian) and r_i positive grasp noise queries:

    L_total = 1/n sum_i (L_i^query + L_i^dn)                                      (2)
    L_i^query = 1/P_i sum_j (l_cls FL(p_j, y_j) + L_reg(G_j_hat, G_j))             (3)
    L_i^dn    = 1/r_i sum_k (l_cls FL(p_k, y_k) + L_reg(G_k_hat, G_k))             (4)
    L_reg = l_box L1(box) + l_theta L_theta + l_fgw L1(fgw) + l_gaw L1(gaw)        (5)
    L_theta = d if d <= 0.5 else 1 - d,  d = |a_hat - a|                          (6)

As in DETR / DINO, the focal term covers every query (unmatched queries and negative
noise queries learn "no grasp"), summed over classes and divided by P_i (or r_i; by 1
for an image without grasps), and the same terms are added for each auxiliary
decoder layer, for the encoder proposals (two-stage) and for the DN queries of every
layer. Weights (DESIGN.md): focal 3, box 5, angle 3, FGW 10, GAW 5.

With `gaw_head="levels"` the GAW term l_gaw L1(gaw) becomes l_gaw CE(gaw logits, level of gaw):
the cross-entropy of the query's 4 level logits against the index of the ground truth's level
(`gaw_levels.level_ce`), summed and normalised like the L1 term, for every part above.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from adapgrasp_lite.core import geometry, grasp as grasp_mod
from adapgrasp_lite.models import gaw_levels as levels_mod
from adapgrasp_lite.models.gaw_levels import level_ce, level_index
from adapgrasp_lite.models.matching import HungarianMatcher

TERMS = ("cls", "box", "angle", "fgw", "gaw")

# The loss is computed vectorised: each part's terms over all images at once (`SetCriterion.part`),
# and the QFL IoU targets of every part in one call per step (`SetCriterion.forward`). True runs
# it as the equations read instead, image by image and part by part with the IoU of each image's
# pairs as the diagonal of the full rotated-IoU matrix (`SetCriterion.part_per_image`): the
# reference that the vectorised form equals up to float round-off (tests/test_step_equality.py
# trains both). A switch for tests and benchmarks, not a setting of a run.
REFERENCE_LOOPS = False


def sigmoid_focal_loss(logits, targets, alpha: float = 0.25, gamma: float = 2.0):
    """Element-wise sigmoid focal loss (Lin et al.), same shape as `logits`.

    FL = -alpha_t (1 - p_t)^gamma log(p_t), p_t = p if target else 1 - p,
    alpha_t = alpha if target else 1 - alpha. Written here because torchvision (which
    has `sigmoid_focal_loss`) is not available.
    """
    p = torch.sigmoid(logits)
    ce = F.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    p_t = p * targets + (1 - p) * (1 - targets)
    alpha_t = alpha * targets + (1 - alpha) * (1 - targets)
    return alpha_t * (1 - p_t) ** gamma * ce


def quality_focal_loss(logits, quality, beta: float = 2.0):
    """Element-wise quality focal loss (Li et al., GFL 2020), same shape as `logits`.

    QFL = BCE(logit, q) |q - sigmoid(logit)|^beta with soft targets q in [0, 1] (0 for every
    unmatched query and class): a matched query learns to score its own localisation quality.
    """
    p = torch.sigmoid(logits)
    return F.binary_cross_entropy_with_logits(logits, quality, reduction="none") * (quality - p).abs().pow(beta)


def matched_iou(pred, target, input_size) -> torch.Tensor:
    """Rotated IoU of each matched pair, detached: pred, target (P, 7) normalised -> (P,) in [0.01, 1].

    Computed in input pixels (`input_size` = (H, W)) by the exact `geometry.rotated_iou_pairs` (the
    pairs only; `REFERENCE_LOOPS` takes the diagonal of the full `geometry.rotated_iou` instead);
    the floor of 0.01 keeps a matched query's target positive.
    """
    if len(pred) == 0:
        return pred.new_zeros((0,))
    h, w = (float(v) for v in input_size)
    a = grasp_mod.from_normalized(pred.detach().double().cpu().numpy(), w, h)
    b = grasp_mod.from_normalized(target.detach().double().cpu().numpy(), w, h)
    a[:, 2:4] = np.maximum(a[:, 2:4], 1e-3)  # a collapsed prediction overlaps nothing, not an error
    iou = np.diagonal(geometry.rotated_iou(a[:, :5], b[:, :5])) if REFERENCE_LOOPS else \
        geometry.rotated_iou_pairs(a[:, :5], b[:, :5])
    return torch.as_tensor(np.clip(iou, 0.01, 1.0), dtype=pred.dtype, device=pred.device)


# A prediction within TIE of its target counts as equal to it (value and gradient 0). At the first
# step the encoder proposals are their anchors, and an anchor can equal a ground-truth value exactly
# (the anchor height 0.025 is a 12-pixel jaw of a 480-pixel image); sigmoid(logit(0.025)) is then
# 0.025 plus or minus an ulp, depending on the CPU's vector kernels, and |p - t| would send a
# gradient of +1 or -1 by chance. In float32 no two different normalised values are this close,
# so float32 training is unchanged; a float64 replay no longer depends on the CPU.
TIE = 1e-12


def l1(diff):
    """|diff| element-wise, with differences below TIE counted as 0."""
    d = diff.abs()
    return torch.where(d < TIE, torch.zeros_like(d), d)


def angle_loss(pred, target):
    """Eq. (6) on normalised angles: d = |pred - target| (taken modulo 1), min(d, 1 - d)."""
    d = torch.remainder(l1(pred - target), 1.0)
    return torch.where(d <= 0.5, d, 1.0 - d)


def naive_angle_loss(pred, target):
    """Plain L1 on normalised angles, which ignores that 0 and 1 are the same grasp (for comparison)."""
    return (pred - target).abs()


def image_terms(logits, grasps, labels, tgt_grasps, pred_idx, tgt_idx, norm, alpha, gamma, quality=None,
                beta: float = 2.0, gaw_logits=None):
    """The five unweighted loss terms of one image, each divided by `norm`.

    logits (Q, C), grasps (Q, 7); labels (K,), tgt_grasps (K, 7); pred_idx, tgt_idx (P,).
    `quality` (P,) switches the class term from the focal loss on one-hot targets to the quality
    focal loss with those targets (the `cls_target="iou"` lever). `gaw_logits` (Q, 4) switches
    the GAW term from L1 to the cross-entropy over the GAW levels (the `gaw_head="levels"` lever).
    """
    p, t = grasps[pred_idx], tgt_grasps[tgt_idx]
    target = torch.zeros_like(logits)
    if len(pred_idx):
        target[pred_idx, labels[tgt_idx]] = 1.0 if quality is None else quality
    cls = sigmoid_focal_loss(logits, target, alpha, gamma) if quality is None else \
        quality_focal_loss(logits, target, beta)
    out = {"cls": cls.sum() / norm}
    out["box"] = l1(p[:, :4] - t[:, :4]).sum() / norm
    out["fgw"] = l1(p[:, 4] - t[:, 4]).sum() / norm
    out["angle"] = angle_loss(p[:, 5], t[:, 5]).sum() / norm
    if gaw_logits is None:
        out["gaw"] = l1(p[:, 6] - t[:, 6]).sum() / norm
    else:
        out["gaw"] = level_ce(gaw_logits[pred_idx], t[:, 6]).sum() / norm
    return out


def matched_pairs(targets, indices, device, dtype):
    """The matched pairs of all images, flattened in image order: targets (B dicts), indices (B pairs
    (pred_idx, tgt_idx)) -> image index (P,), query index (P,), target labels (P,), target grasps
    (P, 7) `dtype`, and each image's norm max(K_b matched, 1) (B,) `dtype`."""
    bi, qi, lab, tg, norms = [], [], [], [], []
    for b, t in enumerate(targets):
        pi, ti = (x.to(device) for x in indices[b])
        bi.append(torch.full((len(pi),), b, dtype=torch.int64, device=device))
        qi.append(pi)
        lab.append(t["labels"][ti])
        tg.append(t["grasps"][ti].to(dtype))
        norms.append(max(len(ti), 1))
    if not targets:
        e = torch.zeros(0, dtype=torch.int64, device=device)
        return e, e, e, torch.zeros(0, 7, dtype=dtype, device=device), torch.ones(0, dtype=dtype, device=device)
    return (torch.cat(bi), torch.cat(qi), torch.cat(lab).long(), torch.cat(tg),
            torch.tensor(norms, dtype=dtype, device=device))


class SetCriterion(nn.Module):
    """forward(outputs, targets) -> dict of scalar tensors; the total under "loss".

    outputs (from `AdapGraspNet.forward`): `logits` (B, Q, C), `grasps` (B, Q, 7),
    `aux` list of {logits, grasps} for the earlier decoder layers, `enc` {logits, grasps}
    of the selected encoder proposals, and, with DN, `dn` list of {logits, grasps} per
    decoder layer with `dn_meta`; with `gaw_head="levels"` each of these parts also has
    `gaw_logits` (B, Q, 4), which the matching cost and the GAW term read instead of the GAW
    in `grasps`. targets: list of {labels (K,), grasps (K, 7) normalised}.
    Keys: loss_<term> (final layer, unweighted), loss_query / loss_aux / loss_enc /
    loss_dn (weighted subtotals) and loss.
    """

    def __init__(self, config):
        super().__init__()
        c = config
        self.matcher = HungarianMatcher(c.cost_class, c.cost_box, c.cost_fgw, c.cost_gaw, c.cost_angle,
                                        c.focal_alpha, c.focal_gamma)
        self.weights = {"cls": c.loss_cls, "box": c.loss_box, "angle": c.loss_angle, "fgw": c.loss_fgw,
                        "gaw": c.loss_gaw}
        self.alpha, self.gamma = c.focal_alpha, c.focal_gamma
        self.quality_targets, self.beta = c.cls_target == "iou", c.qfl_beta
        self.enc_repeat, self.input_size = int(c.enc_repeat), tuple(c.input_size)
        self.gaw_levels = c.gaw_head == "levels"

    def part(self, logits, grasps, targets, indices, gaw_logits=None, quality=None):
        """Mean over images of the per-image terms (Eqs. 2-4); returns (weighted sum, terms).

        logits (B, Q, C), grasps (B, Q, 7); indices: B pairs (pred_idx, tgt_idx); gaw_logits
        (B, Q, 4) or None: see `image_terms`. quality: the QFL targets of the matched pairs in
        image order (P,), or None to compute them here (`cls_target="iou"` only). All images at
        once: per matched pair its terms divided by its image's norm, summed, divided by B;
        the class term is summed per image first. The same values as `part_per_image` up to
        float round-off."""
        if REFERENCE_LOOPS:
            return self.part_per_image(logits, grasps, targets, indices, gaw_logits)
        bi, qi, lab, tg, norms = matched_pairs(targets, indices, logits.device, grasps.dtype)
        p = grasps[bi, qi]
        if self.quality_targets and quality is None:
            quality = matched_iou(p, tg, self.input_size)
        target = torch.zeros_like(logits)
        if len(qi):
            target[bi, qi, lab] = quality if self.quality_targets else 1.0
        cls = quality_focal_loss(logits, target, self.beta) if self.quality_targets else \
            sigmoid_focal_loss(logits, target, self.alpha, self.gamma)
        n = max(len(targets), 1)
        w = norms[bi]    # (P,) the norm of each pair's image
        terms = {"cls": (cls.flatten(1).sum(1) / norms).sum() / n,
                 "box": (l1(p[:, :4] - tg[:, :4]).sum(1) / w).sum() / n,
                 "fgw": (l1(p[:, 4] - tg[:, 4]) / w).sum() / n,
                 "angle": (angle_loss(p[:, 5], tg[:, 5]) / w).sum() / n}
        if gaw_logits is None:
            terms["gaw"] = (l1(p[:, 6] - tg[:, 6]) / w).sum() / n
        else:
            terms["gaw"] = (level_ce(gaw_logits[bi, qi], tg[:, 6]) / w).sum() / n
        return sum(self.weights[k] * terms[k] for k in TERMS), terms

    def part_per_image(self, logits, grasps, targets, indices, gaw_logits=None):
        """`part` image by image, as Eqs. (2)-(4) read (the reference; see `REFERENCE_LOOPS`)."""
        terms = {k: logits.new_zeros(()) for k in TERMS}
        for b, t in enumerate(targets):
            pi, ti = indices[b]
            pi, ti = pi.to(logits.device), ti.to(logits.device)
            norm = max(len(ti), 1)
            q = matched_iou(grasps[b][pi], t["grasps"][ti], self.input_size) if self.quality_targets else None
            it = image_terms(logits[b], grasps[b], t["labels"], t["grasps"], pi, ti, norm, self.alpha, self.gamma,
                             quality=q, beta=self.beta, gaw_logits=None if gaw_logits is None else gaw_logits[b])
            for k in TERMS:
                terms[k] = terms[k] + it[k]
        n = max(len(targets), 1)
        terms = {k: v / n for k, v in terms.items()}
        return sum(self.weights[k] * terms[k] for k in TERMS), terms

    def part_qualities(self, parts):
        """The QFL targets of every part's matched pairs, from one `matched_iou` call for the step:
        parts as in `forward` -> one (P_part,) tensor per part, in `part`'s pair order."""
        preds, tgts, sizes = [], [], []
        for _, out, targets, indices in parts:
            bi, qi, _, tg, _ = matched_pairs(targets, indices, out["grasps"].device, out["grasps"].dtype)
            preds.append(out["grasps"][bi, qi])
            tgts.append(tg)
            sizes.append(len(qi))
        return list(matched_iou(torch.cat(preds), torch.cat(tgts), self.input_size).split(sizes))

    def check_levels(self, targets):
        """With `gaw_head="levels"`, every target GAW must lie on a level (within 1e-4): a ValueError
        naming the first image and value otherwise (the nearest level would be a guess)."""
        for b, t in enumerate(targets):
            g = t["grasps"][:, 6]
            if len(g):
                off = (g - levels_mod.gaw_levels(g)[level_index(g)]).abs()
                if float(off.max()) > 1e-4:
                    bad = float(g[int(off.argmax())])
                    raise ValueError(f"target {b}: GAW {bad:g} is no GAW level {grasp_mod.GAW_LEVELS.tolist()}, "
                                     f"which gaw_head='levels' needs (--no-fgw-gaw trains on the uniform GAW 0.5: "
                                     f"give that arm gaw_head='regress')")

    def forward(self, outputs, targets):
        losses = {}
        gl = (lambda part: part["gaw_logits"]) if self.gaw_levels else (lambda part: None)
        if self.gaw_levels:
            self.check_levels(targets)
        # every part as (name, outputs, targets, matched indices): final layer, aux layers, encoder, DN
        parts = [("query", outputs, targets, self.matcher(outputs["logits"], outputs["grasps"], targets,
                                                          gl(outputs)))]
        for layer in outputs.get("aux", []):
            parts.append(("aux", layer, targets, self.matcher(layer["logits"], layer["grasps"], targets, gl(layer))))
        if outputs.get("enc") is not None:
            e = outputs["enc"]
            many = targets if self.enc_repeat == 1 else [
                {**t, "labels": t["labels"].repeat(self.enc_repeat), "grasps": t["grasps"].repeat(self.enc_repeat, 1)}
                for t in targets]
            parts.append(("enc", e, many, self.matcher(e["logits"], e["grasps"], many, gl(e))))
        if outputs.get("dn"):
            pos_idx = outputs["dn_meta"]["pos_idx"]
            parts += [("dn", layer, targets, pos_idx) for layer in outputs["dn"]]
        quality = self.part_qualities(parts) if self.quality_targets and not REFERENCE_LOOPS else [None] * len(parts)
        total, terms = self.part(outputs["logits"], outputs["grasps"], targets, parts[0][3], gl(outputs), quality[0])
        losses.update({f"loss_{k}": v.detach() for k, v in terms.items()})
        losses["loss_query"] = total.detach()
        sub = {"aux": total.new_zeros(()), "enc": total.new_zeros(()), "dn": total.new_zeros(())}
        for (name, out, tg, idx), q in zip(parts[1:], quality[1:]):
            sub[name] = sub[name] + self.part(out["logits"], out["grasps"], tg, idx, gl(out), q)[0]
        aux, enc, dn = sub["aux"], sub["enc"], sub["dn"]
        losses.update({f"loss_{k}": v.detach() for k, v in sub.items()})
        losses["loss"] = total + aux + enc + dn
        return losses
