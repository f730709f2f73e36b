"""A paired bootstrap over images of the threshold-free detection scores, and its difference.

Two detectors (or two arms of an ablation) evaluated on the same test images are compared by a
score that does not depend on a score threshold, so that a model whose scores sit on another
scale is not judged by how many predictions pass 0.5:

- `gp_at_recall50`: the GP (precision) at the highest threshold of the grid whose recall reaches
  50 % (as `metrics.precision_at_recall`); undefined where no threshold reaches it;
- `best_f1`: the highest F1 = 2 P R / (P + R) over the thresholds (as `metrics.best_f1`, except
  that a set with kept predictions of which none is correct scores 0, not nan); undefined only
  where nothing is ever kept or there is no ground truth.

Both are computed from `metrics.image_counts` (per image and threshold: kept, correct, covered,
and the image's ground truths), so a resample is a weighted sum of rows. `paired_difference`
draws `RESAMPLES` resamples of the image indices with replacement, with `numpy.random.default_rng
(SEED)`, and uses the SAME resampled images for both arms (paired: the images' difficulty cancels
in the difference). The interval is the percentile interval (2.5 %, 97.5 %) of the resampled
differences A - B. With several seeds an arm's score is the mean of its seeds' scores on the same
resampled images. Scores in fractions; differences in fractions too (the book prints points).
"""
from __future__ import annotations

import math

import numpy as np

RESAMPLES = 2000
SEED = 0
SCORES = ("gp_at_recall50", "best_f1")
RECALL = 0.5


def curve_scores(kept, correct, covered, n_gt, thresholds, recall: float = RECALL) -> dict:
    """`SCORES` of summed counts: kept, correct, covered (..., T), n_gt (...,), thresholds (T,).

    Returns {score: array (...,)} of fractions, nan where undefined (module docstring)."""
    kept, correct, covered = (np.asarray(a, dtype=np.float64) for a in (kept, correct, covered))
    g = np.asarray(n_gt, dtype=np.float64)[..., None]
    t = np.asarray(thresholds, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = np.where(kept > 0, correct / np.where(kept > 0, kept, 1.0), np.nan)
        r = np.where(g > 0, covered / np.where(g > 0, g, 1.0), np.nan)
        reach = r >= recall - 1e-12                      # nan compares False
        j = np.argmax(np.where(reach, t, -np.inf), axis=-1)
        gp = np.where(reach.any(axis=-1), np.take_along_axis(p, j[..., None], axis=-1)[..., 0], np.nan)
        f1 = np.where(p + r > 0, 2 * p * r / (p + r), np.where(np.isfinite(p) & np.isfinite(r), 0.0, np.nan))
        f1 = np.where(np.isfinite(f1).any(axis=-1), np.nanmax(np.where(np.isfinite(f1), f1, -1.0), axis=-1), np.nan)
    return {"gp_at_recall50": gp, "best_f1": f1}


def _finite(v):
    v = float(v)
    return v if math.isfinite(v) else None


def resample_weights(n_images: int, resamples: int = RESAMPLES, seed: int = SEED) -> np.ndarray:
    """(resamples, n_images) int: how often each image is drawn in each resample (with replacement)."""
    if n_images < 1 or resamples < 1:
        raise ValueError(f"a bootstrap needs images and resamples, got {n_images} images, {resamples} resamples")
    idx = np.random.default_rng(seed).integers(0, n_images, size=(resamples, n_images))
    w = np.zeros((resamples, n_images), np.int64)
    np.add.at(w, (np.repeat(np.arange(resamples), n_images), idx.ravel()), 1)
    return w


def _arm(counts: list[dict], w: np.ndarray) -> dict:
    """{score: (B,)}: the mean over an arm's seeds of each score on the weighted images."""
    per_seed = [curve_scores(w @ c["kept"], w @ c["correct"], w @ c["covered"], w @ c["n_gt"], c["thresholds"])
                for c in counts]
    return {s: np.mean([x[s] for x in per_seed], axis=0) for s in SCORES}


def predicts_nothing(counts: list[dict]) -> bool:
    """True where an arm keeps no prediction at any threshold on any image of any seed."""
    return all(int(np.asarray(c["kept"]).max(initial=0)) == 0 for c in counts)


def paired_difference(a: list[dict], b: list[dict], resamples: int = RESAMPLES, seed: int = SEED,
                      confidence: float = 0.95) -> dict:
    """A's scores minus B's, with a paired percentile bootstrap over the images.

    a, b: `metrics.image_counts` dicts, one per seed, all over the same images in the same order
    (and the same thresholds). Returns {"images", "resamples", "seed", "confidence", "scores":
    {score: {"a", "b", "value", "lo", "hi", "undefined"}}}: the scores of the whole set, their
    difference, its interval over the resamples where both arms' score is defined (None where a
    number is undefined: valid JSON), and how many resamples it was undefined in (0: the interval
    rests on every resample). ValueError for arms
    over different images or thresholds.
    """
    arms = list(a) + list(b)
    if not a or not b:
        raise ValueError("a paired bootstrap needs counts for both arms")
    n = len(arms[0]["n_gt"])
    for c in arms:
        if len(c["n_gt"]) != n or not np.array_equal(c["n_gt"], arms[0]["n_gt"]):
            raise ValueError(f"per-image counts over different images ({len(c['n_gt'])} vs {n}, or other ground "
                             f"truths): a paired bootstrap needs the same images in the same order")
        if not np.array_equal(np.asarray(c["thresholds"]), np.asarray(arms[0]["thresholds"])):
            raise ValueError("per-image counts at different thresholds")
    full = np.ones((1, n), np.int64)
    fa, fb = _arm(a, full), _arm(b, full)
    w = resample_weights(n, resamples, seed)
    ra, rb = _arm(a, w), _arm(b, w)
    q = 100 * (1 - confidence) / 2
    out = {}
    for s in SCORES:
        d = ra[s] - rb[s]
        ok = np.isfinite(d)
        lo, hi = (np.percentile(d[ok], [q, 100 - q]) if ok.any() else (math.nan, math.nan))
        va, vb = float(fa[s][0]), float(fb[s][0])
        out[s] = {"a": _finite(va), "b": _finite(vb), "value": _finite(va - vb), "lo": _finite(lo), "hi": _finite(hi),
                  "undefined": int((~ok).sum())}
    return {"images": n, "resamples": int(resamples), "seed": int(seed), "confidence": confidence, "scores": out}
