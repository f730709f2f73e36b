"""Grasp detection metrics: the rectangle metric, top-1 accuracy, GP with recall, FW-MAE / FW-MRE.

The official AdapGrasp code ships no evaluation; these definitions are ours (DESIGN.md):

- rectangle metric: a predicted grasp is correct against a ground-truth grasp when the IoU
  of their initial rectangles (w x h) is > 0.25 and their angle difference modulo 180 deg is
  < 30 deg;
- top-1 accuracy (Cornell style): the share of images whose highest-scoring prediction is
  correct against some ground-truth grasp (no score threshold);
- GP, grasp precision: the share of kept predictions (score >= threshold) that are correct
  against some ground truth g whose GAW level is the prediction's nearest level: strictly less
  than half a level (0.125) apart, or beyond g when g is the lowest or highest level. (DESIGN.md
  writes |GAW_pred - GAW_g| <= 0.125; with <= a prediction midway between two levels passes
  against both, and hedging every GAW to the nearest midpoint raised the long run's GP at 50 %
  recall from 0.43 to 0.55 without any training. Strict, a midpoint passes against neither.)
  grasp recall: the share of ground-truth grasps that such a correct kept prediction covers;
- FW-MAE / FW-MRE: over the GP-correct predictions, each paired with the ground truth of
  highest IoU among those it is GP-correct against, mean |FGW_pred - FGW_g| (pixels) and mean
  |FGW_pred - FGW_g| / FGW_g.

Units: gp, recall, top1 and fw_mre are fractions in [0, 1] (the book multiplies by 100 to
print percent); fw_mae is in pixels of the original image. A ratio with nothing to count is
nan: gp with no kept prediction, recall with no ground truth, fw_* with no GP-correct
prediction, top1 with no image.

A ground-truth GAW of nan (Cornell, Jacquard: no affordance labels) has no level to compare
with, so the GAW condition is waived for it and GP becomes the precision of the rectangle
metric. A predicted GAW of nan never satisfies the condition against a labelled ground truth.
Category labels are not used: a grasp is judged by its geometry, as in the Cornell metric.
A degenerate predicted rectangle (w or h <= 0, or not finite) is counted as a wrong
prediction; a degenerate ground-truth rectangle is an error (ValueError naming image and row).

`predictions` is a list with one dict per image, `{"grasps": (K, 7), "scores": (K,)}` (a
`labels` entry is allowed and ignored); `ground_truths` is a list of (M, 7) arrays, the same
length. Grasp columns as in `adapgrasp_lite.core.grasp`.
"""
from __future__ import annotations

import numpy as np

from adapgrasp_lite.core import geometry, grasp

IOU_THRESHOLD = 0.25
ANGLE_THRESHOLD = np.radians(30.0)
GAW_TOLERANCE = 0.125  # half the spacing of the four levels: a prediction must be strictly nearer
_GAW_EPS = 1e-9  # a prediction within this of a midpoint counts as the midpoint (round-off), which fails


def same_gaw_level(gaw_pred, gaw_gt) -> np.ndarray:
    """GP's GAW condition, broadcast: the prediction's nearest level is the ground truth's.

    True where |pred - gt| < 0.125 (by more than round-off), where pred lies beyond gt and gt is
    the lowest or highest of `grasp.GAW_LEVELS` (nothing nearer on that side), and where gt is nan
    (no affordance label: the condition is waived). A nan prediction never passes a labelled gt.
    """
    p, g = np.asarray(gaw_pred, dtype=np.float64), np.asarray(gaw_gt, dtype=np.float64)
    lo, hi = grasp.GAW_LEVELS[0], grasp.GAW_LEVELS[-1]
    with np.errstate(invalid="ignore"):
        near = np.abs(p - g) < GAW_TOLERANCE - _GAW_EPS
        beyond = ((g <= lo + _GAW_EPS) & (p <= g)) | ((g >= hi - _GAW_EPS) & (p >= g))
    return near | beyond | np.isnan(g)


def rectangle_correct(pred, gt) -> np.ndarray:
    """Rectangle metric for all pairs: pred (N, >=5), gt (M, >=5) -> bool (N, M).

    True where IoU > 0.25 and the angle difference modulo pi is < 30 degrees.
    """
    p, g = geometry.as_boxes(pred, "pred"), geometry.as_boxes(gt, "gt")
    iou = geometry.rotated_iou(p, g)
    dang = grasp.angle_diff(p[:, 4][:, None], g[:, 4][None, :])
    return (iou > IOU_THRESHOLD) & (dang < ANGLE_THRESHOLD)


def _check(predictions, ground_truths):
    """Validate the inputs; returns lists of (grasps (K,7), scores (K,)) and gts (M,7)."""
    if len(predictions) != len(ground_truths):
        raise ValueError(f"{len(predictions)} predictions for {len(ground_truths)} ground truths: "
                         "need one entry per image in each")
    preds, gts = [], []
    for i, (p, g) in enumerate(zip(predictions, ground_truths)):
        try:
            pg = grasp.as_grasps(p["grasps"]) if len(p["grasps"]) else grasp.empty()
            ps = np.asarray(p["scores"], dtype=np.float64).reshape(-1)
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"predictions[{i}]: need a dict with 'grasps' (K, 7) and 'scores' (K,): {e}") from None
        if len(ps) != len(pg):
            raise ValueError(f"predictions[{i}]: {len(pg)} grasps but {len(ps)} scores")
        try:
            gg = grasp.as_grasps(g) if len(g) else grasp.empty()
        except ValueError as e:
            raise ValueError(f"ground_truths[{i}]: {e}") from None
        geometry.as_boxes(gg, f"ground_truths[{i}]")  # raises naming the image and row
        preds.append((pg, ps))
        gts.append(gg)
    return preds, gts


def _proper(pg: np.ndarray) -> np.ndarray:
    """(K, 7) -> bool (K,): rows that are proper rectangles (finite, w > 0, h > 0)."""
    r = pg[:, :5]
    return np.isfinite(r).all(axis=1) & (r[:, 2] > 0) & (r[:, 3] > 0)


def _prediction_iou(pg: np.ndarray, gg: np.ndarray) -> np.ndarray:
    """IoU (K, M) of predictions with ground truth; a degenerate prediction (a detector can emit
    w = 0 or NaN) overlaps nothing, so it is simply never correct instead of stopping the run."""
    ok = _proper(pg)
    iou = np.zeros((len(pg), len(gg)))
    iou[ok] = geometry.rotated_iou(pg[ok], gg)
    return iou


def _match_image(pg: np.ndarray, gg: np.ndarray):
    """GP matching of one image's predictions (K, 7) against its ground truth (M, 7).

    Returns correct (K,) bool (GP-correct against some gt), best (K,) int (the gt of highest
    IoU among those, -1 if none) and ok (K, M) bool (the GP condition per pair).
    """
    K, M = len(pg), len(gg)
    if K == 0 or M == 0:
        return np.zeros(K, bool), np.full(K, -1), np.zeros((K, M), bool)
    iou = _prediction_iou(pg, gg)
    dang = grasp.angle_diff(pg[:, grasp.THETA][:, None], gg[:, grasp.THETA][None, :])
    gaw_p, gaw_g = pg[:, grasp.GAW][:, None], gg[:, grasp.GAW][None, :]
    ok = (iou > IOU_THRESHOLD) & (dang < ANGLE_THRESHOLD) & same_gaw_level(gaw_p, gaw_g)
    correct = ok.any(axis=1)
    best = np.where(correct, np.argmax(np.where(ok, iou, -1.0), axis=1), -1)
    return correct, best, ok


def top1_accuracy(predictions, ground_truths) -> float:
    """Share of images whose highest-scoring prediction is rectangle-correct against some gt.

    An image without predictions or without ground truth counts as a miss; nan for no images.
    """
    preds, gts = _check(predictions, ground_truths)
    if not preds:
        return float("nan")
    hits = 0
    for (pg, ps), gg in zip(preds, gts):
        if len(pg) and len(gg):
            top = pg[int(np.argmax(ps))][None]
            dang = grasp.angle_diff(top[:, grasp.THETA][:, None], gg[:, grasp.THETA][None, :])
            hits += bool(((_prediction_iou(top, gg) > IOU_THRESHOLD) & (dang < ANGLE_THRESHOLD)).any())
    return hits / len(preds)


def _ratio(num, den) -> float:
    return float(num) / float(den) if den else float("nan")


def evaluate(predictions, ground_truths, threshold: float = 0.5) -> dict:
    """GP, recall, FW-MAE, FW-MRE and top-1 over a set of images.

    Returns a dict with gp, recall, fw_mae (px), fw_mre, top1 (fractions, see the module
    docstring; nan where undefined), the counts n_images, n_pred (all predictions),
    n_kept (score >= threshold), n_correct (GP-correct kept predictions), n_gt, n_covered
    (ground truths some kept prediction passes the rectangle metric on; recall = n_covered / n_gt),
    and fw_mae_std (px), fw_mre_std: the sample standard deviations (ddof=1) of the errors whose
    means are FW-MAE and FW-MRE (nan for fewer than two), for their confidence intervals.
    """
    preds, gts = _check(predictions, ground_truths)
    n_pred = n_kept = n_correct = n_gt = n_covered = 0
    abs_err, rel_err = [], []
    for (pg, ps), gg in zip(preds, gts):
        keep = ps >= threshold
        pk = pg[keep]
        correct, best, ok = _match_image(pk, gg)
        n_pred += len(pg)
        n_kept += len(pk)
        n_correct += int(correct.sum())
        n_gt += len(gg)
        n_covered += int(ok.any(axis=0).sum())
        if correct.any():
            fp = pk[correct, grasp.FGW]
            fg = gg[best[correct], grasp.FGW]
            abs_err.append(np.abs(fp - fg))
            rel_err.append(np.abs(fp - fg) / fg)
    abs_err = np.concatenate(abs_err) if abs_err else np.zeros(0)
    rel_err = np.concatenate(rel_err) if rel_err else np.zeros(0)
    return {
        "gp": _ratio(n_correct, n_kept),
        "recall": _ratio(n_covered, n_gt),
        "fw_mae": float(abs_err.mean()) if len(abs_err) else float("nan"),
        "fw_mre": float(rel_err.mean()) if len(rel_err) else float("nan"),
        "top1": top1_accuracy(predictions, ground_truths),
        "n_images": len(preds),
        "n_pred": n_pred,
        "n_kept": n_kept,
        "n_correct": n_correct,
        "n_gt": n_gt,
        "n_covered": n_covered,
        "fw_mae_std": float(abs_err.std(ddof=1)) if len(abs_err) > 1 else float("nan"),
        "fw_mre_std": float(rel_err.std(ddof=1)) if len(rel_err) > 1 else float("nan"),
    }


def _count_at_least(values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """How many of `values` (V,) are >= each threshold of t (T,) -> (T,) int."""
    v = np.sort(values)
    return len(v) - np.searchsorted(v, t, side="left")


def pr_curve(predictions, ground_truths, thresholds=None) -> dict:
    """GP (precision) and grasp recall as the score threshold varies.

    thresholds: 1-D array; by default every distinct prediction score, highest first.
    Returns dict(thresholds (T,), precision (T,), recall (T,)) as float arrays; precision is
    nan at a threshold that keeps no prediction, recall nan if there is no ground truth.

    Whether a prediction is GP-correct does not depend on the threshold, so each image is
    matched once and the curve is read off the scores.
    """
    preds, gts = _check(predictions, ground_truths)
    scores, correct, cover = [], [], []
    n_gt = 0
    for (pg, ps), gg in zip(preds, gts):
        c, _, ok = _match_image(pg, gg)
        scores.append(ps)
        correct.append(c)
        # A gt is covered at threshold t iff its best-scoring GP-correct prediction has score >= t.
        cover.append(np.where(ok, ps[:, None], -np.inf).max(axis=0) if len(pg) else np.full(len(gg), -np.inf))
        n_gt += len(gg)
    scores = np.concatenate(scores) if scores else np.zeros(0)
    correct = np.concatenate(correct) if correct else np.zeros(0, bool)
    cover = np.concatenate(cover) if cover else np.zeros(0)
    if thresholds is None:
        thresholds = np.unique(scores)[::-1]
    t = np.asarray(thresholds, dtype=np.float64).reshape(-1)
    n_kept = _count_at_least(scores, t)
    n_ok = _count_at_least(scores[correct], t)
    precision = np.where(n_kept > 0, n_ok / np.maximum(n_kept, 1), np.nan)
    recall = _count_at_least(cover, t) / n_gt if n_gt else np.full(len(t), np.nan)
    return {"thresholds": t, "precision": precision.astype(np.float64), "recall": np.asarray(recall, np.float64)}


def precision_at_recall(curve: dict, recall: float = 0.5) -> float:
    """GP at the highest threshold of a `pr_curve` whose recall reaches `recall` (a fraction).

    curve: dict(thresholds (T,), precision (T,), recall (T,)) as `pr_curve` returns it (lists are
    accepted). Comparing detectors at one recall removes what a common score threshold hides: a
    model that scores low keeps few, easy predictions at 0.5. Returns nan when no threshold of the
    curve reaches `recall`.
    """
    t = np.asarray(curve["thresholds"], dtype=np.float64)
    p = np.asarray([np.nan if v is None else v for v in curve["precision"]], dtype=np.float64)
    r = np.asarray([np.nan if v is None else v for v in curve["recall"]], dtype=np.float64)
    ok = np.flatnonzero(r >= recall)  # nan compares False
    if len(ok) == 0:
        return float("nan")
    i = ok[np.argmax(t[ok])]
    return float(p[i])


def best_f1(curve: dict) -> float:
    """The highest F1 = 2 P R / (P + R) over the thresholds of a `pr_curve` (nan if none has both)."""
    p = np.asarray([np.nan if v is None else v for v in curve["precision"]], dtype=np.float64)
    r = np.asarray([np.nan if v is None else v for v in curve["recall"]], dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where(p + r > 0, 2 * p * r / (p + r), np.nan)
    return float(np.nanmax(f)) if np.isfinite(f).any() else float("nan")


def top_k_quality(predictions, ground_truths) -> dict:
    """Threshold-free quality of each image's top-|GT| predictions (as many as it has ground truths).

    Returns rect_correct (share that pass the rectangle metric against some gt), gaw_given_rect
    (share of those that also carry the gt's GAW level: the GAW half of GP), gp_correct (share that
    are GP-correct) and fw_mae (px, over the GP-correct ones), all nan where nothing counts. Scores
    of different training recipes live on different scales (a quality-focal model scores its
    IoU), so a fixed threshold would compare them unfairly; the top-|GT| predictions do not.
    """
    preds, gts = _check(predictions, ground_truths)
    n = n_rect = n_gp = 0
    err = []
    for (pg, ps), gg in zip(preds, gts):
        if not len(gg):
            continue
        top = pg[np.argsort(-ps, kind="stable")[:len(gg)]]
        n += len(gg)
        if not len(top):
            continue
        dang = grasp.angle_diff(top[:, grasp.THETA][:, None], gg[:, grasp.THETA][None, :])
        rect = (_prediction_iou(top, gg) > IOU_THRESHOLD) & (dang < ANGLE_THRESHOLD)
        correct, best, _ = _match_image(top, gg)
        n_rect += int(rect.any(axis=1).sum())
        n_gp += int(correct.sum())
        if correct.any():
            err.append(np.abs(top[correct, grasp.FGW] - gg[best[correct], grasp.FGW]))
    err = np.concatenate(err) if err else np.zeros(0)
    return {"rect_correct": _ratio(n_rect, n), "gaw_given_rect": _ratio(n_gp, n_rect), "gp_correct": _ratio(n_gp, n),
            "fw_mae": float(err.mean()) if len(err) else float("nan"), "n": n}


def image_counts(predictions, ground_truths, thresholds) -> dict:
    """Per-image counts behind a `pr_curve` at `thresholds`, for a bootstrap over images.

    Returns dict(thresholds (T,), kept (N, T), correct (N, T), covered (N, T), n_gt (N,)) as int
    arrays: for image i and threshold t_j, how many predictions have score >= t_j, how many of
    those are GP-correct, and how many of its ground truths a GP-correct prediction of score >= t_j
    covers. Summed over the images they are `pr_curve`'s numerators and denominators:
    precision = sum correct / sum kept, recall = sum covered / sum n_gt.
    """
    preds, gts = _check(predictions, ground_truths)
    t = np.asarray(thresholds, dtype=np.float64).reshape(-1)
    n = len(preds)
    kept, correct, covered = (np.zeros((n, len(t)), np.int64) for _ in range(3))
    n_gt = np.zeros(n, np.int64)
    for i, ((pg, ps), gg) in enumerate(zip(preds, gts)):
        c, _, ok = _match_image(pg, gg)
        cover = np.where(ok, ps[:, None], -np.inf).max(axis=0) if len(pg) else np.full(len(gg), -np.inf)
        kept[i], correct[i], covered[i] = _count_at_least(ps, t), _count_at_least(ps[c], t), _count_at_least(cover, t)
        n_gt[i] = len(gg)
    return {"thresholds": t, "kept": kept, "correct": correct, "covered": covered, "n_gt": n_gt}


def encode_image_counts(counts: dict) -> dict:
    """`image_counts` as compact JSON: per image, each count as its histogram over the thresholds,
    [[j, c], ...] = c items whose highest threshold passed is t_j (zero bins left out)."""
    def hist(row):
        h = row - np.append(row[1:], 0)
        return [[int(j), int(h[j])] for j in np.flatnonzero(h)]

    return {"thresholds": [float(x) for x in counts["thresholds"]], "n_gt": [int(x) for x in counts["n_gt"]],
            **{k: [hist(r) for r in counts[k]] for k in ("kept", "correct", "covered")}}


def decode_image_counts(doc: dict) -> dict:
    """The inverse of `encode_image_counts` (a ValueError names a malformed field)."""
    t = np.asarray(doc["thresholds"], dtype=np.float64)
    n_gt = np.asarray(doc["n_gt"], dtype=np.int64)
    out = {"thresholds": t, "n_gt": n_gt}
    for k in ("kept", "correct", "covered"):
        rows = doc[k]
        if len(rows) != len(n_gt):
            raise ValueError(f"per-image counts: {len(rows)} rows of {k!r} for {len(n_gt)} images")
        h = np.zeros((len(n_gt), len(t)), np.int64)
        for i, pairs in enumerate(rows):
            for j, c in pairs:
                if not 0 <= int(j) < len(t) or int(c) < 0:
                    raise ValueError(f"per-image counts: {k!r} of image {i} has bin {j} count {c} "
                                     f"(need 0 <= bin < {len(t)}, count >= 0)")
                h[i, int(j)] += int(c)
        out[k] = np.cumsum(h[:, ::-1], axis=1)[:, ::-1]
    return out
