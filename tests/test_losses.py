"""Focal loss vs hand computation, Eq. (6) by hand and its periodicity, the criterion's sums."""
import math

import numpy as np
import pytest
import torch

from adapgrasp_lite.core import grasp
from adapgrasp_lite.models.losses import (
    SetCriterion,
    angle_loss,
    image_terms,
    naive_angle_loss,
    sigmoid_focal_loss,
)
from adapgrasp_lite.models.adapgrasp import ModelConfig


def test_focal_loss_by_hand():
    # x = 0: p = 0.5; target 1: 0.25 * 0.5^2 * ln 2; target 0: 0.75 * 0.5^2 * ln 2
    x = torch.tensor([0.0, 0.0, 2.0, -1.0])
    t = torch.tensor([1.0, 0.0, 1.0, 0.0])
    p2, pm1 = 1 / (1 + math.exp(-2.0)), 1 / (1 + math.exp(1.0))
    expect = [0.25 * 0.25 * math.log(2), 0.75 * 0.25 * math.log(2),
              0.25 * (1 - p2) ** 2 * -math.log(p2), 0.75 * pm1 ** 2 * -math.log(1 - pm1)]
    np.testing.assert_allclose(sigmoid_focal_loss(x, t).numpy(), expect, rtol=1e-5)
    # gamma = 0, alpha = 0.5 is half the binary cross-entropy
    bce = torch.nn.functional.binary_cross_entropy_with_logits(x, t, reduction="none")
    torch.testing.assert_close(sigmoid_focal_loss(x, t, alpha=0.5, gamma=0.0), 0.5 * bce)


def test_angle_loss_eq6_by_hand():
    a = torch.tensor([0.1, 0.1, 0.9, 0.5, 0.0, 0.3])
    b = torch.tensor([0.3, 0.9, 0.1, 0.5, 1.0, 0.8])
    np.testing.assert_allclose(angle_loss(a, b).numpy(), [0.2, 0.2, 0.2, 0.0, 0.0, 0.5], atol=1e-6)
    assert naive_angle_loss(a, b)[1].item() == pytest.approx(0.8)


def test_theta_and_theta_plus_180_give_zero_loss():
    theta = np.radians(np.array([-90.0, -45.0, 0.0, 30.0, 89.9]))
    g = np.zeros((len(theta), 7))
    g[:, 2:4], g[:, 5] = 10, 5
    g1, g2 = g.copy(), g.copy()
    g1[:, 4], g2[:, 4] = theta, theta + np.pi
    a1 = torch.tensor(grasp.to_normalized(g1, 640, 480)[:, 5])
    a2 = torch.tensor(grasp.to_normalized(g2, 640, 480)[:, 5])
    np.testing.assert_allclose(angle_loss(a1, a2).numpy(), 0.0, atol=1e-9)
    # -90 and +90 deg before folding are 0 and 1 when normalised: still zero loss
    assert angle_loss(torch.tensor([0.0]), torch.tensor([1.0])).item() == 0.0
    # periodic in the prediction, unlike the naive L1
    t = torch.tensor([0.2])
    assert angle_loss(t + 1.0, t).item() == pytest.approx(0.0, abs=1e-6)


def test_image_terms_are_per_match_means():
    logits = torch.full((3, 2), -20.0)
    grasps = torch.tensor([[0.5] * 7, [0.1] * 7, [0.9] * 7])
    labels = torch.tensor([1])
    tgt = torch.tensor([[0.6, 0.5, 0.5, 0.5, 0.3, 0.95, 0.375]])
    logits[0, 1] = 20.0
    out = image_terms(logits, grasps, labels, tgt, torch.tensor([0]), torch.tensor([0]), 1, 0.25, 2.0)
    assert out["box"].item() == pytest.approx(0.1, abs=1e-6)
    assert out["fgw"].item() == pytest.approx(0.2, abs=1e-6)
    assert out["angle"].item() == pytest.approx(0.45, abs=1e-6)
    assert out["gaw"].item() == pytest.approx(0.125, abs=1e-6)
    assert out["cls"].item() < 1e-6  # confident and right everywhere


def test_criterion_weights_and_empty_images():
    cfg = ModelConfig.preset("cpu")
    crit = SetCriterion(cfg)
    q = 4
    logits = torch.randn(2, q, 23, requires_grad=True)
    grasps = torch.rand(2, q, 7, requires_grad=True)
    targets = [{"labels": torch.tensor([3, 5]), "grasps": torch.rand(2, 7)},
               {"labels": torch.zeros(0, dtype=torch.int64), "grasps": torch.zeros(0, 7)}]
    out = crit({"logits": logits, "grasps": grasps, "aux": [], "enc": None}, targets)
    w = {"cls": 3, "box": 5, "angle": 3, "fgw": 10, "gaw": 5}
    expect = sum(w[k] * out[f"loss_{k}"] for k in w)
    assert out["loss"].item() == pytest.approx(expect.item(), rel=1e-5)
    out["loss"].backward()
    assert torch.isfinite(grasps.grad).all() and grasps.grad[1].abs().sum() == 0  # empty image: no regression
    assert logits.grad[1].abs().sum() > 0                                         # but learns "no grasp"


# --- the recipe levers (ModelConfig.LEVERS) ---------------------------------------------------

def test_quality_focal_loss_by_hand():
    from adapgrasp_lite.models.losses import quality_focal_loss

    # x = 0, q = 0.6: BCE = -(0.6 ln 0.5 + 0.4 ln 0.5) = ln 2, |q - p|^2 = 0.01
    x, q = torch.tensor([0.0, 0.0, 3.0]), torch.tensor([0.6, 0.0, 1.0])
    p3 = 1 / (1 + math.exp(-3.0))
    expect = [math.log(2) * 0.01, math.log(2) * 0.25, -math.log(p3) * (1 - p3) ** 2]
    np.testing.assert_allclose(quality_focal_loss(x, q).numpy(), expect, rtol=1e-5)
    # a score equal to its quality target costs nothing
    assert quality_focal_loss(torch.logit(torch.tensor([0.3])), torch.tensor([0.3])).item() == pytest.approx(0, abs=1e-9)


def test_matched_iou_is_the_rotated_iou_in_input_pixels():
    shapely = pytest.importorskip("shapely.geometry")
    from adapgrasp_lite.models.losses import matched_iou

    h, w = 240, 320
    px = np.array([[100, 80, 40, 20, 0.3, 30, 0.875], [200, 150, 60, 16, -1.0, 40, 0.375]])
    py = px.copy()
    py[:, 0] += 7
    py[:, 4] += 0.2
    iou = matched_iou(torch.tensor(grasp.to_normalized(px, w, h)), torch.tensor(grasp.to_normalized(py, w, h)), (h, w))
    poly = lambda g: shapely.Polygon(grasp.to_corners(g[None])[0])
    for k in range(2):
        a, b = poly(px[k]), poly(py[k])
        assert iou[k].item() == pytest.approx(a.intersection(b).area / a.union(b).area, rel=1e-6)
    far = py.copy()
    far[:, 0] += 200
    assert matched_iou(torch.tensor(grasp.to_normalized(px, w, h)),
                       torch.tensor(grasp.to_normalized(far, w, h)), (h, w)).tolist() == [0.01, 0.01]


def test_levers_are_off_by_default_and_left_out_of_the_stored_config():
    from adapgrasp_lite.models.adapgrasp.config import LEVERS

    cfg = ModelConfig.preset("cpu")
    assert not set(LEVERS) & set(cfg.to_dict())              # the shipped runs' settings are unchanged
    on = cfg.replace(cls_target="iou", enc_repeat=3)
    assert on.to_dict()["cls_target"] == "iou" and on.to_dict()["enc_repeat"] == 3
    assert ModelConfig.from_dict(on.to_dict()) == on
    with pytest.raises(ValueError, match="cls_target"):
        cfg.replace(cls_target="soft")
    with pytest.raises(ValueError, match="enc_repeat"):
        cfg.replace(enc_repeat=0)


def _criterion_inputs(seed=0):
    g = torch.Generator().manual_seed(seed)
    logits = torch.randn(1, 12, 23, generator=g)
    grasps = torch.rand(1, 12, 7, generator=g) * 0.5 + 0.25
    targets = [{"labels": torch.tensor([3, 5]), "grasps": torch.rand(2, 7, generator=g) * 0.5 + 0.25}]
    return logits, grasps, targets


def test_one_to_many_encoder_matching_gives_each_grasp_k_proposals():
    cfg = ModelConfig.preset("cpu")
    logits, grasps, targets = _criterion_inputs()
    outputs = {"logits": logits, "grasps": grasps, "aux": [], "enc": {"logits": logits, "grasps": grasps}}
    one = SetCriterion(cfg)(outputs, targets)
    many = SetCriterion(cfg.replace(enc_repeat=3))(outputs, targets)
    assert many["loss_query"] == one["loss_query"]            # the decoder stays one-to-one
    assert many["loss_enc"] != one["loss_enc"]
    # by hand: the encoder part against the ground truth repeated 3 times
    crit = SetCriterion(cfg)
    rep = [{"labels": targets[0]["labels"].repeat(3), "grasps": targets[0]["grasps"].repeat(3, 1)}]
    idx = crit.matcher(logits, grasps, rep)
    assert len(idx[0][0]) == 6 and len(set(idx[0][0].tolist())) == 6   # six distinct proposals
    assert many["loss_enc"].item() == pytest.approx(crit.part(logits, grasps, rep, idx)[0].item(), rel=1e-6)


def test_quality_targets_change_only_the_class_term():
    cfg = ModelConfig.preset("cpu")
    logits, grasps, targets = _criterion_inputs(1)
    outputs = {"logits": logits, "grasps": grasps, "aux": [], "enc": None}
    one, q = SetCriterion(cfg)(outputs, targets), SetCriterion(cfg.replace(cls_target="iou"))(outputs, targets)
    for k in ("box", "angle", "fgw", "gaw"):
        assert q[f"loss_{k}"] == one[f"loss_{k}"]
    assert q["loss_cls"] != one["loss_cls"]
