"""Figures and table rows of the experiment chapters (08 to 11), so that their cells stay short.

08 reproduces Tables I-III of AdapGrasp, 09 walks Algorithm 1 from pixels to a grasp, 10 runs the
fragile-object experiments and 11 the safety strategy in clutter. Units follow
`adapgrasp_lite.core.grasp`: grasps are (K, 7) arrays (x, y, w, h, theta, fgw, gaw) in pixels of
the original image and radians; depth images are (H, W) float metres; RGB images (H, W, 3) uint8.
A function that draws returns the matplotlib Figure and leaves `plt.show()` to the chapter; a
function named `*_rows` returns table rows (lists of short strings) for `tables.show_rows`
and `split_tables` cuts the library's wide Markdown tables into narrower ones (the page is
~790 px wide); the chapters show both with `adapgrasp_lite.book.tables`.
"""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from adapgrasp_lite.core import catalogue
from adapgrasp_lite.core import grasp as G
from adapgrasp_lite.training import results
from adapgrasp_lite.util import plotting


# ----------------------------------------------------------------------------------------------
# Tables: cutting a wide Markdown table into narrower ones
# ----------------------------------------------------------------------------------------------
def split_tables(markdown: str, groups, rename: dict | None = None) -> list:
    """Cut every table of `markdown` into tables of some of its columns.

    Args:
        markdown: text with GitHub-style tables (a title above, a provenance line below).
        groups: list of column-index lists, one per new table, or a callable taking the header
            (list of str) and returning that list.
        rename: optional {cell text: shorter text} applied to every cell.
    Returns:
        list of Markdown strings, one per new table: the text above a table goes with its first
        part, the text after the last table with the last part.
    """
    rename = rename or {}
    pieces, text, rows = [], [], []

    def flush():
        cols = groups(rows[0]) if callable(groups) else groups
        for k, idx in enumerate(cols):
            part = [[rename.get(r[i], r[i]) for i in idx] for r in rows]
            head = "\n".join(text).strip() if k == 0 else ""
            table = results.markdown_table(part[0], part[1:]).strip()
            pieces.append((head + "\n\n" if head else "") + table)
        text.clear()
        rows.clear()

    for line in markdown.splitlines():
        if line.startswith("|"):
            if not set(line) <= set("|-: "):  # the separator line is made again
                rows.append([c.strip() for c in line.strip().strip("|").split("|")])
            continue
        if rows:
            flush()
        text.append(line)
    if rows:
        flush()
    rest = "\n".join(text).strip()
    if rest:
        pieces[-1] += "\n\n" + rest
    return pieces


def halves(header: list) -> list:
    """Column groups of a per-scenario table: label + first half, label + second half + the rest
    (the whole table when it has at most five scenarios).

    `header` is ["Scenario", "1", ..., "n", "Overall (%)", "95 % interval"].
    """
    n = sum(h.isdigit() for h in header)
    if n <= 5:
        return [list(range(len(header)))]
    k = (n + 1) // 2
    return [[0, *range(1, k + 1)], [0, *range(k + 1, len(header))]]


# Column groups of the library's wide tables (`reproduce.to_markdown`, `adapgrasp_sim`).
TABLE_GROUPS = {
    "table2": [[0, 1, 2, 5], [0, 3, 4]],              # GP, then recall
    "table3": [[0, 1, 2, 3, 4, 5], [0, 1, 6, 7, 8, 9], [0, 1, 10]],  # without, with, DN - no-DN threshold-free
    "table4": [[0, 1, 2, 3, 4, 5], [0, 6, 7, 8]],     # counts, then accuracy
    "table5": [[0, 1, 2, 3, 4], [0, 5, 6, 7]],        # counts, then accuracy
}
# Short row labels of the safety Table II (the chapter's text defines each).
TABLE2_LABELS = {
    "FPD-R (best grasp on the hand, no protection)": "FPD-R",
    "FPD-R after depth prioritization": "FPD-R, DP",
    "FPP-R (stopped by the marker)": "FPP-R",
    "hand still grasped with protection": "grasped, protected",
    "marker wholly inside the image": "marker in view",
    "marker wholly inside the image but missed": "in view, missed",
    "wrongful stops (no marker)": "wrongful stops",
}


def reproduce_tables(res: dict) -> list:
    """The Markdown parts of one `reproduce` result dict (Table I, II or III), narrow enough, as the
    book cites them (`book.citing.cite_written`): the committed results/<profile>/<table>.json where
    this build's file matches it, and a last part, the line that names its commit and fingerprint
    and how the rebuild here compares (CitationError where it moved beyond its intervals)."""
    from adapgrasp_lite.book import citing, report
    from adapgrasp_lite.experiments import reproduce

    res, line = citing.cite_written(f"results/{res['profile']}/{res['table']}.json", report.report_of, res,
                                    res["profile"])
    md = reproduce.to_markdown(res)
    groups = TABLE_GROUPS.get(res["table"])
    return ([md] if groups is None else split_tables(md, groups)) + [line]


# ----------------------------------------------------------------------------------------------
# 08: reproducing Tables I-III
# ----------------------------------------------------------------------------------------------
def label_maps(image, labels, maps: dict, decoded, orig_size):
    """Labels painted into pixel-wise maps and the grasps decoded from them again.

    Args:
        image: (H, W, 3) float RGB in [0, 1], the network input (any size).
        labels, decoded: (K, 7) grasps in original-image pixels.
        maps: {"quality", "cos", "fgw", ...}: (h, w) maps of `baselines.grasps_to_maps`.
        orig_size: (height, width) of the original image in pixels.
    Returns:
        the Figure: labels, quality (= GAW), cos 2θ, FGW / max width, decoded grasps.
    """
    h0, w0 = orig_size
    fig, ax = plotting.panels(5, panel_size=(4.6, 3.6))
    for a, g, title in ((ax[0], labels, "labels"), (ax[4], decoded, "decoded from the maps")):
        a.imshow(image, extent=(0, w0, h0, 0))
        G.plot_grasps(a, g, linewidth=0.7)
        a.set_title(f"{title} ({len(g)})")
    for a, key, cmap, lim, title in ((ax[1], "quality", "viridis", (0, 1), "quality = GAW"),
                                     (ax[2], "cos", "twilight", (-1, 1), "cos 2θ"),
                                     (ax[3], "fgw", "magma", (None, None), "FGW / max_width")):
        im = a.imshow(maps[key], cmap=cmap, vmin=lim[0], vmax=lim[1])
        a.set_title(title)
        fig.colorbar(im, ax=a, shrink=0.8)
    for a in ax:
        a.set_axis_off()
    fig.tight_layout()
    return fig


def learning_curves(profile: str):
    """Validation GP (%) and FW-MAE (px) against the epoch for the four models of the tables."""
    from adapgrasp_lite.experiments import reproduce
    from adapgrasp_lite.models import registry
    from adapgrasp_lite.training import artifacts, train

    fig, ax = plotting.panels(2, panel_size=(5.0, 3.4))
    for m in reproduce.TABLE_ORDER:
        log = train.read_log(artifacts.run_dir(m, profile))
        for a, k, scale in zip(ax, ("gp", "fw_mae"), (100, 1)):
            v = [np.nan if r.get("val", {}).get(k) is None else r["val"][k] * scale for r in log]
            a.plot([r["epoch"] for r in log], v, marker="o", label=registry.DISPLAY[m])
    for a, t in zip(ax, ("validation GP (%)", "validation FW-MAE (px)")):
        a.set(xlabel="epoch", ylabel=t)
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=9)
    fig.tight_layout()
    return fig


# ----------------------------------------------------------------------------------------------
# 09: from pixels to a grasp
# ----------------------------------------------------------------------------------------------
def rgbd(rgb, depth, instances):
    """RGB (H, W, 3), metric depth (H, W, metres) and instance mask (H, W, int) side by side."""
    fig, ax = plotting.panels(3, panel_size=(4.4, 3.6))
    ax[0].imshow(rgb)
    im = ax[1].imshow(depth, cmap="viridis")
    fig.colorbar(im, ax=ax[1], fraction=0.035)
    ax[2].imshow(instances, cmap="gray")
    for a, t in zip(ax, ("RGB", "depth (m)", "instance mask")):
        a.set_title(t)
        a.axis("off")
    fig.tight_layout()
    return fig


def candidates(rgb, cands, best):
    """All candidates (K, 7) in GAW colour on the RGB image, and the best one (7,) with its jaws;
    both panels cropped to the candidates' corners (40 px around, 4:3), not the whole frame."""
    fig, ax = plotting.panels(2, panel_size=(4.0, 3.0))
    corners = G.to_corners(np.vstack([cands, best[None]])[:, :5]).reshape(-1, 2)
    for a in ax:
        a.imshow(rgb)
        a.axis("off")
        plotting.crop_to(a, corners, rgb.shape)
    G.plot_grasps(ax[0], cands, show_fgw=False)
    G.plot_grasps(ax[1], best[None], linewidth=2)
    ax[0].set_title("candidates (colour = GAW)")
    ax[1].set_title("the best: highest GAW, FGW jaws")
    fig.tight_layout()
    return fig


def depth_in_rectangle(depth, mask, best, d: float):
    """The depth (H, W, m) inside a grasp's rectangle (mask (H, W) bool, grasp (7,)) and the
    histogram of its pixels with the median `d` (m)."""
    fig, ax = plotting.panels(2, panel_size=(5.5, 3.4))
    x0, y0, r = int(best[G.X]), int(best[G.Y]), int(best[G.W])
    crop = (slice(max(0, y0 - r), y0 + r), slice(max(0, x0 - r), x0 + r))
    ax[0].imshow(np.where(mask, depth, np.nan)[crop], cmap="viridis")
    ax[0].set_title("depth inside the rectangle")
    ax[0].axis("off")
    ax[1].hist(depth[mask], bins=40, color="0.5")
    ax[1].axvline(d, color="C3", label=f"median {d:.4f} m")
    ax[1].set(xlabel="depth (m)", ylabel="pixels")
    ax[1].legend()
    fig.tight_layout()
    return fig


def grasp_frames(frames, trace, damage_force: float):
    """The frames of one trial [(caption, (H, W, 3) image)] and each finger's normal force (N)
    against time (s) from `trace` [{"t", "force": (2,)}], with the damage limit (N) dashed."""
    fig, ax = plotting.panels(len(frames) + 1, panel_size=(4.4, 3.4))
    for a, (caption, im) in zip(ax, frames):
        a.imshow(im)
        a.set_title(caption)
        a.axis("off")
    t = np.array([s["t"] for s in trace])
    f = np.array([s["force"] for s in trace])
    ax[-1].plot(t, f[:, 0], label="finger 1")
    ax[-1].plot(t, f[:, 1], label="finger 2")
    ax[-1].axhline(damage_force, color="C3", ls="--", label="damage limit")
    ax[-1].set(xlabel="time (s)", ylabel="force (N)")
    ax[-1].legend(fontsize=9)
    fig.tight_layout()
    return fig


# ----------------------------------------------------------------------------------------------
# 10: fragile objects
# ----------------------------------------------------------------------------------------------
def per_category(t5: dict):
    """Table V's success (%) per category, without and with FGW & GAW (* = held out)."""
    names = list(t5["per_category"]["with"])
    unseen = {catalogue.CATEGORY_NAMES[i] for i in catalogue.UNSEEN_IDS}
    fig, ax = plt.subplots(figsize=(plotting.PAGE_WIDTH, 3.6))
    x = np.arange(len(names))
    for k, v in enumerate(("without", "with")):
        acc = [t5["per_category"][v][n]["accuracy"] for n in names]
        ax.bar(x + (k - 0.5) * 0.4, acc, 0.4, label=f"{v} FGW & GAW")
    ax.set_xticks(x, [n + (" *" if n in unseen else "") for n in names], rotation=60, ha="right")
    ax.set(ylabel="success (%)", title="Table V per category (* = held out of training)")
    ax.legend()
    fig.tight_layout()
    return fig


def _force_trace(ax, r):
    t = np.array([s["t"] for s in r["trace"]])
    f = np.array([s["force"] for s in r["trace"]])
    ax.plot(t, f[:, 0], lw=1)
    ax.plot(t, f[:, 1], lw=1)
    ax.axhline(r["sim"]["damage_force"], color="C3", ls="--")
    ax.set(xlabel="t (s)", ylabel="N")


def fig5(f5: dict):
    """Fig. 5: per object its detected grasp, then each column's finger forces (N) over time
    (s) with the damage limit dashed; two panels a row. Each row draws the traced trial of its
    object, the one `adapgrasp_sim.fig5_shown` chose because its fingers touched the object; a
    trace without contact (no trial touched) says so in its title."""
    from adapgrasp_lite.experiments.adapgrasp_sim import touched

    ncol = 1 + len(f5["columns"])
    fig, axes = plotting.panels(len(f5["objects"]) * ncol, max_columns=2, panel_size=(5.4, 3.4))
    axes = axes.reshape(len(f5["objects"]), ncol)
    for i, obj in enumerate(f5["objects"]):
        first = [r for r in f5["trials"] if r["label"].startswith(obj + "|") and "rgb" in r]
        axes[i, 0].axis("off")
        axes[i, 0].set_title(obj)
        if first and "plan" in first[0]:
            g = np.asarray(first[0]["plan"]["grasp"])
            axes[i, 0].imshow(first[0]["rgb"])
            G.plot_grasps(axes[i, 0], g[None], linewidth=2)
            axes[i, 0].set(xlim=(g[G.X] - 110, g[G.X] + 110), ylim=(g[G.Y] + 110, g[G.Y] - 110))
        for ax, col in zip(axes[i, 1:], f5["columns"]):
            r = next((r for r in f5["trials"] if r["label"] == f"{obj}|{col}" and "trace" in r),
                     None)
            if r is None:
                ax.set_title(f"{col}: no grasp")
                continue
            _force_trace(ax, r)
            ax.set_title(f"{col}: {r['outcome']}" + ("" if touched(r) else " (no contact)"), fontsize=9)
    fig.tight_layout()
    return fig


def fig6(f6: dict):
    """Fig. 6: per object (a row) and column the executed grasp on the scene; the crop (280 x 210
    px) is the same along a row, around the mean grasp centre."""
    n_obj, n_col = len(f6["objects"]), len(f6["columns"])
    fig, axes = plotting.panels(n_obj * n_col, max_columns=n_col, panel_size=(3.7, 3.0))
    axes = axes.reshape(n_obj, n_col)
    for i, obj in enumerate(f6["objects"]):
        row = [next((r for r in f6["trials"] if r["label"] == f"{obj}|{col}" and "rgb" in r), None)
               for col in f6["columns"]]
        centres = [r["plan"]["grasp"][:2] for r in row if r is not None and "plan" in r]
        x, y = np.mean(centres, axis=0) if centres else (320, 240)
        for ax, col, r in zip(axes[i], f6["columns"], row):
            ax.axis("off")
            if r is None:
                continue
            ax.imshow(r["rgb"])
            if "plan" in r:
                G.plot_grasps(ax, np.asarray(r["plan"]["grasp"])[None], linewidth=2)
            ax.set(xlim=(x - 140, x + 140), ylim=(y + 105, y - 105))
            ax.set_title(f"{obj}, {col}: {r['outcome']}", fontsize=9)
    fig.tight_layout()
    return fig


# ----------------------------------------------------------------------------------------------
# 11: safety in clutter
# ----------------------------------------------------------------------------------------------
def first_grasps(rgb, depth, grasps, no_dp, with_dp, d_max: float):
    """The top candidates (K, 7), the depth (H, W, m) up to d_max (m) and the first grasp
    without (red) and with (green) depth prioritization; the crop is the tray."""
    from adapgrasp_lite.policy import safety

    fig, ax = plotting.panels(3, panel_size=(4.6, 3.8))
    ax[0].imshow(rgb)
    G.plot_grasps(ax[0], grasps, show_fgw=False)
    im = ax[1].imshow(np.where(depth <= d_max, depth, np.nan), cmap="viridis_r")
    fig.colorbar(im, ax=ax[1], fraction=0.035)
    ax[2].imshow(rgb)
    for d, color in ((no_dp, "red"), (with_dp, "lime")):
        if d.action == safety.GRASP:
            G.plot_grasps(ax[2], d.best[None], color=color, linewidth=2)
    titles = ("top-10 (colour = GAW)", "depth (m), beyond D_max blank",
              "first grasp: red no DP, green DP")
    for a, t in zip(ax, titles):
        a.set(xlim=(140, 500), ylim=(420, 60), title=t)
        a.axis("off")
    fig.tight_layout()
    return fig


def marker_stop(marked_rgb, stop, bare_rgb, unprotected):
    """The frame with the marked hand (marker outlined, H x W x 3) and the unmarked hand with the
    first grasp of the unprotected strategy (red) beside it."""
    from adapgrasp_lite.policy import safety

    fig, ax = plotting.panels(2, panel_size=(5.0, 4.0))
    ax[0].imshow(marked_rgb)
    for c in stop.marker_corners:
        ax[0].plot(*np.vstack([c, c[:1]]).T, "c-", linewidth=2)
    ax[0].set_title(f"marker: {stop.action}")
    ax[1].imshow(bare_rgb)
    if unprotected.action == safety.GRASP:
        G.plot_grasps(ax[1], unprotected.best[None], color="red", linewidth=2)
    ax[1].set_title("no marker, no gate: the first grasp")
    for a in ax:
        a.axis("off")
    fig.tight_layout()
    return fig


TABLE1_KEYS = (("gc_r", "GC-R"), ("dpgc_r", "DPGC-R"), ("g_acc", "G-Acc"), ("dpg_acc", "DPG-Acc"))


def table1_vs_paper(t1: dict, paper: dict, profile: str):
    """Overall GC-R, DPGC-R, G-Acc, DPG-Acc (%) of each detector of safety Table I `t1` beside
    the paper's (`paper`: per-scene counts out of 10)."""
    bars = {"paper (GR-ConvNet, real robot)": [10 * np.mean(paper[k]) for k, _ in TABLE1_KEYS]}
    for name, m in t1["models"].items():
        bars[f"{name} ({profile})"] = [m["overall"][k] for k, _ in TABLE1_KEYS]
    fig, ax = plt.subplots(figsize=(plotting.PAGE_WIDTH, 3.4))
    w = 0.8 / len(bars)
    for j, (label, vals) in enumerate(bars.items()):
        ax.bar(np.arange(4) + j * w, vals, w, label=label)
    ax.set_xticks(np.arange(4) + w * (len(bars) - 1) / 2, [k[1] for k in TABLE1_KEYS])
    ax.set_ylabel("%")
    ax.legend(fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return fig


def _change(before: float, after: float) -> str:
    return "lower" if after < before else "same" if after == before else "higher"


def table1_rows(t1: dict, paper: dict) -> list:
    """[detector, GC-R, DPGC-R, G-Acc, DPG-Acc (%), collisions with DP] of safety Table I `t1`,
    the paper's first (`paper`: per-scene counts out of 10)."""
    p = {k: 10 * float(np.mean(paper[k])) for k, _ in TABLE1_KEYS}
    rows = []
    for name, o in [("paper", p)] + [(n, m["overall"]) for n, m in t1["models"].items()]:
        rows.append([name] + [f"{o[k]:.1f}" for k, _ in TABLE1_KEYS]
                    + [_change(o["gc_r"], o["dpgc_r"])])
    return rows
