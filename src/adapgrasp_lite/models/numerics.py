"""Numbers that do not depend on the CPU: the inference rule, and the fingerprint of a CPU's kernels.

float32 CPU kernels differ by instruction set: torch's ATen picks AVX-512, AVX2 or plain code
(`torch.backends.cpu.get_cpu_capability()`), oneDNN and MKL pick their own ISA, and each sums in
another order. A model's float32 outputs then differ between an Intel Xeon and an AMD EPYC at the
1e-6 level, and score thresholds, matching and the chaotic physics of a clutter scene amplify that
into other table entries.

The inference rule (the detector contract, CONTRIBUTING.md): every forward pass whose outputs leave
the model (`predict` of AdapGraspNet and of the pixel-wise baselines, hence evaluate, reproduce,
predict, every sim experiment and the chapters) runs

    portable_forward(module, images) = round_to_float32(float64 copy of module (images in float64))

Rounding differences of ~1e-16 to float32 (a relative step of 6e-8) leaves the same bits unless a
value lies within ~1e-16 of a float32 rounding boundary: the outputs are the same on every x86
CPU except with a probability of about 1e-9 per value (measured: the predictions of the shipped
AdapGraspNet, GG-CNN-M and TF-Grasp-M on 20 test images are the same bits under the default and the
emulated kernels, while their float32 forwards differ; `tests/test_numerics.py` regenerates Table II
and a safety scene under both). The float64 copy is made once per state of the weights (a
parameter's version counter changes with every optimiser step) and is never trained. Its cost,
3.2x a float32 forward for AdapGraspNet and up to 10.6x for the convolution-heavy baselines (no
oneDNN path in float64), is measured by `benchmarks/bench_inference.py`.

Training stays in float32 (the float64 cost would be paid on every step); how a shipped run is
proven to come from this code on any CPU is `training.artifacts` (a float64 replay of its first
steps, with initial weights from `portable_init`) and `kernel_fingerprint` (when the exact float32
steps can be compared).

`emulated_kernels()` is the environment that makes this machine compute as another CPU would
(plain ATen code, oneDNN at SSE4.1, MKL at SSE4.2, numpy without its AVX2 / AVX-512 kernels), for
the tests that regenerate results under a second kernel set.
"""
from __future__ import annotations

import os
import weakref

import torch

from adapgrasp_lite.util import cpu_dispatch

OUTPUT_DTYPE = torch.float32
COMPUTE_DTYPE = torch.float64

# One float64 copy per module, rebuilt when the module's weights change (see `_weights_key`).
_COPIES: "weakref.WeakKeyDictionary[torch.nn.Module, tuple]" = weakref.WeakKeyDictionary()


def _weights_key(module: torch.nn.Module) -> tuple:
    """Identity and version of every parameter and buffer: any in-place change (an optimiser step,
    `load_state_dict`) changes some tensor's `_version`."""
    return tuple((id(t), t.data_ptr(), t._version, t.dtype) for t in [*module.parameters(), *module.buffers()])


def float64_copy(module: torch.nn.Module) -> torch.nn.Module:
    """A float64 copy of `module` in eval mode, cached until its weights change. The copy holds the
    module's float32 weights exactly (float32 -> float64 is exact)."""
    import copy

    key = _weights_key(module)
    hit = _COPIES.get(module)
    if hit is not None and hit[0] == key:
        return hit[1]
    twin = copy.deepcopy(module).to(COMPUTE_DTYPE).eval()
    for p in twin.parameters():
        p.requires_grad_(False)
    _COPIES[module] = (key, twin)
    return twin


def to_output(obj):
    """Every floating tensor in `obj` (nested dicts, lists, tuples) rounded to float32; the rest as is."""
    if torch.is_tensor(obj):
        return obj.to(OUTPUT_DTYPE) if obj.is_floating_point() else obj
    if isinstance(obj, dict):
        return {k: to_output(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_output(v) for v in obj)
    return obj


@torch.no_grad()
def portable_forward(module: torch.nn.Module, images: torch.Tensor, fn=None):
    """The inference rule: `fn(float64 copy, images in float64)` (default: the copy's forward), every
    floating output rounded to float32. `fn` lets a caller compute more than the forward in float64
    (AdapGraspNet's scores, whose sigmoid has ISA-specific kernels too) before the rounding."""
    twin = float64_copy(module)
    x = images.to(COMPUTE_DTYPE)
    return to_output(fn(twin, x) if fn is not None else twin(x))


# --------------------------------------------------------------------------------------------
# Which kernels this process runs
# --------------------------------------------------------------------------------------------

# oneDNN's ISA names from the most capable down, with the /proc/cpuinfo flags each needs
_ONEDNN_ISAS = (
    ("AVX512_CORE_AMX", ("avx512f", "avx512bw", "avx512vl", "avx512dq", "amx_tile")),
    ("AVX512_CORE_BF16", ("avx512f", "avx512bw", "avx512vl", "avx512dq", "avx512_bf16")),
    ("AVX512_CORE_VNNI", ("avx512f", "avx512bw", "avx512vl", "avx512dq", "avx512_vnni")),
    ("AVX512_CORE", ("avx512f", "avx512bw", "avx512vl", "avx512dq")),
    ("AVX2_VNNI", ("avx2", "avx_vnni")),
    ("AVX2", ("avx2",)),
    ("AVX", ("avx",)),
    ("SSE41", ("sse4_1",)),
)


def onednn_isa() -> str:
    """The ISA oneDNN dispatches to: the most capable one the CPU's flags allow, capped by
    ONEDNN_MAX_CPU_ISA (or its older name DNNL_MAX_CPU_ISA) when set."""
    _, flags = cpu_dispatch.cpuinfo()
    names = [n for n, _ in _ONEDNN_ISAS]
    best = next((n for n, need in _ONEDNN_ISAS if set(need) <= flags), "SSE41")
    cap = (os.environ.get("ONEDNN_MAX_CPU_ISA") or os.environ.get("DNNL_MAX_CPU_ISA") or "").upper()
    if cap in names and names.index(cap) > names.index(best):
        return cap
    return best


def kernel_fingerprint() -> dict:
    """What decides the bits of a float32 training step on this machine: CPU model, ATen's CPU
    capability, oneDNN's ISA, MKL's instruction cap and the torch version. Two machines with equal
    fingerprints train the same float32 weights from the same seed."""
    name, _ = cpu_dispatch.cpuinfo()
    return {"cpu": name, "aten_capability": torch.backends.cpu.get_cpu_capability(), "onednn_isa": onednn_isa(),
            "mkl_instructions": os.environ.get("MKL_ENABLE_INSTRUCTIONS", "auto"), "torch": torch.__version__}


def emulated_kernels() -> dict:
    """Environment variables under which this machine computes with another CPU's kernels: plain
    ATen code, oneDNN at SSE4.1, MKL at SSE4.2 and numpy without its x86-64-v3/v4 kernels (a group
    this CPU lacks is ignored by numpy). Set them in a fresh process: they are read at start."""
    return {"ATEN_CPU_CAPABILITY": "default", "ONEDNN_MAX_CPU_ISA": "SSE41", "MKL_ENABLE_INSTRUCTIONS": "SSE4_2",
            "NPY_DISABLE_CPU_FEATURES": "X86_V3 " + cpu_dispatch.PORTABLE_NUMPY}


# --------------------------------------------------------------------------------------------
# Initial weights that do not depend on the CPU
# --------------------------------------------------------------------------------------------

def _portable_uniform(t: torch.Tensor, a: float = 0.0, b: float = 1.0, generator=None) -> torch.Tensor:
    """t.uniform_(a, b) with the same random draws as torch's CPU kernel, and its arithmetic
    x * (b - a) + a done in float64 and rounded once. torch's kernel computes it in float32, fused
    to an FMA or not depending on the ISA it was compiled for: 1-ulp differences between CPUs."""
    f, to = torch.tensor(a, dtype=torch.float32), torch.tensor(b, dtype=torch.float32)
    span = (to - f).double()
    x = torch.rand(t.shape, generator=generator, dtype=torch.float32)   # the kernel's draws, exact
    return t.copy_(x.double().mul_(span).add_(f.double()))


def _box_muller16(chunk: list, mean: float, std: float) -> list:
    """torch's normal_fill_16 on 16 uniforms in [0, 1): Box-Muller in float64 with the scalar libm."""
    import math

    out = list(chunk)
    for j in range(8):
        radius = math.sqrt(-2.0 * math.log(1.0 - chunk[j]))
        theta = 2.0 * math.pi * chunk[j + 8]
        out[j] = radius * math.cos(theta) * std + mean
        out[j + 8] = radius * math.sin(theta) * std + mean
    return out


def _portable_normal(t: torch.Tensor, mean: float = 0.0, std: float = 1.0, generator=None) -> torch.Tensor:
    """t.normal_(mean, std) for a contiguous float32 tensor of >= 16 values, with the draws and the
    chunking of torch's CPU `normal_fill` (16 uniforms -> 16 normals by Box-Muller, the last 16 drawn
    again when the size is no multiple of 16) and the transcendental functions of Python's `math`
    (the C library's, the same on every CPU) instead of the ISA-specific vector kernels."""
    n = t.numel()
    u = torch.rand(n, generator=generator, dtype=torch.float32).double().tolist()
    data = list(u)
    for i in range(0, n - 15, 16):
        data[i:i + 16] = _box_muller16(u[i:i + 16], mean, std)
    if n % 16:
        tail = torch.rand(16, generator=generator, dtype=torch.float32).double().tolist()
        data[n - 16:] = _box_muller16(tail, mean, std)
    return t.copy_(torch.tensor(data, dtype=torch.float64).view(t.shape))


class portable_init:
    """Within this context, `Tensor.uniform_`, `Tensor.normal_` and `torch.randn` on float32 CPU
    tensors (what `nn.init` and every module's `reset_parameters` call) give the same bits on every CPU, and
    values within an ulp of torch's own kernels, from the same random draws:

        with numerics.portable_init():
            torch.manual_seed(seed); detector = build_detector(...)

    torch's float32 kernels differ by ISA (fused multiply-add, vectorised log / sin / cos), so
    the initial weights of one seed differ by an ulp between an AVX2 and an AVX-512 machine, and
    training amplifies that. The float64 replay of a shipped run builds its weights here.
    Other dtypes, devices and small or strided tensors fall through to torch."""

    def __enter__(self):
        self._uniform, self._normal = torch.Tensor.uniform_, torch.Tensor.normal_
        uniform, normal = self._uniform, self._normal

        def uniform_(t, a=0.0, b=1.0, *, generator=None):
            if t.dtype != torch.float32 or t.device.type != "cpu":
                return uniform(t, a, b, generator=generator)
            with torch.no_grad():
                return _portable_uniform(t, a, b, generator)

        def normal_(t, mean=0.0, std=1.0, *, generator=None):
            if t.dtype != torch.float32 or t.device.type != "cpu" or t.numel() < 16 or not t.is_contiguous():
                return normal(t, mean, std, generator=generator)
            with torch.no_grad():
                return _portable_normal(t, mean, std, generator)

        def randn(*size, generator=None, dtype=None, **kw):
            shape = tuple(size[0]) if len(size) == 1 and isinstance(size[0], (tuple, list, torch.Size)) else size
            if kw or dtype not in (None, torch.float32) or torch.get_default_dtype() != torch.float32:
                return self._randn(*size, generator=generator, dtype=dtype, **kw)
            return normal_(torch.empty(shape, dtype=torch.float32), generator=generator)

        self._randn = torch.randn
        torch.Tensor.uniform_, torch.Tensor.normal_, torch.randn = uniform_, normal_, randn
        return self

    def __exit__(self, *exc):
        torch.Tensor.uniform_, torch.Tensor.normal_, torch.randn = self._uniform, self._normal, self._randn
        return False
