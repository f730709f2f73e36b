"""The GAW ceiling (data/synth/ceiling.py): an oracle with the exact rectangles and the noise-free
GAW levels, on the book's generated dataset."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from adapgrasp_lite.core import grasp as G
from adapgrasp_lite.data.synth import annotate, ceiling


def test_the_noise_free_level_is_floor_of_four_times_the_score():
    # hand-computed: scores 0.1, 0.3, 0.6, 0.99 lie in quarters 0, 1, 2, 3
    got = annotate.gaw_from_score(np.array([0.1, 0.3, 0.6, 0.99]), None)
    assert got.tolist() == G.GAW_LEVELS.tolist()


def test_annotator_noise_moves_about_a_tenth_of_uniform_scores():
    # the figure: over uniform scores, 10.3 % of the labels differ from the noise-free level
    rng = np.random.default_rng(0)
    s = rng.uniform(0, 1, 200_000)
    differ = np.mean(annotate.gaw_from_score(s, rng) != annotate.gaw_from_score(s, None))
    assert differ == pytest.approx(0.103, abs=0.005)


def test_ceiling_on_the_book_test_split(book_dataset):
    c = ceiling.gaw_ceiling(book_dataset, "test")
    assert c["gp_labels"] == 1.0                     # the oracle's rectangles pass on every ground truth
    assert c["n_grasps"] > 100 and c["n_images"] > 10
    # the levels the annotators agree with, and the ceiling, are the same share up to neighbours
    assert 0.80 < c["level_agreement"] < 0.97
    assert c["gp"] == pytest.approx(c["level_agreement"], abs=0.02)


def test_a_scene_that_does_not_match_its_grasps_is_refused(book_dataset):
    path = sorted((book_dataset / "test_scene").glob("*.json"))[0]
    scene = json.loads(path.read_text())
    free = ceiling.noise_free_grasps(scene)
    stored = np.concatenate([np.asarray(o["grasps_px"]).reshape(-1, 7) for o in scene["objects"]])
    assert np.allclose(free[:, :6], stored[:, :6]) and set(free[:, 6]) <= set(G.GAW_LEVELS)
    scene["objects"][0]["grasps_px"][0][0] += 1.0    # one stored grasp moved by a pixel
    with pytest.raises(ValueError, match="do not match the stored ones"):
        ceiling.noise_free_grasps(scene)


def test_a_dataset_without_scene_files_is_named(tmp_path, book_dataset):
    shutil.copytree(book_dataset / "test_label", tmp_path / "test_label")
    with pytest.raises(FileNotFoundError, match="test_scene: no scene files"):
        ceiling.gaw_ceiling(tmp_path, "test")
