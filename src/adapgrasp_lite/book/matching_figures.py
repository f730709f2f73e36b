"""Figures of the chapters *Matching instead of NMS*, *Grasp noise queries* and *Losses*.

The chapters build each idea in a few lines and call these functions only to draw it, so that
no code cell of the book is mostly plotting. Each drawing function makes one figure (rows of
at most three panels, `plotting.panels`), shows it with `plt.show()` and returns nothing.

Conventions: normalised grasps are the model's 7-vectors [cx, cy, w, h, fgw, angle, gaw] in
[0, 1] (torch tensors or numpy arrays); pixel grasps are `core.grasp` arrays (K, 7) of the
original image, in pixels and radians; images are (H, W, 3) uint8 arrays.
"""
from __future__ import annotations

import numpy as np

from adapgrasp_lite.core import grasp
from adapgrasp_lite.util import plotting


def _plt():
    import matplotlib.pyplot as plt

    return plt


def _np(x) -> np.ndarray:
    """A torch tensor or array-like as a numpy array (float tensors as they are)."""
    return x.detach().cpu().numpy() if hasattr(x, "detach") else np.asarray(x)


# ---------------------------------------------------------------- chapter 04: matching

def display_order(scores, tgt_grasps, n_rows: int = 40):
    """Rows and columns in which the cost figures show a cost matrix.

    Args:
        scores: (Q,) best class probability of each query.
        tgt_grasps: (K, 7) normalised ground truth.
        n_rows: how many queries to show.
    Returns:
        (rows, cols): int64 numpy arrays, the `n_rows` highest-scoring queries (best first)
        and all K ground truths sorted by their centre x.
    """
    rows = np.argsort(-_np(scores), kind="stable")[:n_rows]
    cols = np.argsort(_np(tgt_grasps)[:, 0], kind="stable")
    return rows, cols


def cost_heatmap(cost, rows, cols, pred_idx, tgt_idx):
    """The matching cost C (Q, K) on the shown `rows` x `cols`, with the assignment as circles.

    Args:
        cost: (Q, K) matching cost (dimensionless, low = good).
        rows, cols: from `display_order`.
        pred_idx, tgt_idx: the assignment (P,) each, query i -> ground truth j.
    """
    plt = _plt()
    sub = _np(cost)[rows][:, cols]
    fig, ax = plt.subplots(figsize=(plotting.PAGE_WIDTH, 6.0))
    im = ax.imshow(sub, cmap="viridis_r", aspect="auto")
    rank_q = {int(q): r for r, q in enumerate(rows)}
    rank_t = {int(t): c for c, t in enumerate(cols)}
    pairs = [(rank_q[int(q)], rank_t[int(t)]) for q, t in zip(pred_idx, tgt_idx) if int(q) in rank_q]
    if pairs:
        r, c = zip(*pairs)
        ax.plot(c, r, "o", mfc="none", mec="white", mew=1.5, label="Hungarian assignment")
        ax.legend(loc="lower right")
    ax.set(xlabel="ground-truth grasp (sorted by x)", ylabel="query (sorted by score)",
           title="matching cost $C_{ij}$ (low = good)")
    fig.colorbar(im, ax=ax, fraction=0.03)
    plt.show()


def cost_term_panels(terms: dict, weights: dict, rows, cols):
    """The unweighted terms of the cost, one panel each, on the shown `rows` x `cols`.

    Args:
        terms: name -> (Q, K) term (as `matching.cost_matrix` returns them).
        weights: name -> weight of the term in C.
        rows, cols: from `display_order`.
    """
    plt = _plt()
    fig, axes = plotting.panels(len(terms), panel_size=(4.6, 3.8))
    for ax, (k, v) in zip(axes, terms.items()):
        im = ax.imshow(_np(v)[rows][:, cols], cmap="viridis_r", aspect="auto")
        ax.set_title(f"{k} (weight {weights[k]:g})")
        ax.set_xticks([])
        ax.set_yticks([])
        fig.colorbar(im, ax=ax, fraction=0.05)
    plt.tight_layout()
    plt.show()


def grasp_sets(image, sets, links=None):
    """Grasps drawn on the image, one panel per set (at most three panels).

    Args:
        image: (H, W, 3) the original image.
        sets: list of (grasps (K, 7) in pixels, title).
        links: optional ((P, 7), (P, 7)) pixel grasps; the centres of each pair are joined
            by a cyan line in the last panel (a prediction and its matched ground truth).
    """
    plt = _plt()
    fig, axes = plotting.panels(len(sets), panel_size=(4.0, 3.0))
    drawn = [grasp.to_corners(np.asarray(g)[:, :5]).reshape(-1, 2) for g, _ in sets if len(g)]
    corners = np.vstack(drawn) if drawn else np.zeros((0, 2))
    for ax, (g, title) in zip(axes, sets):
        ax.imshow(image)
        ax.axis("off")
        ax.set_title(title)
        grasp.plot_grasps(ax, g, linewidth=0.8)
        plotting.crop_to(ax, corners, np.shape(image))   # every panel the same box: the grasps' own
    if links is not None:
        for p, g in zip(*links):
            axes[-1].plot([p[0], g[0]], [p[1], g[1]], color="cyan", lw=0.8)
    plt.tight_layout()
    plt.show()


# ---------------------------------------------------------------- chapter 05: noise queries

def _zoom(ax, g0, half):
    ax.set_xlim(g0[grasp.X] - half, g0[grasp.X] + half)
    ax.set_ylim(g0[grasp.Y] + half, g0[grasp.Y] - half)


def _label_panel(ax, image, g0, half, names, clean_name, n):
    """The label noise: the class of each of the n positive (left) and n negative copies."""
    ax.imshow(image)
    ax.axis("off")
    grasp.plot_grasps(ax, g0[None], color="white", linewidth=1.5)
    _zoom(ax, g0, half)
    ax.set_title(f"(b) label noise (clean: {clean_name})", fontsize=10)
    for k in range(n):
        for col, kk, colour in ((0.03, k, "lime"), (0.52, n + k, "red")):
            ax.text(col, 0.95 - 0.055 * k, names[kk], transform=ax.transAxes, fontsize=9,
                    color=colour, va="top", family="monospace",
                    bbox=dict(fc="black", alpha=0.5, pad=0.5, lw=0))


def _gaw_panel(ax, gaw, clean, n):
    """GAW has no geometry: the copies' values on a line, with the four levels."""
    for lv in grasp.GAW_LEVELS:
        ax.axvline(lv, color="0.8", lw=1)
    ax.plot(gaw[:n], np.full(n, 1.0), "o", color="tab:green", label="positive")
    ax.plot(gaw[n:], np.full(len(gaw) - n, 0.0), "o", color="tab:red", label="negative")
    ax.axvline(clean, color="k", lw=2, label="clean")
    ax.set(xlim=(0, 1), ylim=(-1, 2), yticks=[], xlabel="GAW")
    ax.legend(fontsize=9, loc="upper left")


def five_noises(image, clean, noised, names, clean_name, width, height):
    """The five noises of one grasp (the paper's Fig. 3b-f), each part noised alone.

    Args:
        image: (H, W, 3) the original image, `width` x `height` pixels.
        clean: (7,) the normalised ground-truth grasp.
        noised: (2n, 7) normalised noised copies of it, n positives then n negatives.
        names: 2n class names, the (noised) label of each copy.
        clean_name: the class name of the ground truth.
    Each panel takes the clean grasp and replaces only one part by the noised values:
    box (cx, cy, w, h), angle, FGW and GAW; positives green, negatives red, clean white.
    """
    plt = _plt()
    clean, noised = _np(clean).astype(np.float64), _np(noised).astype(np.float64)
    n = len(noised) // 2
    g0 = grasp.from_normalized(clean[None], width, height)[0]
    half = 1.6 * max(g0[grasp.W], g0[grasp.H])
    fig, axes = plotting.panels(5, panel_size=(4.4, 4.2))
    _label_panel(axes[0], image, g0, half, names, clean_name, n)
    parts = {"box": [0, 1, 2, 3], "angle": [5], "FGW": [4], "GAW": [6]}
    for ax, (name, cols), letter in zip(axes[1:], parts.items(), "cdef"):
        copy = np.repeat(clean[None], len(noised), 0)
        copy[:, cols] = noised[:, cols]
        px = grasp.from_normalized(copy, width, height)
        ax.set_title(f"({letter}) {name} noise", fontsize=10)
        if name == "GAW":
            _gaw_panel(ax, px[:, grasp.GAW], g0[grasp.GAW], n)
            continue
        ax.imshow(image)
        ax.axis("off")
        jaws = name == "FGW"
        for g, colour, lw in ((px[n:], "red", 0.7), (px[:n], "lime", 0.7), (g0[None], "white", 1.5)):
            grasp.plot_grasps(ax, g, color=colour, linewidth=lw, show_fgw=jaws)
        _zoom(ax, g0, half)
    plt.tight_layout()
    plt.show()


def noise_histograms(series, positive):
    """Histograms of the measured noise, positives green and negatives red.

    Args:
        series: list of (name, values (N,), bound): one panel each, the bound as a dashed line.
        positive: (N,) bool, which values belong to positive copies.
    """
    plt = _plt()
    pos = _np(positive).astype(bool)
    fig, axes = plotting.panels(len(series), panel_size=(4.4, 3.2))
    for ax, (name, v, b) in zip(axes, series):
        v = _np(v)
        ax.hist(v[pos], bins=30, color="tab:green", alpha=0.7, label="positive")
        ax.hist(v[~pos], bins=30, color="tab:red", alpha=0.7, label="negative")
        ax.axvline(b, color="k", ls="--", lw=1)
        ax.set_title(name, fontsize=10)
    axes[0].legend(fontsize=9)
    plt.tight_layout()
    plt.show()


def dn_mask(mask, pad_size: int, num_groups: int):
    """The decoder's self-attention mask, black = blocked, with the group borders in blue.

    Args:
        mask: (pad_size + Q, pad_size + Q) bool, True = may not attend.
        pad_size: number of noise queries (the first rows and columns).
        num_groups: number of noise groups.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(plotting.PAGE_WIDTH, plotting.PAGE_WIDTH))
    ax.imshow(_np(mask), cmap="gray_r", interpolation="nearest")
    s = pad_size // max(num_groups, 1)
    for gi in range(num_groups + 1):
        ax.axhline(gi * s - 0.5, color="tab:blue", lw=0.6)
        ax.axvline(gi * s - 0.5, color="tab:blue", lw=0.6)
    ax.set(xlabel="key (attended to)", ylabel="query (attending)",
           title="self-attention mask (black = blocked): groups | matching")
    plt.show()


# ---------------------------------------------------------------- chapter 06: losses

def focal_curves(focal_loss, gammas=(0.0, 0.5, 1.0, 2.0, 5.0)):
    """The focal loss against the probability of the right answer.

    Args:
        focal_loss: function (logits, targets, alpha, gamma) -> element-wise loss, e.g.
            `losses.sigmoid_focal_loss`.
        gammas: the focusing exponents of the left panel (alpha = 0.5, loss x 2, so gamma = 0
            is the cross-entropy).
    Right panel: AdapGraspNet's setting (alpha 0.25, gamma 2) for a positive and a negative.
    """
    import torch

    plt = _plt()
    p = torch.linspace(0.001, 0.999, 500)
    x = torch.log(p / (1 - p))
    one, zero = torch.ones_like(x), torch.zeros_like(x)
    fig, axes = plotting.panels(2, panel_size=(6, 3.8))
    for gamma in gammas:
        label = f"gamma = {gamma:g}" + (" (cross-entropy)" if gamma == 0 else "")
        axes[0].plot(p, focal_loss(x, one, 0.5, gamma) * 2, label=label)
    axes[0].set(xlabel="$p_t$, probability of the right answer", ylabel="loss", ylim=(0, 5),
                title="focal loss, alpha = 0.5 (x 2)")
    axes[1].plot(p, focal_loss(x, one, 0.25, 2.0), label="positive (y = 1), alpha = 0.25")
    axes[1].plot(p, focal_loss(x, zero, 0.25, 2.0), label="negative (y = 0), 1 - alpha = 0.75")
    axes[1].set(xlabel="predicted p", ylabel="loss", ylim=(0, 1.5),
                title="AdapGraspNet's setting: gamma = 2")
    for ax in axes:
        ax.legend(fontsize=9)
    plt.tight_layout()
    plt.show()


def angle_loss_curves(periodic, naive, targets_deg=(0.0, -80.0)):
    """The periodic angle loss and a plain L1 against the predicted angle, one panel per target.

    Args:
        periodic, naive: functions (pred, target) -> loss on normalised angles
            (`losses.angle_loss`, `losses.naive_angle_loss`).
        targets_deg: ground-truth angles in degrees, in [-90, 90).
    """
    import torch

    plt = _plt()
    theta_hat = np.linspace(-90, 90, 721)
    a_hat = torch.tensor((theta_hat + 90) / 180)
    fig, axes = plotting.panels(len(targets_deg), panel_size=(6, 3.8))
    for ax, target_deg in zip(axes, targets_deg):
        a = torch.full_like(a_hat, (target_deg + 90) / 180)
        ax.plot(theta_hat, periodic(a_hat, a), label="Eq. (6), periodic")
        ax.plot(theta_hat, naive(a_hat, a), "--", label="naive L1")
        ax.axvline(target_deg, color="k", lw=0.8)
        ax.set(xlabel="predicted angle (deg)", ylabel="loss (normalised)",
               title=f"ground truth at {target_deg:g} deg")
        ax.legend(fontsize=9)
    plt.tight_layout()
    plt.show()


def angle_paths(paths: dict, target_deg: float):
    """Predicted angle (degrees) at each optimiser step, one series per run.

    Args:
        paths: run name -> (steps,) predicted angles in degrees.
        target_deg: the ground truth, drawn as a dotted line.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(plotting.PAGE_WIDTH, 3.5))
    for name, path in paths.items():
        ax.plot(path, ".", ms=3, label=name)
    ax.axhline(target_deg, color="k", lw=0.8, ls=":")
    ax.set(xlabel="Adam step", ylabel="predicted angle (deg)", ylim=(-92, 92))
    ax.legend(fontsize=9)
    plt.show()
