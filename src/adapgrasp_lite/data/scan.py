"""`adapgrasp data check`: scan an AdapGraspDataset-layout folder and list every problem.

`scan_dataset(root)` reads every label and image header of every split, with the manifest checks
of `dataset_json`, and returns one line per problem (file, key or line, index, what is wrong)
instead of stopping at the first; `check_main` is the command.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from adapgrasp_lite.util import errors, fileio
from adapgrasp_lite.core import grasp
from adapgrasp_lite.data.dataset_json import meta_problems
from adapgrasp_lite.data.formats import SPLITS, DatasetError, parse_label, read_label_json, visible_files


def _image_size(path: Path):
    """((H, W), None) of an image, or (None, what is wrong) if it cannot be read or decoded."""
    import cv2

    try:
        im = fileio.imread(path, cv2.IMREAD_UNCHANGED)
    except OSError as e:
        return None, f"unreadable image: {e.strerror or e}"
    return (None, "unreadable image") if im is None else (im.shape[:2], None)


class InvalidDataset(ValueError):
    """`data check` found problems: `problems` lists them, one line each; the message is the
    first with the count of the others and the command that lists them all."""

    def __init__(self, root, problems):
        self.problems = list(problems)
        super().__init__(f"{self.problems[0]} (and {len(self.problems) - 1} more problem(s); "
                         f"see `adapgrasp data check {root}`)" if len(self.problems) > 1 else self.problems[0])


def require_valid(root, splits, need_grasps: str | None = None) -> dict:
    """The check `train` and `evaluate` run before their work: `data check`'s scan of the splits
    they read (each present one; "train" must be there), with the manifest's sizes and SHA-256 of
    their image and label files. InvalidDataset with the first problem otherwise, or when the split
    `need_grasps` holds no grasp (nothing to train on). Returns the counts of `_scan`, with
    "splits": {split: {"images", "grasps"}}."""
    root = Path(root)
    splits = [s for s in splits if s == "train" or (root / f"{s}_img").is_dir() or (root / f"{s}_label").is_dir()]
    if "train" in splits and not (root / "train_label").is_dir() and not (root / "train_img").is_dir():
        raise InvalidDataset(root, [f"{root / 'train_label'}: missing: split 'train' needs train_img/ and "
                                    f"train_label/"])
    folders = {f"{s}_{k}" for s in splits for k in ("img", "label")}
    first = meta_problems(root, hashes=False, folders=folders)   # a stat per file: incomplete, missing
    if first:                                                    # files, the command that repairs them
        raise InvalidDataset(root, first)
    problems, counts = _scan(root, splits=splits, kinds=("img", "label"))
    if problems:
        raise InvalidDataset(root, problems)
    if need_grasps is not None and not counts["splits"].get(need_grasps, {}).get("grasps"):
        n = counts["splits"].get(need_grasps, {}).get("images", 0)
        raise InvalidDataset(root, [f"{root / (need_grasps + '_label')}: its {n} label file(s) hold no grasp; "
                                    f"there is nothing to train on (label some grasps, or choose another --data)"])
    return counts


def scan_dataset(root) -> list[str]:
    """Check an AdapGraspDataset-layout folder; returns every problem, one line each.

    For every split present (`<split>_img/` and/or `<split>_label/` for train, val, test,
    unseen): each image readable and of the same size as the others, each label valid and
    paired with an image (and each image with a label), each grasp centre inside its image,
    no other files in those folders. A line reads `path: key[index]: what is wrong` (or
    `path: what is wrong` for a whole file). An empty list means the folder is valid.
    """
    return _scan(root)[0]


def _scan(root, splits=None, kinds=None) -> tuple[list[str], dict]:
    """`scan_dataset` plus counts {images, objects, grasps} over the valid image/label pairs.
    `splits` restricts the scan (all when None), `kinds` the manifest's folders (e.g. ("img",
    "label"): those of the scanned splits only)."""
    root = Path(root)
    problems: list[str] = []
    counts = {"images": 0, "objects": 0, "grasps": 0, "splits": {}}
    if not root.is_dir():
        return [f"{root}: no such directory"], counts
    sizes: dict[Path, tuple] = {}
    labelled = []  # (label path, grasps, objects, image path)
    found = False
    for split in SPLITS if splits is None else splits:
        img_dir, lab_dir = root / f"{split}_img", root / f"{split}_label"
        if not img_dir.is_dir() and not lab_dir.is_dir():
            continue
        found = True
        if not lab_dir.is_dir():
            problems.append(f"{lab_dir}: missing (its images in {img_dir.name}/ have no labels)")
            continue
        if not img_dir.is_dir():
            problems.append(f"{img_dir}: missing (the labels in {lab_dir.name}/ have no images)")
            continue
        images, labels = visible_files(img_dir, ".png"), visible_files(lab_dir, ".json")
        for folder, keep in ((img_dir, ".png"), (lab_dir, ".json")):
            for p in sorted(folder.iterdir()):
                if p.suffix != keep and not p.name.startswith("."):
                    problems.append(f"{p}: unexpected file (expected only NNNN{keep} here)")
        for stem, ip in images.items():
            if stem not in labels:
                problems.append(f"{ip}: no label {lab_dir.name}/{stem}.json")
            size, err = _image_size(ip)
            if size is None:
                problems.append(f"{ip}: {err}")
            else:
                sizes[ip] = size
        for stem, lp in labels.items():
            try:
                obj = read_label_json(lp)
            except DatasetError as e:
                problems.append(str(e))
                continue
            g, _, _, n_obj, errs = parse_label(obj, lp)
            problems.extend(str(e) for e in errs)
            if stem not in images:
                problems.append(f"{lp}: missing image {img_dir.name}/{stem}.png")
            elif not errs:
                labelled.append((lp, obj, g, n_obj, images[stem]))
    if not found:
        problems.append(f"{root}: no {'/'.join(SPLITS)} folders (<split>_img/ and <split>_label/)")
    folders = None if splits is None and kinds is None else {
        f"{sp}_{k}" for sp in (SPLITS if splits is None else splits) for k in (kinds or ("img", "label", "depth",
                                                                                            "mask", "scene"))}
    problems.extend(meta_problems(root, hashes=True, folders=folders))
    # The common image size is the most frequent one; others are reported.
    if sizes:
        values = list(sizes.values())
        common = max(set(values), key=values.count)
        for ip, s in sizes.items():
            if s != common:
                problems.append(f"{ip}: image is {s[1]}x{s[0]}, the others are {common[1]}x{common[0]}")
    for lp, obj, g, n_obj, ip in labelled:
        if ip not in sizes:
            continue
        h, w = sizes[ip]
        keys = [(k, i) for k, v in obj.items() for i in range(len(v))]  # same order as the rows of g
        outside = (g[:, grasp.X] < 0) | (g[:, grasp.X] > w) | (g[:, grasp.Y] < 0) | (g[:, grasp.Y] > h)
        for r in np.flatnonzero(outside):
            k, i = keys[r]
            problems.append(f"{lp}: {k}[{i}]: centre ({g[r, 0]:g}, {g[r, 1]:g}) outside the {w}x{h} image")
        diag = float(np.hypot(w, h))   # no opening or jaw is longer than the image's diagonal
        for col, name in ((grasp.W, "width_i"), (grasp.FGW, "width_e"), (grasp.H, "height")):
            for r in np.flatnonzero(g[:, col] > diag):
                k, i = keys[r]
                problems.append(f"{lp}: {k}[{i}]: {name} {g[r, col]:g} is longer than the diagonal of the "
                                f"{w}x{h} image ({diag:.0f} px)")
        counts["images"] += 1
        counts["objects"] += n_obj
        counts["grasps"] += len(g)
        per = counts["splits"].setdefault(lp.parent.name[:-len("_label")], {"images": 0, "grasps": 0})
        per["images"] += 1
        per["grasps"] += len(g)
    return problems, counts


def check_main(args) -> int:
    """`adapgrasp data check PATH`: print every problem (exit 1) or a summary line (exit 0)."""
    root = Path(args.path)
    if not root.is_dir():
        what = "not a directory" if root.exists() else "no such directory"
        return errors.fail("data check", f"{what} ({root})", 2)
    try:
        problems, counts = _scan(root)
    except OSError as e:
        return errors.fail("data check", e)
    for p in problems:
        print(p)
    if problems:
        return errors.fail("data check", f"{len(problems)} problem(s) ({root})")
    print(f"{counts['images']} images, {counts['objects']} objects, {counts['grasps']} grasps")
    return 0
