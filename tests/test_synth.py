"""AdapGrasp-Sim: the catalogue, the annotation invariants and physics, the generator's contracts."""
import json
import math
import os

import numpy as np
import pytest

from adapgrasp_lite.core import grasp as G
from adapgrasp_lite.sim import physics as sim
from adapgrasp_lite.core import mechanics
from adapgrasp_lite.data import datasets
from adapgrasp_lite.data import scan
from adapgrasp_lite.data import formats
from adapgrasp_lite.data.synth import annotate, generator, scene
from adapgrasp_lite.core import catalogue
from adapgrasp_lite.data.synth.stats import stats as dataset_stats
from adapgrasp_lite.data.synth import CATALOGUE, CATEGORY_NAMES, SEEN_IDS, UNSEEN_IDS

SHAPES = {"box": 3, "cyl": 2, "cylz": 2, "sphere": 1, "capsule": 2}


# ---- catalogue -------------------------------------------------------------------------------

def test_catalogue_table():
    assert len(CATALOGUE) == 22 and [c["id"] for c in CATALOGUE] == list(range(22))
    assert len(set(CATEGORY_NAMES)) == 22
    assert {c["group"] for c in CATALOGUE} == set(catalogue.GROUPS)
    assert len(UNSEEN_IDS) == 3 and not set(UNSEEN_IDS) & set(SEEN_IDS)
    assert sorted(UNSEEN_IDS + SEEN_IDS) == list(range(22))
    for c in CATALOGUE:
        assert 0 < c["mass"][0] <= c["mass"][1], c["name"]
        assert c["friction"] > 0 and c["spinning"] > 0 and c["stiffness"] > 0 and c["damping"] > 0, c["name"]
        assert c["damage_force"] > 0 and c["kind"] in ("rigid", "fragile", "soft"), c["name"]
        for pt in c["parts"]:
            assert len(pt["size"]) == SHAPES[pt["shape"]] and min(pt["size"]) > 0, c["name"]
        # the centre of mass lies on the object
        foot = annotate.object_footprint(c)
        assert foot[:, 0].min() < c["com_x"] < foot[:, 0].max(), c["name"]


def test_category_lookup_errors():
    assert catalogue.category("egg")["id"] == 16
    with pytest.raises(KeyError, match="unknown category"):
        catalogue.category("teapot")
    with pytest.raises(KeyError, match="out of range"):
        catalogue.category(22)


# ---- annotation ------------------------------------------------------------------------------

def _instance(cat, yaw=0.3, seed=0):
    return scene.instantiate(cat, np.random.default_rng(seed), (0.02, -0.01), yaw, str(cat), 1)


@pytest.mark.parametrize("cat", range(22))
def test_annotation_invariants(cat):
    obj = _instance(cat)
    go = annotate.object_grasps(obj, np.random.default_rng(1))
    assert len(go) >= 2, CATEGORY_NAMES[cat]
    contact, open_w, fgw, gaw = go[:, 4], go[:, 5], go[:, 6], go[:, 7]
    assert np.all(fgw > 0) and np.all(fgw < contact) and np.all(contact < open_w)
    assert np.all(open_w <= mechanics.GRIPPERS["compliant"].max_width)
    assert np.all(np.isin(gaw, G.GAW_LEVELS))
    gw = annotate.to_world(obj, go)
    if not obj["round"]:  # theta across the graspable axis
        np.testing.assert_allclose(G.angle_diff(gw[:, 3], obj["yaw"]), math.pi / 2, atol=1e-9)
    K, T = scene.sample_camera(np.random.default_rng(2))
    gp = annotate.to_image(gw, K, T, 0.02)
    assert np.all(gp[:, G.FGW] <= gp[:, G.W]) and np.all(gp[:, G.H] > 0)
    assert np.all((gp[:, G.THETA] >= -math.pi / 2) & (gp[:, G.THETA] < math.pi / 2))


def test_gaw_is_highest_at_the_centre_of_mass():
    obj = _instance(catalogue.category("screwdriver")["id"])
    go = annotate.object_grasps(obj, None)  # no annotator noise
    com = obj["profile"]["com"][0]
    d = np.abs(go[:, 0] - com)
    assert go[np.argmin(d), 7] == 0.875 and go[np.argmax(d), 7] == 0.125
    # farther from the centre of mass never scores higher (noise-free)
    order = np.argsort(d)
    assert np.all(np.diff(go[order, 7]) <= 0)


def test_annotators_average_then_quantise():
    rng = np.random.default_rng(0)
    out = annotate.gaw_from_score(np.array([0.0, 0.3, 0.6, 1.0]), rng)
    assert np.all(np.isin(out, G.GAW_LEVELS))
    np.testing.assert_array_equal(annotate.gaw_from_score(np.array([0.0, 0.3, 0.6, 1.0]), None),
                                  [0.125, 0.375, 0.625, 0.875])


def test_grip_force_rule_hand_computed():
    prof = {"mass": 0.2, "friction": 0.5, "stiffness": 1e5, "damage_force": 100.0, "kind": "rigid"}
    f_hold = mechanics.HOLD_MARGIN * 0.2 * mechanics.GRAVITY / (2 * 0.5)  # 4.905 N
    assert mechanics.grip_force_target(prof) == pytest.approx(max(f_hold, mechanics.FIRM_FORCE))
    soft = dict(prof, kind="soft", damage_force=6.0)
    assert mechanics.grip_force_target(soft) == pytest.approx(min(max(f_hold, mechanics.MIN_FORCE), 3.0))
    # squeeze = 2 F / k_c with k_c the series stiffness
    k_c = 1 / (1 / 1e5 + 1 / mechanics.GRIPPERS["compliant"].pad_stiffness)
    assert mechanics.squeeze_for_force(5.0, prof) == pytest.approx(2 * 5.0 / k_c)
    assert mechanics.force_for_squeeze(mechanics.squeeze_for_force(5.0, prof), prof) == pytest.approx(5.0)


def test_fgw_near_edges_for_fragile_and_deeper_for_rigid_heavy():
    """The paper's rule: soft or fragile light objects close little, rigid heavy ones further."""
    def squeeze(name):
        obj = _instance(catalogue.category(name)["id"])
        go = annotate.object_grasps(obj, None)
        return float(np.median(go[:, 4] - go[:, 6]))

    fragile = [squeeze(n) for n in ("cake", "strawberry", "plastic_cup", "egg")]
    rigid = [squeeze(n) for n in ("rolling_pin", "screwdriver", "peeler")]
    assert max(fragile) < min(rigid)


def test_annotated_fgw_gives_the_target_force_in_the_simulator():
    """Annotation and dynamics are one model: closing to FGW yields F = k_c * squeeze / 2."""
    for name in ("cake", "screwdriver"):
        obj = _instance(catalogue.category(name)["id"])
        gw = annotate.to_world(obj, annotate.object_grasps(obj, None))
        best = gw[np.argmax(gw[:, 6])]
        r = sim.run_grasp_trial(obj, 0, best[:3], best[3], best[4], final_width=best[5])
        target = mechanics.grip_force_target(obj["profile"])
        assert r.hold_force == pytest.approx(target, rel=0.2), name


# ---- scenes ------------------------------------------------------------------------------------

def test_scenes_respect_splits_and_limits():
    for i in range(12):
        s = scene.sample_scene(np.random.default_rng([5, i]), unseen=(i % 3 == 0))
        cats = [o["category"] for o in s["objects"]]
        assert 1 <= len(cats) <= (3 if i % 3 == 0 else 5)
        assert set(cats) <= set(UNSEEN_IDS if i % 3 == 0 else SEEN_IDS)
        assert max(cats.count(c) for c in cats) <= 2
        keys = [o["key"] for o in s["objects"]]
        assert len(set(keys)) == len(keys)


# ---- generator -------------------------------------------------------------------------------

def _files(root):
    out = {}
    for dp, _, fs in os.walk(root):
        for f in fs:
            p = os.path.join(dp, f)
            out[os.path.relpath(p, root)] = open(p, "rb").read()
    return out


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    root = tmp_path_factory.mktemp("sim") / "ds"
    generator.generate(root, images=10, seed=3, workers=2, progress=False)
    return root


def test_layout_and_official_format(small):
    meta = json.loads((small / "dataset.json").read_text())
    assert meta["complete"] and meta["settings"]["images"] == 10
    sizes = generator.split_sizes(10)
    assert sizes == {"train": 7, "val": 1, "test": 1, "unseen": 1}
    for split, n in sizes.items():
        for kind in generator.KINDS:
            assert len(list((small / f"{split}_{kind}").glob("[0-9]*"))) == n
    assert scan.scan_dataset(small) == []
    sc = json.loads((small / "train_scene" / "0000.json").read_text())
    g, lab = formats.load_adapgrasp_label(small / "train_label" / "0000.json")
    assert len(g) == sum(len(o["grasps_px"]) for o in sc["objects"])
    assert np.all(g[:, G.FGW] <= g[:, G.W] + 1e-9)
    c = G.to_corners(g)
    assert c[..., 0].min() >= 0 and c[..., 0].max() <= 639 and c[..., 1].min() >= 0 and c[..., 1].max() <= 479
    depth = np.load(small / "train_depth" / "0000.npy")
    assert depth.dtype == np.float32 and depth.shape == (480, 640)
    assert np.asarray(sc["K"]).shape == (3, 3) and np.asarray(sc["cam_to_world"]).shape == (4, 4)
    # the unseen split holds unseen categories only, the others none
    for split in ("train", "val", "test", "unseen"):
        for f in (small / f"{split}_label").glob("*.json"):
            _, lab = formats.load_adapgrasp_label(f)
            assert set(lab.tolist()) <= set(UNSEEN_IDS if split == "unseen" else SEEN_IDS)


def test_mask_ids_are_scene_objects(small):
    import cv2

    sc = json.loads((small / "train_scene" / "0001.json").read_text())
    mask = cv2.imread(str(small / "train_mask" / "0001.png"), cv2.IMREAD_UNCHANGED)
    assert mask.dtype == np.uint8
    assert set(np.unique(mask).tolist()) <= set(range(len(sc["objects"]) + 1))
    for o in sc["objects"]:  # every grasp centre of an object sits on or near its own mask
        for g in o["grasps_px"][:1]:
            u, v = int(round(g[0])), int(round(g[1]))
            assert (mask[max(v - 3, 0):v + 4, max(u - 3, 0):u + 4] == o["instance"]).any()


def test_same_seed_same_bytes_whatever_the_workers(small, tmp_path):
    other = tmp_path / "one_worker"
    generator.generate(other, images=10, seed=3, workers=1, progress=False)
    assert _files(other) == _files(small)


def test_skip_resume_and_refusals(small, tmp_path):
    root = tmp_path / "ds"
    generator.generate(root, images=4, seed=3, workers=1, progress=False)
    ref = _files(root)
    label = root / "train_label" / "0002.json"
    t0 = label.stat().st_mtime_ns
    generator.generate(root, images=4, seed=3, workers=1, progress=False)  # complete: skipped
    assert label.stat().st_mtime_ns == t0
    # an interrupted run: one image lost its label and a temporary file was left behind
    label.unlink()
    from adapgrasp_lite.util import temporaries

    (root / "train_img" / temporaries.temporary_name("0002.png", "tmp12345")).write_bytes(b"partial")
    meta = json.loads((root / "dataset.json").read_text())
    meta["complete"] = False
    (root / "dataset.json").write_text(json.dumps(meta))
    generator.generate(root, images=4, seed=3, workers=1, progress=False)
    assert _files(root) == ref
    with pytest.raises(ValueError, match="other settings"):
        generator.generate(root, images=4, seed=4, workers=1, progress=False)
    # the same request made by an older generator version is regenerated, not reused
    meta = json.loads((root / "dataset.json").read_text())
    meta["settings"]["version"] = 0
    (root / "dataset.json").write_text(json.dumps(meta))
    (root / "train_img" / "0000.png").write_bytes(b"old")
    generator.generate(root, images=4, seed=3, workers=1, progress=False)
    assert _files(root) == ref
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="not empty"):
        generator.generate(junk, images=4, seed=3, workers=1, progress=False)


def test_stats_counts(small):
    c = dataset_stats(small)
    assert c["total"]["images"] == 10
    n_obj = sum(len(json.loads(f.read_text())["objects"]) for f in small.glob("*_scene/*.json"))
    n_g = sum(len(formats.load_adapgrasp_label(f)[0]) for f in small.glob("*_label/*.json"))
    assert c["total"]["objects"] <= n_obj and c["total"]["grasps"] == n_g
    assert sum(c["gaw"].values()) == n_g
    assert sum(c["objects_per_image"].values()) == 10
    with pytest.raises(ValueError, match="no such folder"):
        dataset_stats(small / "missing")


def test_cli_errors_are_one_line(tmp_path, capsys):
    from adapgrasp_lite import cli

    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "x").write_text("x")
    assert cli.main(["data", "generate", "--out", str(junk), "--images", "10"]) == 2
    err = capsys.readouterr().err
    assert "not empty" in err and "Traceback" not in err
    assert cli.main(["data", "stats", str(tmp_path / "nothing")]) == 2


def test_concurrent_generators_of_one_folder_agree(small, tmp_path):
    """Two chapters calling ensure_dataset at once: the second waits for the first's lock."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    root = tmp_path / "shared"
    with ProcessPoolExecutor(2, mp_context=mp.get_context("spawn")) as ex:
        futs = [ex.submit(generator.generate, root, 4, 3, 1, False) for _ in range(2)]
        assert [str(f.result()) for f in futs] == [str(root)] * 2
    ref = generator.generate(tmp_path / "serial", images=4, seed=3, workers=1, progress=False)
    assert _files(root) == _files(ref)
