"""Beyond the safety paper: when does the ArUco gate see its marker?

The printed marker is pasted in perspective into a frame and degraded one factor at a time (size,
tilt, motion blur, noise); `marker_robustness` measures the gate's detection rate per setting and
its false detections on degraded frames without a marker; `plot_robustness` draws the four curves.
"""
from __future__ import annotations

import numpy as np

from adapgrasp_lite.experiments.clutter_world import MARKER_DICT, MARKER_ID, SCENE_SEED, ClutterWorld, marker_image

# --- beyond the paper: marker detection robustness -----------------------------------------------------

ROBUSTNESS = {  # one factor varied at a time around the nominal marker (60 px, flat, sharp, clean)
    "size_px": [6, 8, 10, 12, 16, 24, 40, 60],
    "tilt_deg": [0, 30, 50, 60, 70, 75, 80, 85],
    "blur_px": [0, 3, 5, 7, 9, 11, 15, 21],
    "noise_sigma": [0, 25, 50, 75, 100, 125, 150, 200],
}
NOMINAL = {"size_px": 60, "tilt_deg": 0, "blur_px": 0, "noise_sigma": 0}


def paste_marker(background, rng, size_px: float, tilt_deg: float = 0.0, blur_px: int = 0,
                 noise_sigma: float = 0.0, marker_id: int = MARKER_ID, focal: float = 580.0) -> np.ndarray:
    """A copy of `background` (H, W, 3) uint8 with the printed marker seen in perspective.

    The black square is `size_px` pixels wide when seen face-on; the marker plane is turned by
    `tilt_deg` about a random in-plane axis (pinhole with `focal` pixels at 0.35 m), placed at a random
    spot; then the whole frame gets a linear motion blur of `blur_px` pixels in a random direction and
    Gaussian sensor noise of `noise_sigma` grey levels.
    """
    import cv2

    img = background.copy()
    h, w = img.shape[:2]
    if size_px <= 0:  # no marker: only the degradations (for the wrongful-stop count)
        return _degrade(img, rng, blur_px, noise_sigma)
    border = 0.25
    m = marker_image(marker_id, pixels=120, border=border)
    n = m.shape[0]
    z = 0.35
    side = size_px * (1 + 2 * border) * z / focal  # metres, quiet zone included
    sq = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], dtype=np.float64) * side / 2
    t, phi = np.radians(tilt_deg), rng.uniform(0, 2 * np.pi)
    Rx = np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
    Rz = np.array([[np.cos(phi), -np.sin(phi), 0], [np.sin(phi), np.cos(phi), 0], [0, 0, 1]])
    pts = sq @ (Rz @ Rx @ Rz.T).T @ Rz.T  # tilt about a random axis, then a random in-plane turn
    margin = size_px * (1 + 2 * border)
    cu, cv = rng.uniform(margin, w - margin), rng.uniform(margin, h - margin)
    uv = focal * pts[:, :2] / (z + pts[:, 2:3]) + [cu, cv]
    src = np.array([[0, 0], [n - 1, 0], [n - 1, n - 1], [0, n - 1]], dtype=np.float32)
    Hm = cv2.getPerspectiveTransform(src, uv.astype(np.float32))
    warped = cv2.warpPerspective(m, Hm, (w, h), flags=cv2.INTER_AREA if size_px < 40 else cv2.INTER_LINEAR)
    cover = cv2.warpPerspective(np.full_like(m, 255), Hm, (w, h)) > 127
    img[cover] = warped[cover][:, None]
    return _degrade(img, rng, blur_px, noise_sigma)


def _degrade(img, rng, blur_px: int, noise_sigma: float) -> np.ndarray:
    """Linear motion blur of `blur_px` pixels in a random direction, then Gaussian noise (grey levels)."""
    import cv2

    if blur_px > 1:
        k = np.zeros((blur_px, blur_px), np.float32)
        k[blur_px // 2, :] = 1.0 / blur_px
        rot = cv2.getRotationMatrix2D(((blur_px - 1) / 2, (blur_px - 1) / 2), float(rng.uniform(0, 180)), 1.0)
        k = cv2.warpAffine(k, rot, (blur_px, blur_px))
        img = cv2.filter2D(img, -1, k / max(k.sum(), 1e-9))
    if noise_sigma > 0:
        img = np.clip(img.astype(np.float64) + rng.normal(0, noise_sigma, img.shape), 0, 255).astype(np.uint8)
    return img


def marker_robustness(reps: int = 12, seed: int = 0, background=None) -> dict:
    """Detection rate of the ArUco gate as each factor of `ROBUSTNESS` varies (others nominal), and the
    wrongful-stop count on the unmodified backgrounds. The background is a rendered clutter scene."""
    from adapgrasp_lite.policy.safety import ArucoGate

    gate = ArucoGate(MARKER_DICT)
    if background is None:
        with ClutterWorld(SCENE_SEED + 900, 10) as w:
            background = w.render().rgb
    rng = np.random.default_rng(seed)
    rates = {}
    for factor, values in ROBUSTNESS.items():
        rates[factor] = []
        for v in values:
            kw = dict(NOMINAL)
            kw[factor] = v
            hits = sum(gate(paste_marker(background, rng, **kw)) for _ in range(reps))
            rates[factor].append(hits / reps)
    # wrongful stops: the same degradations on the frame without a marker
    false = {k: [sum(gate(paste_marker(background, rng, 0, **{k: v})) for _ in range(reps)) for v in ROBUSTNESS[k]]
             for k in ("blur_px", "noise_sigma")}
    return {"values": ROBUSTNESS, "rates": rates, "reps": reps, "nominal": NOMINAL, "false_detections": false,
            "false_detection_frames": reps * sum(len(ROBUSTNESS[k]) for k in false)}


def plot_robustness(rob: dict, ax=None):
    """Four panels: detection rate vs marker size, tilt, motion blur and noise."""
    from adapgrasp_lite.util import plotting

    labels = {"size_px": "marker side (pixels)", "tilt_deg": "tilt (degrees)", "blur_px": "motion blur (pixels)",
              "noise_sigma": "noise sigma (grey levels)"}
    fig, axes = plotting.panels(4, max_columns=2, panel_size=(5.0, 3.2)) if ax is None else (None, ax)
    for a, (k, lab) in zip(axes, labels.items()):
        a.plot(rob["values"][k], rob["rates"][k], "o-")
        a.set_xlabel(lab)
        a.set_ylim(-0.05, 1.05)
        a.grid(alpha=0.3)
    for a in axes:
        a.set_ylabel(f"detection rate ({rob['reps']} per point)")
    if fig is not None:
        fig.tight_layout()
    return fig
