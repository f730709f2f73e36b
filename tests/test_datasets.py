"""Dataset formats: loaders against hand-computed conversions, every bad-input kind, the folder
scan and `adapgrasp data check`, and the torch Dataset (shapes, resize, flips)."""
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from adapgrasp_lite import cli
from adapgrasp_lite.data import datasets
from adapgrasp_lite.data import scan
from adapgrasp_lite.data import formats
from adapgrasp_lite.core import grasp

FIX = Path(__file__).resolve().parents[1] / "data" / "fixtures"
TINY = FIX / "adapgrasp_tiny"
BROKEN = FIX / "adapgrasp_broken"
D = np.radians


# ---- official labels -------------------------------------------------------------------------

def test_load_adapgrasp_label_conversions():
    g, lab, inst = formats.load_adapgrasp_label(TINY / "train_label" / "0000.json", return_instances=True)
    # [x, y, width_i, width_e, height, angle, rank] -> (x, y, w, h, theta, fgw, gaw)
    expected = np.array([
        [320, 240, 60, 20, -np.pi / 2, 40, 0.875],   # 90 deg folds to -90 deg; rank 4 -> 0.875
        [300, 240, 60, 20, -np.pi / 2, 45, 0.625],   # rank 3
        [150, 100, 50, 18, 0.0, 30, 0.375],          # key "3a": category 3, second instance
        [500, 380, 80, 25, -np.pi / 4, 70, 0.125],   # rank 1
    ])
    np.testing.assert_allclose(g, expected, atol=1e-12)
    assert g.dtype == np.float64 and lab.dtype == np.int64
    assert lab.tolist() == [3, 3, 3, 12] and inst.tolist() == [0, 0, 1, 0]


def test_angle_270_is_folded():
    g, lab = formats.load_adapgrasp_label(TINY / "train_label" / "0001.json")
    # 270 deg -> -90 deg; 135 deg -> -45 deg.
    np.testing.assert_allclose(g[:, grasp.THETA], [-np.pi / 2, -np.pi / 4], atol=1e-12)
    np.testing.assert_allclose(g[0, :2], [100.5, 200.25])
    assert lab.tolist() == [0, 21]


BAD = {  # fixture -> (key, index, message fragment); key None = a file-level problem
    "not_json.json": (None, None, "not valid JSON"),
    "not_object.json": (None, None, "must be a JSON object"),
    "unknown_key.json": ("3b", None, "unknown key"),
    "not_a_list.json": ("3", None, "must be a list of grasps"),
    "wrong_arity.json": ("3", 1, "needs 7 values"),
    "non_numeric.json": ("5", 0, "x is not a number"),
    "non_finite.json": ("5", 0, "y is not finite"),
    "rank_outside.json": ("7", 1, "rank must be an integer 1..4, got 5"),
    "rank_non_integer.json": ("7", 0, "rank must be an integer 1..4, got 2.5"),
    "fgw_exceeds_w.json": ("1", 0, "width_e (FGW) 70 exceeds width_i 60"),
    "fgw_nonpositive.json": ("1", 0, "width_e (FGW) must be > 0"),
    "negative_size.json": ("2", 0, "height must be > 0, got -5"),
    "zero_width.json": ("2", 0, "width_i must be > 0, got 0"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_label_names_file_key_index(name):
    key, index, fragment = BAD[name]
    path = FIX / "bad_labels" / name
    with pytest.raises(formats.DatasetError) as e:
        formats.load_adapgrasp_label(path)
    err = e.value
    assert isinstance(err, ValueError)
    assert (err.file, err.key, err.index) == (str(path), key, index)
    assert fragment in err.message
    where = f"{path}: " + ("" if key is None else f"{key}[{index}]: " if index is not None else f"{key}: ")
    assert str(err).startswith(where)


@pytest.mark.parametrize("key", ["23", "03", "3aa", "a", "-1", " 3", "3A"])
def test_unknown_keys(tmp_path, key):
    p = tmp_path / "0000.json"
    p.write_text(json.dumps({key: [[1, 1, 10, 5, 4, 0, 1]]}))
    with pytest.raises(formats.DatasetError, match="unknown key"):
        formats.load_adapgrasp_label(p)


@pytest.mark.parametrize("key, cat", [("0", 0), ("22", 22), ("22a", 22), ("10a", 10)])
def test_valid_keys(tmp_path, key, cat):
    p = tmp_path / "0000.json"
    p.write_text(json.dumps({key: [[1, 1, 10, 5, 4, 0, 1]]}))
    assert formats.load_adapgrasp_label(p)[1].tolist() == [cat]


def test_booleans_are_not_numbers(tmp_path):
    p = tmp_path / "0000.json"
    p.write_text(json.dumps({"1": [[1, 1, 10, 5, 4, 0, True]]}))
    with pytest.raises(formats.DatasetError, match=r"1\[0\]: rank is not a number"):
        formats.load_adapgrasp_label(p)


def test_save_load_round_trip(tmp_path):
    g = np.array([[320.25, 240, 60, 20, -np.pi / 2, 40, 0.875],
                  [300, 240.5, 60, 20, 0.3, 45.5, 0.625],
                  [150, 100, 50, 18, -0.7, 30, 0.375],
                  [500, 380, 80, 25, np.pi / 4, 80, 0.125]])
    labels, inst = np.array([3, 3, 3, 21]), np.array([0, 0, 1, 0])
    p = tmp_path / "out" / "0000.json"
    formats.save_adapgrasp_label(p, g, labels, inst)
    raw = json.loads(p.read_text())
    assert list(raw) == ["3", "3a", "21"]
    assert raw["3"][0] == [320.25, 240.0, 60.0, 40.0, 20.0, -90.0, 4]
    g2, l2, i2 = formats.load_adapgrasp_label(p, return_instances=True)
    np.testing.assert_allclose(g2, g, atol=1e-12)
    assert l2.tolist() == labels.tolist() and i2.tolist() == inst.tolist()
    assert not list(p.parent.glob(".*"))  # no temporary left behind


def test_save_refuses_what_the_format_cannot_hold(tmp_path):
    g = np.array([[10, 10, 20, 5, 0, 10, 0.875]] * 3)
    with pytest.raises(ValueError, match="at most 2 instances"):
        formats.save_adapgrasp_label(tmp_path / "a.json", g, [4, 4, 4], [0, 1, 2])
    with pytest.raises(ValueError, match="not one of the levels"):
        formats.save_adapgrasp_label(tmp_path / "a.json", [[10, 10, 20, 5, 0, 10, 0.5]], [4])
    with pytest.raises(ValueError, match="exceeds width_i"):
        formats.save_adapgrasp_label(tmp_path / "a.json", [[10, 10, 20, 5, 0, 30, 0.875]], [4])
    assert not (tmp_path / "a.json").exists()


# ---- Cornell and Jacquard ---------------------------------------------------------------------

def test_cornell_loader():
    g = formats.load_cornell_grasps(FIX / "cornell" / "pcd0100cpos.txt")
    nan = np.nan
    expected = np.array([
        [25, 25, 30, 10, 0.0, 30, nan],                # p0 (10,20) -> p1 (40,20): along +x
        # the NaN group is skipped
        [98, 105, 10, 4, -np.pi / 2, 10, nan],         # p0 -> p1 along +y: 90 deg folds to -90 deg
        [209, 213, 30, 10, np.arctan2(18, 24), 30, nan],  # 3-4-5 triangle: w 30, h 10
    ])
    np.testing.assert_allclose(g, expected, atol=1e-12)


def test_cornell_bad_input(tmp_path):
    p = tmp_path / "pcd0000cpos.txt"
    p.write_text("1 2\n3 4\n5 6\n")
    with pytest.raises(formats.DatasetError, match=r"line 3: 3 point lines is not a multiple of 4"):
        formats.load_cornell_grasps(p)
    p.write_text("1 2\n3 4\n5 x\n7 8\n")
    with pytest.raises(formats.DatasetError, match=r"pcd0000cpos.txt: line 3: not a number"):
        formats.load_cornell_grasps(p)
    p.write_text("1 2\n1 2\n1 2\n1 2\n")
    with pytest.raises(formats.DatasetError, match=r"line 1: degenerate rectangle"):
        formats.load_cornell_grasps(p)


def test_jacquard_loader():
    g = formats.load_jacquard_grasps(FIX / "jacquard" / "0_fixture_grasps.txt")
    nan = np.nan
    expected = np.array([
        [512, 300.5, 40, 15, D(-30), 40, nan],   # theta_ours = -theta
        [100, 900, 25.5, 10, D(-60), 25.5, nan],  # -(-120) = 120 deg folds to -60 deg
        [700, 700, 60, 20, D(-90), 60, nan],
    ])
    np.testing.assert_allclose(g, expected, atol=1e-12)


def test_jacquard_bad_input(tmp_path):
    p = tmp_path / "x_grasps.txt"
    p.write_text("1;2;3;4;5\n1;2;3;4\n")
    with pytest.raises(formats.DatasetError, match=r"line 2: expected 5 values, got 4"):
        formats.load_jacquard_grasps(p)
    p.write_text("1;2;3;-4;5\n")
    with pytest.raises(formats.DatasetError, match=r"line 1: w and h must be > 0"):
        formats.load_jacquard_grasps(p)


# ---- folder scan and the CLI ------------------------------------------------------------------

def test_scan_valid_folder():
    assert scan.scan_dataset(TINY) == []
    assert scan._scan(TINY)[1] == {"images": 3, "objects": 6, "grasps": 7,
                                   "splits": {"train": {"images": 2, "grasps": 6}, "val": {"images": 1, "grasps": 1}}}


def test_scan_reports_every_problem():
    problems = scan.scan_dataset(BROKEN)
    expected = [
        "train_img/notes.txt: unexpected file",
        "train_img/0001.png: no label train_label/0001.json",
        "train_img/0005.png: unreadable image",
        "train_label/0002.json: missing image train_img/0002.png",
        "train_label/0004.json: 3[0]: rank must be an integer 1..4",
        "train_label/0004.json: x: unknown key",
        "val_label: missing",
        "train_img/0003.png: image is 320x240, the others are 640x480",
        "train_label/0000.json: 3[1]: centre (700, 240) outside the 640x480 image",
    ]
    assert len(problems) == len(expected)
    for frag in expected:
        assert sum(f"{BROKEN}/{frag}" in p for p in problems) == 1, frag


def test_check_cli_ok(capsys):
    assert cli.main(["data", "check", str(TINY)]) == 0
    out = capsys.readouterr().out
    assert out.strip() == "3 images, 6 objects, 7 grasps"


def test_check_cli_problems(capsys):
    assert cli.main(["data", "check", str(BROKEN)]) == 1
    cap = capsys.readouterr()
    lines = cap.out.strip().splitlines()
    assert len(lines) == 9 and all(ln.startswith(str(BROKEN)) for ln in lines)
    assert "9 problem(s)" in cap.err and "Traceback" not in cap.err + cap.out


def test_check_cli_missing_path(capsys, tmp_path):
    assert cli.main(["data", "check", str(tmp_path / "nope")]) == 2
    cap = capsys.readouterr()
    assert "no such directory" in cap.err and cap.out == ""
    assert cli.main(["data", "check", str(TINY / "train_label" / "0000.json")]) == 2
    assert "not a directory" in capsys.readouterr().err


def test_check_cli_empty_folder(capsys, tmp_path):
    assert cli.main(["data", "check", str(tmp_path)]) == 1
    assert "no train/val/test/unseen folders" in capsys.readouterr().out


# ---- torch Dataset ----------------------------------------------------------------------------

def test_dataset_items():
    ds = datasets.AdapGraspDataset(TINY, "train", input_size=(120, 160))
    assert isinstance(ds, torch.utils.data.Dataset) and len(ds) == 2
    image, t = ds[0]
    assert image.shape == (3, 120, 160) and image.dtype == torch.float32
    assert 0.0 <= image.min() and image.max() <= 1.0 and image.max() > 0.5
    assert t["image_id"] == "0000" and t["orig_size"].tolist() == [480, 640]
    assert t["grasps"].dtype == torch.float32 and t["labels"].dtype == torch.int64
    g, lab = formats.load_adapgrasp_label(TINY / "train_label" / "0000.json")
    np.testing.assert_allclose(t["grasps"].numpy(), g, rtol=1e-6)  # original pixels, not resized
    assert t["labels"].tolist() == lab.tolist()
    # Pixel (row 60, col 80) of the 4x-reduced image is the mean of a 4x4 block (INTER_AREA);
    # the block at the centre of the tiny scene lies inside the object drawn at (320, 240).
    import cv2

    rgb = cv2.cvtColor(cv2.imread(str(TINY / "train_img" / "0000.png")), cv2.COLOR_BGR2RGB)
    np.testing.assert_allclose(image[:, 60, 80].numpy(), rgb[240:244, 320:324].reshape(-1, 3).mean(0) / 255,
                               atol=1e-6)


def test_collate():
    ds = datasets.AdapGraspDataset(TINY, "train", input_size=(48, 64))
    images, targets = datasets.collate([ds[0], ds[1]])
    assert images.shape == (2, 3, 48, 64) and len(targets) == 2
    assert [t["image_id"] for t in targets] == ["0000", "0001"]


def test_hflip_is_seeded_and_consistent():
    plain = datasets.AdapGraspDataset(TINY, "train", input_size=(120, 160))
    ds = datasets.AdapGraspDataset(TINY, "train", input_size=(120, 160), hflip=True, seed=3)
    patterns = []
    for epoch in range(12):
        ds.set_epoch(epoch)
        patterns.append(tuple(ds.flipped(i) for i in range(len(ds))))
    assert len(set(patterns)) > 1  # epochs differ
    again = datasets.AdapGraspDataset(TINY, "train", input_size=(120, 160), hflip=True, seed=3)
    again.set_epoch(5)
    ds.set_epoch(5)
    assert [again.flipped(i) for i in range(2)] == [ds.flipped(i) for i in range(2)]

    # Find an epoch where item 0 is flipped and compare it with the plain item.
    epoch = next(e for e, p in enumerate(patterns) if p[0])
    ds.set_epoch(epoch)
    image, t = ds[0]
    image0, t0 = plain[0]
    torch.testing.assert_close(image, torch.flip(image0, dims=[-1]))  # 4x INTER_AREA commutes with a flip
    g, g0 = t["grasps"].double().numpy(), t0["grasps"].double().numpy()
    # Flipping twice is the identity.
    np.testing.assert_allclose(grasp.hflip(g, 640), g0, atol=1e-4)
    # The flipped rectangles' corners are the mirrored corners x -> 640 - x (as point sets).
    c, c0 = grasp.to_corners(g), grasp.to_corners(g0)
    mirrored = c0.copy()
    mirrored[..., 0] = 640 - mirrored[..., 0]
    for k in range(len(g)):
        np.testing.assert_allclose(sorted(map(tuple, np.round(c[k], 3))), sorted(map(tuple, np.round(mirrored[k], 3))),
                                   atol=2e-3)
    # Everything but x and theta is unchanged.
    np.testing.assert_allclose(g[:, [grasp.Y, grasp.W, grasp.H, grasp.FGW, grasp.GAW]],
                               g0[:, [grasp.Y, grasp.W, grasp.H, grasp.FGW, grasp.GAW]])


def test_dataset_bad_folders(tmp_path):
    with pytest.raises(formats.DatasetError, match="test_img: missing"):
        datasets.AdapGraspDataset(TINY, "test")
    root = tmp_path / "d"
    shutil.copytree(TINY, root)
    (root / "train_img" / "0001.png").unlink()
    with pytest.raises(formats.DatasetError, match=r"0001.json: missing image train_img/0001.png"):
        datasets.AdapGraspDataset(root, "train")
    shutil.copy(FIX / "bad_labels" / "rank_outside.json", root / "val_label" / "0000.json")
    with pytest.raises(formats.DatasetError, match=r"val_label/0000.json: 7\[1\]: rank"):
        datasets.AdapGraspDataset(root, "val")
