"""Tests of the grasp representation (adapgrasp_lite.core.grasp) against hand-computed cases and invariants."""
import numpy as np
import pytest

from adapgrasp_lite.core import grasp as G

PI = np.pi


def random_grasps(n, seed=0, width=640, height=480):
    rng = np.random.default_rng(seed)
    w = rng.uniform(5, 120, n)
    return np.stack([
        rng.uniform(0, width, n), rng.uniform(0, height, n), w, rng.uniform(5, 60, n),
        rng.uniform(-PI / 2, PI / 2, n), w * rng.uniform(0.1, 1.0, n), rng.choice(G.GAW_LEVELS, n),
    ], axis=1)


# --- shapes -------------------------------------------------------------------

def test_as_grasps_shapes_and_errors():
    assert G.as_grasps([1, 2, 3, 4, 0, 2, 0.875]).shape == (1, 7)
    assert G.empty().shape == (0, 7)
    with pytest.raises(ValueError, match=r"\(K, 7\)"):
        G.as_grasps(np.zeros((3, 5)))


# --- angles -------------------------------------------------------------------

@pytest.mark.parametrize("theta, folded", [
    (0.0, 0.0), (PI / 2, -PI / 2), (-PI / 2, -PI / 2), (PI, 0.0), (3 * PI / 4, -PI / 4),
    (-3 * PI / 4, PI / 4), (np.radians(270), -PI / 2), (np.radians(100), np.radians(-80)),
])
def test_fold_angle_hand_cases(theta, folded):
    assert G.fold_angle(theta) == pytest.approx(folded, abs=1e-12)


def test_fold_angle_range_and_period():
    t = np.random.default_rng(1).uniform(-20, 20, 10_000)
    f = G.fold_angle(t)
    assert np.all(f >= -PI / 2) and np.all(f < PI / 2)
    # a grasp and its 180-degree turn are one grasp; folding is idempotent
    np.testing.assert_allclose(G.fold_angle(t + PI), f, atol=1e-9)
    np.testing.assert_allclose(G.fold_angle(f), f, atol=0)
    # the folded angle differs from the original by a whole number of half turns
    k = (t - f) / PI
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)


def test_angle_diff_wraps():
    assert G.angle_diff(np.radians(89), np.radians(-89)) == pytest.approx(np.radians(2))
    assert G.angle_diff(0.0, PI / 2) == pytest.approx(PI / 2)
    assert G.angle_diff(0.1, 0.1 + PI) == pytest.approx(0.0, abs=1e-12)
    d = G.angle_diff(np.random.default_rng(2).uniform(-9, 9, 1000), np.random.default_rng(3).uniform(-9, 9, 1000))
    assert np.all(d >= 0) and np.all(d <= PI / 2 + 1e-12)


# --- GAW and rank -------------------------------------------------------------

def test_rank_gaw_levels():
    np.testing.assert_allclose(G.rank_to_gaw([1, 2, 3, 4]), [0.125, 0.375, 0.625, 0.875])
    np.testing.assert_array_equal(G.gaw_to_rank(G.GAW_LEVELS), [1, 2, 3, 4])
    # averaged annotations snap to the nearest level; out-of-range values clip
    np.testing.assert_allclose(G.quantize_gaw([0.2, 0.3, 0.55, 0.99, -1.0]), [0.125, 0.375, 0.625, 0.875, 0.125])


# --- corners ------------------------------------------------------------------

def test_corners_hand_case_axis_aligned():
    c = G.to_corners([[10, 20, 8, 4, 0.0]])[0]
    # p0 -> p1 along the opening axis (+x, length w = 8), p1 -> p2 across it (+y, length h = 4)
    np.testing.assert_allclose(c, [[6, 18], [14, 18], [14, 22], [6, 22]])


def test_corners_hand_case_rotated_90():
    # theta = -pi/2: the opening axis points to -y (up on screen)
    c = G.to_corners([[0, 0, 8, 4, -PI / 2]])[0]
    np.testing.assert_allclose(c, [[-2, 4], [-2, -4], [2, -4], [2, 4]], atol=1e-12)


def test_cornell_order_edges():
    g = random_grasps(200, seed=4)
    c = G.to_corners(g)
    e01, e12 = c[:, 1] - c[:, 0], c[:, 2] - c[:, 1]
    np.testing.assert_allclose(np.linalg.norm(e01, axis=1), g[:, G.W])
    np.testing.assert_allclose(np.linalg.norm(e12, axis=1), g[:, G.H])
    np.testing.assert_allclose(np.einsum("ki,ki->k", e01, e12), 0, atol=1e-9)
    np.testing.assert_allclose(np.arctan2(e01[:, 1], e01[:, 0]), g[:, G.THETA], atol=1e-12)


def test_corners_round_trip():
    g = random_grasps(1000, seed=5)
    back = G.from_corners(G.to_corners(g))
    np.testing.assert_allclose(back, g[:, :5], atol=1e-9)


def test_from_corners_folds_reversed_order():
    # starting the rectangle at p2 turns the opening direction by 180 degrees: same grasp
    g = random_grasps(50, seed=6)
    c = G.to_corners(g)[:, [2, 3, 0, 1]]
    np.testing.assert_allclose(G.from_corners(c), g[:, :5], atol=1e-9)


def test_from_corners_rejects_bad_shape():
    with pytest.raises(ValueError, match=r"\(K, 4, 2\)"):
        G.from_corners(np.zeros((2, 3, 2)))


# --- normalised form ----------------------------------------------------------

def test_normalized_hand_case():
    n = G.to_normalized([[320, 120, 64, 48, 0.0, 32, 0.875]], 640, 480)[0]
    np.testing.assert_allclose(n, [0.5, 0.25, 0.1, 0.1, 0.05, 0.5, 0.875])
    n = G.to_normalized([[0, 0, 1, 1, -PI / 2, 1, 0.125]], 640, 480)[0]
    assert n[5] == pytest.approx(0.0)
    n = G.to_normalized([[0, 0, 1, 1, np.radians(45), 1, 0.125]], 640, 480)[0]
    assert n[5] == pytest.approx(0.75)


def test_normalized_round_trip_and_range():
    g = random_grasps(1000, seed=7)
    n = G.to_normalized(g, 640, 480)
    assert np.all(n >= 0) and np.all(n <= 1)
    np.testing.assert_allclose(G.from_normalized(n, 640, 480), g, atol=1e-9)


# --- flip and resize ----------------------------------------------------------

def test_hflip_twice_is_identity():
    g = random_grasps(500, seed=8)
    np.testing.assert_allclose(G.hflip(G.hflip(g, 640), 640), g, atol=1e-9)


def test_hflip_corners_are_mirrored_corners():
    g = random_grasps(500, seed=9)
    mirrored = G.to_corners(g).copy()
    mirrored[..., 0] = 640 - mirrored[..., 0]
    flipped = G.to_corners(G.hflip(g, 640))
    # same rectangles: every mirrored corner is a corner of the flipped grasp (order may differ)
    d = np.linalg.norm(mirrored[:, :, None, :] - flipped[:, None, :, :], axis=-1)
    assert np.all(d.min(axis=2) < 1e-9)
    np.testing.assert_array_equal(G.hflip(g, 640)[:, [G.W, G.H, G.FGW, G.GAW]], g[:, [G.W, G.H, G.FGW, G.GAW]])


def test_resize_uniform_scales_lengths():
    g = random_grasps(200, seed=10)
    r = G.resize(g, 0.5, 0.5)
    np.testing.assert_allclose(r[:, [G.X, G.Y, G.W, G.H, G.FGW]], g[:, [G.X, G.Y, G.W, G.H, G.FGW]] * 0.5)
    np.testing.assert_allclose(r[:, G.THETA], g[:, G.THETA], atol=1e-12)
    np.testing.assert_allclose(G.to_corners(r), G.to_corners(g) * 0.5, atol=1e-9)


def test_resize_anisotropic_hand_cases():
    # horizontal grasp, x stretched by 2: w and FGW double, h unchanged, angle kept
    r = G.resize([[10, 10, 20, 6, 0.0, 12, 0.625]], 2.0, 0.5)[0]
    np.testing.assert_allclose(r, [20, 5, 40, 3, 0.0, 24, 0.625], atol=1e-12)
    # 45 degrees, y squashed to 0: the opening axis becomes horizontal
    r = G.resize([[0, 0, np.sqrt(2), 1, PI / 4, np.sqrt(2), 0.125]], 1.0, 1e-12)[0]
    assert r[G.THETA] == pytest.approx(0.0, abs=1e-9)
    assert r[G.W] == pytest.approx(1.0)


def test_resize_opening_axis_maps_like_points():
    # the endpoints of the opening axis map to the endpoints of the resized axis
    g = random_grasps(200, seed=11)
    sx, sy = 1.7, 0.6
    t = g[:, G.THETA]
    ends = g[:, None, :2] + np.array([-1, 1])[None, :, None] * (g[:, G.W] / 2)[:, None, None] * \
        np.stack([np.cos(t), np.sin(t)], axis=1)[:, None, :]
    r = G.resize(g, sx, sy)
    tr = r[:, G.THETA]
    ends_r = r[:, None, :2] + np.array([-1, 1])[None, :, None] * (r[:, G.W] / 2)[:, None, None] * \
        np.stack([np.cos(tr), np.sin(tr)], axis=1)[:, None, :]
    scaled = ends * np.array([sx, sy])
    # same segment, possibly traversed the other way
    same = np.minimum(np.abs(scaled - ends_r).max(axis=(1, 2)), np.abs(scaled[:, ::-1] - ends_r).max(axis=(1, 2)))
    assert np.all(same < 1e-9)


# --- jaws and drawing ---------------------------------------------------------

def test_jaw_segments_hand_case():
    j = G.jaw_segments([[100, 50, 40, 10, 0.0, 20, 0.875]])[0]
    np.testing.assert_allclose(j, [[[90, 45], [90, 55]], [[110, 45], [110, 55]]])


def test_draw_grasps_marks_pixels_and_keeps_input():
    img = np.zeros((100, 200, 3), np.uint8)
    out = G.draw_grasps(img, [[100, 50, 60, 20, 0.0, 30, 0.875]])
    assert img.sum() == 0 and out.shape == img.shape and out.dtype == np.uint8
    # the jaw marks at x = 100 +- 15 are drawn, the far corner of the image is not
    assert out[50, 85].any() and out[50, 115].any() and not out[5, 5].any()


def test_gaw_color_is_ordered_red_to_green():
    c = G.gaw_color(G.GAW_LEVELS)
    assert c.shape == (4, 3)
    assert c[0, 0] > c[0, 1] and c[-1, 1] > c[-1, 0]
