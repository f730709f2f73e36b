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
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from adapgrasp_lite.models.matching import HungarianMatcher

TERMS = ("cls", "box", "angle", "fgw", "gaw")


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


def angle_loss(pred, target):
    """Eq. (6) on normalised angles: d = |pred - target| (taken modulo 1), min(d, 1 - d)."""
    d = torch.remainder((pred - target).abs(), 1.0)
    return torch.where(d <= 0.5, d, 1.0 - d)


def naive_angle_loss(pred, target):
    """Plain L1 on normalised angles, which ignores that 0 and 1 are the same grasp (for comparison)."""
    return (pred - target).abs()


def image_terms(logits, grasps, labels, tgt_grasps, pred_idx, tgt_idx, norm, alpha, gamma):
    """The five unweighted loss terms of one image, each divided by `norm`.

    logits (Q, C), grasps (Q, 7); labels (K,), tgt_grasps (K, 7); pred_idx, tgt_idx (P,).
    """
    onehot = torch.zeros_like(logits)
    if len(pred_idx):
        onehot[pred_idx, labels[tgt_idx]] = 1.0
    out = {"cls": sigmoid_focal_loss(logits, onehot, alpha, gamma).sum() / norm}
    p, t = grasps[pred_idx], tgt_grasps[tgt_idx]
    out["box"] = (p[:, :4] - t[:, :4]).abs().sum() / norm
    out["fgw"] = (p[:, 4] - t[:, 4]).abs().sum() / norm
    out["angle"] = angle_loss(p[:, 5], t[:, 5]).sum() / norm
    out["gaw"] = (p[:, 6] - t[:, 6]).abs().sum() / norm
    return out


class SetCriterion(nn.Module):
    """forward(outputs, targets) -> dict of scalar tensors; the total under "loss".

    outputs (from `AdapGraspNet.forward`): `logits` (B, Q, C), `grasps` (B, Q, 7),
    `aux` list of {logits, grasps} for the earlier decoder layers, `enc` {logits, grasps}
    of the selected encoder proposals, and, with DN, `dn` list of {logits, grasps} per
    decoder layer with `dn_meta`. targets: list of {labels (K,), grasps (K, 7) normalised}.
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

    def part(self, logits, grasps, targets, indices):
        """Mean over images of the per-image terms (Eqs. 2-4); returns (weighted sum, terms)."""
        terms = {k: logits.new_zeros(()) for k in TERMS}
        for b, t in enumerate(targets):
            pi, ti = indices[b]
            pi, ti = pi.to(logits.device), ti.to(logits.device)
            norm = max(len(ti), 1)
            it = image_terms(logits[b], grasps[b], t["labels"], t["grasps"], pi, ti, norm, self.alpha, self.gamma)
            for k in TERMS:
                terms[k] = terms[k] + it[k]
        n = max(len(targets), 1)
        terms = {k: v / n for k, v in terms.items()}
        return sum(self.weights[k] * terms[k] for k in TERMS), terms

    def forward(self, outputs, targets):
        losses = {}
        indices = self.matcher(outputs["logits"], outputs["grasps"], targets)
        total, terms = self.part(outputs["logits"], outputs["grasps"], targets, indices)
        losses.update({f"loss_{k}": v.detach() for k, v in terms.items()})
        losses["loss_query"] = total.detach()
        aux = total.new_zeros(())
        for layer in outputs.get("aux", []):
            idx = self.matcher(layer["logits"], layer["grasps"], targets)
            aux = aux + self.part(layer["logits"], layer["grasps"], targets, idx)[0]
        losses["loss_aux"] = aux.detach()
        enc = total.new_zeros(())
        if outputs.get("enc") is not None:
            e = outputs["enc"]
            idx = self.matcher(e["logits"], e["grasps"], targets)
            enc = self.part(e["logits"], e["grasps"], targets, idx)[0]
        losses["loss_enc"] = enc.detach()
        dn = total.new_zeros(())
        if outputs.get("dn"):
            pos_idx = outputs["dn_meta"]["pos_idx"]
            for layer in outputs["dn"]:
                dn = dn + self.part(layer["logits"], layer["grasps"], targets, pos_idx)[0]
        losses["loss_dn"] = dn.detach()
        losses["loss"] = total + aux + enc + dn
        return losses
