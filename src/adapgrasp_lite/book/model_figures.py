"""Figures and small tables of the chapter "AdapGraspNet" (notebooks/07_adapgraspnet.ipynb).

The chapter computes; these functions draw. Each returns the matplotlib Figure it made (laid
out with `plotting.panels`, never more than three panels in a row) and leaves showing it to
the notebook (`plt.show()`), or returns `(header, rows)` for `tables.show_rows`.

Units: losses are the training code's (Eq. 2 of the paper, summed terms); GP, recall, top-1
and F1 are fractions in the inputs and drawn or printed in percent; FW-MAE is in pixels of
the original 640 x 480 image; CPU time is one thread's seconds, drawn in minutes.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from adapgrasp_lite.core import grasp, metrics
from adapgrasp_lite.util.plotting import panels

TOTALS = ("loss", "loss_query", "loss_aux", "loss_enc", "loss_dn")
FINAL_TERMS = ("loss_cls", "loss_box", "loss_angle", "loss_fgw", "loss_gaw")
SEARCH_KEYS = (("best_f1", "best F1 (%)"), ("gp_at_recall50", "GP at 50 % recall (%)"),
               ("top1", "top-1 (%)"))


def _pct(v, digits: int = 1) -> str:
    """A fraction as a percent string; "–" for None (nothing to count)."""
    return "–" if v is None else f"{100 * v:.{digits}f}"


def _nan_pct(v) -> float:
    """A fraction in percent, NaN for None (a gap in a plotted line)."""
    return np.nan if v is None else 100 * v


# ------------------------------------------------------------------------------ training log
def learning_curves(rows):
    """Three panels from a run's log: the loss subtotals, the final layer's terms, val metrics.

    Args:
        rows: `train.read_log(run)`, one dict per epoch with the keys of TOTALS and
            FINAL_TERMS (mean over the epoch's images) and `val` ({gp, recall, top1} as
            fractions, fw_mae in px; empty or missing where the epoch was not validated).
    Returns:
        the Figure: losses against epoch (left, middle), val GP / recall / top-1 in % with
        FW-MAE in px on a second axis (right).
    """
    ep = [r["epoch"] for r in rows]
    fig, ax = panels(3, panel_size=(4.4, 3.6))
    for a, keys in zip(ax[:2], (TOTALS, FINAL_TERMS)):
        for k in keys:
            if k in rows[0]:
                a.plot(ep, [r[k] for r in rows], marker="o", label=k)
        a.legend(fontsize=9)
    ax[0].set(xlabel="epoch", ylabel="loss", title="training loss (Eq. 2)")
    ax[1].set(xlabel="epoch", title="terms of the final layer")
    val = [r.get("val", {}) for r in rows]
    for k, label in (("gp", "GP"), ("recall", "recall"), ("top1", "top-1")):
        ax[2].plot(ep, [_nan_pct(v.get(k)) for v in val], marker="o", label=label)
    twin = ax[2].twinx()
    mae = [np.nan if v.get("fw_mae") is None else v["fw_mae"] for v in val]
    twin.plot(ep, mae, "k--", marker="x", label="FW-MAE (px)")
    ax[2].set(xlabel="epoch", ylabel="%", title="validation (threshold 0.5)")
    twin.set_ylabel("FW-MAE (px)")
    ax[2].legend(loc="lower left", fontsize=9)
    twin.legend(loc="upper right", fontsize=9)
    fig.tight_layout()
    return fig


def profile_curves(curves, bench, profile: str):
    """Val GP and recall of every run against images seen and against CPU time (2 x 2 panels).

    Args:
        curves: {run name: `train.learning_curve(run)`}, points with images_seen, cpu_s (s of
            one thread) and gp, recall (fractions or None); drawn solid.
        bench: {variant: {"curve": points}} of `results/bench_convergence.json` (may be
            empty); drawn dashed.
        profile: the profile's name, for the title.
    Returns:
        the Figure; the rows share their y axis.
    """
    fig, ax = panels(4, max_columns=2, panel_size=(6.0, 3.5), sharey="row")
    groups = (("-", curves), ("--", {f"bench {k}": v["curve"] for k, v in bench.items()}))
    for style, group in groups:
        for name, pts in group.items():
            if not pts:
                continue
            for row, key in enumerate(("gp", "recall")):
                y = [_nan_pct(p[key]) for p in pts]
                x_seen = [p["images_seen"] / 1000 for p in pts]
                ax[2 * row].plot(x_seen, y, style, label=name)
                ax[2 * row + 1].plot([p["cpu_s"] / 60 for p in pts], y, style, label=name)
    for row, label in enumerate(("val GP (%)", "val recall (%)")):
        ax[2 * row].set(xlabel="images seen (thousands)", ylabel=label)
        ax[2 * row + 1].set(xlabel="CPU-minutes (one thread)")
    ax[1].legend(fontsize=9, loc="lower right")
    fig.suptitle(f"learning curves of the {profile} profile's runs (score >= 0.5)")
    fig.tight_layout()
    return fig


def final_points(curves):
    """(header, rows) of the last point of each learning curve: epochs, images, steps,
    CPU-hours (one thread), val GP and recall (%) and FW-MAE (px) at score 0.5."""
    header = ["run", "epochs", "images", "steps", "CPU-h", "val GP (%)", "recall (%)",
              "FW-MAE (px)"]
    rows = []
    for name, pts in curves.items():
        if not pts:
            continue
        p = pts[-1]
        mae = "–" if p["fw_mae"] is None else f"{p['fw_mae']:.2f}"
        rows.append([name, p["epoch"], f"{p['images_seen']:,}", f"{p['steps']:,}",
                     f"{p['cpu_s'] / 3600:.2f}", _pct(p["gp"] or 0), _pct(p["recall"] or 0), mae])
    return header, rows


# ----------------------------------------------------------------------------- recipe search
def search_rounds(folder, pattern: str = "*.json", exclude: str | None = None):
    """{"variant (seed s)": scored snapshots} of the recipe-search results `folder/<pattern>`
    (file names matching `exclude` left out).

    Each snapshot: epoch, cpu_s (one thread) and `eval` / `train` dicts of
    `evaluate.recipe_scores` (fractions or None; fw_mae in px). Variants without scores, and
    files that hold no variants (a round's summary, `bench_convergence --summarize`), are left out.
    """
    out = {}
    for f in sorted(Path(folder).glob(pattern)):
        if exclude and f.match(exclude):
            continue
        doc = json.loads(f.read_text())
        if "variants" not in doc:
            continue
        seed = doc["provenance"]["seeds"][0]
        for name, v in doc["variants"].items():
            if v.get("scores"):
                out[f"{name} (seed {seed})"] = v["scores"]
    return out


def search_figure(search, control: str = "cpu-b4"):
    """Best F1, GP at 50 % recall and top-1 (%) of each variant against CPU-minutes.

    Args:
        search: `search_rounds(...)`.
        control: variants whose name starts with this are the control, drawn dashed.
    Returns:
        the Figure (three panels).
    """
    fig, ax = panels(3, panel_size=(4.7, 4.0))
    for label, pts in search.items():
        style = "--" if label.startswith(control) else "-"
        x = [p["cpu_s"] / 60 for p in pts]
        for a, (key, _) in zip(ax, SEARCH_KEYS):
            a.plot(x, [_nan_pct(p["eval"][key]) for p in pts], style, marker="o", label=label)
    for a, (_, name) in zip(ax, SEARCH_KEYS):
        a.set(xlabel="CPU-minutes (one thread)", ylabel=name)
    ax[0].legend(fontsize=9)
    fig.suptitle("recipe search on 300 images of seed 4242 (dashed: the control)")
    fig.tight_layout()
    return fig


def search_tables(search):
    """Two (header, rows) tables of each variant's last snapshot, narrow enough for the page:
    the ranking scores (GP at 50 % recall, best F1, top-1, in %) with epoch and CPU-minutes,
    then the top-|GT| quality (rectangle-correct, GAW given the rectangle, in %), FW-MAE (px)
    and the best F1 on the run's own training images (%)."""
    ranking, quality = [], []
    for label, pts in search.items():
        p = pts[-1]
        e, t = p["eval"], p["train"]
        mae = "–" if e["fw_mae"] is None else f"{e['fw_mae']:.2f}"
        ranking.append([label, p["epoch"], f"{p['cpu_s'] / 60:.0f}", _pct(e["gp_at_recall50"]),
                        _pct(e["best_f1"]), _pct(e["top1"])])
        quality.append([label, _pct(e["rect_correct"]), _pct(e["gaw_given_rect"]), mae,
                        _pct(t["best_f1"])])
    return ((["variant", "epoch", "CPU-min", "GP@50%R", "best F1", "top-1"], ranking),
            (["variant", "rect-correct", "GAW given rect", "FW-MAE (px)", "train best F1"],
             quality))


# --------------------------------------------------------------------------- test predictions
def pr_figure(pr, mark: float = 0.5):
    """The precision-recall curve over the score threshold, `mark` starred.

    Args:
        pr: `metrics.pr_curve(...)` or `evaluate.evaluate(...)["pr_curve"]`: arrays or lists
            thresholds, precision, recall (fractions; NaN or None where undefined), one
            entry per threshold.
        mark: the threshold to star (the nearest one in `pr["thresholds"]`).
    Returns:
        the Figure (one panel, GP (%) against grasp recall (%)).
    """
    fig, ax = panels(1, panel_size=(4.5, 3.6))
    ax = ax[0]
    ax.plot([_nan_pct(r) for r in pr["recall"]], [_nan_pct(p) for p in pr["precision"]],
            marker=".")
    i = int(np.argmin(np.abs(np.asarray(pr["thresholds"], dtype=float) - mark)))
    point = [0.0 if v is None or v != v else 100 * v for v in (pr["recall"][i], pr["precision"][i])]
    ax.plot(*point, "r*", ms=12, label=f"threshold {mark}")
    ax.set(xlabel="grasp recall (%)", ylabel="GP (%)", title="test split, over the score threshold")
    ax.legend()
    fig.tight_layout()
    return fig


def prediction_grid(images, gts, kept, preds, ids, top: int = 10):
    """One row per image: ground truth, the kept predictions, the `top` highest-scoring queries.

    Args:
        images: list of RGB images (H0, W0, 3), the original size.
        gts: list of (K, 7) ground-truth grasps in original pixels.
        kept: list of prediction dicts ({"grasps": (N, 7) px, "scores": (N,)}) at score 0.5.
        preds: the same at threshold 0, scores descending.
        ids: the images' ids, for the titles.
        top: how many of the highest-scoring queries the right panel draws.
    Returns:
        the Figure (len(images) rows of three panels).
    """
    fig, ax = panels(3 * len(images), panel_size=(5.0, 3.9))
    for row, (img, g, k, p, name) in enumerate(zip(images, gts, kept, preds, ids)):
        s = p["scores"]
        scores = f", scores {s[top - 1]:.2f} .. {s[0]:.2f}" if len(s) >= top else ""
        shown = ((g, f"{name}: ground truth ({len(g)})"),
                 (k["grasps"], f"kept at score >= 0.5 ({len(k['grasps'])})"),
                 (p["grasps"][:top], f"top {top}{scores}"))
        for a, (grasps, title) in zip(ax[3 * row:3 * row + 3], shown):
            a.imshow(img)
            if len(grasps):
                grasp.plot_grasps(a, grasps)
            a.set_title(title)
            a.axis("off")
    fig.tight_layout()
    return fig


def per_image_gp(kept, gts):
    """(per-image `metrics.evaluate` results, GP per image with -1 where nothing was kept)."""
    per_image = [metrics.evaluate([p], [g], threshold=0.5) for p, g in zip(kept, gts)]
    gp = np.array([r["gp"] if r["gp"] == r["gp"] else -1.0 for r in per_image])  # nan -> -1
    return per_image, gp


def correct_mask(pred_grasps, gt):
    """(N,) bool: which of the predictions (N, 7) px is GP-correct against `gt` (K, 7) alone."""
    one = lambda k: {"grasps": pred_grasps[k:k + 1], "scores": np.ones(1)}
    return np.array([metrics.evaluate([one(k)], [gt])["n_correct"] == 1
                     for k in range(len(pred_grasps))], dtype=bool)


def failure_figure(images, kept, gts, per_image, ids):
    """The given images with their kept predictions: correct green, wrong red, GT thin grey.

    Args:
        images: RGB images (H0, W0, 3) to draw, one panel each.
        kept, gts, per_image, ids: the kept predictions (px), the ground truth (K, 7) px,
            `per_image_gp(...)[0]` and the ids of those images, in the same order.
    Returns:
        the Figure.
    """
    fig, ax = panels(len(images), panel_size=(6.5, 4.6))
    for a, img, k, g, r, name in zip(ax, images, kept, gts, per_image, ids):
        p = k["grasps"]
        a.imshow(img)
        a.axis("off")
        if len(g):
            grasp.plot_grasps(a, g, linewidth=0.6, show_fgw=False, color=(0.7, 0.7, 0.7))
        ok = correct_mask(p, g) if len(p) else np.zeros(0, dtype=bool)
        for sel, color in ((ok, (0.1, 0.8, 0.1)), (~ok, (0.9, 0.1, 0.1))):
            if sel.any():
                grasp.plot_grasps(a, p[sel], color=color)
        a.set_title(f"{name}: {r['n_correct']} of {r['n_kept']} kept correct, {len(g)} ground truth")
    fig.tight_layout()
    return fig


def architecture_diagram(cfg: dict, title: str = ""):
    """AdapGraspNet's stages as boxes and arrows, every label read from the model's config.

    Args:
        cfg: `ModelConfig.to_dict()` (input_size, backbone, backbone_widths, feature_strides,
            hidden_dim, nheads, enc_layers, dec_layers, dim_feedforward, attention, n_points,
            num_queries, num_classes, use_dn, dn_number).
        title: the figure's title (the preset's name, say).
    Returns:
        the Figure, 6.8 in wide: image -> backbone -> tokens -> encoder on the first row, query
        filter -> decoder -> heads on the second, and the grasp noise queries joining the decoder
        in training (dashed) where `use_dn` is on.
    """
    import math

    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyBboxPatch

    h, w = cfg["input_size"]
    strides = list(cfg["feature_strides"])
    tokens = sum(math.ceil(h / s) * math.ceil(w / s) for s in strides)
    att = cfg["attention"] + (f", {cfg['n_points']} pts" if cfg["attention"] == "deformable" else "")
    slash = lambda values: "/".join(str(v) for v in values)
    boxes = {  # name: (x, y, text); x, y the box centre in axes units
        "image": (0.11, 0.78, f"image\n{h} x {w}"),
        "backbone": (0.37, 0.78, f"backbone\n{cfg['backbone']}\nwidths {slash(cfg['backbone_widths'])}"),
        "tokens": (0.63, 0.78, f"tokens + positions\nstrides {slash(strides)}\nS = {tokens}, C = {cfg['hidden_dim']}"),
        "encoder": (0.89, 0.78, f"encoder\n{cfg['enc_layers']} layers\n{att}"),
        "filter": (0.89, 0.30, f"query filter\nthe top {cfg['num_queries']}\nof S proposals"),
        "decoder": (0.56, 0.30, f"decoder\n{cfg['dec_layers']} layers, each\nrefines the grasp"),
        "heads": (0.23, 0.30, f"heads\n{cfg['num_classes']} class logits\n+ 7 grasp values"),
    }
    fig, ax = plt.subplots(figsize=(6.8, 3.4))
    ax.set(xlim=(0, 1), ylim=(0, 1))
    ax.axis("off")
    for x, y, text in boxes.values():
        ax.add_patch(FancyBboxPatch((x - 0.1, y - 0.12), 0.2, 0.24, boxstyle="round,pad=0.005",
                                    facecolor="#e8f0fb", edgecolor="#30507a"))
        ax.text(x, y, text, ha="center", va="center", fontsize=9)
    chain = ["image", "backbone", "tokens", "encoder", "filter", "decoder", "heads"]
    for a, b in zip(chain, chain[1:]):
        (xa, ya, _), (xb, yb, _) = boxes[a], boxes[b]
        start = (xa + 0.1, ya) if ya == yb and xb > xa else (xa - 0.1, ya) if ya == yb else (xa, ya - 0.12)
        end = (xb - 0.1, yb) if ya == yb and xb > xa else (xb + 0.1, yb) if ya == yb else (xb, yb + 0.12)
        ax.annotate("", end, start, arrowprops=dict(arrowstyle="->", color="#30507a"))
    ax.annotate("", (0.56 + 0.06, 0.42), (0.89 - 0.06, 0.66), arrowprops=dict(arrowstyle="->", color="#30507a"))
    ax.text(0.70, 0.55, "memory", fontsize=9, ha="center", color="#30507a")
    if cfg.get("use_dn"):
        ax.text(0.56, 0.04, f"grasp noise queries ({cfg['dn_number']} slots, training only)",
                ha="center", va="center", fontsize=9, bbox=dict(boxstyle="round", fc="white", ec="#b0401a", ls="--"))
        ax.annotate("", (0.56, 0.18), (0.56, 0.08), arrowprops=dict(arrowstyle="->", color="#b0401a", ls="--"))
    fig.suptitle(title or "AdapGraspNet", fontsize=10)
    fig.tight_layout()
    return fig
