"""The physics fingerprint: a few hashes that say whether this machine simulates as another does.

A sim result (AdapGrasp Tables IV-V, Figs. 5-6, the safety tables) is the same bits on two
machines only when PyBullet's physics and renderer and the numpy kernels around them compute the
same bits there. `fingerprint()` measures that in well under a second and returns a small dict:

- ``pybullet``: SHA-256 (first 16 hex) of a canonical PyBullet run in DIRECT mode: four bodies
  (box, sphere, cylinder, capsule; SI units, metres and kilograms) dropped from fixed poses onto a
  plane and stepped 200 times at 1/240 s; what is hashed is each body's final position,
  orientation quaternion and linear and angular velocity, as exact float hex. Nothing but PyBullet
  computes in the loop: no numpy maths, no torch, no OpenCV;
- ``render``: the same of one tiny-renderer frame (80 x 60 px: RGBA, depth buffer and
  segmentation) of that final scene from a fixed camera, with the view and projection matrices
  PyBullet itself computes;
- ``numpy``: the same of a fixed numpy probe: float64 exp, log, tan, arccos, arcsin, arctan,
  sinh, cosh, tanh and cbrt of 257 fixed values, the inverse of a fixed 4 x 4 camera pose and a
  64 x 64 matrix product (OpenBLAS);
- ``numpy_kernels`` and ``openblas_core``: `util.cpu_dispatch.state()`, what decides numpy's bits;
- ``id``: the first 16 hex of the SHA-256 of the three hashes: two machines with one ``id`` make
  the same sim results from the same code, checkpoints and seeds.

Every sim results file records it in its provenance (`provenance["fingerprint"]`);
`tests/test_results.py` compares results exactly where it equals the committed file's, and
statistically elsewhere. `python -m adapgrasp_lite.sim.fingerprint` prints it as JSON, so that
a user on another CPU can compare.
"""
from __future__ import annotations

import functools
import hashlib
import json
import struct

HASHED = ("pybullet", "render", "numpy")   # the keys that decide `same`
STEPS = 200
TIME_STEP = 1.0 / 240.0
WIDTH, HEIGHT = 80, 60
# (shape, size parameters, mass kg, start position m, start quaternion xyzw): tilted so that they
# tumble, touch the plane and each other
BODIES = (
    ("box", {"halfExtents": [0.03, 0.02, 0.015]}, 0.2, (0.0, 0.0, 0.10), (0.1, 0.2, 0.3, 0.927362)),
    ("sphere", {"radius": 0.025}, 0.1, (0.02, 0.01, 0.17), (0.0, 0.0, 0.0, 1.0)),
    ("cylinder", {"radius": 0.015, "height": 0.06}, 0.15, (-0.03, 0.02, 0.13), (0.3, 0.0, 0.1, 0.948683)),
    ("capsule", {"radius": 0.01, "height": 0.05}, 0.05, (0.01, -0.03, 0.21), (0.0, 0.5, 0.0, 0.866025)),
)
EYE, TARGET, UP = (0.25, -0.2, 0.3), (0.0, 0.0, 0.02), (0.0, 0.0, 1.0)


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:16]


def _floats_hex(values) -> bytes:
    """Exact text of a sequence of floats (float.hex), so that the hash sees every bit."""
    return ",".join(float(v).hex() for v in values).encode()


def _buffer_bytes(buf, fmt: str) -> bytes:
    """The bytes of a pybullet image buffer, whether pybullet hands a numpy array or a tuple."""
    if hasattr(buf, "tobytes"):
        return buf.tobytes()
    flat = list(buf)
    return struct.pack(f"<{len(flat)}{fmt}", *flat)


def _pybullet_run() -> tuple[str, str]:
    """(hash of the final poses and velocities, hash of one tiny-renderer frame) of the canonical run."""
    from adapgrasp_lite.sim.bullet import p

    cid = p.connect(p.DIRECT)
    try:
        p.resetSimulation(physicsClientId=cid)
        p.setPhysicsEngineParameter(fixedTimeStep=TIME_STEP, deterministicOverlappingPairs=1,
                                    numSolverIterations=50, physicsClientId=cid)
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
        p.createMultiBody(0, plane, -1, [0, 0, 0], physicsClientId=cid)
        shapes = {"box": p.GEOM_BOX, "sphere": p.GEOM_SPHERE, "cylinder": p.GEOM_CYLINDER,
                  "capsule": p.GEOM_CAPSULE}
        bodies = []
        for i, (shape, size, mass, pos, quat) in enumerate(BODIES):
            col_size = dict(size)
            vis_size = dict(size)
            if "height" in size:   # the collision shape calls it height, the visual shape length
                vis_size["length"] = vis_size.pop("height")
            col = p.createCollisionShape(shapes[shape], physicsClientId=cid, **col_size)
            vis = p.createVisualShape(shapes[shape], rgbaColor=[0.2 + 0.2 * i, 0.8 - 0.15 * i, 0.5, 1],
                                      physicsClientId=cid, **vis_size)
            bodies.append(p.createMultiBody(mass, col, vis, list(pos), list(quat), physicsClientId=cid))
        for _ in range(STEPS):
            p.stepSimulation(physicsClientId=cid)
        state = []
        for b in bodies:
            pos, orn = p.getBasePositionAndOrientation(b, physicsClientId=cid)
            lin, ang = p.getBaseVelocity(b, physicsClientId=cid)
            state += [*pos, *orn, *lin, *ang]
        view = p.computeViewMatrix(list(EYE), list(TARGET), list(UP), physicsClientId=cid)
        proj = p.computeProjectionMatrixFOV(50.0, WIDTH / HEIGHT, 0.05, 2.0, physicsClientId=cid)
        _, _, rgba, depth, seg = p.getCameraImage(WIDTH, HEIGHT, view, proj, renderer=p.ER_TINY_RENDERER,
                                                  lightDirection=[0.3, 0.2, 1.0], shadow=0, physicsClientId=cid)
        frame = (_buffer_bytes(rgba, "B") + _buffer_bytes(depth, "f") + _buffer_bytes(seg, "i")
                 + _floats_hex(view) + _floats_hex(proj))
        return _digest(_floats_hex(state)), _digest(frame)
    finally:
        p.disconnect(physicsClientId=cid)


def _numpy_probe() -> str:
    """Hash of the float64 functions and OpenBLAS calls whose kernels differ by CPU, on fixed inputs."""
    import numpy as np

    x = np.linspace(0.05, 1.45, 257)
    parts = [f(x) for f in (np.exp, np.log, np.tan, np.arctan, np.sinh, np.cosh, np.tanh, np.cbrt)]
    parts += [f(x / 1.5) for f in (np.arccos, np.arcsin)]   # inside their domain [-1, 1]
    c, s = np.cos(0.3), np.sin(0.3)
    pose = np.array([[c, -s, 0.0, 0.11], [s * 0.8, c * 0.8, -0.6, -0.23], [s * 0.6, c * 0.6, 0.8, 0.71],
                     [0.0, 0.0, 0.0, 1.0]])
    parts.append(np.linalg.inv(pose))
    a = np.sin(np.arange(64 * 64, dtype=np.float64).reshape(64, 64) * 0.37)
    parts.append(a @ a.T)
    return _digest(b"".join(np.ascontiguousarray(v, dtype=np.float64).tobytes() for v in parts))


@functools.lru_cache(maxsize=1)
def _measure() -> str:
    from adapgrasp_lite.util import cpu_dispatch

    physics, render = _pybullet_run()
    out = {"pybullet": physics, "render": render, "numpy": _numpy_probe(), **cpu_dispatch.state()}
    out["id"] = _digest("".join(out[k] for k in HASHED).encode())
    return json.dumps(out, sort_keys=True)


def fingerprint() -> dict:
    """{"id", "pybullet", "render", "numpy", "numpy_kernels", "openblas_core"} of this process
    (measured once per process, ~0.1 s; hashes are 16 hex)."""
    return json.loads(_measure())


def same(a, b) -> bool:
    """True when fingerprints `a` and `b` (dicts, e.g. from two results files) hash the same physics,
    renderer and numpy; False when either is missing or not a fingerprint."""
    if not isinstance(a, dict) or not isinstance(b, dict):
        return False
    return all(isinstance(a.get(k), str) and a.get(k) == b.get(k) for k in HASHED)


def describe(fp) -> str:
    """'1a2b3c4d5e6f7a8b (numpy X86_V3, OpenBLAS Haswell)', or 'unknown' for a file without one."""
    if not isinstance(fp, dict) or not fp.get("id"):
        return "unknown"
    return f"{fp['id']} (numpy {fp.get('numpy_kernels', '?')}, OpenBLAS {fp.get('openblas_core', '?')})"


def main() -> int:
    """Print this machine's fingerprint as one JSON line."""
    print(json.dumps(fingerprint(), sort_keys=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
