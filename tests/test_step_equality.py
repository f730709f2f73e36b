"""The vectorised loss is a pure speed change: trained with it, the gated recipe takes the same
steps as with the loss computed as the equations read (`losses.REFERENCE_LOOPS`: image by image,
part by part, each image's QFL IoU targets as the diagonal of the full rotated-IoU matrix).

The first 32 step losses must agree within 1e-6 relative. They are compared in float64, where
the two differ by round-off only (~1e-15), so the check does not depend on the CPU, while any
change of what is computed (a pair, a norm, a target) shows far above 1e-6; one step is also
compared in float32, loss and gradients, at float32 round-off. Over 32 float32 steps training
amplifies that round-off (measured on this fixture: 1e-7 at the first steps, 1e-6 by step 21,
7e-5 by step 32), as it amplifies the 1.3e-5 by which two CPUs' kernels already differ at the first
step (`training.artifacts`); so the 32-step check is in float64. The run mirrors `train`'s step
(loss, zero_grad, backward, clip, AdamW with the recipe's parameter groups) on the tiny fixture
images at a small input size, to keep the test short.
"""
from __future__ import annotations

import pytest
import torch

from conftest import ROOT
from adapgrasp_lite.data import datasets
from adapgrasp_lite.models import losses, registry, schedule
from adapgrasp_lite.training import train

GATED = ROOT / "configs" / "adapgrasp-qfl-o2m-enc3.json"
TINY = ROOT / "data" / "fixtures" / "adapgrasp_tiny"
INPUT = (96, 128)
RTOL = 1e-6


def _recipe():
    preset, cfg = registry.resolve_config("adapgrasp", str(GATED))
    cfg = {**cfg, "input_size": list(INPUT)}
    return cfg, schedule.schedule_for("adapgrasp", preset, cfg)


def _batch(step, size=4):
    """`size` images of the tiny fixture (train and val), flipped by the dataset's seeded rule per step."""
    items = []
    for split in ("train", "val"):
        ds = datasets.AdapGraspDataset(TINY, split, input_size=INPUT, hflip=True, seed=0)
        ds.set_epoch(step)
        items += [ds[i] for i in range(len(ds))]
    chosen = [items[(step + j) % len(items)] for j in range(size)]
    return datasets.collate(chosen)


def step_losses(reference: bool, steps: int, dtype=torch.float64, monkeypatch=None):
    """The losses of the first `steps` optimiser steps of the gated recipe, with the reference loss
    (`REFERENCE_LOOPS`) or the vectorised one."""
    cfg, sched = _recipe()
    old = losses.REFERENCE_LOOPS
    losses.REFERENCE_LOOPS = reference
    try:
        torch.manual_seed(0)
        det = registry.build_detector("adapgrasp", cfg).to(dtype)
        opt = torch.optim.AdamW(train._param_groups(det, sched), lr=sched.lr, weight_decay=sched.weight_decay)
        det.train()
        out = []
        for step in range(steps):
            images, targets = _batch(step)
            loss = det.loss(images.to(dtype), targets)["loss"]
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if sched.clip > 0:
                torch.nn.utils.clip_grad_norm_(det.parameters(), sched.clip)
            opt.step()
            out.append(float(loss.detach()))
        return out
    finally:
        losses.REFERENCE_LOOPS = old


def largest_relative_difference(a, b):
    return max(abs(x - y) / abs(y) for x, y in zip(a, b))


pytestmark = pytest.mark.usefixtures("one_thread")   # conftest.one_thread


def test_fixture_batches_hold_grasps():
    images, targets = _batch(0)
    assert images.shape == (4, 3, *INPUT)
    assert sum(len(t["grasps"]) for t in targets) >= 4   # matching, QFL and DN all have work


@pytest.mark.slow
def test_first_32_step_losses_equal_the_reference():
    ref = step_losses(True, 32)
    new = step_losses(False, 32)
    assert len(ref) == len(new) == 32
    assert len(set(ref)) > 16   # the run trains: the losses change from step to step
    assert largest_relative_difference(new, ref) <= RTOL


def test_one_float32_step_has_the_reference_loss_and_gradients():
    cfg, _ = _recipe()
    images, targets = _batch(0)
    res = {}
    for reference in (True, False):
        old, losses.REFERENCE_LOOPS = losses.REFERENCE_LOOPS, reference
        try:
            torch.manual_seed(0)
            det = registry.build_detector("adapgrasp", cfg)
            det.train()
            torch.manual_seed(1)   # the DN noise
            out = det.loss(images, targets)
            out["loss"].backward()
        finally:
            losses.REFERENCE_LOOPS = old
        grads = torch.cat([p.grad.flatten() for p in det.parameters() if p.grad is not None])
        res[reference] = ({k: float(v.detach()) for k, v in out.items()}, grads)
    (lr, gr), (ln, gn) = res[True], res[False]
    assert sorted(lr) == sorted(ln)
    for k in lr:
        assert ln[k] == pytest.approx(lr[k], rel=RTOL, abs=1e-12), k
    assert float((gn - gr).abs().max()) <= 1e-5 * float(gr.abs().max())


def test_the_comparison_sees_a_changed_target(monkeypatch):
    """The check can fail: QFL targets 1e-4 too high in the vectorised path move the losses by far
    more than the tolerance within two steps."""
    part_qualities = losses.SetCriterion.part_qualities
    monkeypatch.setattr(losses.SetCriterion, "part_qualities",
                        lambda self, parts: [q * (1 + 1e-4) for q in part_qualities(self, parts)])
    ref = step_losses(True, 2)
    new = step_losses(False, 2)
    assert largest_relative_difference(new, ref) > RTOL
