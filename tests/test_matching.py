"""Hungarian matcher vs brute force over all assignments; empty targets; rotated NMS."""
import itertools

import numpy as np
import pytest
import torch

from adapgrasp_lite.models.matching import HungarianMatcher, cost_matrix, periodic_distance, rotated_nms

W = dict(cls=3.0, box=5.0, fgw=10.0, gaw=5.0, angle=3.0)


def numpy_cost(logits, grasps, labels, tgt, alpha=0.25, gamma=2.0):
    """Independent per-pair cost, written out term by term."""
    q, k = len(logits), len(labels)
    c = np.zeros((q, k))
    for i in range(q):
        for j in range(k):
            p = 1 / (1 + np.exp(-logits[i, labels[j]]))
            focal = alpha * (1 - p) ** gamma * -np.log(p) - (1 - alpha) * p ** gamma * -np.log(1 - p)
            d = abs(grasps[i, 5] - tgt[j, 5])
            ang = d if d <= 0.5 else 1 - d
            c[i, j] = (W["cls"] * focal + W["box"] * np.abs(grasps[i, :4] - tgt[j, :4]).sum()
                       + W["fgw"] * abs(grasps[i, 4] - tgt[j, 4]) + W["gaw"] * abs(grasps[i, 6] - tgt[j, 6])
                       + W["angle"] * ang)
    return c


def brute_force(c):
    q, k = c.shape
    if q >= k:
        return min(sum(c[p[j], j] for j in range(k)) for p in itertools.permutations(range(q), k))
    return min(sum(c[i, p[i]] for i in range(q)) for p in itertools.permutations(range(k), q))


@pytest.mark.parametrize("q,k,seed", [(5, 3, 0), (4, 4, 1), (6, 2, 2), (3, 5, 3), (6, 6, 4)])
def test_matcher_equals_brute_force(q, k, seed):
    rng = np.random.default_rng(seed)
    logits = rng.normal(size=(q, 4))
    grasps = rng.uniform(size=(q, 7))
    labels = rng.integers(0, 4, size=k)
    tgt = rng.uniform(size=(k, 7))
    m = HungarianMatcher()
    t = [{"labels": torch.tensor(labels), "grasps": torch.tensor(tgt, dtype=torch.float32)}]
    (i, j), = m(torch.tensor(logits, dtype=torch.float32)[None], torch.tensor(grasps, dtype=torch.float32)[None], t)
    c = numpy_cost(logits, grasps, labels, tgt)
    assert len(i) == len(j) == min(q, k)
    assert len(set(i.tolist())) == len(i) and len(set(j.tolist())) == len(j)  # one-to-one
    assert c[i.numpy(), j.numpy()].sum() == pytest.approx(brute_force(c), rel=1e-5, abs=1e-5)


def test_cost_matrix_matches_numpy():
    rng = np.random.default_rng(7)
    logits, grasps = rng.normal(size=(4, 3)), rng.uniform(size=(4, 7))
    labels, tgt = np.array([2, 0, 2]), rng.uniform(size=(3, 7))
    c, _ = cost_matrix(torch.tensor(logits), torch.tensor(grasps), torch.tensor(labels), torch.tensor(tgt),
                       {"class": 3.0, "box": 5.0, "fgw": 10.0, "gaw": 5.0, "angle": 3.0})
    np.testing.assert_allclose(c.numpy(), numpy_cost(logits, grasps, labels, tgt), rtol=1e-6, atol=1e-6)


def test_empty_targets_give_empty_indices():
    m = HungarianMatcher()
    t = [{"labels": torch.zeros(0, dtype=torch.int64), "grasps": torch.zeros(0, 7)},
         {"labels": torch.tensor([1]), "grasps": torch.full((1, 7), 0.5)}]
    out = m(torch.zeros(2, 5, 3), torch.rand(2, 5, 7), t)
    assert out[0][0].numel() == 0 and out[0][1].numel() == 0 and out[0][0].dtype == torch.int64
    assert len(out[1][0]) == 1


def test_angle_cost_is_periodic():
    # a query at -89 deg (0.005) is closest to a target at +89 deg (0.995), not to one at 0 deg
    a = torch.tensor([[0.005]])
    assert periodic_distance(a, torch.tensor([[0.995]])).item() == pytest.approx(0.01, abs=1e-6)
    m = HungarianMatcher(cost_class=0, cost_box=0, cost_fgw=0, cost_gaw=0, cost_angle=1)
    g = torch.full((1, 2, 7), 0.5)
    g[0, 0, 5], g[0, 1, 5] = 0.5, 0.005
    t = [{"labels": torch.tensor([0]), "grasps": torch.tensor([[0.5, 0.5, 0.5, 0.5, 0.5, 0.995, 0.5]])}]
    (i, j), = m(torch.zeros(1, 2, 1), g, t)
    assert i.tolist() == [1]


def test_rotated_nms():
    g = np.array([[100, 100, 40, 20, 0.0, 30, 0.5],
                  [102, 100, 40, 20, 0.05, 30, 0.5],     # near-duplicate of 0, lower score
                  [100, 100, 40, 20, np.pi / 2 - 0.1, 30, 0.5],  # same place, other axis
                  [300, 300, 40, 20, 0.0, 30, 0.5]])     # far away
    s = np.array([0.9, 0.8, 0.7, 0.6])
    assert rotated_nms(g, s).tolist() == [0, 2, 3]
    # without the angle condition the perpendicular grasp overlaps too much (IoU of a cross > 0.25)
    assert rotated_nms(g, s, angle_threshold_deg=None).tolist() == [0, 3]
    assert rotated_nms(np.zeros((0, 7)), np.zeros(0)).tolist() == []
    with pytest.raises(ValueError, match="rotated_nms"):
        rotated_nms(g, s[:2])
