"""AdapGraspNet: presets, shapes for both presets, the detector contract, overfitting one image."""
import json

import numpy as np
import pytest
import torch

from adapgrasp_lite.core import geometry, metrics
from adapgrasp_lite.models.adapgrasp import PRESETS, AdapGraspNet, ModelConfig, normalize_targets
from adapgrasp_lite.models.adapgrasp.deformable_attention import MSDeformAttn, ms_deform_attn_core
from adapgrasp_lite.models.adapgrasp.layers import refine, sine_embed


pytestmark = pytest.mark.usefixtures("one_thread")   # conftest.one_thread


def target(grasps, labels, size=(480, 640)):
    return {"grasps": torch.tensor(grasps, dtype=torch.float32), "labels": torch.tensor(labels, dtype=torch.int64),
            "orig_size": torch.tensor(size)}


def test_presets_and_round_trip():
    p = ModelConfig.preset("paper")
    assert (p.backbone, p.backbone_layers, p.hidden_dim, p.nheads, p.enc_layers, p.dec_layers) == \
        ("resnet50", (3, 4, 6, 3), 256, 8, 6, 6, )
    assert (p.num_queries, p.num_classes, p.dn_number, p.num_levels, p.attention) == (100, 23, 100, 4, "deformable")
    assert (p.loss_cls, p.loss_box, p.loss_angle, p.loss_fgw, p.loss_gaw) == (3, 5, 3, 10, 5)
    assert (p.cost_class, p.cost_box, p.cost_fgw, p.cost_gaw, p.cost_angle) == (3, 5, 10, 5, 3)
    c = ModelConfig.preset("cpu")
    assert c.attention == "dense" and c.num_levels <= 2 and c.num_queries > 50
    for cfg in PRESETS.values():
        d = json.loads(json.dumps(cfg.to_dict()))
        assert ModelConfig.from_dict(d) == cfg
    m = AdapGraspNet("cpu")
    assert m.config == c.to_dict() and m.config["input_size"] == [240, 320]
    with pytest.raises(ValueError, match="bogus"):
        ModelConfig.from_dict({**c.to_dict(), "bogus": 1})
    with pytest.raises(ValueError, match="preset"):
        ModelConfig.preset("huge")
    with pytest.raises(ValueError, match="attention"):
        ModelConfig.preset("cpu", attention="sparse")


def test_refine_is_periodic_in_angle():
    ref = torch.tensor([[0.5, 0.5, 0.2, 0.2, 0.1, 0.98, 0.5]])
    delta = torch.zeros(1, 7)
    delta[0, 5] = 0.05
    out = refine(ref, delta)
    assert out[0, 5].item() == pytest.approx(0.03, abs=1e-6)          # crossed the seam at 90 deg
    torch.testing.assert_close(out[0, :5], ref[0, :5], atol=1e-6, rtol=0)
    # the angle embedding is the same on both sides of the seam
    e0, e1 = sine_embed(torch.tensor([[0.5] * 5 + [0.0, 0.5]]), 16), sine_embed(torch.tensor([[0.5] * 5 + [1.0, 0.5]]), 16)
    torch.testing.assert_close(e0, e1, atol=1e-5, rtol=0)


def test_deformable_core_samples_bilinearly():
    # one level 2x2, one head: sampling the centre of the top-left pixel gives its value
    value = torch.tensor([1.0, 2.0, 3.0, 4.0]).view(1, 4, 1, 1)
    loc = torch.tensor([0.25, 0.25]).view(1, 1, 1, 1, 1, 2)
    w = torch.ones(1, 1, 1, 1, 1)
    assert ms_deform_attn_core(value, [(2, 2)], loc, w).item() == pytest.approx(1.0)
    loc = torch.tensor([0.5, 0.5]).view(1, 1, 1, 1, 1, 2)             # the middle: mean of the four
    assert ms_deform_attn_core(value, [(2, 2)], loc, w).item() == pytest.approx(2.5)
    attn = MSDeformAttn(16, 2, 2, 3)
    out = attn(torch.rand(2, 5, 16), torch.rand(2, 5, 4), torch.rand(2, 4 * 4 + 2 * 2, 16), [(4, 4), (2, 2)])
    assert out.shape == (2, 5, 16)


def test_normalize_targets_uses_original_size_and_names_bad_input():
    t = target([[320, 240, 64, 48, 0.0, 32, 0.875]], [3])
    n = normalize_targets([t])[0]
    np.testing.assert_allclose(n["grasps"].numpy(), [[0.5, 0.5, 0.1, 0.1, 0.05, 0.5, 0.875]], atol=1e-6)
    with pytest.raises(ValueError, match="target 0: grasps"):
        normalize_targets([target(np.zeros((2, 6)), [0, 0])])
    with pytest.raises(ValueError, match="target 0: labels"):
        normalize_targets([target(np.zeros((2, 7)), [0])])
    with pytest.raises(ValueError, match="orig_size"):
        normalize_targets([{"grasps": torch.zeros(0, 7), "labels": torch.zeros(0, dtype=torch.int64)}])


def test_cpu_preset_shapes_and_contract():
    torch.manual_seed(0)
    cfg = ModelConfig.preset("cpu")
    m = AdapGraspNet(cfg.to_dict())
    h, w = cfg.input_size
    images = torch.rand(2, 3, h, w)
    targets = [target([[100, 100, 40, 20, 0.3, 30, 0.875], [300, 200, 60, 20, -1.5, 40, 0.375]], [1, 2]),
               target(np.zeros((0, 7)), [])]
    m.train()
    out = m(images, normalize_targets(targets))
    q = cfg.num_queries
    assert out["logits"].shape == (2, q, 23) and out["grasps"].shape == (2, q, 7)
    assert len(out["aux"]) == cfg.dec_layers - 1 and out["enc"]["grasps"].shape == (2, q, 7)
    pad = out["dn_meta"]["pad_size"]
    assert len(out["dn"]) == cfg.dec_layers and out["dn"][0]["grasps"].shape == (2, pad, 7)
    assert ((out["grasps"] >= 0) & (out["grasps"] <= 1)).all()
    losses = m.loss(images, targets)
    assert set(losses) >= {"loss", "loss_cls", "loss_box", "loss_angle", "loss_fgw", "loss_gaw", "loss_dn", "loss_enc"}
    losses["loss"].backward()
    assert all(p.grad is not None for p in m.parameters() if p.requires_grad)
    preds = m.predict(images, [(480, 640), (480, 640)], topk=5)
    assert len(preds) == 2
    for p in preds:
        assert p["grasps"].shape == (5, 7) and p["grasps"].dtype == np.float64
        assert p["scores"].dtype == np.float64 and np.all(np.diff(p["scores"]) <= 0)
        assert p["labels"].dtype == np.int64 and ((p["labels"] >= 0) & (p["labels"] < 23)).all()
        assert (p["grasps"][:, 4] >= -np.pi / 2).all() and (p["grasps"][:, 4] < np.pi / 2).all()
    assert m.training  # predict restores the mode
    assert len(m.predict(images, [(480, 640)] * 2, threshold=1.1)[0]["scores"]) == 0
    # a batch without any grasp still trains (no DN queries that step)
    m.loss(images, [target(np.zeros((0, 7)), [])] * 2)["loss"].backward()


@pytest.mark.slow
def test_paper_preset_forward_backward_small_batch():
    torch.manual_seed(0)
    cfg = ModelConfig.preset("paper", input_size=(128, 160))
    m = AdapGraspNet(cfg)
    assert sum(p.numel() for p in m.backbone.parameters()) > 23e6        # a ResNet-50 body
    m.train()
    images = torch.rand(2, 3, 128, 160)
    targets = [target([[100, 100, 40, 20, 0.3, 30, 0.875]], [1]),
               target([[300, 200, 60, 20, -1.5, 40, 0.375], [200, 100, 50, 20, 1.0, 30, 0.625]], [5, 22])]
    losses = m.loss(images, targets)
    losses["loss"].backward()
    assert torch.isfinite(losses["loss"])
    out = m(images)
    assert out["logits"].shape == (2, 100, 23) and len(out["aux"]) == 5
    assert m.backbone.num_channels == [512, 1024, 2048, 2048]


@pytest.mark.slow  # over 5 s on 2 cores
def test_overfit_one_image():
    torch.manual_seed(0)
    cfg = ModelConfig.preset("cpu", input_size=(96, 128), num_queries=20, dn_number=20)
    m = AdapGraspNet(cfg)
    m.train()
    img = torch.zeros(1, 3, 96, 128)
    img[0, :, 30:60, 40:90] = 0.9
    gt = np.array([[260., 180., 120., 40., 0.2, 80., 0.875], [360., 190., 110., 40., 0.2, 60., 0.375]])
    t = [target(gt, [4, 4])]
    opt = torch.optim.AdamW(m.parameters(), lr=1e-3, weight_decay=1e-4)
    first = None
    for _ in range(100):
        loss = m.loss(img, t)["loss"]
        first = loss.item() if first is None else first
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(m.parameters(), 0.1)
        opt.step()
    assert loss.item() < first / 4
    p = m.predict(img, [(480, 640)], topk=2)[0]
    correct = metrics.rectangle_correct(p["grasps"], gt)
    assert correct[0].any() and p["labels"][0] == 4 and p["scores"][0] > 0.5
    # each ground truth is covered by one of the two top predictions, and FGW is close
    assert correct.any(0).all()
    j = np.argmax(geometry.rotated_iou(p["grasps"][:1, :5], gt[:, :5])[0])
    assert abs(p["grasps"][0, 5] - gt[j, 5]) < 10.0
