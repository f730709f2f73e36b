"""The physics fingerprint (`sim.fingerprint`): stable on one machine, moved by the numpy kernels
it is there to see, computed by PyBullet alone (no torch, no OpenCV), and compared by its hashes."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys

from adapgrasp_lite.sim import fingerprint as fp

KEYS = {"id", "pybullet", "render", "numpy", "numpy_kernels", "openblas_core"}
NO_KERNEL_ENV = ("NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE")


def _in_subprocess(extra: dict | None = None, code: str | None = None) -> dict:
    """The fingerprint a fresh `python` prints, under this environment plus `extra`."""
    env = {k: v for k, v in os.environ.items() if k not in NO_KERNEL_ENV}
    env.update(extra or {})
    args = ["-c", code] if code else ["-m", "adapgrasp_lite.sim.fingerprint"]
    out = subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_fingerprint_has_its_keys_and_16_hex_hashes():
    f = fp.fingerprint()
    assert set(f) == KEYS
    for k in ("id", *fp.HASHED):
        assert re.fullmatch(r"[0-9a-f]{16}", f[k]), (k, f[k])


def test_the_canonical_run_is_the_same_bits_twice_in_one_process_and_in_another():
    first = fp._pybullet_run()
    assert fp._pybullet_run() == first          # not the cache: the run itself
    assert _in_subprocess() == fp.fingerprint()  # the printing entry, a fresh interpreter


def test_the_run_uses_neither_torch_nor_opencv():
    code = ("import json, sys; from adapgrasp_lite.sim import fingerprint as f; f.fingerprint(); "
            "print(json.dumps({'torch': 'torch' in sys.modules, 'cv2': 'cv2' in sys.modules}))")
    assert _in_subprocess(code=code) == {"torch": False, "cv2": False}


def test_other_numpy_kernels_move_the_numpy_hash_and_not_the_physics():
    """Without numpy's AVX2 kernels (any x86-64 CPU with AVX2 has them to lose) the probe's bits
    change; PyBullet's own hashes do not, as they use no numpy."""
    here = fp.fingerprint()
    if here["numpy_kernels"] != "X86_V3":
        import pytest

        pytest.skip(f"this CPU runs numpy's {here['numpy_kernels']} kernels, so there are no AVX2 kernels to disable")
    other = _in_subprocess({"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"})
    assert other["numpy_kernels"] == "X86_V2 or other"
    assert other["numpy"] != here["numpy"] and other["id"] != here["id"]
    assert (other["pybullet"], other["render"]) == (here["pybullet"], here["render"])
    assert not fp.same(other, here)


def test_same_compares_the_hashes_only():
    a = fp.fingerprint()
    assert fp.same(a, dict(a))
    assert fp.same(a, {**a, "openblas_core": "something else"})   # the numpy hash decides that
    for k in fp.HASHED:
        assert not fp.same(a, {**a, k: "0" * 16})
    assert not fp.same(a, None) and not fp.same(None, None) and not fp.same({}, {})
    assert fp.describe(None) == "unknown"
    assert fp.describe(a).startswith(a["id"])
