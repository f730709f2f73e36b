"""The GAW ceiling of AdapGrasp-Sim: the GP an oracle reaches that knows each grasp's true level.

A label's GAW is the mean of `annotate.ANNOTATORS` simulated annotators, each reading the grasp's
affordance score with Gaussian error (`annotate.ANNOTATOR_NOISE`), snapped to a level
(`annotate.gaw_from_score`). So the label level differs from the noise-free level floor(4 * score)
for some grasps, and no detector, however good, can be right there more often than by chance.

The oracle predicts every ground-truth rectangle exactly (score 1) with its *noise-free* level. Its
GP (`metrics.evaluate`, the same rule as Table II's) is the ceiling of GP on that split: the share of
grasps whose label agrees with the truth, give or take an oracle rectangle that also passes on an
overlapping neighbour with the other level. The noise-free levels are recomputed from the scene files
the generator writes beside the labels (`{split}_scene/NNNN.json`: objects, profiles, camera), with
the annotation code itself and no noise (`object_grasps(obj, rng=None)`), and checked row by row
against the stored grasps.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from adapgrasp_lite.core import grasp as G
from adapgrasp_lite.core import mechanics, metrics
from adapgrasp_lite.data import formats
from adapgrasp_lite.data.synth import annotate

ALIGN_TOL_PX = 0.01   # stored grasps are rounded to 1e-3 px; recomputed ones must agree this well


def noise_free_grasps(scene: dict, gripper: str = "compliant") -> np.ndarray:
    """(N, 7) pixel grasps of a scene (its objects' `grasps_px`, in object order) with the GAW column
    replaced by the noise-free level. Raises ValueError when a recomputed grasp does not match the
    stored one (a scene written by other code)."""
    spec = mechanics.gripper_spec(gripper)
    K, T = np.asarray(scene["K"], dtype=np.float64), np.asarray(scene["cam_to_world"], dtype=np.float64)
    W, H = scene["image_size"]
    out = []
    for obj in scene["objects"]:
        stored = np.asarray(obj["grasps_px"], dtype=np.float64).reshape(-1, 7)
        gw = annotate.to_world(obj, annotate.object_grasps(obj, None, spec))
        gp = annotate.to_image(gw, K, T, spec.pad_size)
        gp = gp[annotate.inside_image(gp, W, H)]
        if gp.shape != stored.shape or (len(gp) and np.abs(gp[:, :6] - stored[:, :6]).max() > ALIGN_TOL_PX):
            raise ValueError(f"object {obj.get('name', '?')} (instance {obj.get('instance', '?')}): the "
                             f"recomputed grasps do not match the stored ones ({len(gp)} vs {len(stored)} rows)")
        out.append(np.concatenate([stored[:, :6], gp[:, 6:7]], axis=1))
    return np.concatenate(out) if out else G.empty()


def gaw_ceiling(data, split: str = "test") -> dict:
    """The oracle's GP on `split` of the dataset folder `data` (see the module docstring).

    Returns gp (the ceiling), gp_labels (the same oracle with the label levels: 1.0, the check that
    the rectangles alone pass), n_images, n_grasps, and level_agreement (the share of grasps whose
    label level is the noise-free level).
    """
    data = Path(data)
    scenes = sorted((data / f"{split}_scene").glob("*.json"))
    if not scenes:
        raise FileNotFoundError(f"{data / (split + '_scene')}: no scene files (the GAW ceiling needs the "
                                f"generator's scene files beside the labels)")
    truth, labelled, preds_true, preds_label = [], [], [], []
    for path in scenes:
        label = data / f"{split}_label" / path.name
        gts, _ = formats.load_adapgrasp_label(label)
        free = noise_free_grasps(json.loads(path.read_text()))
        if len(free) != len(gts) or (len(gts) and np.abs(np.sort(free[:, 0]) - np.sort(gts[:, 0])).max() > ALIGN_TOL_PX):
            raise ValueError(f"{label}: the label's grasps are not the scene's ({len(gts)} vs {len(free)})")
        order = np.lexsort((free[:, 1], free[:, 0]))
        gorder = np.lexsort((gts[:, 1], gts[:, 0]))
        free, gts = free[order], gts[gorder]
        truth.append(free[:, G.GAW])
        labelled.append(gts[:, G.GAW])
        preds_true.append({"grasps": np.concatenate([gts[:, :6], free[:, 6:7]], axis=1), "scores": np.ones(len(gts))})
        preds_label.append({"grasps": gts, "scores": np.ones(len(gts))})
    gt_list = [p["grasps"] for p in preds_label]
    t, lab = np.concatenate(truth), np.concatenate(labelled)
    return {"split": split, "gp": metrics.evaluate(preds_true, gt_list)["gp"],
            "gp_labels": metrics.evaluate(preds_label, gt_list)["gp"], "n_images": len(scenes),
            "n_grasps": int(len(t)), "level_agreement": float(np.mean(metrics.same_gaw_level(t, lab))) if len(t) else float("nan")}
