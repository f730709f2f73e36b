"""Evaluation and prediction of a trained detector: `adapgrasp evaluate` and `adapgrasp predict`.

    load_detector(RUN/checkpoint.pt)          -> detector in eval mode (CPU)
    predict_split(detector, data, split)      -> (predictions, ground truth, image ids)
    evaluate(detector, data, split)           -> GP, recall, FW-MAE, FW-MRE, top-1 (+ PR curve)

Predictions are made once at threshold 0 and every metric at `threshold` (0.5 by default) is
computed from them, so that the precision-recall curve costs no extra inference.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

from adapgrasp_lite.util import fileio
from adapgrasp_lite.core import grasp
from adapgrasp_lite.models.checkpoint import (
    CheckpointError,
    detector_from_checkpoint,
    load_checkpoint,
    resolve_checkpoint,
)

METRIC_KEYS = ("gp", "recall", "fw_mae", "fw_mre", "top1")
METRIC_NAMES = {"gp": "GP (%)", "recall": "recall (%)", "fw_mae": "FW-MAE (px)", "fw_mre": "FW-MRE (%)",
                "top1": "top-1 (%)"}
# `metrics` returns fractions for these; they are printed in percent
PERCENT = ("gp", "recall", "fw_mre", "top1")
PR_THRESHOLDS = np.round(np.linspace(0.0, 1.0, 101), 2)


def load_detector(checkpoint):
    """The detector stored in `checkpoint` (our format, weights_only), on the CPU, in eval mode."""
    checkpoint = resolve_checkpoint(checkpoint)
    ck = load_checkpoint(checkpoint)
    det = detector_from_checkpoint(ck, checkpoint)
    det.eval()
    det.checkpoint_info = {"path": str(checkpoint), "model_name": ck["model_name"], "epoch": ck["epoch"],
                           "settings": ck["settings"]}
    return det


def _device_of(module) -> torch.device:
    p = next(module.parameters(), None)
    return p.device if p is not None else torch.device("cpu")


@torch.no_grad()
def predict_split(detector, data=None, split: str = "test", batch_size: int = 8, dataset=None,
                  threshold: float = 0.0, topk: int | None = None):
    """Predictions over a split: (list of prediction dicts, list of (K, 7) ground-truth arrays, image ids).

    `dataset` (an AdapGraspDataset at the detector's input size) replaces `data`/`split` when given.
    """
    from adapgrasp_lite.data import datasets

    if dataset is None:
        dataset = datasets.AdapGraspDataset(data, split, input_size=tuple(detector.config["input_size"]),
                                            hflip=False)
    loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=0,
                                         collate_fn=datasets.collate)
    was = detector.training
    detector.eval()
    device = _device_of(detector)
    preds, gts, ids = [], [], []
    try:
        for images, targets in loader:
            sizes = [tuple(int(v) for v in t["orig_size"]) for t in targets]
            preds.extend(detector.predict(images.to(device), sizes, threshold=threshold, topk=topk))
            gts.extend(t["grasps"].numpy().astype(np.float64).reshape(-1, 7) for t in targets)
            ids.extend(t.get("image_id", "") for t in targets)
    finally:
        detector.train(was)
    for p, i in zip(preds, ids):
        check_finite(p, f"image {i}")
    return preds, gts, ids


class NonFiniteOutput(ValueError):
    """The model produced NaN or infinite scores or grasps: its weights or input are broken."""


def check_finite(pred: dict, where: str) -> dict:
    """`pred` unchanged when its scores and grasps are finite; NonFiniteOutput otherwise (a
    model that outputs NaN is an error, not "0 grasps")."""
    for key in ("scores", "grasps"):
        v = pred.get(key)
        if v is None or not len(v):
            continue
        a = v.detach().cpu().numpy() if torch.is_tensor(v) else np.asarray(v, dtype=np.float64)
        if key == "grasps":
            a = a[..., :6]  # GAW is nan for ground truth without a level; predictions carry one
        if not np.isfinite(a).all():
            raise NonFiniteOutput(f"the model output non-finite {key} ({where}); its weights are broken: retrain it")
    return pred


def evaluate(detector, data=None, split: str = "test", threshold: float = 0.5, batch_size: int = 8,
             dataset=None, pr_curve: bool = True, per_image: bool = False) -> dict:
    """GP, recall, FW-MAE, FW-MRE and top-1 of `detector` on a split (`metrics.evaluate`).

    Returns the metrics dict of `metrics.evaluate` at `threshold` (gp, recall, fw_mre, top1 as
    fractions, fw_mae in original pixels, None where a ratio has nothing to count) plus `images`, `split`,
    `threshold`, `inference_images_per_s` and, with `pr_curve`, `pr_curve` (lists of thresholds,
    precision, recall from `metrics.pr_curve`) and, with `per_image`, `per_image`: each image's
    counts at the thresholds of that curve (`metrics.encode_image_counts`), for a bootstrap over images.
    """
    from adapgrasp_lite.core import metrics

    t0 = time.perf_counter()
    preds, gts, _ = predict_split(detector, data, split, batch_size=batch_size, dataset=dataset)
    dt = time.perf_counter() - t0
    res = dict(metrics.evaluate(preds, gts, threshold=threshold))
    res.update(split=split, threshold=threshold, images=len(gts),
               inference_images_per_s=round(len(gts) / dt, 2) if dt > 0 else None)
    if pr_curve:
        pr = metrics.pr_curve(preds, gts, thresholds=PR_THRESHOLDS)
        res["pr_curve"] = {k: [_plain(x) for x in np.asarray(v).tolist()] for k, v in dict(pr).items()}
    if per_image:
        res["per_image"] = metrics.encode_image_counts(metrics.image_counts(preds, gts, PR_THRESHOLDS))
    return {k: _plain(v) for k, v in res.items()}


def recipe_scores(detector, dataset, batch_size: int = 8) -> dict:
    """The scores that tell training recipes apart (chapter "Training on a CPU"), threshold-free:
    GP at 50 % recall and best F1 (over every distinct score of the PR curve), top-1, and the
    quality of each image's top-|GT| predictions (`metrics.top_k_quality`: rectangle-correct share,
    GAW level given the rectangle, FW-MAE px over the GP-correct). Fractions; None where undefined.

    `dataset`: an AdapGraspDataset at the detector's input size (e.g. the val split of a set of
    another seed, or a Subset of the train split to tell underfitting from overfitting)."""
    from adapgrasp_lite.core import metrics

    preds, gts, _ = predict_split(detector, dataset=dataset, batch_size=batch_size)
    curve = metrics.pr_curve(preds, gts)
    q = metrics.top_k_quality(preds, gts)
    res = {"images": len(gts), "gp_at_recall50": metrics.precision_at_recall(curve, 0.5),
           "best_f1": metrics.best_f1(curve), "top1": metrics.top1_accuracy(preds, gts),
           "rect_correct": q["rect_correct"], "gaw_given_rect": q["gaw_given_rect"], "fw_mae": q["fw_mae"]}
    return {k: _plain(v) for k, v in res.items()}


def _plain(v):
    """numpy scalars -> Python numbers; nan (a ratio with nothing to count) -> None, valid JSON."""
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return None if not np.isfinite(v) else float(v)
    return v


def format_metrics(res: dict) -> str:
    """One line per metric, as `adapgrasp evaluate` prints them."""
    lines = []
    for k in METRIC_KEYS:
        v = res.get(k)
        if v is None:
            lines.append(f"{METRIC_NAMES[k]:<12}      n/a")
        else:
            lines.append(f"{METRIC_NAMES[k]:<12} {v * (100 if k in PERCENT else 1):8.2f}")
    return "\n".join(lines)


def evaluate_main(args) -> int:
    """`adapgrasp evaluate CHECKPOINT --data DIR --split S [--out FILE | -] [--force]`.

    The split name, the output (never an input, never inside the dataset, never a file that
    evaluate did not write unless --force: `outputs.Guard`), the checkpoint and the dataset
    (`data check`'s scan of the split, `scan.require_valid`) are checked before any inference;
    every failure is one line (`errors.fail`). `--out -` prints the metrics JSON on stdout."""
    from adapgrasp_lite.data import scan
    from adapgrasp_lite.data.formats import SPLITS
    from adapgrasp_lite.util import errors, outputs
    from adapgrasp_lite.training import results

    started = time.time()
    cmd = "evaluate"
    if args.split not in SPLITS:
        return errors.fail(cmd, f"--split must be one of {', '.join(SPLITS)}, got {args.split!r}", 2)
    try:
        ck_path = resolve_checkpoint(args.checkpoint)
        data = Path(args.data)
        if not data.is_dir():
            return errors.fail(cmd, f"dataset folder does not exist ({data})" if not data.exists()
                               else f"dataset folder is not a folder ({data})")
        out = args.out if args.out else ck_path.parent / f"metrics_{args.split}.json"
        out = outputs.Guard(cmd, inputs={"CHECKPOINT": ck_path, "--data": data},
                            force=getattr(args, "force", False)).file("--out", out, mark=outputs.marker(cmd),
                                                                     kind="json")
        det = load_detector(ck_path)
        info = det.checkpoint_info
        scan.require_valid(data, [args.split])
        res = evaluate(det, data, args.split)
    except (FileNotFoundError, CheckpointError, ValueError) as e:
        return errors.fail(cmd, e)
    res["written_by"] = outputs.marker(cmd)
    res["checkpoint"] = {"path": str(args.checkpoint), "model": info["model_name"], "epoch": info["epoch"]}
    res["provenance"] = results.provenance(
        f"adapgrasp evaluate {args.checkpoint} --data {args.data} --split {args.split}",
        info["settings"].get("profile", "?"), info["settings"].get("seed", 0), data_dir=args.data, started=started)
    report = sys.stdout if out is not None else sys.stderr   # stdout carries the JSON with --out -
    if out is None:
        print(json.dumps(res, indent=1, sort_keys=True))
    else:
        fileio.write_json(out, res)
    print(f"{info['model_name']} epoch {info['epoch']} on {args.split} ({res['images']} images, "
          f"threshold {res['threshold']})", file=report)
    print(format_metrics(res), file=report)
    if out is not None:
        print(f"wrote {out}", file=report)
    return 0


def read_image(path) -> np.ndarray:
    """An RGB uint8 image (H, W, 3); a clear error for a missing or unreadable file."""
    import cv2

    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"image {p} does not exist")
    try:
        img = fileio.imread(p, cv2.IMREAD_COLOR)
    except OSError as e:
        raise ValueError(f"cannot read image {p}: {e.strerror or e}") from None
    if img is None:
        raise ValueError(f"cannot read image {p}: not an image file OpenCV can decode")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


@torch.no_grad()
def predict_image(detector, image: np.ndarray, threshold: float = 0.5, topk: int | None = None) -> dict:
    """Predictions for one RGB uint8 image (H0, W0, 3) at its own size: the detector's prediction dict."""
    import cv2

    h, w = detector.config["input_size"]
    h0, w0 = image.shape[:2]
    x = cv2.resize(image, (int(w), int(h)), interpolation=cv2.INTER_AREA)
    x = torch.from_numpy(x).permute(2, 0, 1).float().div(255.0)[None]
    was = detector.training
    detector.eval()
    try:
        pred = detector.predict(x.to(_device_of(detector)), [(h0, w0)], threshold=threshold, topk=topk)[0]
    finally:
        detector.train(was)
    return check_finite(pred, "the image")


def prediction_json(pred: dict) -> dict:
    """A prediction dict as JSON: our 7-tuple with score and label per grasp, and the official
    label form {category id: [[x, y, width_i, width_e, height, angle_deg, rank], ...]}."""
    g = grasp.as_grasps(pred["grasps"]) if len(pred["grasps"]) else grasp.empty()
    rows, official = [], {}
    for k in range(len(g)):
        label = int(pred["labels"][k])
        rows.append({"x": g[k, grasp.X], "y": g[k, grasp.Y], "w": g[k, grasp.W], "h": g[k, grasp.H],
                     "theta_deg": float(np.degrees(g[k, grasp.THETA])), "fgw": g[k, grasp.FGW],
                     "gaw": g[k, grasp.GAW], "score": float(pred["scores"][k]), "label": label})
        official.setdefault(str(label), []).append(
            [g[k, grasp.X], g[k, grasp.Y], g[k, grasp.W], g[k, grasp.FGW], g[k, grasp.H],
             float(np.degrees(g[k, grasp.THETA])), int(grasp.gaw_to_rank(g[k, grasp.GAW]))])
    return {"grasps": rows, "official": official,
            "columns": "x, y, w, h (pixels), theta_deg (jaw-opening axis from +x toward +y), fgw (pixels), gaw, "
                       "score, label (category id, -1 where the model has none)"}


DRAW_TYPES = (".png", ".jpg", ".jpeg")   # the drawings carry our marker (fileio.imwrite comment)


def predict_main(args) -> int:
    """`adapgrasp predict CHECKPOINT IMAGE [--out grasps.json | -] [--draw out.png] [--threshold T]
    [--force]`: the outputs are checked (`outputs.Guard`: never an input, never inside a dataset,
    never a file that predict did not write unless --force) before the image is read."""
    import math

    import cv2

    from adapgrasp_lite.util import errors, outputs

    cmd = "predict"
    if not (isinstance(args.threshold, float) and math.isfinite(args.threshold) and 0.0 <= args.threshold <= 1.0):
        return errors.fail(cmd, f"--threshold must be a number in [0, 1], got {args.threshold}", 2)
    if args.draw and (str(args.draw) == outputs.STDOUT or Path(args.draw).suffix.lower() not in DRAW_TYPES):
        return errors.fail(cmd, f"cannot draw to a file with the extension {Path(args.draw).suffix!r}; use "
                                f"{', '.join(DRAW_TYPES)} (--draw {args.draw})", 2)
    try:
        ck_path = resolve_checkpoint(args.checkpoint)
        guard = outputs.Guard(cmd, inputs={"CHECKPOINT": ck_path, "IMAGE": args.image},
                              force=getattr(args, "force", False))
        out = guard.file("--out", args.out, mark=outputs.marker(cmd), kind="json")
        draw = guard.file("--draw", args.draw, mark=outputs.marker(f"{cmd} --draw")) if args.draw else None
        image = read_image(args.image)
        det = load_detector(ck_path)
        pred = predict_image(det, image, threshold=args.threshold)
    except (FileNotFoundError, CheckpointError, ValueError) as e:
        return errors.fail(cmd, e)
    doc = {"checkpoint": str(args.checkpoint), "image": str(args.image), "image_size": list(image.shape[:2]),
           "threshold": args.threshold, "written_by": outputs.marker(cmd), **prediction_json(pred)}
    if out is not None:
        fileio.write_json(out, doc)
    else:
        print(json.dumps(doc, indent=1))
    if draw is not None:
        drawn = grasp.draw_grasps(image, pred["grasps"]) if len(pred["grasps"]) else image.copy()
        fileio.imwrite(draw, cv2.cvtColor(drawn, cv2.COLOR_RGB2BGR), comment=outputs.marker(f"{cmd} --draw"))
    print(f"{len(pred['grasps'])} grasps with score >= {args.threshold}"
          + (f"; wrote {out}" if out is not None else "") + (f"; drew {draw}" if draw is not None else ""),
          file=sys.stderr)
    return 0
