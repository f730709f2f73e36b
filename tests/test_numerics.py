"""The inference rule and portable initial weights (`models.numerics`), and a second CPU emulated.

A second kind of CPU is emulated on this one by the environment of `numerics.emulated_kernels()`
(plain ATen code, oneDNN at SSE4.1, MKL at SSE4.2, numpy without AVX2): in a fresh process, the
float32 kernels then round differently, as an AMD EPYC's differ from an Intel Xeon's. The last
tests regenerate Table II and one safety scene there and require the numbers of the default kernels;
a control shows that a plain float32 forward does differ there, so they fail without the rule.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from adapgrasp_lite.models import numerics, registry
from adapgrasp_lite.models.adapgrasp import AdapGraspNet, ModelConfig

from conftest import ROOT, in_ci


def _tiny_net(seed=0):
    torch.manual_seed(seed)
    cfg = ModelConfig.preset("cpu", input_size=(64, 96), hidden_dim=32, dim_feedforward=64, enc_layers=1,
                             dec_layers=1, num_queries=8, backbone_widths=(8, 8, 16, 16))
    return AdapGraspNet(cfg).eval()


def test_portable_forward_is_the_float64_forward_rounded():
    net = _tiny_net()
    x = torch.rand(2, 3, 64, 96, generator=torch.Generator().manual_seed(1))
    out = numerics.portable_forward(net, x)
    assert out["logits"].dtype == torch.float32 and out["grasps"].dtype == torch.float32
    with torch.no_grad():
        ref64 = net.double()(x.double())
        net.float()
        ref32 = net(x)
    assert torch.equal(out["logits"], ref64["logits"].float())          # the float64 values, rounded once
    assert torch.allclose(out["logits"], ref32["logits"], rtol=1e-4, atol=1e-5)  # and close to float32
    assert next(net.parameters()).dtype == torch.float32                # the model itself is untouched


def test_the_float64_copy_follows_the_weights():
    net = _tiny_net()
    x = torch.rand(1, 3, 64, 96)
    a = numerics.portable_forward(net, x)["logits"]
    assert numerics.float64_copy(net) is numerics.float64_copy(net)     # cached while the weights stand
    with torch.no_grad():
        net.heads.cls.bias.add_(1.0)                                    # an optimiser step, in place
    b = numerics.portable_forward(net, x)["logits"]
    assert torch.allclose(b - a, torch.ones_like(a), atol=1e-5)
    net.load_state_dict(_tiny_net(seed=3).state_dict())
    assert not torch.equal(numerics.portable_forward(net, x)["logits"], b)


def test_predict_of_every_detector_goes_through_the_rule(monkeypatch):
    calls = []
    real = numerics.portable_forward
    monkeypatch.setattr(numerics, "portable_forward", lambda *a, **k: calls.append(1) or real(*a, **k))
    _tiny_net().predict(torch.rand(1, 3, 64, 96), [(480, 640)])
    _, cfg = registry.resolve_config("ggcnn", "cpu")
    registry.build_detector("ggcnn", cfg).predict(torch.rand(1, 3, 120, 160), [(480, 640)])
    assert len(calls) == 2


def test_portable_init_is_torch_init_to_an_ulp():
    originals = (torch.Tensor.uniform_, torch.Tensor.normal_, torch.randn)

    def build(portable):
        torch.manual_seed(0)
        if portable:
            with numerics.portable_init():
                return _tiny_net().state_dict()
        return _tiny_net().state_dict()

    a, b = build(True), build(False)
    assert a.keys() == b.keys()
    for k in a:
        if a[k].is_floating_point() and a[k].numel():
            scale = b[k].abs().max().clamp_min(1e-12)
            assert ((a[k] - b[k]).abs().max() / scale).item() < 1e-6, k
    # the same draws: the generator ends in the same state
    torch.manual_seed(0)
    with numerics.portable_init():
        _tiny_net()
    after_portable = torch.rand(3)
    torch.manual_seed(0)
    _tiny_net()
    assert torch.equal(after_portable, torch.rand(3))
    assert (torch.Tensor.uniform_, torch.Tensor.normal_, torch.randn) == originals  # restored on exit


def test_portable_normal_by_hand():
    """Box-Muller of torch's normal_fill: 16 uniforms u -> r cos / r sin, r = sqrt(-2 ln(1 - u_j)),
    angle 2 pi u_{j+8}; a size of no multiple of 16 draws its last 16 values again."""
    g = torch.Generator().manual_seed(5)
    u = torch.rand(20, generator=g, dtype=torch.float32).double().numpy()   # one uniform per value first
    tail = torch.rand(16, generator=g, dtype=torch.float32).double().numpy()
    t = torch.empty(20)
    numerics._portable_normal(t, 0.0, 2.0, torch.Generator().manual_seed(5))
    r = np.sqrt(-2 * np.log(1 - u[:8]))
    expect = np.concatenate([r * np.cos(2 * np.pi * u[8:16]), r * np.sin(2 * np.pi * u[8:16])]) * 2.0
    np.testing.assert_allclose(t[:4].numpy(), expect[:4], rtol=1e-6)   # the first chunk, before the tail
    r2 = np.sqrt(-2 * np.log(1 - tail[:8]))
    tail_expect = np.concatenate([r2 * np.cos(2 * np.pi * tail[8:]), r2 * np.sin(2 * np.pi * tail[8:])]) * 2.0
    np.testing.assert_allclose(t[4:].numpy(), tail_expect, rtol=1e-6)


def test_kernel_fingerprint_names_the_kernels(monkeypatch):
    fp = numerics.kernel_fingerprint()
    assert set(fp) == {"cpu", "aten_capability", "onednn_isa", "mkl_instructions", "torch"}
    assert fp["torch"] == torch.__version__ and fp["aten_capability"] == torch.backends.cpu.get_cpu_capability()
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "SSE41")
    assert numerics.onednn_isa() == "SSE41"
    env = numerics.emulated_kernels()
    assert env["ATEN_CPU_CAPABILITY"] == "default" and env["ONEDNN_MAX_CPU_ISA"] == "SSE41"


# --- a second CPU, emulated ------------------------------------------------------------------

REGENERATE = r"""
import json, sys
import torch
from adapgrasp_lite.experiments import clutter, detectors, reproduce
from adapgrasp_lite.training import artifacts
torch.set_num_threads(1)
out = {"kernels": __import__("adapgrasp_lite.models.numerics", fromlist=["x"]).kernel_fingerprint()}
if "table2" in sys.argv:
    out["table2"] = reproduce.model_metrics("book", progress=False)
if "scene" in sys.argv:
    det = detectors.make_detector(artifacts.run_dir("adapgrasp", "book") / "checkpoint.pt")
    s = clutter.run_scene(3, det, depth_prioritization=True, n_objects=6, max_attempts=4)
    out["scene"] = {k: v for k, v in s.items() if k != "frames"}
if "float32" in sys.argv:   # the control: the forward without the rule
    from adapgrasp_lite.training import evaluate
    from adapgrasp_lite.data import datasets
    det = evaluate.load_detector(artifacts.run_dir("adapgrasp", "book") / "checkpoint.pt")
    x = torch.stack([datasets.AdapGraspDataset(artifacts.dataset_dir("book"), "test", input_size=(240, 320))[i][0]
                     for i in range(2)])
    with torch.no_grad():
        out["float32"] = det(x)["logits"].flatten().tolist()
print(json.dumps(out))
"""


def _start(what, emulated: bool):
    """Start REGENERATE in a subprocess (this machine's kernels, or the emulated CPU's); its output
    goes to temporary files, so that two can run at once without filling a pipe."""
    import tempfile

    env = dict(os.environ)
    if emulated:
        env.update(numerics.emulated_kernels())
    else:   # the machine's own kernels, also when the suite itself runs under the emulation
        for k in ("ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA", "MKL_ENABLE_INSTRUCTIONS", "NPY_DISABLE_CPU_FEATURES"):
            env.pop(k, None)
    out, err = tempfile.TemporaryFile("w+"), tempfile.TemporaryFile("w+")
    proc = subprocess.Popen([sys.executable, "-c", REGENERATE, *what], cwd=ROOT, env=env, stdout=out, stderr=err,
                            text=True)
    return proc, out, err


def _finish(started) -> dict:
    """The JSON a `_start`ed subprocess printed last (it must exit 0 within 900 s)."""
    proc, out, err = started
    try:
        rc = proc.wait(timeout=900)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    out.seek(0)
    err.seek(0)
    stdout, stderr = out.read(), err.read()
    out.close()
    err.close()
    assert rc == 0, stderr[-2000:]
    return json.loads(stdout.strip().splitlines()[-1])


def _regenerate(what, emulated: bool) -> dict:
    return _finish(_start(what, emulated))


BUILT_TABLE2 = ROOT / "results" / "book" / "table2.json"


def _table2_rows(metrics: dict) -> str:
    """Table II's rows as `reproduce` writes them into results/book/table2.json, from
    `model_metrics` output, as canonical JSON text (exact floats; NaN equal to NaN)."""
    from adapgrasp_lite.experiments import reproduce
    from adapgrasp_lite.training import results

    rows = results.portable(reproduce.build_table12("table2", metrics, "book", [0], 0.0)["rows"])
    return json.dumps(_numbers(rows), sort_keys=True)


def built_table2() -> str | None:
    """Under CI, the rows of results/book/table2.json (`_table2_rows`' form) when the book stage has
    just computed it from this clean commit (its provenance names the current commit); else None."""
    from adapgrasp_lite.util.project import git_commit

    if not in_ci():
        return None
    try:
        data = json.loads(BUILT_TABLE2.read_text())
    except (OSError, ValueError):
        return None
    commit = git_commit()
    if commit == "unknown" or commit.endswith("-dirty") or data.get("provenance", {}).get("git_commit") != commit:
        return None
    return json.dumps(_numbers(data["rows"]), sort_keys=True)


@pytest.fixture(scope="session")
def both_cpus(book_dataset):
    """One subprocess per kernel set for every test of the emulated CPU (about 70 s in all on
    two idle cores, most of it Table II twice): computed once per session. Under CI, where the
    book stage has just computed Table II at this commit on this machine, its file stands for this
    machine's Table II (`built_table2`) instead of a second computation (about 30 s). The two
    subprocesses (one thread each) run at the same time, one per core."""
    what = ("table2", "scene", "float32")
    built = built_table2()
    started = [_start(what if built is None else what[1:], emulated=False), _start(what, emulated=True)]
    try:
        here = _finish(started[0])
    except BaseException:   # the first failed: end the second, report the first
        started[1][0].kill()
        started[1][0].wait()
        raise
    there = _finish(started[1])
    here["table2_rows"] = built if built is not None else _table2_rows(here["table2"])
    here["table2_source"] = "results/book/table2.json (the book stage)" if built is not None else "a subprocess"
    there["table2_rows"] = _table2_rows(there["table2"])
    return here, there


@pytest.mark.slow
def test_the_emulated_cpu_runs_other_kernels(both_cpus):
    here, there = both_cpus
    assert here["kernels"]["aten_capability"] != there["kernels"]["aten_capability"] or \
        here["kernels"]["onednn_isa"] != there["kernels"]["onednn_isa"]
    # the control: without the inference rule the outputs differ in their last bits
    assert here["float32"] != there["float32"]
    assert np.allclose(here["float32"], there["float32"], rtol=1e-4, atol=1e-5)


TIMINGS = {"inference_images_per_s", "wall_s"}


def _numbers(obj):
    """`obj` without its timings (which differ between any two runs)."""
    if isinstance(obj, dict):
        return {k: _numbers(v) for k, v in obj.items() if k not in TIMINGS}
    if isinstance(obj, list):
        return [_numbers(v) for v in obj]
    return obj


@pytest.mark.slow
def test_table2_is_the_same_on_the_emulated_cpu(both_cpus):
    here, there = both_cpus
    assert set(there["table2"]) == {"ggcnn", "grcnn", "tfgrasp", "adapgrasp"}
    if "table2" in here:   # computed here too: every number evaluate returns, not only the table's
        assert _numbers(here["table2"]) == _numbers(there["table2"])
    assert here["table2_rows"] == there["table2_rows"], f"this machine's Table II from {here['table2_source']}"


@pytest.mark.slow
def test_a_safety_scene_is_the_same_on_the_emulated_cpu(both_cpus):
    here, there = both_cpus
    assert _numbers(here["scene"]) == _numbers(there["scene"])
    assert here["scene"]["attempts"], "the scene made no attempt: it tests nothing"
