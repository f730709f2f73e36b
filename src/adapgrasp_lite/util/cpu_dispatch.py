"""One code path for numpy and OpenBLAS on every x86-64 CPU, so that sim results do not depend on it.

numpy 2.x picks its kernels by CPU at import time. Where the CPU has AVX-512 (Intel Xeon, AMD EPYC
Zen 4) it runs float64 exp, log, tan, arcsin, arccos, arctan, the hyperbolic functions and cbrt
with AVX-512 (x86-64-v4) kernels, whose last bits differ from the AVX2 (x86-64-v3) ones; its
bundled OpenBLAS picks SkylakeX kernels there instead of Haswell ones, and `np.linalg.inv` of the
camera's 4 x 4 pose then differs in the last bit. Measured on an AMD EPYC with AVX-512 (2026-12-21):
the hand of Safety Table II's scenario 3, test 4, covered 54195 pixels here and 54194 on the AVX2-only
EPYC that made `results/book/`; with the two settings below it covers 54194 here too.

`hold()` (called when `adapgrasp_lite` is imported, before numpy is) sets them for this process and
the processes it starts, unless the user set them:
- ``NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL AVX512_SPR"``: numpy's AVX2 kernels at most. A group
  the CPU lacks is ignored by numpy (an ImportWarning, hidden by default), so this is safe everywhere;
- ``OPENBLAS_CORETYPE=Haswell``: the same OpenBLAS kernels on Intel and AMD, only where the CPU
  has AVX2 and FMA (Haswell kernels would stop with an illegal instruction elsewhere).
A CPU without AVX2 still computes differently; `state()` says so, and the results' fingerprint
records it. Both settings must be in place before numpy is imported: `require_portable()` refuses
to make sim results in a process where numpy came first with other kernels.
"""
from __future__ import annotations

import ctypes
import glob
import os
import platform
import sys

PORTABLE_NUMPY = "X86_V4 AVX512_ICL AVX512_SPR"
PORTABLE_OPENBLAS = "Haswell"


def cpuinfo() -> tuple[str, set]:
    """(model name, flags) from /proc/cpuinfo; platform.processor() (or "unknown") and no flags
    where it has none (the one place the project reads the CPU's name)."""
    try:
        with open("/proc/cpuinfo") as f:
            text = f.read()
    except OSError:
        text = ""
    name, flags = None, set()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "model name" and name is None:
            name = value.strip()
        elif key == "flags" and not flags:
            flags = set(value.split())
    return name or platform.processor() or "unknown", flags


def portable_env() -> dict:
    """The environment variables that hold numpy and OpenBLAS to one code path on this CPU."""
    env = {"NPY_DISABLE_CPU_FEATURES": PORTABLE_NUMPY}
    if {"avx2", "fma"} <= cpuinfo()[1]:
        env["OPENBLAS_CORETYPE"] = PORTABLE_OPENBLAS
    return env


def hold() -> None:
    """Set `portable_env()` in os.environ where unset. Does nothing once numpy is imported (too late)."""
    if "numpy" in sys.modules:
        return
    for key, value in portable_env().items():
        os.environ.setdefault(key, value)


def _openblas_core() -> str:
    """The kernel family numpy's bundled OpenBLAS runs ('Haswell', 'SkylakeX', ...), or 'unknown'."""
    import numpy

    libs = glob.glob(os.path.join(os.path.dirname(numpy.__file__), os.pardir, "numpy.libs", "*openblas*.so*"))
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for symbol in ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename", "openblas_get_corename"):
            fn = getattr(lib, symbol, None)
            if fn is not None:
                fn.restype = ctypes.c_char_p
                return fn().decode()
    return "unknown"


def state() -> dict:
    """What decides numpy's bits here: the highest x86-64 kernel group numpy runs and OpenBLAS's core."""
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:  # numpy < 2 or not x86
        features = {}
    group = next((g for g in ("X86_V4", "X86_V3") if features.get(g)), "X86_V2 or other")
    return {"numpy_kernels": group, "openblas_core": _openblas_core()}


def portable() -> tuple[bool, str]:
    """(True, "") when numpy runs the kernels `portable_env()` asks for; else (False, what differs)."""
    s, want = state(), portable_env()
    problems = []
    if s["numpy_kernels"] == "X86_V4":
        problems.append("numpy runs its AVX-512 (x86-64-v4) kernels")
    if "OPENBLAS_CORETYPE" in want and s["openblas_core"] not in (want["OPENBLAS_CORETYPE"], "unknown"):
        problems.append(f"OpenBLAS runs its {s['openblas_core']} kernels, not {want['OPENBLAS_CORETYPE']}")
    return not problems, "; ".join(problems)


class DispatchError(RuntimeError):
    """numpy was imported with CPU-dependent kernels before `hold()` could set the portable ones."""


def require_portable(what: str) -> None:
    """Raise DispatchError (one line) unless numpy runs the portable kernels; call before `what` starts."""
    ok, why = portable()
    if not ok:
        settings = " ".join(f"{k}='{v}'" for k, v in portable_env().items())
        raise DispatchError(f"{what} would not match other CPUs: {why} (numpy was imported before "
                            f"adapgrasp_lite); import adapgrasp_lite first, or start Python with {settings}")
