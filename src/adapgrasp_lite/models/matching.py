"""One-to-one assignment of predictions to ground-truth grasps (Hungarian matching), and,
for comparison only, the rotated non-maximum suppression that AdapGraspNet does without.

The cost of assigning query i to ground truth j (DETR / DINO, with AdapGrasp's terms):

    C_ij = w_cls * focal_cost(p_i[c_j]) + w_box * |box_i - box_j|_1 + w_fgw * |fgw_i - fgw_j|
         + w_gaw * |gaw_i - gaw_j| + w_angle * periodic(|a_i - a_j|)

with the normalised 7-vectors [cx, cy, w, h, fgw, angle, gaw], periodic(d) = min(d, 1 - d)
(Eq. 6) and focal_cost(p) = alpha (1 - p)^gamma (-log p) - (1 - alpha) p^gamma (-log(1 - p)).
With GAW predicted as levels (`gaw_head="levels"`), the GAW term is instead
w_gaw * (1 - softmax(gaw_logits_i)[level(gaw_j)]): like DETR's -p class cost, 0 for a query
sure of the ground truth's level, 1 for one sure of another, 0.75 at uniform odds; its range
[0, 1] is that of the L1 term's (whose distance between levels is 0.25 to 0.75).
`scipy.optimize.linear_sum_assignment` solves each image.
"""
from __future__ import annotations

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch import nn

from adapgrasp_lite.models.gaw_levels import level_cost

# The grid float64 costs are rounded to before the assignment (`HungarianMatcher`): far above
# float64 round-off of costs of order 1-100, far below any difference that matters.
TIE_GRID = 1e-9


def periodic_distance(a, b):
    """Distance between normalised angles on the circle of circumference 1, in [0, 0.5]."""
    d = torch.remainder(a - b, 1.0)
    return torch.minimum(d, 1.0 - d)


def cost_matrix(logits, grasps, tgt_labels, tgt_grasps, weights: dict, alpha: float = 0.25, gamma: float = 2.0,
                gaw_logits=None):
    """Matching cost of one image.

    logits: (Q, C); grasps: (Q, 7) normalised; tgt_labels: (K,) int64; tgt_grasps: (K, 7).
    weights: keys class, box, fgw, gaw, angle. gaw_logits: (Q, 4) logits over
    `GAW_LEVELS` ("levels"; the GAW term is then 1 - the probability of the ground truth's
    level) or None (the L1 term). Returns (Q, K) float tensor and a dict of the unweighted
    terms (each (Q, K)).
    """
    p = logits.sigmoid()
    neg = (1 - alpha) * p ** gamma * (-(1 - p + 1e-8).log())
    pos = alpha * (1 - p) ** gamma * (-(p + 1e-8).log())
    terms = {
        "class": (pos - neg)[:, tgt_labels],
        "box": torch.cdist(grasps[:, :4], tgt_grasps[:, :4], p=1),
        "fgw": torch.cdist(grasps[:, 4:5], tgt_grasps[:, 4:5], p=1),
        "gaw": torch.cdist(grasps[:, 6:7], tgt_grasps[:, 6:7], p=1) if gaw_logits is None else
               level_cost(gaw_logits, tgt_grasps[:, 6]),
        "angle": periodic_distance(grasps[:, 5:6], tgt_grasps[None, :, 5]),
    }
    c = sum(weights[k] * v for k, v in terms.items())
    return c, terms


class HungarianMatcher(nn.Module):
    """forward(logits (B, Q, C), grasps (B, Q, 7), targets, gaw_logits (B, Q, 4) or None)
    -> list of (pred_idx, tgt_idx).

    targets: list of B dicts with `labels` (K,) int64 and `grasps` (K, 7) normalised.
    Each pair holds int64 tensors of length min(Q, K); an image without grasps gives two
    empty tensors.
    """

    def __init__(self, cost_class=3.0, cost_box=5.0, cost_fgw=10.0, cost_gaw=5.0, cost_angle=3.0,
                 alpha=0.25, gamma=2.0):
        super().__init__()
        self.weights = dict(**{"class": cost_class}, box=cost_box, fgw=cost_fgw, gaw=cost_gaw, angle=cost_angle)
        self.alpha, self.gamma = alpha, gamma

    @torch.no_grad()
    def forward(self, logits, grasps, targets, gaw_logits=None):
        out = []
        for b, t in enumerate(targets):
            k = int(t["labels"].shape[0])
            if k == 0:
                e = torch.zeros(0, dtype=torch.int64)
                out.append((e, e.clone()))
                continue
            dt = torch.promote_types(logits.dtype, torch.float32)  # float32, or float64 in a float64 replay
            c, _ = cost_matrix(logits[b].to(dt), grasps[b].to(dt), t["labels"].long(), t["grasps"].to(dt),
                               self.weights, self.alpha, self.gamma,
                               None if gaw_logits is None else gaw_logits[b].to(dt))
            c = c.cpu().numpy()
            if dt == torch.float64:
                # A float64 replay (train's replay_dtype): at the first steps, anchors on a grid lie at
                # exactly equal distances from a ground truth, and their costs then differ only by
                # round-off (1e-16), whose sign depends on the CPU's kernels. On a grid of TIE_GRID such
                # ties are exact, and the assignment of equal costs is the same on every CPU. float32
                # costs are left as they are (the shipped float32 runs were matched on them).
                c = np.round(c / TIE_GRID) * TIE_GRID
            i, j = linear_sum_assignment(c)
            out.append((torch.as_tensor(i, dtype=torch.int64), torch.as_tensor(j, dtype=torch.int64)))
        return out


def rotated_nms(grasps, scores, iou_threshold: float = 0.25, angle_threshold_deg: float | None = 30.0):
    """Greedy rotated NMS, the post-processing that set prediction makes unnecessary.

    grasps: (N, >=5) pixel grasps (x, y, w, h, theta, ...); scores: (N,).
    A grasp is suppressed by a higher-scoring kept grasp whose rotated IoU is above
    `iou_threshold` (and, unless `angle_threshold_deg` is None, whose axis is within
    that many degrees, the rectangle metric's notion of "the same grasp").
    Returns the kept indices (int64 numpy), by descending score.
    """
    from adapgrasp_lite.core import geometry
    from adapgrasp_lite.core.grasp import angle_diff

    g = np.asarray(grasps, dtype=np.float64)
    s = np.asarray(scores, dtype=np.float64)
    if g.ndim != 2 or g.shape[1] < 5 or s.shape != (len(g),):
        raise ValueError(f"rotated_nms needs grasps (N, >=5) and scores (N,), got {g.shape} and {s.shape}")
    order = np.argsort(-s, kind="stable")
    if len(g) == 0:
        return order.astype(np.int64)
    iou = np.asarray(geometry.rotated_iou(g[order, :5], g[order, :5]))
    same = iou > iou_threshold
    if angle_threshold_deg is not None:
        t = g[order, 4]
        same &= angle_diff(t[:, None], t[None, :]) < np.radians(angle_threshold_deg)
    keep = np.ones(len(g), dtype=bool)
    for i in range(len(g)):
        if keep[i]:
            later = np.arange(len(g)) > i
            keep[later & same[i]] = False
    return order[keep].astype(np.int64)
