"""Counts and distributions of a dataset in the AdapGraspDataset layout (simulated or real).

Reads only the label files, so it works on the official dataset as well: objects are the keys of
a label file, grasps its rows. The figure mirrors the paper's Fig. 2f-h: objects per image,
category distribution, GAW distribution.
"""
from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

from adapgrasp_lite.core import grasp as G
from adapgrasp_lite.core.catalogue import CATEGORY_NAMES

SPLITS = ("train", "val", "test", "unseen")


def _category_id(key: str, path: Path) -> int:
    k = key[:-1] if key and key[-1].isalpha() else key
    if not k.isdigit():
        raise ValueError(f"{path}: key {key!r} is not a category id")
    return int(k)


def count(root) -> dict:
    """Counts per split and in total, per category, objects per image, GAW levels."""
    root = Path(root)
    splits, per_cat, per_img, gaw = {}, Counter(), Counter(), Counter()
    cat_grasps = Counter()
    for split in SPLITS:
        d = root / f"{split}_label"
        if not d.is_dir():
            continue
        n_img = n_obj = n_g = 0
        for f in sorted(d.glob("[0-9]*.json")):
            try:
                lab = json.loads(f.read_text())
            except json.JSONDecodeError as e:
                raise ValueError(f"{f}: not valid JSON ({e})") from None
            n_img += 1
            n_obj += len(lab)
            per_img[len(lab)] += 1
            for key, rows in lab.items():
                c = _category_id(key, f)
                per_cat[c] += 1
                cat_grasps[c] += len(rows)
                n_g += len(rows)
                for r in rows:
                    gaw[float(G.rank_to_gaw(int(r[6])))] += 1
        splits[split] = {"images": n_img, "objects": n_obj, "grasps": n_g}
    total = {k: sum(s[k] for s in splits.values()) for k in ("images", "objects", "grasps")}
    name = (lambda c: CATEGORY_NAMES[c] if c < len(CATEGORY_NAMES) else str(c))
    return {"splits": splits, "total": total,
            "per_category": {name(c): {"id": c, "objects": per_cat[c], "grasps": cat_grasps[c]} for c in sorted(per_cat)},
            "objects_per_image": {str(k): per_img[k] for k in sorted(per_img)},
            "gaw": {f"{k:.3f}": gaw[k] for k in sorted(gaw)}}


def stats(root) -> dict:
    """`count(root)` of an existing dataset folder that passes `adapgrasp data check`'s validation
    (`scan.scan_dataset`): InvalidDataset with its first problem otherwise, so that no NaN,
    unknown id or truncated file is counted."""
    from adapgrasp_lite.data.scan import InvalidDataset, scan_dataset

    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"{root}: no such folder")
    if not any((root / f"{s}_label").is_dir() for s in SPLITS):
        raise ValueError(f"{root}: no <split>_label folder (train_label, val_label, ...)")
    problems = scan_dataset(root)
    if problems:
        raise InvalidDataset(root, problems)
    c = count(root)
    if not c["splits"]:
        raise ValueError(f"{root}: no <split>_label folder (train_label, val_label, ...)")
    return c


def plot(c: dict, axes=None):
    """Draw Fig. 2f-h: objects per image, objects per category, grasps per GAW level; returns the figure."""
    import matplotlib.pyplot as plt

    if axes is None:  # the 22 categories get the whole width; the two small panels share a row below
        fig = plt.figure(figsize=(6.8, 6.2))   # util.plotting.PAGE_WIDTH: the book page
        gs = fig.add_gridspec(2, 2, height_ratios=[1, 1])
        axes = [fig.add_subplot(gs[1, 0]), fig.add_subplot(gs[0, :]), fig.add_subplot(gs[1, 1])]
    else:
        fig = axes[0].figure
    k = list(c["objects_per_image"])
    axes[0].bar(k, [c["objects_per_image"][i] for i in k], color="tab:blue")
    axes[0].set(xlabel="objects per image", ylabel="images", title="(f) object number")
    names = list(c["per_category"])
    axes[1].bar(range(len(names)), [c["per_category"][n]["objects"] for n in names], color="tab:orange")
    axes[1].set_xticks(range(len(names)), names, rotation=60, ha="right", fontsize=9)
    axes[1].set(ylabel="objects", title="(g) object category")
    levels = list(c["gaw"])
    axes[2].bar(levels, [c["gaw"][v] for v in levels], color=G.gaw_color([float(v) for v in levels]))
    axes[2].set(xlabel="GAW", ylabel="grasps", title="(h) grasp affordance")
    fig.tight_layout()
    return fig


PLOT_TYPES = ("png", "pdf", "svg", "jpg", "jpeg")


def stats_main(args) -> int:
    """`adapgrasp data stats DIR [--plot FILE] [--force]`: print counts, optionally draw the
    distributions. The --plot file is checked before the dataset is read (it may not lie inside a
    dataset folder nor replace a file that is not one of our plots, `outputs.Guard`); a failure
    is one line."""
    from adapgrasp_lite.data import scan
    from adapgrasp_lite.util import errors, fileio, outputs

    cmd = "data stats"
    plot_to = getattr(args, "plot", None)
    mark = outputs.marker("data stats --plot")
    try:
        if plot_to:
            if Path(plot_to).suffix.lower().lstrip(".") not in PLOT_TYPES:
                return errors.fail(cmd, f"--plot needs a file name ending in one of "
                                        f"{', '.join('.' + t for t in PLOT_TYPES)} (--plot {plot_to})", 2)
            if str(plot_to) == outputs.STDOUT:
                return errors.fail(cmd, "--plot needs a file name (a figure is not written to stdout)", 2)
            outputs.Guard(cmd, inputs={"DIR": args.path}, force=getattr(args, "force", False)).file(
                "--plot", plot_to, mark=mark)
        c = stats(args.path)
    except (scan.InvalidDataset, fileio.OutputError) as e:
        return errors.fail(cmd, e, 1)
    except ValueError as e:
        return errors.fail(cmd, e, 2)
    print(f"{'split':8s} {'images':>7s} {'objects':>8s} {'grasps':>8s}")
    for s, v in c["splits"].items():
        print(f"{s:8s} {v['images']:7d} {v['objects']:8d} {v['grasps']:8d}")
    t = c["total"]
    print(f"{'total':8s} {t['images']:7d} {t['objects']:8d} {t['grasps']:8d}")
    print("\nper category (objects / grasps):")
    for n, v in c["per_category"].items():
        print(f"  {v['id']:2d} {n:14s} {v['objects']:6d} {v['grasps']:7d}")
    print("objects per image:", ", ".join(f"{k}: {v}" for k, v in c["objects_per_image"].items()))
    print("GAW levels:", ", ".join(f"{k}: {v}" for k, v in c["gaw"].items()))
    if plot_to:
        import matplotlib

        matplotlib.use("Agg")
        fig = plot(c)
        key = "Software" if Path(plot_to).suffix.lower() == ".png" else "Creator"
        meta = {key: mark} if Path(plot_to).suffix.lower() in (".png", ".pdf", ".svg") else None
        kw = {"pil_kwargs": {"comment": mark}} if Path(plot_to).suffix.lower() in (".jpg", ".jpeg") else {}
        with fileio.atomic_path(plot_to) as tmp:
            fig.savefig(tmp, dpi=120, metadata=meta, **kw)
        print(f"wrote {plot_to}")
    return 0
