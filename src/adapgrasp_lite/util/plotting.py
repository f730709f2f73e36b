"""Figure layout for the book's page width: never more than three panels side by side.

The book's text column is about 800 px wide. A figure is scaled to fit it, so a row of five
panels leaves each ~150 px wide, too small to read. `panels(n)` lays `n` panels out in rows of
at most `MAX_COLUMNS`, so each panel gets at least ~250 px on the page; chapters and library
plotting functions use it instead of `plt.subplots(1, n)`.
"""
from __future__ import annotations

import math

import numpy as np

MAX_COLUMNS = 3                 # panels per row on the book's page
PANEL_SIZE = (4.6, 3.5)         # inches (width, height) of one panel


def grid_shape(n: int, max_columns: int = MAX_COLUMNS) -> tuple[int, int]:
    """(rows, columns) holding `n` panels with at most `max_columns` per row (n >= 1)."""
    if n < 1:
        raise ValueError(f"need at least one panel, got {n}")
    cols = min(n, max_columns)
    return math.ceil(n / cols), cols


def panels(n: int, max_columns: int = MAX_COLUMNS, panel_size=PANEL_SIZE, **subplots_kw):
    """A figure with `n` panels in rows of at most `max_columns`.

    Args:
        n: number of panels.
        max_columns: panels per row (at most MAX_COLUMNS for the book).
        panel_size: (width, height) of one panel in inches.
        subplots_kw: passed to `plt.subplots` (sharey=..., gridspec_kw=...).
    Returns:
        (fig, axes): `axes` is a flat numpy array of the first `n` Axes in reading order;
        the grid's unused cells are removed from the figure.
    """
    import matplotlib.pyplot as plt

    rows, cols = grid_shape(n, max_columns)
    fig, grid = plt.subplots(rows, cols, figsize=(panel_size[0] * cols, panel_size[1] * rows), squeeze=False,
                             **subplots_kw)
    flat = grid.ravel()
    for ax in flat[n:]:
        ax.remove()
    return fig, np.asarray(flat[:n])
