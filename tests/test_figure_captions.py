"""Every figure of the book has a caption and an alt text (issue 29, item 5).

myst-nb wraps a code cell's display outputs in a figure with the caption of the cell's metadata
`mystnb: {figure: {caption}}` and gives its images the alt text of `mystnb: {image: {alt}}`;
without them the page shows an uncaptioned image whose alt text is its file name. Checked on the
notebook sources, with no build: every cell that draws a figure (it calls `plt.show()` or a
function of the book's figure modules that opens one) carries both, and neither is empty or a
file name. Where executed notebooks exist (`build/notebooks/`, from `adapgrasp notebooks`), every
cell with an image output carries them too, and a captioned cell has exactly one display output
(its figure), so that the caption does not repeat under a table.
"""
import ast
import json
import re
from pathlib import Path

import pytest

from conftest import ROOT

NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
EXECUTED = ROOT / "build" / "notebooks"
FIGURE_MODULES = ("grasp_figures", "experiment_figures", "matching_figures", "model_figures")
OPENERS = {"subplots", "figure", "panels", "subplot_mosaic"}   # calls that open a matplotlib figure
FILE_NAME = re.compile(r"^\S*\.(png|jpe?g|gif|svg|pdf)$", re.IGNORECASE)


def _opens_figure(fn: ast.FunctionDef) -> bool:
    return any(isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute) and n.func.attr in OPENERS
               for n in ast.walk(fn))


def figure_functions() -> dict[str, set[str]]:
    """{module: names of its functions whose body opens a matplotlib figure, or calls one of the
    module's functions that does}, over the book's figure modules and the experiments (their
    plot_ helpers)."""
    out = {}
    files = [ROOT / "src" / "adapgrasp_lite" / "book" / f"{m}.py" for m in FIGURE_MODULES]
    files += sorted((ROOT / "src" / "adapgrasp_lite" / "experiments").glob("*.py"))
    for f in files:
        fns = {n.name: n for n in ast.parse(f.read_text()).body if isinstance(n, ast.FunctionDef)}
        found = {k for k, fn in fns.items() if _opens_figure(fn)}
        grew = True
        while grew:   # a function that calls a figure function draws one too
            more = {k for k, fn in fns.items() if k not in found and any(
                isinstance(n, ast.Call) and getattr(n.func, "id", getattr(n.func, "attr", None)) in found
                for n in ast.walk(fn))}
            grew = bool(more)
            found |= more
        out[f.stem] = {k for k in found if not k.startswith("_")}
    return out


FIGURE_FUNCTIONS = figure_functions()


def aliases(cells) -> dict[str, str]:
    """{name a notebook imports a module under: the module's file name}, from its import lines."""
    out = {}
    for c in cells:
        if c["cell_type"] != "code":
            continue
        for line in "".join(c["source"]).splitlines():
            m = re.match(r"\s*from\s+[\w.]+\s+import\s+(.+)$", line) or re.match(r"\s*import\s+(.+)$", line)
            if not m:
                continue
            for part in m.group(1).strip("()").split(","):
                words = part.split()
                if words:
                    module = words[0].split(".")[-1]
                    out[words[-1] if "as" in words else module] = module
    return out


def draws_figure(source: str, names: dict[str, str]) -> bool:
    """Whether a code cell's source draws a figure: plt.show(), a figure opened in the cell, or a
    call `alias.name(` of a figure function of the module `alias` names (`names`: `aliases`)."""
    if "plt.show()" in source or re.search(r"\bplt\.(subplots|figure)\(", source):
        return True
    return any(fn in FIGURE_FUNCTIONS.get(names.get(alias, ""), ())
               for alias, fn in re.findall(r"\b(\w+)\.(\w+)\(", source))


def problems_of(cell) -> list[str]:
    meta = cell.get("metadata", {}).get("mystnb") or {}
    caption = str((meta.get("figure") or {}).get("caption") or "").strip()
    alt = str((meta.get("image") or {}).get("alt") or "").strip()
    bad = []
    if not caption:
        bad.append("no caption (metadata mystnb.figure.caption)")
    if not alt or FILE_NAME.match(alt):
        bad.append(f"no alt text that says what it shows (metadata mystnb.image.alt: {alt!r})")
    elif alt == caption:
        bad.append("the alt text repeats the caption: it should describe what the image shows")
    return bad


def test_the_figure_detection_sees_the_book_s_figure_functions():
    F = FIGURE_FUNCTIONS
    assert "fig6" in F["experiment_figures"] and "architecture_diagram" in F["model_figures"]
    assert "cost_heatmap" in F["matching_figures"] and "annotated_grasp" in F["grasp_figures"]
    assert not {"split_tables", "reproduce_tables", "display_order", "search_rounds"} & set().union(*F.values())
    names = aliases([{"cell_type": "code", "source": ["from adapgrasp_lite.book import matching_figures as figs\n",
                                                      "from adapgrasp_lite.book import readings, tables"]}])
    assert names == {"figs": "matching_figures", "readings": "readings", "tables": "tables"}
    assert draws_figure("figs.cost_heatmap(cost, *shown)", names) and draws_figure("x = 1\nplt.show()", names)
    assert not draws_figure("tables.show(part)", names)
    assert not draws_figure("tables.show(readings.fig6(f6))", names)   # a reading named like a figure


def test_problems_of_a_cell_catch_each_missing_piece():
    good = {"metadata": {"mystnb": {"figure": {"caption": "GP against epoch."},
                                    "image": {"alt": "A line rising with the epoch."}}}}
    assert problems_of(good) == []
    assert problems_of({"metadata": {}}) and len(problems_of({"metadata": {}})) == 2
    named = {"metadata": {"mystnb": {"figure": {"caption": "x"}, "image": {"alt": "fig_1.png"}}}}
    assert any("alt" in p for p in problems_of(named))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_every_figure_cell_has_a_caption_and_an_alt_text(path):
    cells = json.loads(path.read_text())["cells"]
    names = aliases(cells)
    bad = [f"cell {i} ({''.join(c['source']).splitlines()[0][:50]!r}): {'; '.join(problems_of(c))}"
           for i, c in enumerate(cells) if c["cell_type"] == "code"
           and "remove-output" not in c.get("metadata", {}).get("tags", [])
           and draws_figure("".join(c["source"]), names) and problems_of(c)]
    assert not bad, f"{path.name}:\n  " + "\n  ".join(bad)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_executed_figures_are_captioned_alone(path):
    executed = EXECUTED / path.name
    if not executed.exists():
        pytest.skip(f"no executed copy at {executed} (adapgrasp notebooks --profile book)")
    source = {c.get("id"): c for c in json.loads(path.read_text())["cells"]}
    bad = []
    for i, c in enumerate(json.loads(executed.read_text())["cells"]):
        if c["cell_type"] != "code" or c.get("id") not in source or c["source"] != source[c["id"]]["source"]:
            continue   # a cell the sources changed since the copy ran: judged by the sources alone
        shown = [o for o in c.get("outputs", []) if o["output_type"] in ("display_data", "execute_result")]
        images = [o for o in shown if any(k.startswith("image/") for k in o.get("data", {}))]
        if images and problems_of(source[c["id"]]):
            bad.append(f"cell {i}: an image without {'; '.join(problems_of(source[c['id']]))}")
        if (source[c["id"]].get("metadata", {}).get("mystnb") or {}).get("figure") and len(shown) > 1:
            bad.append(f"cell {i}: {len(shown)} display outputs under one caption (split the figure into its own cell)")
    assert not bad, f"{path.name}:\n  " + "\n  ".join(bad)
