"""Camera geometry against hand-computed cases and against PyBullet's own renderer (ground truth)."""
import math

import numpy as np
import pybullet as p
import pytest

from adapgrasp_lite.core import camera
from adapgrasp_lite.sim import physics as sim

W, H, FOV = 640, 480, 45.0


def test_intrinsics_from_fov_hand_computed():
    K = camera.intrinsics_from_fov(90.0, 640, 480)
    # tan(45 deg) = 1: f = (H / 2) / 1
    assert K[0, 0] == pytest.approx(240.0) and K[1, 1] == pytest.approx(240.0)
    assert K[0, 2] == pytest.approx(319.5) and K[1, 2] == pytest.approx(239.5)


def test_intrinsics_from_projection_matches_fov():
    proj = p.computeProjectionMatrixFOV(FOV, W / H, 0.05, 2.5)
    np.testing.assert_allclose(camera.intrinsics_from_projection(proj, W, H),
                               camera.intrinsics_from_fov(FOV, W, H), rtol=1e-6)


def test_bad_fov_and_projection_rejected():
    with pytest.raises(ValueError, match="fov"):
        camera.intrinsics_from_fov(0.0, W, H)
    with pytest.raises(ValueError, match="16"):
        camera.intrinsics_from_projection([1.0] * 9, W, H)


def test_view_matrix_roundtrip_and_pybullet_agreement():
    T = camera.look_at([0.1, -0.2, 0.6], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    np.testing.assert_allclose(camera.cam_to_world_from_view(camera.view_matrix(T)), T, atol=1e-12)
    ref = p.computeViewMatrix([0.1, -0.2, 0.6], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    np.testing.assert_allclose(camera.view_matrix(T), ref, atol=1e-6)


def test_pixel_camera_roundtrip():
    K = camera.intrinsics_from_fov(FOV, W, H)
    u, v, z = np.array([0.0, 100.5, 639.0]), np.array([0.0, 240.25, 479.0]), np.array([0.3, 0.5, 1.2])
    pc = camera.pixel_to_camera(u, v, z, K)
    np.testing.assert_allclose(camera.camera_to_pixel(pc, K), np.stack([u, v, z], 1), atol=1e-9)
    # the principal point back-projects onto the optical axis
    np.testing.assert_allclose(camera.pixel_to_camera(K[0, 2], K[1, 2], 0.7, K), [0, 0, 0.7], atol=1e-12)
    with pytest.raises(ValueError, match="behind"):
        camera.camera_to_pixel([0.0, 0.0, -1.0], K)


def test_width_projection_hand_computed_and_inverse():
    K = np.array([[500.0, 0, 320], [0, 400.0, 240], [0, 0, 1]])
    assert camera.project_width_to_robot(100.0, 0.5, K, 0.0) == pytest.approx(0.1)       # 100 * 0.5 / 500
    assert camera.project_width_to_robot(100.0, 0.5, K, math.pi / 2) == pytest.approx(0.125)  # / fy
    t = 0.7
    m = camera.project_width_to_robot(80.0, 0.42, K, t)
    assert camera.project_width_to_image(m, 0.42, K, t) == pytest.approx(80.0)


def test_extract_depth_median_holes_and_no_depth():
    d = np.full((50, 60), 0.5, dtype=np.float32)
    d[20:30, 20:40] = 0.4
    d[24, 30] = np.nan
    d[25, 30] = 0.0
    g = [30.0, 25.0, 10.0, 6.0, 0.0]  # a 10 x 6 rectangle fully inside the 0.4 patch
    assert camera.extract_depth(d, g) == pytest.approx(0.4)
    holes = np.full((50, 60), np.nan, dtype=np.float32)
    assert camera.extract_depth(holes, g) is None
    zeros = np.zeros((50, 60), dtype=np.float32)
    assert camera.extract_depth(zeros, g) is None
    with pytest.raises(ValueError, match="shape"):
        camera.extract_depth(np.zeros((2, 3, 4)), g)


@pytest.fixture(scope="module")
def rendered_box():
    """A 6 x 4 x 5 cm box on the table, rendered from 0.4 m by the dataset's renderer."""
    cid = sim.connect()
    obj = {"parts": [{"shape": "box", "size": [0.06, 0.04, 0.05], "at": [0, 0], "yaw": 0.0, "color": [0.8, 0.2, 0.2]}],
           "position": [0.03, -0.02, 0.0], "yaw": 0.0,
           "profile": {"mass": 0.1, "com": [0, 0, 0.025], "friction": 0.5, "spinning": 0.004, "stiffness": 1e5,
                       "damping": 100.0, "damage_force": 100.0}}
    world = sim.build_scene(cid, {"objects": [obj]})
    K = camera.intrinsics_from_fov(FOV, W, H)
    T = camera.look_at([0.0, 0.0, 0.4], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    rgb, depth, mask = sim.render(world, K, T, W, H)
    sim.disconnect(cid)
    return K, T, depth, mask


def test_depth_is_metric(rendered_box):
    K, T, depth, mask = rendered_box
    # table pixels: camera at 0.4 m above the table top; box top at 0.05 m
    assert np.median(depth[mask == 0]) == pytest.approx(0.4, abs=1e-3)
    assert np.median(depth[mask == 1]) == pytest.approx(0.35, abs=1e-3)


def test_back_projected_pixel_lands_on_true_point(rendered_box):
    K, T, depth, mask = rendered_box
    for true in ([0.03, -0.02, 0.05], [0.045, -0.005, 0.05], [0.015, -0.035, 0.05]):  # points on the box top
        u, v, _ = camera.world_to_pixel(true, K, T)
        d = depth[int(round(v)), int(round(u))]
        back = camera.camera_to_world(camera.pixel_to_camera(u, v, d, K), T)
        assert np.linalg.norm(back - true) < 1e-3


def test_mask_edges_match_projection(rendered_box):
    """The renderer's pixel grid agrees with K: projected box corners sit on the mask's edges (1 px)."""
    K, T, depth, mask = rendered_box
    cols = np.where(mask.any(axis=0))[0]
    rows = np.where(mask.any(axis=1))[0]
    top = camera.world_to_pixel([[0.0, -0.04, 0.05], [0.06, 0.0, 0.05]], K, T)
    assert abs(cols.min() - top[:, 0].min()) <= 1.0 and abs(cols.max() - top[:, 0].max()) <= 1.0
    assert abs(rows.min() - top[:, 1].min()) <= 1.0 and abs(rows.max() - top[:, 1].max()) <= 1.0


def test_projected_width_matches_true_separation(rendered_box):
    """Pixels across the box top (from the mask) -> metres at the box-top depth: within 1 mm of 6 / 4 cm."""
    K, T, depth, mask = rendered_box
    u, v, z = camera.world_to_pixel([0.03, -0.02, 0.05], K, T)
    row = mask[int(round(v))] == 1
    col = mask[:, int(round(u))] == 1
    # the camera's image x runs along world x here (up = +y puts rows along -y)
    w_x = camera.project_width_to_robot(row.sum(), z, K, 0.0)
    w_y = camera.project_width_to_robot(col.sum(), z, K, math.pi / 2)
    assert abs(w_x - 0.06) < 1e-3
    assert abs(w_y - 0.04) < 1e-3
