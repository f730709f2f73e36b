"""GAW as 4 levels (`ModelConfig.gaw_head="levels"`, issue 26 step 3): the head, its cross-entropy,
its matching cost, the argmax level the model outputs, a few training steps and their checkpoint,
and the refusals. The default ("regress") is covered by the existing model tests and the shipped-run
replay; the last test here checks that the shipped checkpoints still load."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

import tiny_detector
from adapgrasp_lite import cli
from adapgrasp_lite.core import grasp
from adapgrasp_lite.models import checkpoint, gaw_levels
from adapgrasp_lite.models.adapgrasp import AdapGraspNet, ModelConfig, config as config_mod, normalize_targets
from adapgrasp_lite.models.adapgrasp.heads import GraspHeads
from adapgrasp_lite.models.losses import image_terms
from adapgrasp_lite.models.matching import HungarianMatcher, cost_matrix
from adapgrasp_lite.training import evaluate, train

ROOT = Path(__file__).resolve().parents[1]
LEVELS = [0.125, 0.375, 0.625, 0.875]


def _tiny_cfg(**kw) -> ModelConfig:
    return ModelConfig.preset("cpu", input_size=(32, 48), backbone_widths=(8, 8, 16, 16), hidden_dim=16, nheads=2,
                              enc_layers=1, dec_layers=2, dim_feedforward=32, num_queries=8, dn_number=8,
                              gaw_head="levels", **kw)


def _targets():
    """Two images of 48 x 64 pixels: two grasps (GAW 0.375, 0.875), then one (GAW 0.125)."""
    return [{"grasps": torch.tensor([[20., 20, 10, 6, 0.3, 6, 0.375], [40, 30, 12, 6, -0.5, 8, 0.875]]),
             "labels": torch.tensor([0, 0]), "orig_size": (48, 64)},
            {"grasps": torch.tensor([[30., 25, 14, 5, 1.0, 7, 0.125]]), "labels": torch.tensor([0]),
             "orig_size": (48, 64)}]


def test_levels_are_the_grasp_levels_and_labels_map_to_their_own_index():
    assert gaw_levels.gaw_levels(torch.zeros(1)).tolist() == grasp.GAW_LEVELS.tolist() == LEVELS
    assert gaw_levels.level_index(torch.tensor([0.875, 0.125, 0.625, 0.375])).tolist() == [3, 0, 2, 1]


def test_head_shapes_argmax_output_and_expected_reference():
    torch.manual_seed(0)
    heads = GraspHeads(16, 5, "levels")
    torch.nn.init.normal_(heads.gaw_levels.layers[-1].weight)      # not the uniform start
    h, ref = torch.randn(2, 3, 16), torch.rand(2, 3, 7)
    g, nxt, logits = heads.refine(ref, h)
    assert g.shape == nxt.shape == (2, 3, 7) and logits.shape == (2, 3, 4)
    assert heads.delta(h).shape == (2, 3, 7) and not nxt.requires_grad
    p = torch.softmax(logits, -1)
    lv = torch.tensor(LEVELS)
    assert torch.equal(g[..., 6], lv[p.argmax(-1)])                              # the argmax level, exactly
    assert torch.allclose(nxt[..., 6], (p * lv).sum(-1))                        # the expectation
    assert torch.equal(g[..., :6], nxt[..., :6])
    assert "gaw.layers.0.weight" not in heads.state_dict() and "gaw_levels.layers.1.weight" in heads.state_dict()
    # "regress" is the head of before: no level logits, and the GAW is the refined reference
    _, _, none = GraspHeads(16, 5).refine(ref, h)
    assert none is None


def test_network_parts_carry_level_logits_and_dn_queries_use_them():
    torch.manual_seed(0)
    net = AdapGraspNet(_tiny_cfg())
    net.train()
    tg = normalize_targets(_targets())
    out = net.forward(torch.rand(2, 3, 32, 48), tg)
    q = net.cfg.num_queries
    assert out["gaw_logits"].shape == (2, q, 4)
    assert [a["gaw_logits"].shape for a in out["aux"]] == [(2, q, 4)]
    assert out["enc"]["gaw_logits"].shape == (2, q, 4)
    pad = out["dn_meta"]["pad_size"]
    assert pad > 0 and [d["gaw_logits"].shape for d in out["dn"]] == [(2, pad, 4)] * 2
    losses = net.criterion(out, tg)
    # at the start every GAW head is uniform: the CE of each matched / positive DN query is log 4
    assert float(losses["loss_gaw"]) == pytest.approx(math.log(4), rel=1e-6)
    losses["loss"].backward()
    assert net.heads.gaw_levels.layers[-1].weight.grad.abs().sum() > 0
    assert net.enc_heads.gaw_levels.layers[-1].weight.grad.abs().sum() > 0


def test_cross_entropy_against_a_hand_computed_value():
    # query 0: logits (0, ln 3, 0, 0) -> p = (1/6, 1/2, 1/6, 1/6), matched to GAW 0.375 (level 1): -ln 1/2
    # query 2: logits 0 -> p = 1/4 each, matched to GAW 0.875 (level 3): -ln 1/4; query 1 is unmatched
    gl = torch.tensor([[0.0, math.log(3), 0, 0], [9.0, 0, 0, 0], [0.0, 0, 0, 0]])
    grasps = torch.full((3, 7), 0.5)
    tgt = torch.tensor([[0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.375], [0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.875]])
    out = image_terms(torch.zeros(3, 2), grasps, torch.tensor([0, 1]), tgt, torch.tensor([0, 2]),
                      torch.tensor([0, 1]), 2, 0.25, 2.0, gaw_logits=gl)
    assert float(out["gaw"]) == pytest.approx((math.log(2) + math.log(4)) / 2, rel=1e-6)
    # the other terms do not see the logits: equal to those without the lever
    l1 = image_terms(torch.zeros(3, 2), grasps, torch.tensor([0, 1]), tgt, torch.tensor([0, 2]),
                     torch.tensor([0, 1]), 2, 0.25, 2.0)
    assert all(float(out[k]) == float(l1[k]) for k in ("cls", "box", "fgw", "angle"))
    assert float(l1["gaw"]) == pytest.approx((0.125 + 0.375) / 2)


def test_matching_cost_is_one_minus_the_level_probability():
    gl = torch.tensor([[math.log(3), 0.0, 0, 0], [0.0, 0, 0, 0]])   # p = (1/2, 1/6, 1/6, 1/6); 1/4 each
    tgt = torch.full((2, 7), 0.5)
    tgt[:, 6] = torch.tensor([0.125, 0.625])
    w = {"class": 0.0, "box": 0.0, "fgw": 0.0, "gaw": 2.0, "angle": 0.0}
    c, terms = cost_matrix(torch.zeros(2, 1), torch.full((2, 7), 0.5), torch.tensor([0, 0]), tgt, w, gaw_logits=gl)
    expect = torch.tensor([[1 - 1 / 2, 1 - 1 / 6], [1 - 1 / 4, 1 - 1 / 4]])
    assert torch.allclose(terms["gaw"], expect) and torch.allclose(c, 2 * expect)
    # the assignment follows the levels: query 0 is sure of level 3, query 1 of level 0
    m = HungarianMatcher(cost_class=0, cost_box=0, cost_fgw=0, cost_gaw=1, cost_angle=0)
    sure = torch.tensor([[[0.0, 0, 0, 20], [20.0, 0, 0, 0]]])
    tg = [{"labels": torch.tensor([0, 0]), "grasps": torch.tensor([[0.5] * 6 + [0.125], [0.5] * 6 + [0.875]])}]
    (pi, ti), = m(torch.zeros(1, 2, 1), torch.full((1, 2, 7), 0.5), tg, sure)
    assert dict(zip(pi.tolist(), ti.tolist())) == {0: 1, 1: 0}


def test_predict_returns_exact_level_values():
    torch.manual_seed(1)
    net = AdapGraspNet(_tiny_cfg()).eval()
    torch.nn.init.normal_(net.heads.gaw_levels.layers[-1].weight, std=1.0)
    res = net.predict(torch.rand(2, 3, 32, 48), [(48, 64)] * 2, topk=8)
    gaw = np.concatenate([r["grasps"][:, grasp.GAW] for r in res])
    assert len(gaw) == 16 and np.isin(gaw, LEVELS).all()
    with torch.no_grad():
        net.heads.gaw_levels.layers[-1].weight.zero_()
        net.heads.gaw_levels.layers[-1].bias.copy_(torch.tensor([0.0, 0, 3, 0]))
    res = net.predict(torch.rand(1, 3, 32, 48), [(48, 64)], topk=8)
    assert res[0]["grasps"][:, grasp.GAW].tolist() == [0.625] * 8


@pytest.fixture
def tiny_data(tmp_path):
    return tiny_detector.write_dataset(tmp_path / "data")


def _cfg_file(tmp_path, **kw) -> Path:
    p = tmp_path / "levels.json"
    p.write_text(json.dumps(_tiny_cfg(**kw).to_dict()))
    return p


def test_few_steps_train_save_load_and_evaluate(tiny_data, tmp_path):
    ck = train.train("adapgrasp", tiny_data, tmp_path / "run", config=str(_cfg_file(tmp_path)), epochs=1,
                     progress=False)
    row = train.read_log(tmp_path / "run")[0]
    assert np.isfinite(row["loss"]) and row["loss_gaw"] > 0
    saved = torch.load(ck, map_location="cpu", weights_only=True)
    assert saved["config"]["gaw_head"] == "levels"
    det = evaluate.load_detector(ck)
    assert det.cfg.gaw_head == "levels"
    for k, v in saved["model"].items():
        assert torch.equal(det.state_dict()[k], v), k
    res = evaluate.evaluate(det, tiny_data, "test")
    assert res["images"] == 2 and set(evaluate.METRIC_KEYS) <= set(res)
    g = det.predict(torch.rand(1, 3, 32, 48), [(48, 64)], topk=4)[0]["grasps"]
    assert np.isin(g[:, grasp.GAW], LEVELS).all()


def test_default_is_left_out_of_the_config_and_levels_are_recorded():
    assert config_mod.LEVERS["gaw_head"] == "regress"
    assert "gaw_head" not in ModelConfig.preset("cpu").to_dict()
    d = ModelConfig.preset("cpu", gaw_head="levels").to_dict()
    assert d["gaw_head"] == "levels" and ModelConfig.from_dict(d).gaw_head == "levels"


def test_bad_gaw_head_is_one_clear_line(tiny_data, tmp_path, capsys):
    with pytest.raises(ValueError, match=r"^ModelConfig.gaw_head must be 'regress' or 'levels', got 'soft'$"):
        ModelConfig.preset("cpu", gaw_head="soft")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**_tiny_cfg().to_dict(), "gaw_head": "soft"}))
    rc = cli.main(["train", "--model", "adapgrasp", "--config", str(bad), "--data", str(tiny_data),
                   "--out", str(tmp_path / "run"), "--profile", "smoke"])
    err = capsys.readouterr().err.strip()
    assert rc != 0 and len(err.splitlines()) == 1 and "gaw_head" in err and "soft" in err, err
    assert not (tmp_path / "run" / "checkpoint.pt").exists()


def test_uniform_gaw_of_no_fgw_gaw_is_refused_with_one_line(tiny_data, tmp_path):
    with pytest.raises(ValueError) as e:
        train.train("adapgrasp", tiny_data, tmp_path / "run", config=str(_cfg_file(tmp_path)), epochs=1,
                    fgw_gaw=False, progress=False)
    msg = str(e.value)
    assert "\n" not in msg and "0.5" in msg and "--no-fgw-gaw" in msg and "gaw_head" in msg, msg
    assert not (tmp_path / "run").exists()                 # refused with the settings, before any work
    # the loss refuses a GAW off the levels too (a caller that bypasses train)
    net = AdapGraspNet(_tiny_cfg())
    tg = normalize_targets(_targets())
    tg[1]["grasps"][0, 6] = 0.5
    with pytest.raises(ValueError, match=r"^target 1: GAW 0.5 is no GAW level .*gaw_head='levels'"):
        net.criterion(net.train().forward(torch.rand(2, 3, 32, 48), tg), tg)


@pytest.mark.parametrize("run", sorted(p.name for p in (ROOT / "runs" / "book").glob("adapgrasp*")
                                       if (p / "checkpoint.pt").exists()))
def test_shipped_regress_checkpoints_still_load(run):
    ck = checkpoint.load_checkpoint(ROOT / "runs" / "book" / run / "checkpoint.pt")
    assert "gaw_head" not in ck["config"]
    det = evaluate.load_detector(ROOT / "runs" / "book" / run / "checkpoint.pt")   # strict state-dict load
    assert det.cfg.gaw_head == "regress" and "heads.gaw.layers.1.weight" in det.state_dict()
