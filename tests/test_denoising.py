"""Grasp noise queries: group layout, noise bounds per component, attention mask, no leakage."""
import numpy as np
import pytest
import torch

from adapgrasp_lite.models import denoising
from adapgrasp_lite.models.adapgrasp import AdapGraspNet, ModelConfig


def targets(counts, seed=0):
    g = torch.Generator().manual_seed(seed)
    out = []
    for k in counts:
        grasps = torch.stack([0.3 + 0.4 * torch.rand(k, generator=g),      # cx
                              0.3 + 0.4 * torch.rand(k, generator=g),      # cy
                              0.05 + 0.1 * torch.rand(k, generator=g),     # w
                              0.05 + 0.1 * torch.rand(k, generator=g),     # h
                              0.02 + 0.03 * torch.rand(k, generator=g),    # fgw
                              torch.rand(k, generator=g),                  # angle
                              torch.tensor([0.125, 0.375, 0.625, 0.875])[torch.randint(0, 4, (k,), generator=g)]],
                             1)
        out.append({"labels": torch.randint(0, 23, (k,), generator=g), "grasps": grasps})
    return out


def test_layout_and_group_sizes():
    t = targets([3, 5, 0])
    dn = denoising.build_dn_queries(t, num_queries=7, num_classes=23, dn_number=100)
    groups, m = dn.meta["num_groups"], dn.meta["max_gt"]
    assert (groups, m) == (100 // 10, 5)
    assert dn.meta["pad_size"] == 2 * groups * m == dn.labels.shape[1] == dn.references.shape[1]
    for b, k in enumerate([3, 5, 0]):
        qi, ti = dn.meta["pos_idx"][b]
        assert len(qi) == len(ti) == groups * k
        # positives then negatives of each group: slots g*2M + [0, k) and g*2M + M + [0, k)
        expect = [g * 2 * m + j for g in range(groups) for j in range(k)]
        assert qi.tolist() == expect and ti.tolist() == list(range(k)) * groups
        assert dn.meta["neg_idx"][b].tolist() == [e + m for e in expect]
    # image 2 has no grasps: all its slots are padding
    assert (dn.labels[2] == 23).all()
    # no grasps in the whole batch: no DN queries
    assert denoising.build_dn_queries(targets([0, 0]), 7, 23) is None


def test_noise_bounds_per_component():
    torch.manual_seed(0)
    t = targets([50], seed=1)[0]
    gt = t["grasps"].repeat(20, 1)
    n = len(gt)
    for negative in (False, True):
        neg = torch.full((n,), negative)
        out = denoising.noise_grasps(gt, neg, box_noise_scale=0.4, angle_deg=30.0, gaw_noise=0.125)
        w, h, f = gt[:, 2], gt[:, 3], gt[:, 4]
        bounds = 0.4 * 0.5 * torch.stack([w, h, w, h, f], 1)
        r = (out[:, :5] - gt[:, :5]).abs() / bounds
        da = torch.remainder(out[:, 5] - gt[:, 5], 1.0)
        da = torch.minimum(da, 1 - da) * 180.0                       # degrees
        dg = (out[:, 6] - gt[:, 6]).abs()
        if not negative:
            assert (r < 1 + 1e-5).all()
            assert (da < 30.0 + 1e-3).all()
            assert (dg < 0.125 + 1e-6).all()
        else:
            assert (r >= 1 - 1e-5).all() and (r < 2 + 1e-5).all()
            assert (da >= 30.0 - 1e-3).all() and (da <= 90.0 + 1e-3).all()
            assert (dg >= 0.125 - 1e-6).all() and (dg < 0.375 + 1e-6).all()
        assert ((out >= 0) & (out <= 1)).all()
        # the noise is spread over its range, not stuck at one value
        assert r.std() > 0.2 and da.std() > 5.0


def test_label_noise_ratio():
    torch.manual_seed(0)
    lab = torch.zeros(20000, dtype=torch.int64)
    out = denoising.noise_labels(lab, num_classes=23, ratio=0.5)
    # replaced with probability 0.25, and a replacement is class 0 again 1/23 of the time
    assert (out != 0).float().mean().item() == pytest.approx(0.25 * 22 / 23, abs=0.01)


def test_attention_mask_blocks_groups_and_matching():
    pad, groups, q = 12, 3, 4
    mask = denoising.attention_mask(pad, groups, q)
    s = pad // groups
    for i in range(pad + q):
        for j in range(pad + q):
            gi, gj = (i // s if i < pad else None), (j // s if j < pad else None)
            if i >= pad:                 # matching query: sees matching queries only
                allowed = j >= pad
            else:                        # DN query: its own group and the matching queries
                allowed = j >= pad or gi == gj
            assert mask[i, j].item() == (not allowed), (i, j)


def tiny_config(**kw):
    return ModelConfig.preset("cpu", input_size=(64, 96), num_queries=10, hidden_dim=32, nheads=2,
                              dim_feedforward=64, backbone_widths=(8, 8, 16, 16), **kw)


@pytest.mark.slow  # over 5 s on 2 cores
@pytest.mark.parametrize("attention", ["dense", "deformable"])
def test_perturbing_a_dn_query_leaks_nowhere(attention):
    torch.manual_seed(0)
    m = AdapGraspNet(tiny_config(attention=attention, dn_number=12))
    m.train()
    for mod in m.modules():              # batch-norm statistics would couple the two runs otherwise
        if isinstance(mod, torch.nn.BatchNorm2d):
            mod.eval()
    images = torch.rand(1, 3, 64, 96)
    t = targets([2], seed=3)
    torch.manual_seed(5)
    a = m(images, t)
    meta = a["dn_meta"]
    s = meta["pad_size"] // meta["num_groups"]
    assert meta["num_groups"] == 3
    # the same noise again, but with group 0's first query changed (content and reference)
    torch.manual_seed(5)
    dn = denoising.build_dn_queries(t, 10, 23, 12)
    dn.references[0, 0] = torch.tensor([0.9, 0.1, 0.3, 0.3, 0.2, 0.7, 0.1])
    dn.labels[0, 0] = 7
    orig = denoising.build_dn_queries
    denoising.build_dn_queries = lambda *args, **kw: dn
    try:
        b = m(images, t)
    finally:
        denoising.build_dn_queries = orig
    for la, lb in zip([*a["aux"], a], [*b["aux"], b]):   # matching queries unchanged in every layer
        torch.testing.assert_close(la["logits"], lb["logits"], rtol=0, atol=1e-5)
        torch.testing.assert_close(la["grasps"], lb["grasps"], rtol=0, atol=1e-5)
    last_a, last_b = a["dn"][-1], b["dn"][-1]
    # other groups unchanged, the perturbed group changed
    torch.testing.assert_close(last_a["logits"][:, s:], last_b["logits"][:, s:], rtol=0, atol=1e-5)
    assert (last_a["logits"][:, 1:s] - last_b["logits"][:, 1:s]).abs().max() > 1e-4


@pytest.mark.slow  # over 5 s on 2 cores
def test_dn_disabled_at_inference_and_by_flag():
    torch.manual_seed(0)
    t = targets([2])
    m = AdapGraspNet(tiny_config())
    m.eval()
    assert "dn" not in m(torch.rand(1, 3, 64, 96), t)
    m2 = AdapGraspNet(tiny_config(use_dn=False))
    m2.train()
    assert "dn" not in m2(torch.rand(1, 3, 64, 96), t) and m2.label_enc is None
