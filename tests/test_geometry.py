"""Rotated IoU against shapely (an independent exact oracle) and hand-computed cases."""
import numpy as np
import pytest
import shapely

from adapgrasp_lite.core import geometry, grasp


def shapely_iou(a, b):
    """(N, 5), (M, 5) -> (N, M) IoU with shapely 2 (polygons from grasp.to_corners)."""
    pa = shapely.polygons(grasp.to_corners(a))
    pb = shapely.polygons(grasp.to_corners(b))
    inter = shapely.area(shapely.intersection(pa[:, None], pb[None, :]))
    return inter / (shapely.area(pa)[:, None] + shapely.area(pb)[None, :] - inter)


def random_boxes(rng, n, extent=200.0):
    return np.stack([rng.uniform(0, extent, n), rng.uniform(0, extent, n), rng.uniform(1, 100, n),
                     rng.uniform(1, 60, n), rng.uniform(-np.pi, np.pi, n)], axis=1)


def iou1(a, b):
    return float(geometry.rotated_iou(np.array([a], float), np.array([b], float))[0, 0])


def test_random_pairs_match_shapely():
    rng = np.random.default_rng(0)
    a, b = random_boxes(rng, 120), random_boxes(rng, 110)  # 13,200 pairs
    ref = shapely_iou(a, b)
    got = geometry.rotated_iou(a, b)
    assert got.shape == (120, 110) and got.dtype == np.float64
    assert (ref > 0).sum() > 1000  # the test exercises many real overlaps
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)


def test_collinear_and_shared_angle_pairs_match_shapely():
    # Integer centres and sizes with shared angles: many edges collinear or vertices on edges,
    # the cases where clipping arithmetic is most fragile.
    rng = np.random.default_rng(1)
    n = 110
    th = rng.choice([0.0, np.pi / 2, np.pi / 4, -np.pi / 3], n)
    a = np.stack([rng.integers(0, 20, n), rng.integers(0, 20, n), rng.integers(1, 12, n),
                  rng.integers(1, 12, n), th], axis=1).astype(float)
    b = a[rng.permutation(n)]
    b[:, 0] += rng.integers(-3, 4, n)
    np.testing.assert_allclose(geometry.rotated_iou(a, b), shapely_iou(a, b), rtol=0, atol=1e-9)


def test_intersection_area_matches_shapely():
    rng = np.random.default_rng(2)
    a, b = random_boxes(rng, 40), random_boxes(rng, 30)
    pa, pb = shapely.polygons(grasp.to_corners(a)), shapely.polygons(grasp.to_corners(b))
    ref = shapely.area(shapely.intersection(pa[:, None], pb[None, :]))
    np.testing.assert_allclose(geometry.rotated_intersection_area(a, b), ref, rtol=0, atol=1e-8)


def test_identical():
    box = [10.0, 20.0, 30.0, 7.0, 0.3]
    assert iou1(box, box) == pytest.approx(1.0, abs=1e-12)


def test_contained():
    # 2x2 square inside a 10x4 rectangle (rotated together): IoU = 4 / 40.
    assert iou1([0, 0, 10, 4, 0.7], [1, 0.5, 2, 2, 0.7]) == pytest.approx(0.1, abs=1e-12)


def test_touching_edge_and_corner_are_zero():
    assert iou1([0, 0, 2, 2, 0], [2, 0, 2, 2, 0]) == pytest.approx(0.0, abs=1e-12)
    assert iou1([0, 0, 2, 2, 0], [2, 2, 2, 2, 0]) == pytest.approx(0.0, abs=1e-12)
    assert iou1([0, 0, 2, 2, 0], [2, 2, 2, 2, np.pi / 4]) == pytest.approx(0.0, abs=1e-12)


def test_ninety_degree_cross():
    # 10x2 bars crossing at right angles: intersection 2x2 = 4, union 20 + 20 - 4.
    assert iou1([5, 5, 10, 2, 0], [5, 5, 10, 2, np.pi / 2]) == pytest.approx(4 / 36, abs=1e-12)


def test_square_and_its_45_degree_turn():
    # Intersection is a regular octagon with inradius 1: area 8 tan(22.5 deg) = 8 (sqrt2 - 1).
    oct_area = 8 * (np.sqrt(2) - 1)
    assert iou1([0, 0, 2, 2, 0], [0, 0, 2, 2, np.pi / 4]) == pytest.approx(oct_area / (8 - oct_area), abs=1e-12)


def test_tiny_overlap():
    eps = 1e-6
    # Overlap strip eps x 2 between two 2x2 squares.
    assert iou1([0, 0, 2, 2, 0], [2 - eps, 0, 2, 2, 0]) == pytest.approx(2 * eps / (8 - 2 * eps), rel=1e-6)
    # Corner overlap of a rotated square barely poking in: triangle of area d^2 for a 45 deg tip.
    d = 1e-4
    tip = 1 + np.sqrt(2) - d  # centre x so that the diamond's left tip reaches x = 1 - d ... inside by d
    expected = d * d  # triangle with apex angle 90 deg and height d: area d^2
    got = iou1([0, 0, 2, 2, 0], [tip, 0, 2, 2, np.pi / 4])
    assert got == pytest.approx(expected / (8 - expected), rel=1e-5)


def test_theta_plus_pi_is_the_same_rectangle():
    rng = np.random.default_rng(3)
    a, b = random_boxes(rng, 50, 100), random_boxes(rng, 40, 100)
    b_turned = b.copy()
    b_turned[:, 4] += np.pi
    np.testing.assert_allclose(geometry.rotated_iou(a, b), geometry.rotated_iou(a, b_turned), rtol=0, atol=1e-12)


def test_symmetry():
    rng = np.random.default_rng(4)
    a, b = random_boxes(rng, 30, 100), random_boxes(rng, 20, 100)
    np.testing.assert_allclose(geometry.rotated_iou(a, b), geometry.rotated_iou(b, a).T, rtol=0, atol=1e-12)


def test_far_apart_is_zero_and_not_clipped():
    a = np.array([[0, 0, 10, 10, 0.0]])
    b = np.array([[100, 100, 10, 10, 0.3], [-50, 0, 20, 5, 1.0]])
    assert geometry.rotated_iou(a, b).tolist() == [[0.0, 0.0]]
    assert len(geometry.candidate_pairs(a, b)[0]) == 0


def test_prefilter_keeps_every_overlapping_pair():
    rng = np.random.default_rng(5)
    a, b = random_boxes(rng, 80), random_boxes(rng, 70)
    ii, jj = geometry.candidate_pairs(a, b)
    cand = np.zeros((80, 70), bool)
    cand[ii, jj] = True
    overlapping = shapely_iou(a, b) > 0
    assert not (overlapping & ~cand).any()
    assert cand.sum() < cand.size  # it does filter


def test_chunking_gives_the_same_result(monkeypatch):
    rng = np.random.default_rng(6)
    a, b = random_boxes(rng, 60), random_boxes(rng, 50)
    full = geometry.rotated_iou(a, b)
    monkeypatch.setattr(geometry, "_PAIR_CHUNK", 7)
    monkeypatch.setattr(geometry, "_PREFILTER_ELEMENTS", 100)
    # Equal up to summation order (chunks pad polygons to different widths).
    np.testing.assert_allclose(geometry.rotated_iou(a, b), full, rtol=0, atol=1e-13)


def test_empty_inputs():
    b = np.array([[0, 0, 1, 1, 0.0]] * 3)
    assert geometry.rotated_iou(np.zeros((0, 5)), b).shape == (0, 3)
    assert geometry.rotated_iou(b, np.zeros((0, 5))).shape == (3, 0)
    assert geometry.rotated_iou([], []).shape == (0, 0)


def test_grasp_arrays_use_the_first_five_columns():
    g = np.array([[10, 10, 20, 5, 0.2, 15, 0.875], [12, 11, 18, 6, 0.1, 9, np.nan]])
    np.testing.assert_array_equal(geometry.rotated_iou(g, g), geometry.rotated_iou(g[:, :5], g[:, :5]))


@pytest.mark.parametrize("row, what", [
    ([0, 0, 0, 1, 0], "degenerate"), ([0, 0, 1, -2, 0], "degenerate"),
    ([np.nan, 0, 1, 1, 0], "not finite"), ([0, 0, 1, 1, np.inf], "not finite"),
])
def test_bad_boxes_name_array_and_row(row, what):
    good = np.array([[0, 0, 1, 1, 0.0], [0, 0, 1, 1, 0.0]])
    bad = np.array([[0, 0, 1, 1, 0.0], row], float)
    with pytest.raises(ValueError, match=rf"b\[1\] is {what}"):
        geometry.rotated_iou(good, bad)
    with pytest.raises(ValueError, match=rf"a\[1\] is {what}"):
        geometry.rotated_iou(bad, good)


def test_wrong_shape():
    with pytest.raises(ValueError, match="shape"):
        geometry.rotated_iou(np.zeros((2, 4)) + 1, np.ones((1, 5)))


def test_rasterized_iou_is_close_for_large_boxes_and_zero_for_disjoint():
    a = np.array([100.0, 100, 80, 40, 0.3])
    b = np.array([110.0, 105, 70, 50, -0.2])
    exact = iou1(a, b)
    assert geometry.rasterized_iou(a, b, (240, 320)) == pytest.approx(exact, abs=0.02)
    assert geometry.rasterized_iou(a, [300, 200, 10, 10, 0], (240, 320)) == 0.0
    # Outside the image nothing is drawn: the rasterised IoU loses it.
    assert geometry.rasterized_iou([-50, -50, 10, 10, 0], [-50, -50, 10, 10, 0], (240, 320)) == 0.0


def test_pairs_are_the_diagonal_and_match_shapely(monkeypatch):
    rng = np.random.default_rng(11)
    a = random_boxes(rng, 300)
    b = a + np.stack([rng.normal(0, 8, 300), rng.normal(0, 8, 300), rng.normal(0, 5, 300),
                      rng.normal(0, 3, 300), rng.normal(0, 0.5, 300)], axis=1)
    b[:, 2:4] = np.abs(b[:, 2:4]) + 0.5
    b[:5] = a[:5] + [500.0, 0, 0, 0, 0]          # far apart: 0
    b[5:10] = a[5:10]                             # identical: 1
    got = geometry.rotated_iou_pairs(a, b)
    assert got.shape == (300,) and got.dtype == np.float64
    assert (got[10:] > 0.05).sum() > 200          # real overlaps, most of them partial
    assert np.all(got[:5] == 0) and np.allclose(got[5:10], 1.0)
    ref = np.array([shapely_iou(a[i:i + 1], b[i:i + 1])[0, 0] for i in range(300)])
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got, np.diagonal(geometry.rotated_iou(a, b)), rtol=0, atol=1e-13)
    monkeypatch.setattr(geometry, "_PAIR_CHUNK", 7)
    np.testing.assert_allclose(geometry.rotated_iou_pairs(a, b), got, rtol=0, atol=1e-13)


def test_pairs_refuse_unequal_lengths_and_bad_rows():
    a = np.array([[0, 0, 2, 1, 0.0]] * 3)
    assert geometry.rotated_iou_pairs(np.zeros((0, 5)), np.zeros((0, 5))).shape == (0,)
    with pytest.raises(ValueError, match="as many rows"):
        geometry.rotated_iou_pairs(a, a[:2])
    with pytest.raises(ValueError, match=r"b\[1\] is degenerate"):
        geometry.rotated_iou_pairs(a, [[0, 0, 1, 1, 0], [0, 0, 0, 1, 0], [0, 0, 1, 1, 0]])
