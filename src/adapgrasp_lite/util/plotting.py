"""Figure layout for the book's page: PAGE_WIDTH inches wide, never more than three panels
side by side, text of at least MIN_FONT_PT points.

A figure wider than the text column is shrunk to fit it, and its text with it: a 13 in row of
three panels showed its 8 pt legends about 5 px tall. So every book figure is drawn PAGE_WIDTH
(6.8 in) wide, which the inline backend's 100 dpi makes about 680 px, at most the chapters' text
column (about 950 px at a 1280 px window, `_static/book.css`), so it is shown at its own size and
a 9 pt label stays 9 pt. `panels(n)` lays `n` panels out in rows of at most `MAX_COLUMNS` on that
width (chapters and library plotting functions use it instead of `plt.subplots(1, n)`);
`notebooks/matplotlibrc` (read by matplotlib from the kernel's folder) sets the same width and
the fonts (BOOK_RC, checked equal by the tests); `crop_to` zooms a grasp overlay onto the
objects instead of the whole 640 x 480 frame.
"""
from __future__ import annotations

import math

import numpy as np

MAX_COLUMNS = 3                 # panels per row on the book's page
PANEL_SIZE = (4.6, 3.5)         # inches (width, height) of one panel: its aspect ratio on the page
PAGE_WIDTH = 6.8                # inches: the width of every book figure
MIN_FONT_PT = 9                 # points: the smallest text of a book figure
# The book's matplotlib settings (notebooks/matplotlibrc holds the same; sizes in points).
BOOK_RC = {
    "figure.figsize": (PAGE_WIDTH, 4.25),
    "font.size": 10.0,
    "axes.titlesize": 10.0,
    "axes.labelsize": 10.0,
    "xtick.labelsize": 9.0,
    "ytick.labelsize": 9.0,
    "legend.fontsize": 9.0,
    "legend.title_fontsize": 9.0,
    "figure.titlesize": 11.0,
}


def grid_shape(n: int, max_columns: int = MAX_COLUMNS) -> tuple[int, int]:
    """(rows, columns) holding `n` panels with at most `max_columns` per row (n >= 1)."""
    if n < 1:
        raise ValueError(f"need at least one panel, got {n}")
    cols = min(n, max_columns)
    return math.ceil(n / cols), cols


def panels_figsize(n: int, max_columns: int = MAX_COLUMNS, panel_size=PANEL_SIZE,
                   width: float = PAGE_WIDTH) -> tuple[float, float]:
    """(width, height) in inches of `panels(n, ...)`: `width` across, each panel with the aspect
    ratio of `panel_size` (width, height; any unit)."""
    rows, cols = grid_shape(n, max_columns)
    return width, width / cols * panel_size[1] / panel_size[0] * rows


def panels(n: int, max_columns: int = MAX_COLUMNS, panel_size=PANEL_SIZE, width: float = PAGE_WIDTH,
           **subplots_kw):
    """A figure PAGE_WIDTH inches wide with `n` panels in rows of at most `max_columns`.

    Args:
        n: number of panels.
        max_columns: panels per row (at most MAX_COLUMNS for the book).
        panel_size: (width, height) of one panel: only its aspect ratio counts, the row is
            `width` inches wide whatever the number of columns.
        width: the figure's width in inches (PAGE_WIDTH for the book).
        subplots_kw: passed to `plt.subplots` (sharey=..., gridspec_kw=...).
    Returns:
        (fig, axes): `axes` is a flat numpy array of the first `n` Axes in reading order;
        the grid's unused cells are removed from the figure.
    """
    import matplotlib.pyplot as plt

    rows, cols = grid_shape(n, max_columns)
    fig, grid = plt.subplots(rows, cols, figsize=panels_figsize(n, max_columns, panel_size, width),
                             squeeze=False, **subplots_kw)
    flat = grid.ravel()
    for ax in flat[n:]:
        ax.remove()
    return fig, np.asarray(flat[:n])


def figure(aspect: float = 0.5, **subplots_kw):
    """One Axes on a figure PAGE_WIDTH inches wide and `aspect` x PAGE_WIDTH tall: (fig, ax)."""
    import matplotlib.pyplot as plt

    return plt.subplots(figsize=(PAGE_WIDTH, aspect * PAGE_WIDTH), **subplots_kw)


def crop_box(points, image_shape, margin: float = 40.0, aspect: float | None = None):
    """The box (x0, x1, y0, y1), pixels, that holds every point of `points` (N, 2) (x, y) with
    `margin` pixels around, widened to `aspect` (width / height) when given, then moved and cut
    to lie inside the image of `image_shape` (H, W, ...). The whole image when `points` is empty."""
    h, w = image_shape[:2]
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not len(pts):
        return 0.0, float(w), 0.0, float(h)
    (x0, y0), (x1, y1) = pts.min(0) - margin, pts.max(0) + margin
    if aspect:
        bw, bh = x1 - x0, y1 - y0
        if bw / bh < aspect:
            x0, x1 = (x0 + x1 - bh * aspect) / 2, (x0 + x1 + bh * aspect) / 2
        else:
            y0, y1 = (y0 + y1 - bw / aspect) / 2, (y0 + y1 + bw / aspect) / 2
    bw, bh = min(x1 - x0, w), min(y1 - y0, h)
    x0 = min(max(x0, 0.0), w - bw)
    y0 = min(max(y0, 0.0), h - bh)
    return float(x0), float(x0 + bw), float(y0), float(y0 + bh)


def crop_to(ax, points, image_shape, margin: float = 40.0, aspect: float | None = 4 / 3):
    """Zoom the image Axes `ax` onto `crop_box(points, ...)` (image y pointing down)."""
    x0, x1, y0, y1 = crop_box(points, image_shape, margin, aspect)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y1, y0)
    return x0, x1, y0, y1


SAME_IMAGE = 1.0   # mean |pixel difference| (0-255) under which an image repeats the one before


def distinct_images(images, threshold: float | None = None) -> list[int]:
    """Indices of the images of a sequence (each (H, W, C) uint8, one shape) that show something
    new: the first, then each whose mean absolute pixel difference (over all pixels and channels,
    0-255) from the last kept one is `threshold` (default SAME_IMAGE) or more; the last image is
    always kept (a strip's final state), repeated or not."""
    threshold = SAME_IMAGE if threshold is None else threshold
    kept = []
    for i, im in enumerate(images):
        last = images[kept[-1]] if kept else None
        if last is None or np.abs(im.astype(np.float64) - last.astype(np.float64)).mean() >= threshold \
                or i == len(images) - 1:
            kept.append(i)
    return kept
