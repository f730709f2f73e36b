"""Pinhole camera geometry: intrinsics, back-projection, width projection, depth over a grasp.

Conventions
-----------
- Pixels: u to the right, v down, the centre of pixel (row r, column c) is at (u, v) = (c, r)
  (OpenCV). An image is H x W.
- Camera frame (OpenCV): x right, y down, z forward along the optical axis, metres.
  `depth` is the z coordinate of a point in this frame (not the length of the ray).
- K is the 3x3 intrinsic matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], pixels.
- `cam_to_world` is a 4x4 rigid transform taking camera-frame points to world (robot) points;
  AdapGrasp's T_c^r is this matrix when the robot base is the world frame.

PyBullet renders with OpenGL matrices (camera looking down its -z, y up, column-major 4x4
lists); `view_matrix` and `intrinsics_from_projection` convert between the two worlds.
"""
from __future__ import annotations

import math

import numpy as np

# OpenGL camera axes (x right, y up, z backward) -> OpenCV camera axes (x right, y down, z forward).
_GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])


def intrinsics_from_fov(fov_deg: float, width: int, height: int) -> np.ndarray:
    """K (3, 3) of a camera with vertical field of view `fov_deg` and square pixels.

    This is the camera of `pybullet.computeProjectionMatrixFOV(fov_deg, width / height, near, far)`.
    """
    if not (0.0 < fov_deg < 180.0):
        raise ValueError(f"fov_deg must be in (0, 180), got {fov_deg}")
    f = (height / 2.0) / math.tan(math.radians(fov_deg) / 2.0)
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def intrinsics_from_projection(projection, width: int, height: int) -> np.ndarray:
    """K (3, 3) from an OpenGL projection matrix (PyBullet's 16-list, column-major, or a 4x4 array).

    With the normalised device coordinate x_ndc = P00 X / Z - P02 (OpenCV X, Z) and the pixel
    u = (x_ndc + 1) W / 2 - 0.5: fx = P00 W / 2, cx = W (1 - P02) / 2 - 0.5, and likewise for y
    with the image rows running down.
    """
    P = np.asarray(projection, dtype=np.float64)
    if P.size != 16:
        raise ValueError(f"projection must have 16 entries, got {P.size}")
    if P.ndim == 1:
        P = P.reshape(4, 4).T  # PyBullet lists are column-major
    fx = P[0, 0] * width / 2.0
    fy = P[1, 1] * height / 2.0
    cx = width * (1.0 - P[0, 2]) / 2.0 - 0.5
    cy = height * (1.0 + P[1, 2]) / 2.0 - 0.5
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def look_at(eye, target, up) -> np.ndarray:
    """cam_to_world (4, 4) of a camera at `eye` looking at `target`; `up` points up in the image
    (rows run along -up), as in `pybullet.computeViewMatrix(eye, target, up)`."""
    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)  # OpenCV: y (down) = -up, x = y cross z = z cross up
    n = np.linalg.norm(x)
    if n < 1e-9:
        raise ValueError("look_at: `up` is parallel to the viewing direction")
    x /= n
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def view_matrix(cam_to_world) -> list:
    """PyBullet view matrix (16-list, column-major) of an OpenCV-convention `cam_to_world`."""
    T = np.asarray(cam_to_world, dtype=np.float64)
    world_to_gl = _GL_TO_CV @ np.linalg.inv(T)
    return [float(v) for v in world_to_gl.T.reshape(-1)]


def cam_to_world_from_view(view) -> np.ndarray:
    """Inverse of `view_matrix`: PyBullet view matrix (16-list) -> cam_to_world (4, 4)."""
    V = np.asarray(view, dtype=np.float64).reshape(4, 4).T
    return np.linalg.inv(_GL_TO_CV @ V)


def linearize_depth(buffer, near: float, far: float) -> np.ndarray:
    """OpenGL depth buffer values in [0, 1] -> metric depth (camera z, metres), float32.

    z = far * near / (far - (far - near) * d); the far plane (d = 1, nothing rendered) maps to `far`.
    """
    d = np.asarray(buffer, dtype=np.float64)
    return (far * near / (far - (far - near) * d)).astype(np.float32)


def pixel_to_camera(u, v, depth, K) -> np.ndarray:
    """Back-project pixel(s) (u, v) at `depth` (metres) to camera-frame points, shape (..., 3)."""
    K = np.asarray(K, dtype=np.float64)
    u, v, z = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (u, v, depth)))
    x = (u - K[0, 2]) * z / K[0, 0]
    y = (v - K[1, 2]) * z / K[1, 1]
    return np.stack([x, y, z], axis=-1)


def camera_to_pixel(p_cam, K) -> np.ndarray:
    """Camera-frame points (..., 3) -> (..., 3) holding u, v (pixels) and depth (metres)."""
    K = np.asarray(K, dtype=np.float64)
    p = np.asarray(p_cam, dtype=np.float64)
    z = p[..., 2]
    if np.any(z <= 0):
        raise ValueError("camera_to_pixel: a point lies behind the camera (z <= 0)")
    u = K[0, 0] * p[..., 0] / z + K[0, 2]
    v = K[1, 1] * p[..., 1] / z + K[1, 2]
    return np.stack([u, v, z], axis=-1)


def transform(T, p) -> np.ndarray:
    """Apply the 4x4 rigid transform T to points (..., 3)."""
    T = np.asarray(T, dtype=np.float64)
    p = np.asarray(p, dtype=np.float64)
    return p @ T[:3, :3].T + T[:3, 3]


def camera_to_world(p_cam, cam_to_world) -> np.ndarray:
    """Camera-frame points (..., 3) -> world (robot) frame, metres."""
    return transform(cam_to_world, p_cam)


def world_to_camera(p_world, cam_to_world) -> np.ndarray:
    """World points (..., 3) -> camera frame, metres."""
    return transform(np.linalg.inv(np.asarray(cam_to_world, dtype=np.float64)), p_world)


def world_to_pixel(p_world, K, cam_to_world) -> np.ndarray:
    """World points (..., 3) -> (..., 3) holding u, v (pixels) and depth (metres)."""
    return camera_to_pixel(world_to_camera(p_world, cam_to_world), K)


def _metres_per_pixel(depth, K, theta):
    """Metres covered by one pixel along image direction theta at `depth` (fronto-parallel plane)."""
    K = np.asarray(K, dtype=np.float64)
    c, s = np.cos(theta), np.sin(theta)
    return np.asarray(depth, dtype=np.float64) * np.hypot(c / K[0, 0], s / K[1, 1])


def project_width_to_robot(width_px, depth, K, theta=0.0):
    """A width along image direction `theta` (radians) in pixels -> metres at `depth`.

    Exact for a segment parallel to the image plane at that depth (top-down grasps):
    a pixel step (cos t, sin t) spans depth * (cos t / fx, sin t / fy) in the camera frame.
    """
    return np.asarray(width_px, dtype=np.float64) * _metres_per_pixel(depth, K, theta)


def project_width_to_image(width_m, depth, K, theta=0.0):
    """Inverse of `project_width_to_robot`: metres at `depth` -> pixels along `theta`."""
    return np.asarray(width_m, dtype=np.float64) / _metres_per_pixel(depth, K, theta)


def grasp_mask(shape, grasp) -> np.ndarray:
    """Boolean (H, W) mask of the pixels inside a grasp's initial rectangle (x, y, w, h, theta, ...)."""
    import cv2

    from adapgrasp_lite.core import grasp as G

    corners = G.to_corners(np.asarray(grasp, dtype=np.float64)[None, :5])[0]
    mask = np.zeros(shape[:2], dtype=np.uint8)
    cv2.fillConvexPoly(mask, np.round(corners).astype(np.int32), 1)
    return mask.astype(bool)


def extract_depth(depth_img, grasp, min_depth: float = 1e-3, max_depth: float | None = None):
    """Median of the valid depth pixels inside the grasp rectangle (AdapGrasp's ExtractDepth).

    depth_img: (H, W) metres; invalid pixels are NaN, inf, <= `min_depth` or >= `max_depth`.
    grasp: one grasp (x, y, w, h, theta, ...) in pixels.
    Returns the median depth in metres, or None when no pixel inside the rectangle is valid
    ("no depth": the caller must skip the candidate, never guess).
    """
    d = np.asarray(depth_img, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"depth_img must be (H, W), got shape {d.shape}")
    vals = d[grasp_mask(d.shape, grasp)]
    ok = np.isfinite(vals) & (vals > min_depth)
    if max_depth is not None:
        ok &= vals < max_depth
    if not np.any(ok):
        return None
    return float(np.median(vals[ok]))
