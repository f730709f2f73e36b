"""The book's figure conventions (issue 29, "pages that fit"): figures PAGE_WIDTH inches wide,
no text under MIN_FONT_PT points, overlays cropped to the objects. Fast, no notebook run."""
import ast
import re

import matplotlib
import numpy as np
import pytest

from adapgrasp_lite.util import plotting
from conftest import ROOT

matplotlib.use("Agg")

FIGURE_MODULES = sorted((ROOT / "src" / "adapgrasp_lite" / "book").glob("*figures*.py")) + [
    ROOT / "src" / "adapgrasp_lite" / p for p in ("experiments/arm.py", "experiments/reproduce.py", "data/synth/stats.py")]
FONT_KEYS = ("font.size", "axes.titlesize", "axes.labelsize", "xtick.labelsize", "ytick.labelsize",
             "legend.fontsize", "legend.title_fontsize", "figure.titlesize")


def test_the_kernels_matplotlibrc_is_the_book_style():
    """notebooks/matplotlibrc (what the chapters' kernels read) holds BOOK_RC, and BOOK_RC keeps
    every font at MIN_FONT_PT or more and the figures PAGE_WIDTH wide."""
    rc = matplotlib.rc_params_from_file(str(ROOT / "notebooks" / "matplotlibrc"), use_default_template=False)
    assert set(rc) == set(plotting.BOOK_RC)
    for key, value in plotting.BOOK_RC.items():
        assert tuple(rc[key]) == tuple(value) if key == "figure.figsize" else rc[key] == value, key
    assert all(plotting.BOOK_RC[k] >= plotting.MIN_FONT_PT for k in FONT_KEYS)
    assert plotting.BOOK_RC["figure.figsize"][0] == plotting.PAGE_WIDTH


@pytest.mark.parametrize("n, columns", [(1, 3), (2, 3), (3, 3), (5, 3), (4, 2), (7, 2)])
def test_panels_are_page_wide_and_keep_the_panel_aspect(n, columns):
    import matplotlib.pyplot as plt

    fig, axes = plotting.panels(n, max_columns=columns, panel_size=(5.0, 4.0))
    rows, cols = plotting.grid_shape(n, columns)
    w, h = fig.get_size_inches()
    assert w == plotting.PAGE_WIDTH and h == pytest.approx(rows * (w / cols) * 4.0 / 5.0)
    assert len(axes) == n
    plt.close(fig)


def _literal_number(node):
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) else None


def small_print(source: str, name: str = "<source>") -> list[str]:
    """Every literal `fontsize=` / `labelsize=` under MIN_FONT_PT and every literal `figsize=(w, h)`
    other than PAGE_WIDTH wide, in figure code `source`: 'name:line: what'."""
    bad = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Call):
            continue
        for kw in node.keywords:
            if kw.arg in ("fontsize", "labelsize", "size") and (v := _literal_number(kw.value)) is not None:
                if v < plotting.MIN_FONT_PT:
                    bad.append(f"{name}:{node.lineno}: {kw.arg}={v} (< {plotting.MIN_FONT_PT} pt)")
            if kw.arg == "figsize" and isinstance(kw.value, ast.Tuple):
                v = _literal_number(kw.value.elts[0])
                if v is not None and abs(v - plotting.PAGE_WIDTH) > 1e-9:
                    bad.append(f"{name}:{node.lineno}: figsize {v} in wide (the page: {plotting.PAGE_WIDTH})")
    return bad


@pytest.mark.parametrize("path", FIGURE_MODULES, ids=[p.stem for p in FIGURE_MODULES])
def test_figure_code_draws_page_wide_with_readable_fonts(path):
    bad = small_print(path.read_text(), path.name)
    assert not bad, "\n".join(bad)


def test_the_print_check_catches_small_fonts_and_wide_figures():
    assert small_print("ax.legend(fontsize=9)\nplt.subplots(figsize=(6.8, 3))\nax.text(0, 0, 's')") == []
    for src, what in [("ax.legend(fontsize=8)", "fontsize=8"), ("a.set_title('x', fontsize=7.5)", "7.5"),
                      ("ax.tick_params(labelsize=6)", "labelsize=6"), ("plt.subplots(figsize=(13, 3.6))", "13")]:
        bad = small_print(src)
        assert len(bad) == 1 and what in bad[0], (src, bad)


def test_crop_box_holds_the_points_with_their_margin_inside_the_image():
    shape = (480, 640, 3)
    pts = np.array([[300.0, 200.0], [340.0, 260.0]])
    x0, x1, y0, y1 = plotting.crop_box(pts, shape, margin=20, aspect=None)
    assert (x0, x1, y0, y1) == (280.0, 360.0, 180.0, 280.0)
    x0, x1, y0, y1 = plotting.crop_box(pts, shape, margin=20, aspect=4 / 3)
    assert (x1 - x0) / (y1 - y0) == pytest.approx(4 / 3) and x0 <= 280 and x1 >= 360 and y0 <= 180 and y1 >= 280
    # near a corner: moved inside, never cut below the box's size
    x0, x1, y0, y1 = plotting.crop_box([[5.0, 470.0]], shape, margin=30, aspect=None)
    assert (x0, x1, y0, y1) == (0.0, 60.0, 420.0, 480.0)
    # larger than the image: the whole image
    assert plotting.crop_box([[0, 0], [639, 479]], shape, margin=50) == (0.0, 640.0, 0.0, 480.0)
    assert plotting.crop_box(np.zeros((0, 2)), shape) == (0.0, 640.0, 0.0, 480.0)


def test_crop_to_zooms_an_image_axes_with_y_down():
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.imshow(np.zeros((480, 640, 3)))
    plotting.crop_to(ax, [[100, 100], [200, 150]], (480, 640), margin=10, aspect=None)
    assert ax.get_xlim() == (90.0, 210.0) and ax.get_ylim() == (160.0, 90.0)
    plt.close(fig)


def test_validation_heatmap_shows_each_cells_rate_and_failures():
    """Chapter 03's heatmap (conditions x categories) from hand-made counts: the colour is the
    success rate and each cell's text counts successes, damaged (D) and unstable (U) trials."""
    import matplotlib.pyplot as plt

    from adapgrasp_lite.book import grasp_figures

    counts = {"egg": {"a": {"success": 5, "damaged": 0, "unstable": 0},
                      "b": {"success": 1, "damaged": 3, "unstable": 1}},
              "cake": {"a": {"success": 2, "damaged": 0, "unstable": 3},
                       "b": {"success": 0, "damaged": 5, "unstable": 0}}}
    res = {"counts": counts, "trials": 5, "seed": 0}
    rates, labels = grasp_figures.validation_cells(res, ("a", "b"))
    assert rates.tolist() == [[1.0, 0.2], [0.4, 0.0]]
    assert labels == [["5/5", "1/5 D3 U1"], ["2/5 U3", "0/5 D5"]]
    fig = grasp_figures.validation_heatmap(res, ("a", "b"))
    ax = fig.axes[0]
    assert ax.images[0].get_array().tolist() == rates.tolist()
    assert sorted(t.get_text() for t in ax.texts) == sorted(sum(labels, []))
    assert [t.get_text() for t in ax.get_yticklabels()] == ["egg", "cake"]
    assert fig.get_size_inches()[0] == plotting.PAGE_WIDTH
    assert min(t.get_fontsize() for t in ax.texts) >= plotting.MIN_FONT_PT
    plt.close(fig)


def test_fig5_draws_each_rows_traced_trial_and_names_a_trace_without_contact():
    import matplotlib.pyplot as plt

    from adapgrasp_lite.book import experiment_figures

    def trial(obj, col, forces, traced=True):
        r = {"label": f"{obj}|{col}", "seed": 1, "outcome": "success", "sim": {"damage_force": 5.0}}
        if traced:
            r["trace"] = [{"t": 0.1 * k, "force": [f, f]} for k, f in enumerate(forces)]
        return r

    f5 = {"objects": ["apple"], "columns": ["rigid", "fgw"],
          "trials": [trial("apple", "rigid", [0.0, 2.0]), trial("apple", "rigid", [9.0], traced=False),
                     trial("apple", "fgw", [0.0, 0.0])]}
    fig = experiment_figures.fig5(f5)
    titles = [a.get_title() for a in fig.axes]
    assert titles == ["apple", "rigid: success", "fgw: success (no contact)"]
    assert fig.get_size_inches()[0] == plotting.PAGE_WIDTH
    assert fig.axes[1].lines[0].get_ydata().tolist() == [0.0, 2.0]   # the traced trial, not the other
    plt.close(fig)


def test_distinct_images_keeps_the_first_the_changed_and_the_last():
    a, b = np.zeros((4, 4, 3), np.uint8), np.full((4, 4, 3), 2, np.uint8)
    nearly_a = a.copy()
    nearly_a[0, 0] = 10                      # mean difference 30 / 48 = 0.625 < SAME_IMAGE
    assert plotting.distinct_images([a, nearly_a, b, b, a]) == [0, 2, 4]
    assert plotting.distinct_images([a, nearly_a, b, b]) == [0, 2, 3]      # the last always stays
    assert plotting.distinct_images([a, nearly_a], threshold=0.5) == [0, 1]
    assert plotting.distinct_images([]) == [] and plotting.distinct_images([a]) == [0]
