"""numpy and OpenBLAS run one code path on every x86-64 CPU once adapgrasp_lite is imported
(`util.cpu_dispatch`), so sim results do not depend on the CPU; a process where numpy came first
with other kernels is refused before any sim work."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from adapgrasp_lite.util import cpu_dispatch

PROBE = """
import json, math, sys
{first}
import numpy as np
from adapgrasp_lite.util import cpu_dispatch
x = np.linspace(-20.0, 20.0, 4001)
# glibc's scalar exp/log/tan/arccos (the math module) is one oracle; numpy's AVX2 and portable paths
# call the same kind of code, its AVX-512 ones do not
ref = {{"exp": [math.exp(v) for v in x], "tan": [math.tan(v) for v in x], "log": [math.log(abs(v) + 1) for v in x]}}
got = {{"exp": np.exp(x).tolist(), "tan": np.tan(x).tolist(), "log": np.log(np.abs(x) + 1).tolist()}}
ok, why = cpu_dispatch.portable()
print(json.dumps({{"state": cpu_dispatch.state(), "portable": ok, "why": why,
                  "ulps": {{k: max(abs(a - b) / math.ulp(b) for a, b in zip(got[k], ref[k]) if b) for k in ref}},
                  "inv": np.linalg.inv(np.array([[2.0, 1, 0, 0.3], [1, 3, 1, 0], [0, 1, 4, 1], [0.1, 0, 1, 5]])).tolist()}}))
"""


def _probe(first: str, env_extra: dict | None = None) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE")}
    env.update(env_extra or {})
    out = subprocess.run([sys.executable, "-c", PROBE.format(first=first)], capture_output=True, text=True, env=env,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout)


def test_importing_the_package_first_holds_numpy_to_the_portable_kernels():
    r = _probe("import adapgrasp_lite")
    assert r["portable"], r["why"]
    assert r["state"]["numpy_kernels"] != "X86_V4"
    if {"avx2", "fma"} <= cpu_dispatch.cpuinfo()[1]:
        assert r["state"]["openblas_core"] in ("Haswell", "unknown")


def test_the_portable_kernels_agree_with_glibc_within_an_ulp():
    """glibc's exp/log/tan are correctly rounded in nearly all cases; the AVX2 path stays within 1 ulp
    of them. (numpy's AVX-512 exp differs from both on this kind of input, which is why it is held back.)"""
    r = _probe("import adapgrasp_lite")
    assert all(u <= 1.0 for u in r["ulps"].values()), r["ulps"]


def test_the_same_process_gives_the_same_bits_whatever_the_cpu_groups_disabled_beyond_v4():
    """Disabling groups this CPU lacks changes nothing: the settings are safe on every CPU."""
    a = _probe("import adapgrasp_lite")
    b = _probe("import adapgrasp_lite", {"NPY_DISABLE_CPU_FEATURES": cpu_dispatch.PORTABLE_NUMPY + " AVX512_SPR"})
    assert a["inv"] == b["inv"] and a["ulps"] == b["ulps"]


@pytest.mark.skipif(not {"avx512f"} <= cpu_dispatch.cpuinfo()[1], reason="needs a CPU with AVX-512 to show the "
                    "kernels numpy would pick without the settings")
def test_numpy_imported_first_on_an_avx512_cpu_is_refused_with_one_line():
    r = _probe("pass")
    assert not r["portable"] and "AVX-512" in r["why"]
    with pytest.raises(cpu_dispatch.DispatchError, match="would not match other CPUs"):
        code = "import numpy, adapgrasp_lite\nfrom adapgrasp_lite.util import cpu_dispatch\n" \
               "cpu_dispatch.require_portable('adapgrasp sim table5')"
        env = {k: v for k, v in os.environ.items() if k not in ("NPY_DISABLE_CPU_FEATURES", "OPENBLAS_CORETYPE")}
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
        if "DispatchError" in out.stderr:
            raise cpu_dispatch.DispatchError(out.stderr.strip().splitlines()[-1])


def test_the_user_settings_win_over_the_defaults(monkeypatch):
    monkeypatch.setenv("NPY_DISABLE_CPU_FEATURES", "X86_V3 X86_V4")
    monkeypatch.delitem(sys.modules, "numpy", raising=False)
    cpu_dispatch.hold()  # monkeypatch puts numpy back into sys.modules afterwards
    assert os.environ["NPY_DISABLE_CPU_FEATURES"] == "X86_V3 X86_V4"
