"""Pixel-wise baselines (`adapgrasp_lite.models.baselines`): label conversion, peak decoding, the detector contract.

Expectations are independent of the code under test: shapely decides which pixel centres lie
in a rectangle, hand-made images fix where the peaks are, and decoding must return the grasp
that painted a map (the round trip the GG-CNN lineage relies on).
"""
from __future__ import annotations

import numpy as np
import pytest
import torch
from shapely import contains_xy
from shapely.geometry import Polygon

from adapgrasp_lite.models import baselines as B
from adapgrasp_lite.core import grasp as G
from adapgrasp_lite.models.baselines import maps as M


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """These tensors are tiny: one thread is faster than two and immune to a loaded machine."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _grasp(x, y, w, h, deg, fgw, gaw):
    return np.array([[x, y, w, h, G.fold_angle(np.radians(deg)), fgw, gaw]])


# --- label conversion ---------------------------------------------------------------------------

def test_painted_pixels_are_the_central_third_shapely_oracle():
    g = _grasp(40.3, 30.7, 45.0, 12.0, 33.0, 30.0, 0.625)
    m = M.grasps_to_maps(g, (64, 80), (64, 80))
    compact = g.copy()
    compact[0, G.W] = 15.0  # a third of w along the axis, full h across
    poly = Polygon(G.to_corners(compact)[0])
    yy, xx = np.mgrid[0:64, 0:80]
    want = contains_xy(poly, xx + 0.5, yy + 0.5)
    assert want.sum() > 50
    assert np.array_equal(m["quality"] > 0, want)
    assert np.allclose(m["quality"][want], 0.625)
    assert np.allclose(m["cos"][want], np.cos(2 * g[0, G.THETA]))
    assert np.allclose(m["sin"][want], np.sin(2 * g[0, G.THETA]))
    assert np.allclose(m["width"][want], 45.0 / 200.0) and np.allclose(m["fgw"][want], 30.0 / 200.0)
    for k in M.MAP_NAMES:
        assert np.all(m[k][~want] == 0), k


def test_scaled_maps_paint_in_map_pixels_and_original_units():
    g = _grasp(320.0, 240.0, 120.0, 40.0, 0.0, 60.0, 0.875)
    m = M.grasps_to_maps(g, (120, 160), (480, 640), max_width=100.0)
    rows, cols = np.nonzero(m["quality"])
    # centre (80, 60) in map pixels; 40 px / 4 = 10 map px along x, 40 px / 4 = 10 across
    assert (cols.min(), cols.max()) == (75, 84) and (rows.min(), rows.max()) == (55, 64)
    assert np.allclose(m["width"][rows, cols], 1.2) and np.allclose(m["fgw"][rows, cols], 0.6)


def test_higher_gaw_wins_where_grasps_overlap_in_any_order():
    lo = _grasp(40, 30, 60, 20, 0, 40, 0.125)
    hi = _grasp(44, 30, 60, 20, 90, 30, 0.875)
    for g in (np.vstack([lo, hi]), np.vstack([hi, lo])):
        m = M.grasps_to_maps(g, (64, 80), (64, 80))
        assert m["quality"][30, 43] == pytest.approx(0.875)
        assert m["cos"][30, 43] == pytest.approx(-1.0)  # the 90 deg grasp: cos(180 deg)
        assert m["fgw"][30, 43] == pytest.approx(30 / 200)
        # pixels only the low grasp covers keep it
        assert m["quality"][30, 32] == pytest.approx(0.125)


def test_tiny_grasp_marks_its_centre_pixel_and_empty_gives_zeros():
    m = M.grasps_to_maps(_grasp(401.0, 203.0, 6.0, 3.0, 10, 5, 0.375), (120, 160), (480, 640))
    assert np.count_nonzero(m["quality"]) == 1 and m["quality"][50, 100] == pytest.approx(0.375)
    e = M.grasps_to_maps(np.zeros((0, 7)), (12, 16), (480, 640))
    assert all(v.shape == (12, 16) and not v.any() for v in e.values())


def test_bad_input_is_rejected_with_a_clear_error():
    with pytest.raises(ValueError, match="shape"):
        M.grasps_to_maps(np.zeros((2, 5)), (8, 8), (8, 8))
    with pytest.raises(ValueError, match="grasp 1"):
        M.grasps_to_maps(np.vstack([_grasp(4, 4, 4, 4, 0, 2, .5), _grasp(np.nan, 4, 4, 4, 0, 2, .5)]), (8, 8), (8, 8))
    with pytest.raises(ValueError, match="out_size"):
        M.grasps_to_maps(_grasp(4, 4, 4, 4, 0, 2, .5), (0, 8), (8, 8))
    with pytest.raises(KeyError, match="fgw"):
        M.maps_to_grasps({k: np.zeros((4, 4)) for k in M.MAP_NAMES[:4]}, (4, 4))


# --- peak finding -------------------------------------------------------------------------------

def test_peak_local_max_on_a_hand_made_image():
    img = np.zeros((20, 30))
    img[5, 5] = 1.0
    img[5, 8] = 0.9      # within 3 px of the higher peak: suppressed
    img[15, 25] = 0.7
    img[10:12, 14:16] = 0.5  # a 2x2 plateau: one peak
    img[18, 2] = 0.05    # below the threshold
    p = M.peak_local_max(img, min_distance=3, threshold_abs=0.1)
    assert p.tolist() == [[5, 5], [15, 25], [10, 14]]
    assert M.peak_local_max(img, min_distance=1, threshold_abs=0.1).tolist()[:2] == [[5, 5], [5, 8]]
    assert M.peak_local_max(img, min_distance=3, threshold_abs=0.1, num_peaks=2).tolist() == [[5, 5], [15, 25]]
    assert M.peak_local_max(np.zeros((4, 4)), 1, 0.1).shape == (0, 2)


# --- decoding: a rendered map decodes back to the grasp that painted it ---------------------------

@pytest.mark.parametrize("deg", [0.0, 30.0, -45.0, 89.5, -89.5, -90.0, 75.0])
def test_round_trip_at_full_resolution(deg):
    g = _grasp(60.0, 45.0, 90.0, 30.0, deg, 55.0, 0.875)
    m = M.grasps_to_maps(g, (100, 120), (100, 120))
    out, score = M.maps_to_grasps(m, (100, 120))
    assert len(out) == 1
    d = out[0]
    assert abs(d[G.X] - 60.0) <= 1.0 and abs(d[G.Y] - 45.0) <= 1.0
    assert np.degrees(G.angle_diff(d[G.THETA], g[0, G.THETA])) < 1.0
    assert -np.pi / 2 <= d[G.THETA] < np.pi / 2
    assert d[G.W] == pytest.approx(90.0, abs=1.0) and d[G.FGW] == pytest.approx(55.0, abs=1.0)
    assert d[G.H] == pytest.approx(0.5 * d[G.W])
    assert d[G.GAW] == pytest.approx(0.875, abs=1e-3) and score[0] == d[G.GAW]


@pytest.mark.parametrize("deg", [12.0, 88.0, -88.0])
def test_round_trip_from_model_resolution_to_original_pixels(deg):
    g = _grasp(250.0, 310.0, 140.0, 40.0, deg, 80.0, 0.625)
    m = M.grasps_to_maps(g, (120, 160), (480, 640))
    out, _ = M.maps_to_grasps(m, (480, 640))
    assert len(out) == 1
    assert abs(out[0, G.X] - 250.0) <= 4.0 and abs(out[0, G.Y] - 310.0) <= 4.0  # one map pixel
    assert np.degrees(G.angle_diff(out[0, G.THETA], g[0, G.THETA])) < 1.0
    assert out[0, G.W] == pytest.approx(140.0, abs=1.0) and out[0, G.GAW] == pytest.approx(0.625, abs=1e-3)


def test_decoding_commutes_with_a_horizontal_flip():
    gs = np.vstack([_grasp(40.0, 30.0, 60.0, 20.0, 80.0, 40.0, 0.875),
                    _grasp(100.0, 70.0, 66.0, 18.0, -20.0, 30.0, 0.625)])
    m = M.grasps_to_maps(gs, (96, 128), (96, 128))
    flipped = {k: v[:, ::-1].copy() * (-1.0 if k == "sin" else 1.0) for k, v in m.items()}
    a, _ = M.maps_to_grasps(m, (96, 128))
    b, _ = M.maps_to_grasps(flipped, (96, 128))
    # the flipped maps are the maps of the flipped grasps ...
    mf = M.grasps_to_maps(G.hflip(gs, 128), (96, 128), (96, 128))
    assert all(np.abs(mf[k] - flipped[k]).max() < 1e-6 for k in M.MAP_NAMES)
    # ... and decode to the flipped decoded grasps (order by score, then position, may differ)
    a_f = G.hflip(a, 128)
    order_a, order_b = np.lexsort((a_f[:, 0], -a_f[:, 6])), np.lexsort((b[:, 0], -b[:, 6]))
    a_f, b = a_f[order_a], b[order_b]
    assert len(a) == len(b) == 2
    assert np.abs(a_f[:, :2] - b[:, :2]).max() <= 1.0
    assert np.degrees(G.angle_diff(a_f[:, 4], b[:, 4])).max() < 1.0
    assert np.allclose(a_f[:, [2, 5, 6]], b[:, [2, 5, 6]], atol=1e-6)


def test_decoded_fgw_never_exceeds_w_and_scores_are_sorted():
    rng = np.random.default_rng(0)
    m = {k: rng.uniform(0, 1, (40, 50)) for k in M.MAP_NAMES}
    m["fgw"] = m["width"] + 0.5  # a network may predict FGW > w
    out, s = M.maps_to_grasps(m, (80, 100), quality_sigma=0.0, min_distance=1, threshold=0.0, num_peaks=None)
    assert len(out) > 5
    assert np.all(out[:, G.FGW] <= out[:, G.W]) and np.all(out[:, G.FGW] >= 1.0)
    assert np.all(np.diff(s) <= 0) and np.all((s >= 0) & (s <= 1))


# --- the detector contract --------------------------------------------------------------------------

def test_default_config_and_unknown_names():
    for n in B.NAMES:
        c = B.default_config(n)
        assert c["name"] == n and len(c["input_size"]) == 2 and {"lr", "batch_size"} <= set(c)
        c["lr"] = -1
        assert B.default_config(n)["lr"] > 0  # a fresh dict every time
    assert B.default_config("ggcnn")["loss"] == "mse" and B.default_config("grcnn")["loss"] == "smooth_l1"
    with pytest.raises(ValueError, match="unknown baseline 'yolo'"):
        B.default_config("yolo")
    with pytest.raises(ValueError, match="loss"):
        B.build("ggcnn", {"loss": "l3"})


def _batch(h0=96, w0=128):
    g = torch.tensor([[64.0, 48.0, 60.0, 20.0, 0.4, 40.0, 0.875], [30.0, 70.0, 40.0, 16.0, -1.2, 20.0, 0.375]])
    return [{"grasps": g, "labels": torch.zeros(2, dtype=torch.int64), "orig_size": torch.tensor([h0, w0]),
             "image_id": "a"},
            {"grasps": torch.zeros((0, 7)), "labels": torch.zeros(0, dtype=torch.int64),
             "orig_size": torch.tensor([h0, w0]), "image_id": "b"}]


@pytest.mark.parametrize("name", B.NAMES)
def test_forward_loss_backward_predict(name):
    torch.manual_seed(0)
    det = B.build(name, {"input_size": [48, 64]})
    x = torch.rand(2, 3, 48, 64)
    assert det(x).shape == (2, 5, 48, 64)
    losses = det.loss(x, _batch())
    assert set(losses) == {"loss"} | {f"loss_{k}" for k in M.MAP_NAMES}
    total = sum(v for k, v in losses.items() if k != "loss")
    assert torch.isfinite(losses["loss"]) and torch.allclose(losses["loss"], total)
    losses["loss"].backward()
    assert all(p.grad is not None for p in det.parameters() if p.requires_grad)
    preds = det.predict(x, [(96, 128), (96, 128)], threshold=0.0, topk=3)
    assert len(preds) == 2
    for p in preds:
        assert p["grasps"].dtype == np.float64 and p["grasps"].shape[1] == 7 and len(p["grasps"]) <= 3
        assert p["scores"].dtype == np.float64 and np.all(np.diff(p["scores"]) <= 0)
        assert p["labels"].dtype == np.int64 and np.all(p["labels"] == -1)
    # the config rebuilds the same architecture
    again = B.build(name, det.config)
    assert again.state_dict().keys() == det.state_dict().keys()


def test_targets_are_checked_with_the_image_named():
    det = B.build("ggcnn", {"input_size": [24, 32]})
    bad = _batch()
    bad[1]["grasps"] = torch.zeros((1, 5))
    with pytest.raises(ValueError, match=r"target 1 \(b\)"):
        det.loss(torch.rand(2, 3, 24, 32), bad)


@pytest.mark.parametrize("name", B.NAMES)
def test_a_baseline_learns_to_find_a_painted_grasp(name):
    """Overfitting one image: after a few dozen Adam steps the top prediction is the labelled grasp."""
    torch.manual_seed(0)
    det = B.build(name, {"input_size": [48, 64]})
    img = torch.full((1, 3, 48, 64), 0.2)
    img[:, :, 18:30, 20:44] = 0.9  # a bright bar under the grasp
    t = [{"grasps": torch.tensor([[128.0, 96.0, 96.0, 40.0, 0.0, 60.0, 0.875]]),
          "labels": torch.zeros(1, dtype=torch.int64), "orig_size": torch.tensor([192, 256]), "image_id": "x"}]
    opt = torch.optim.Adam(det.parameters(), lr=3e-3)
    first = None
    for _ in range(60):
        loss = det.loss(img, t)["loss"]
        first = float(loss.detach()) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss.detach()) < 0.5 * first
    p = det.predict(img, [(192, 256)], threshold=0.1)[0]
    assert len(p["grasps"]) >= 1
    top = p["grasps"][0]
    assert abs(top[G.X] - 128.0) < 16 and abs(top[G.Y] - 96.0) < 16


def test_predicted_h_is_the_mean_jaw_size_of_the_training_labels():
    det = B.build("ggcnn", {"input_size": [48, 64]})
    x = torch.rand(2, 3, 48, 64)
    det.eval()
    before = det.predict(x, [(96, 128)] * 2, threshold=-1.0)[0]["grasps"]
    if len(before):
        assert np.allclose(before[:, G.H], 0.5 * before[:, G.W])  # untrained: GG-CNN's h = w / 2
    det.train()
    det.loss(x, _batch())  # labels with h 20 and 16
    assert det.jaw_size() == pytest.approx(18.0)
    det.eval()
    det.loss(x, _batch())  # evaluation losses do not count
    assert det.jaw_size() == pytest.approx(18.0)
    with torch.no_grad():
        det.net.heads.heads[0].bias.fill_(0.9)  # force peaks
    g = det.predict(x, [(96, 128)] * 2, threshold=0.0)[0]["grasps"]
    assert len(g) and np.allclose(g[:, G.H], 18.0)
    again = B.build("ggcnn", det.config)
    again.load_state_dict(det.state_dict())  # the statistic travels with the weights
    assert again.jaw_size() == pytest.approx(18.0)
    assert B.build("ggcnn", {**det.config, "h_mode": "ratio"}).jaw_size() is None


def test_fit_to_crops_and_pads_at_the_far_edges():
    x = torch.arange(12.0).view(1, 1, 3, 4)
    assert torch.equal(B.nets.fit_to(x, (2, 3)), x[..., :2, :3])
    y = B.nets.fit_to(x, (4, 6))
    assert y.shape == (1, 1, 4, 6) and torch.equal(y[..., :3, :4], x)
    assert torch.equal(y[..., 3, :4], x[..., 2, :]) and torch.equal(y[..., :3, 5], x[..., :, 3])


@pytest.mark.parametrize("name", B.NAMES)
def test_outputs_stay_aligned_with_the_input(name):
    """Translation equivariance: shifting the input by the net's total stride shifts the maps alike
    (interior pixels; a resized output would drift by up to the size mismatch)."""
    torch.manual_seed(0)
    det = B.build(name, {"input_size": [48, 64]}).eval()
    stride = {"ggcnn": 12, "grcnn": 4, "tfgrasp": 8}[name]
    x = torch.zeros(1, 3, 48, 100)
    x[..., 16:32, 30:44] = torch.rand(3, 16, 14)
    shifted = torch.roll(x, stride, dims=-1)
    with torch.no_grad():
        a, b = det(x), det(shifted)
    assert a.shape[-2:] == (48, 100)
    if name == "tfgrasp":  # global attention with absolute positions: equivariant only up to the encoding
        return
    assert torch.allclose(a[..., 20:80], b[..., 20 + stride:80 + stride], atol=1e-5)


def test_map_statistics_compares_prediction_and_target_on_painted_pixels():
    det = B.build("ggcnn", {"input_size": [48, 64]})
    with torch.no_grad():
        for h in det.net.heads.heads:
            h.weight.zero_()
            h.bias.fill_(0.25)  # every map predicts 0.25 everywhere
    st = det.map_statistics(torch.rand(2, 3, 48, 64), _batch())
    m = det.target_maps(_batch(), (48, 64))[:, 0]
    assert st["painted_fraction"] == pytest.approx(float((m > 0).float().mean()))
    assert st["target_quality"] == pytest.approx(float(m[m > 0].mean()))
    assert st["predicted_quality"] == pytest.approx(0.25) and st["predicted_background"] == pytest.approx(0.25)
    assert st["predicted_max"] == pytest.approx(0.25)


def test_painted_weighting_balances_quality_and_ignores_background_maps():
    from adapgrasp_lite.models.baselines.detector import painted_losses

    target = torch.zeros(1, 5, 2, 2)
    target[0, :, 0, 0] = torch.tensor([0.875, 1.0, 0.0, 0.3, 0.2])    # one painted pixel
    pred = torch.zeros(1, 5, 2, 2)
    pred[0, 0] = torch.tensor([[0.375, 0.1], [0.2, 0.3]])             # quality
    pred[0, 1:, 1, 1] = 5.0                                            # junk where nothing is painted
    mse = torch.nn.functional.mse_loss
    out = painted_losses(pred, target, mse)
    # quality: half the painted mean (0.5^2) + half the background mean ((0.01 + 0.04 + 0.09) / 3)
    assert float(out["loss_quality"]) == pytest.approx(0.5 * 0.25 + 0.5 * 0.14 / 3)
    # the other maps only at the painted pixel: (0 - 1)^2, 0, 0.3^2, 0.2^2; the junk is ignored
    assert [float(out[f"loss_{k}"]) for k in ("cos", "sin", "width", "fgw")] == pytest.approx([1.0, 0.0, 0.09, 0.04])
    # a batch with nothing painted: only the background quality term, the rest 0 (and in the graph)
    empty = painted_losses(pred.requires_grad_(), torch.zeros_like(target), mse)
    assert float(empty["loss_quality"]) == pytest.approx(0.5 * float((pred[0, 0] ** 2).mean()))
    assert float(empty["loss_width"]) == 0.0
    sum(empty.values()).backward()


def test_loss_weighting_is_checked():
    with pytest.raises(ValueError, match="loss_weighting"):
        B.build("ggcnn", {"loss_weighting": "some"})
    assert B.default_config("grcnn")["loss_weighting"] == "painted"
