"""Figures of the first chapters, and the small hand-made inputs they draw.

The chapters 01 (the grasp representation), 02 (judging a grasp) and 03 (the dataset) keep
their cells short by calling these functions for anything that is only plotting. Units are
those of `adapgrasp_lite.core.grasp`: pixels of the original image for positions and widths,
radians for angles, grasps as (K, 7) arrays (x, y, w, h, theta, fgw, gaw) and rotated
rectangles as (K, 5) arrays (x, y, w, h, theta). Each function that draws returns the
matplotlib Figure and leaves `plt.show()` to the chapter. Rows of panels come from
`adapgrasp_lite.util.plotting.panels` (at most three per row, `plotting.PAGE_WIDTH` = 6.8
inches wide).

Kept as one module (about 420 lines): chapters 01-03 draw the same grasps, rectangles, jaws and
GAW colours with the same hand-made inputs, and each of them imports this one figure module.
"""
from __future__ import annotations

import json

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon

from adapgrasp_lite.core import geometry, grasp
from adapgrasp_lite.util import plotting


# 01: the grasp representation
def annotated_grasp(g):
    """One grasp g (7,) or (1, 7), px and rad, drawn large: corners p0..p3, w, h, theta and
    the final jaws. Returns the Figure (6.8 x 5.2 inches, 150 x 120 px around the centre)."""
    g = grasp.as_grasps(g)
    x, y, w, h, t, _, _ = g[0]
    corners, jaws = grasp.to_corners(g)[0], grasp.jaw_segments(g)[0]
    centre = np.array([x, y])
    u, v = np.array([np.cos(t), np.sin(t)]), np.array([-np.sin(t), np.cos(t)])
    fig, ax = plt.subplots(figsize=(plotting.PAGE_WIDTH, 5.2))
    grasp.plot_grasps(ax, g, linewidth=2)
    for k, p in enumerate(corners):
        d = (p - centre) / np.linalg.norm(p - centre)
        ax.text(*(p + 9 * d), f"$p_{k}$", fontsize=12, ha="center", va="center")
    arrow = dict(arrowstyle="<->", color="k", lw=1)
    ax.annotate("", xy=centre + u * w / 2, xytext=centre - u * w / 2, arrowprops=arrow)
    ax.text(*(centre + u * 12 - v * 9), "$w$", fontsize=13)
    ax.annotate("", xy=corners[3] - u * 6, xytext=corners[0] - u * 6,
                arrowprops=dict(arrow, color="0.4"))
    ax.text(*((corners[0] + corners[3]) / 2 - u * 14), "$h$", fontsize=13, color="0.3")
    ax.plot([x, x + 70], [y, y], "k:", lw=1)
    ax.text(x + 48, y + 2, rf"$\theta$ = {np.degrees(t):.0f}°", fontsize=11, va="top")
    ax.annotate("final jaws, FGW apart", xy=jaws[1].mean(axis=0) + v * 8,
                xytext=(x + 10, y + 50), fontsize=10, color="darkgreen",
                arrowprops=dict(arrowstyle="->", color="darkgreen"))
    ax.plot(x, y, "k+", ms=10)
    ax.set(xlim=(x - 70, x + 80), ylim=(y + 60, y - 60), aspect="equal",
           xlabel="x (px)", ylabel="y (px)",
           title="One grasp: initial rectangle, corners and final jaws")
    return fig


def tool_and_cake_scene():
    """A painted 640 x 480 scene: a screwdriver (heavy handle, thin shaft) and a round cake.

    Returns:
        (image, layout): image (480, 640, 3) uint8 RGB; layout a dict with `axis` (the
        screwdriver's axis direction, rad), `c0` (where handle meets shaft, (2,) px), `ua`
        (unit vector along the axis), `com` (its centre of mass, (2,) px, in the handle),
        `cake_c` ((2,) px) and `cake_r` (px).
    """
    import cv2

    img = np.full((480, 640, 3), (214, 200, 178), np.uint8)  # a wooden table, RGB
    axis, c0 = np.radians(-20.0), np.array([230.0, 270.0])
    ua = np.array([np.cos(axis), np.sin(axis)])

    def rect(centre, length, width):  # a rotated rectangle as a polygon (grasp corners)
        return np.round(grasp.to_corners([[*centre, length, width, axis]])[0]).astype(np.int32)

    cv2.fillPoly(img, [rect(c0 + ua * 95, 190, 14)], (150, 150, 160), cv2.LINE_AA)  # shaft
    cv2.fillPoly(img, [rect(c0 - ua * 80, 160, 56)], (40, 70, 140), cv2.LINE_AA)  # handle
    cake_c, cake_r = np.array([505.0, 300.0]), 78.0
    centre = tuple(int(v) for v in cake_c)
    cv2.circle(img, centre, int(cake_r), (250, 226, 170), -1, cv2.LINE_AA)
    cv2.circle(img, centre, int(cake_r), (205, 170, 120), 4, cv2.LINE_AA)
    layout = dict(axis=axis, c0=c0, ua=ua, com=c0 + ua * -75.0, cake_c=cake_c, cake_r=cake_r)
    return img, layout


def two_styles(image, g, titles=("Cornell style", "AdapGrasp style (FGW jaws, GAW colour)"),
               linewidth=1.0, com=None, legend=False):
    """The same grasps twice: plain rectangles (Cornell) and with FGW jaws and GAW colour.

    Args:
        image: RGB image (H, W, 3).
        g: grasps (K, 7) in pixels of `image`.
        titles: the two panel titles.
        linewidth: rectangle line width (points).
        com: optional centre of mass (2,) px, marked on the right panel.
        legend: whether to add the legend of the four GAW levels.
    Returns:
        the Figure (two panels, 6.8 inches wide).
    """
    fig, axes = plotting.panels(2, panel_size=(6.5, 5))
    for ax, title in zip(axes, titles):
        ax.imshow(image)
        ax.set_title(title)
        ax.axis("off")
    grasp.plot_grasps(axes[0], g, linewidth=linewidth, show_fgw=False, color="magenta")
    grasp.plot_grasps(axes[1], g, linewidth=linewidth, show_fgw=True)
    if com is not None:
        axes[1].plot(*com, "kx", ms=9, mew=2)
        axes[1].annotate("centre of mass", com, xytext=(60, 150), fontsize=9,
                         arrowprops=dict(arrowstyle="->"))
    if legend:
        levels = grasp.GAW_LEVELS
        axes[1].legend([Line2D([], [], color=c, lw=3) for c in grasp.gaw_color(levels)],
                       [f"GAW {v} (rank {r})" for v, r in zip(levels, grasp.gaw_to_rank(levels))],
                       loc="lower left", fontsize=9, framealpha=0.9)
    fig.tight_layout()
    return fig


def flip_and_resize(image, flipped, small):
    """RGB `image` (H, W, 3) mirrored with the grasps `flipped` (K, 7), and resized to
    320 x 240 with `small` (K, 7, px of the small image). Returns the Figure (11 x 4 in)."""
    import cv2

    fig, axes = plotting.panels(2, panel_size=(5.5, 4))
    axes[0].imshow(image[:, ::-1])
    grasp.plot_grasps(axes[0], flipped, linewidth=1.2)
    axes[0].set_title("hflip: image and grasps mirrored")
    axes[1].imshow(cv2.resize(image, (320, 240), interpolation=cv2.INTER_AREA))
    grasp.plot_grasps(axes[1], small, linewidth=1.0)
    axes[1].set_title("resize to 320 x 240")
    for ax in axes:
        ax.axis("off")
    fig.tight_layout()
    return fig


# 02: judging a grasp
def _filled(ax, box, color):
    """Draw one rotated rectangle (5,) px filled and outlined in `color`."""
    corners = grasp.to_corners(np.asarray(box)[None])[0]
    ax.add_patch(Polygon(corners, closed=True, alpha=0.35, color=color))
    ax.add_patch(Polygon(corners, closed=True, fill=False, ec=color, lw=1.5))


def iou_pairs(gt, preds, xlim=(130, 270), ylim=(180, 60)):
    """One panel per prediction: annotation (green) and prediction (purple), IoU in the title.

    Args:
        gt: the annotated rectangle (>=5,), px and rad.
        preds: predicted rectangles (P, >=5), P <= 3.
        xlim, ylim: the view in px (y down).
    Returns:
        the Figure (P panels, 4 x 3.6 inches each).
    """
    gt, preds = np.asarray(gt)[:5], np.asarray(preds)[:, :5]
    iou = geometry.rotated_iou(gt[None], preds)[0]
    fig, axes = plotting.panels(len(preds), panel_size=(4.0, 3.6))
    for ax, p, j in zip(axes, preds, iou):
        _filled(ax, gt, "tab:green")
        _filled(ax, p, "tab:purple")
        dtheta = np.degrees(grasp.angle_diff(gt[4], p[4]))
        ax.set(title=f"IoU = {j:.3f},  Δθ = {dtheta:.0f}°", xlim=xlim, ylim=ylim, aspect="equal")
    axes[0].legend(handles=[Polygon([[0, 0]], color="tab:green", alpha=0.5, label="annotation"),
                            Polygon([[0, 0]], color="tab:purple", alpha=0.5, label="prediction")],
                   loc="lower left")
    fig.tight_layout()
    return fig


def rotation_sweep(shapes=((100, 12), (80, 30), (60, 50))):
    """IoU of a w x h rectangle (px, each of `shapes`) with a copy turned by 0..90 degrees.
    Returns (fig, largest): the largest rotation (deg) per (w, h) that
    `metrics.rectangle_correct` still accepts."""
    from adapgrasp_lite.core import metrics

    dtheta = np.radians(np.arange(0, 91, 1.0))
    fig, ax = plt.subplots(figsize=(plotting.PAGE_WIDTH, 3.7))
    largest = {}
    for w, h in shapes:
        turned = np.zeros((len(dtheta), 5))
        turned[:, 2:] = np.stack([np.full_like(dtheta, w), np.full_like(dtheta, h), dtheta], 1)
        base = np.array([[0.0, 0.0, w, h, 0.0]])
        iou = geometry.rotated_iou(base, turned)[0]
        ok = metrics.rectangle_correct(turned, base)[:, 0]
        (line,) = ax.plot(np.degrees(dtheta), iou, label=f"{w} x {h}")
        ax.plot(np.degrees(dtheta[ok]), iou[ok], "o", ms=3, color=line.get_color())
        largest[(w, h)] = float(np.degrees(dtheta[ok]).max())
    ax.axhline(metrics.IOU_THRESHOLD, color="k", ls=":", lw=1)
    ax.axvline(np.degrees(metrics.ANGLE_THRESHOLD), color="k", ls="--", lw=1)
    ax.text(31, 0.9, "angle limit 30°", fontsize=9)
    ax.text(70, 0.27, "IoU 0.25", fontsize=9)
    ax.set(xlabel="rotation about the centre (deg)", ylabel="IoU",
           title="Rectangle metric: dots mark the rotations judged correct")
    ax.legend(title="w x h (px)")
    return fig, largest


def synthetic_detections(seed=2, n_images=40):
    """A seeded stand-in for a detector: noisy copies of random annotations plus false positives.

    Each image has 2..6 annotated grasps (640 x 480 px); each is predicted with positional,
    angular, GAW and FGW noise scaled by one exponential draw, and scored 1 / (1 + noise)
    (plus a little jitter); 0..2 false positives per image get scores below 0.6.
    Returns:
        (predictions, ground_truths) in the form of `metrics.evaluate`: a list of dicts
        {"grasps": (K, 7), "scores": (K,)} and a list of (M, 7) arrays.
    """
    rng = np.random.default_rng(seed)
    preds, gts = [], []
    for _ in range(n_images):
        k = rng.integers(2, 7)
        g = np.stack([rng.uniform(60, 580, k), rng.uniform(60, 420, k), rng.uniform(40, 100, k),
                      rng.uniform(15, 30, k), rng.uniform(-np.pi / 2, np.pi / 2, k), np.zeros(k),
                      rng.choice(grasp.GAW_LEVELS, k)], 1)
        g[:, grasp.FGW] = g[:, grasp.W] * rng.uniform(0.5, 0.9, k)
        noise = rng.exponential(1.0, k)
        p = g.copy()
        p[:, :2] += rng.normal(0, 6, (k, 2)) * noise[:, None]
        p[:, grasp.THETA] = grasp.fold_angle(p[:, grasp.THETA] + rng.normal(0, 0.25, k) * noise)
        p[:, grasp.GAW] = np.clip(p[:, grasp.GAW] + rng.normal(0, 0.1, k) * noise, 0, 1)
        p[:, grasp.FGW] += rng.normal(0, 3, k)
        score = np.clip(1 / (1 + noise) + rng.normal(0, 0.05, k), 0, 1)
        fp = rng.integers(0, 3)
        false = np.stack([rng.uniform(0, 640, fp), rng.uniform(0, 480, fp), np.full(fp, 60.0),
                          np.full(fp, 20.0), rng.uniform(-1.5, 1.5, fp), np.full(fp, 40.0),
                          np.full(fp, 0.625)], 1)
        preds.append(dict(grasps=np.vstack([p, false]),
                          scores=np.concatenate([score, rng.uniform(0, 0.6, fp)])))
        gts.append(g)
    return preds, gts


def pr_figure(curve, at, threshold=0.5):
    """Precision-recall and GP / recall against the score threshold: `curve` from
    `metrics.pr_curve` ((T,) fractions), `at` from `metrics.evaluate` at `threshold` (marked).
    Returns the Figure (two panels, 6.8 inches wide)."""
    fig, axes = plotting.panels(2, panel_size=(5.5, 3.8))
    axes[0].plot(curve["recall"], curve["precision"], "-", color="tab:blue")
    axes[0].plot(at["recall"], at["gp"], "o", color="tab:red", label=f"threshold {threshold}")
    axes[0].set(xlabel="grasp recall", ylabel="GP (precision)",
                title="precision-recall over the score threshold")
    axes[0].legend()
    axes[1].plot(curve["thresholds"], curve["precision"], label="GP")
    axes[1].plot(curve["thresholds"], curve["recall"], label="recall")
    axes[1].axvline(threshold, color="k", ls=":", lw=1)
    axes[1].set(xlabel="score threshold", title="GP and recall vs threshold")
    axes[1].legend()
    fig.tight_layout()
    return fig


def raster_errors(scales, n_per_scale, base, seed=0, shape=(480, 640)):
    """|rasterised IoU - exact IoU| on random pairs around `base` scaled by each of `scales`.

    Args:
        scales: (S,) size factors applied to base's w and h.
        n_per_scale: random pairs per scale.
        base: the rectangle (5,) px and rad; its partner is jittered in position (20 px x
            scale), size (x 0.7..1.3) and angle (0.3 rad).
        shape: the image (H, W) the masks are filled in.
    Returns:
        errors (S, n_per_scale), IoU units.
    """
    rng = np.random.default_rng(seed)
    errors = np.zeros((len(scales), n_per_scale))
    for i, s in enumerate(scales):
        a = np.asarray(base, dtype=np.float64) * [1, 1, s, s, 1]
        for j in range(n_per_scale):
            b = np.array([a[0] + rng.normal(0, 20 * s), a[1] + rng.normal(0, 20 * s),
                          a[2] * rng.uniform(0.7, 1.3), a[3] * rng.uniform(0.7, 1.3),
                          a[4] + rng.normal(0, 0.3)])
            exact = geometry.rotated_iou(a[None], b[None])[0, 0]
            errors[i, j] = abs(geometry.rasterized_iou(a, b, shape) - exact)
    return errors


def raster_error_figure(sizes, errors):
    """Mean and max rasterisation error (S, n) against the jaw size h (S,) px, log-log."""
    fig, ax = plt.subplots(figsize=(plotting.PAGE_WIDTH, 4.0))
    ax.plot(sizes, errors.mean(axis=1), "o-", label="mean |raster - exact|")
    ax.plot(sizes, errors.max(axis=1), "s--", label="max |raster - exact|")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(sizes, [f"{v:g}" for v in sizes])
    ax.minorticks_off()
    ax.set(xlabel="jaw size h of the rectangles (px)", ylabel="IoU error",
           title=f"Rasterised IoU error, {errors.shape[1]} random pairs per size")
    ax.legend()
    ax.grid(alpha=0.3)
    return fig


def bench_bars(runs):
    """The three IoU methods' times (s, log scale), one panel per (label, result) of `runs`;
    result is a `benchmarks/bench_iou.py` dict (time_*_s, speedup_*). Returns the Figure."""
    fig, axes = plotting.panels(len(runs), panel_size=(5.5, 3.6))
    names = ["rotated_iou\n(exact)", "shapely 2\n(exact)", "rasterised\n(approx.)"]
    for ax, (label, r) in zip(axes, runs):
        t = [r["time_rotated_iou_s"], r["time_shapely_s"], r["time_rasterized_extrapolated_s"]]
        bars = ax.bar(names, t, color=["tab:green", "tab:blue", "tab:red"])
        ax.set_yscale("log")
        ax.set_ylabel("seconds for all pairs")
        ax.set_title(f"{label} pairs: rotated_iou {r['speedup_vs_shapely']:.0f}x faster than "
                     f"shapely, {r['speedup_vs_rasterized']:.0f}x than rasterising", fontsize=9)
        for b, v in zip(bars, t):
            ax.text(b.get_x() + b.get_width() / 2, v, f"{v:.3g} s", ha="center", va="bottom",
                    fontsize=9)
    fig.tight_layout()
    return fig


# 03: the dataset
def gaw_along_axis(names=("screwdriver", "spoon", "eggplant", "banana")):
    """Top views (cm) of one instance per category with its grasp positions in GAW colour.

    Args:
        names: up to four category names (`synth.CATEGORY_NAMES`).
    Returns:
        the Figure (two panels a row, 5.2 x 3.6 inches each); the dashed line is the
        centre of mass.
    """
    from adapgrasp_lite.data.synth import CATEGORY_NAMES, annotate, scene

    fig, axes = plotting.panels(len(names), max_columns=2, panel_size=(5.2, 3.6))
    for ax, name in zip(axes, names):
        obj = scene.instantiate(CATEGORY_NAMES.index(name), np.random.default_rng(1), (0, 0), 0.0,
                                name, 1)
        go = annotate.object_grasps(obj, np.random.default_rng(2))
        foot = annotate.object_footprint(obj)
        ax.fill(foot[:, 0] * 100, foot[:, 1] * 100, color="0.85")
        for part in obj["parts"]:
            pf = annotate.part_footprint(part)
            ax.fill(pf[:, 0] * 100, pf[:, 1] * 100, color=part["color"], alpha=0.8)
        ax.scatter(go[:, 0] * 100, go[:, 1] * 100, c=grasp.gaw_color(go[:, 7]), s=80,
                   edgecolor="k", zorder=3)
        ax.axvline(obj["profile"]["com"][0] * 100, color="k", ls="--", lw=1)
        ax.set(title=f"{name}: GAW along the axis", xlabel="x (cm)", aspect="equal")
    axes[0].set_ylabel("y (cm)")
    fig.tight_layout()
    return fig


def dataset_samples(root, n=4):
    """The first `n` (<= 4) training images of a generated dataset with their labels, then
    image 0's metric depth (m) and instance mask.

    Args:
        root: the dataset folder (train_img/, train_label/, train_scene/, train_depth/,
            train_mask/).
    Returns:
        the Figure (two rows of three panels, 6.8 inches wide).
    """
    import cv2

    from adapgrasp_lite.data import formats

    fig, axes = plotting.panels(n + 2, panel_size=(4.3, 3.4))
    for ax, i in zip(axes[:n], range(n)):
        ax.imshow(cv2.imread(str(root / "train_img" / f"{i:04d}.png"))[..., ::-1])
        g, _ = formats.load_adapgrasp_label(root / "train_label" / f"{i:04d}.json")
        grasp.plot_grasps(ax, g, linewidth=0.8)
        sc = json.loads((root / "train_scene" / f"{i:04d}.json").read_text())
        ax.set_title(f"train {i:04d}: camera {sc['cam_to_world'][2][3]:.2f} m,\n"
                     f"{len(sc['objects'])} objects, {len(g)} grasps", fontsize=9)
    im = axes[n].imshow(np.load(root / "train_depth" / "0000.npy"), cmap="viridis")
    fig.colorbar(im, ax=axes[n], label="depth (m)")
    axes[n].set_title("train 0000: metric depth")
    mask = cv2.imread(str(root / "train_mask" / "0000.png"), cv2.IMREAD_UNCHANGED)
    axes[n + 1].imshow(mask, cmap="tab10", interpolation="nearest")
    axes[n + 1].set_title("train 0000: instance mask")
    for ax in axes:
        ax.axis("off")
    fig.tight_layout()
    return fig


OUTCOME_LETTERS = {"damaged": "D", "unstable": "U"}


def validation_cells(res, conditions):
    """The heatmap's numbers from `synth.validate.validate`'s output `res`: (rates, labels) with
    rates (categories, conditions) the success fraction of each cell and labels the same shape
    of strings "successes/trials", followed by " D<n>" and " U<n>" for the damaged and unstable
    trials where there are any."""
    trials = res["trials"]
    names = list(res["counts"])
    rates = np.array([[res["counts"][nm][k]["success"] / trials for k in conditions] for nm in names])
    labels = [[f"{res['counts'][nm][k]['success']}/{trials}"
               + "".join(f" {letter}{res['counts'][nm][k][o]}" for o, letter in OUTCOME_LETTERS.items()
                         if res["counts"][nm][k][o])
               for k in conditions] for nm in names]
    return rates, labels


def validation_heatmap(res, conditions):
    """The simulator check of chapter 03 as a heatmap: one row per category, one column per
    condition of `conditions`, coloured by the success rate (red 0 to green 1) and annotated
    with `validation_cells`' "successes/trials D<damaged> U<unstable>". Returns the Figure
    (PAGE_WIDTH wide, 0.3 in per category)."""
    rates, labels = validation_cells(res, conditions)
    names = list(res["counts"])
    fig, ax = plt.subplots(figsize=(plotting.PAGE_WIDTH, 1.6 + 0.3 * len(names)))
    cmap = plt.get_cmap("RdYlGn")
    im = ax.imshow(rates, cmap=cmap, vmin=0.0, vmax=1.0, aspect="auto")
    for i, row in enumerate(labels):
        for j, text in enumerate(row):
            r, g, b, _ = cmap(rates[i, j])
            ink = "white" if 0.299 * r + 0.587 * g + 0.114 * b < 0.5 else "black"
            ax.text(j, i, text, ha="center", va="center", fontsize=9, color=ink)
    ax.set_xticks(range(len(conditions)), conditions, rotation=20, ha="right")
    ax.set_yticks(range(len(names)), names)
    ax.tick_params(length=0)
    ax.set_title(f"Success per category and condition: {res['trials']} trial(s) each, seed {res['seed']}\n"
                 f"(D = damaged, U = unstable)")
    fig.colorbar(im, ax=ax, fraction=0.04, pad=0.02, label="success rate")
    fig.tight_layout()
    return fig
