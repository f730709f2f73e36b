"""Every chapter notebook runs in the smoke profile, and each has a papermill parameters cell."""
import ast
import json
from pathlib import Path

import pytest

from adapgrasp_lite.book import notebooks
from conftest import ROOT, in_ci

NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))


def _cells(path):
    return json.loads(path.read_text())["cells"]


def test_there_are_notebooks():
    assert NOTEBOOKS, "no notebooks in notebooks/"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_parameters_cell_defines_profile(path):
    code = [c for c in _cells(path) if c["cell_type"] == "code"]
    assert code, f"{path.name}: no code cells"
    first = code[0]
    assert "parameters" in first.get("metadata", {}).get("tags", []), \
        f"{path.name}: the first code cell is not tagged 'parameters'"
    tree = ast.parse("".join(first["source"]))
    values = {t.id: n.value.value for n in tree.body if isinstance(n, ast.Assign)
              for t in n.targets if isinstance(t, ast.Name) and isinstance(n.value, ast.Constant)}
    # the default is the profile the book is built with: a reader who opens the notebook runs what the page shows
    assert values.get("profile") == "book", f"{path.name}: parameters cell must set profile = \"book\""
    tags = first.get("metadata", {}).get("tags", [])
    assert "remove-cell" in tags, f"{path.name}: the parameters cell must be tagged remove-cell (one profile line per page)"


BUILT = ROOT / "build" / "notebooks"   # where scripts/book's notebooks stage writes, with its stamp


@pytest.fixture(scope="module")
def book_stage():
    """Under CI, the stamp (`notebooks.fresh_run`) of the book stage that has just executed every
    chapter of this commit; None outside CI or without such a run."""
    return notebooks.fresh_run(BUILT) if in_ci() else None


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_in_smoke_profile(path, tmp_path, book_stage):
    """The developer's loop for a chapter. Under CI, when the book stage has just run every chapter
    of this commit (its stamp says so), running them again in the smoke profile adds no check
    that stage has not made: the test skips, naming the stage."""
    if book_stage is not None:
        pytest.skip(f"CI: the book stage (bash scripts/book, `adapgrasp notebooks --profile {book_stage['profile']}`) "
                    f"ran {path.stem} at {book_stage['git_commit'][:12]} in {book_stage['seconds'][path.stem]} s "
                    f"(stamp {BUILT.relative_to(ROOT)}/timings.json)")
    out = notebooks.run_notebook(path, tmp_path / path.name, profile="smoke", timeout=600)
    cells = _cells(out)
    errors = [o for c in cells if c["cell_type"] == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors
    # one parameters cell, holding the profile that ran (papermill's injected cell folded into it)
    params = [c for c in cells if {"parameters", "injected-parameters"} & set(c.get("metadata", {}).get("tags", []))]
    assert len(params) == 1 and 'profile = "smoke"' in "".join(params[0]["source"])


def test_runner_reports_failing_cell(tmp_path):
    import nbformat

    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell('profile = "smoke"', metadata={"tags": ["parameters"]}),
                nbformat.v4.new_code_cell("x = 1"),
                nbformat.v4.new_code_cell("raise KeyError('no such grasp')")]
    src = tmp_path / "src" / "99_broken.ipynb"
    src.parent.mkdir()
    nbformat.write(nb, src)
    ok = tmp_path / "src" / "98_fine.ipynb"
    nbformat.write(nbformat.v4.new_notebook(cells=nb.cells[:2]), ok)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "99_broken.ipynb").write_text("{}")  # a stale copy from an earlier run
    with pytest.raises(notebooks.NotebookError, match=r"99_broken\.ipynb failed in cell \d.*KeyError.*no such grasp"):
        notebooks.run_all("smoke", out=tmp_path / "out", folder=src.parent, stream=open("/dev/null", "w"))
    # the notebook that ran is there, the failed one only under .failed
    assert (tmp_path / "out" / "98_fine.ipynb").exists()
    assert not (tmp_path / "out" / "99_broken.ipynb").exists()
    assert (tmp_path / "out" / "99_broken.failed.ipynb").exists()
    timings = json.loads((tmp_path / "out" / "timings.json").read_text())
    assert timings["completed"] == 1 and timings["requested"] == 2


def test_fresh_run_is_a_complete_run_of_these_notebooks_at_this_clean_commit(tmp_path, monkeypatch):
    """`fresh_run` (the stamp CI's smoke-notebook skip trusts) refuses every run that is not this
    commit's complete run of the notebooks as they are now."""
    import nbformat

    src, out = tmp_path / "src", tmp_path / "out"
    src.mkdir()
    for name in ("01_a", "02_b"):
        nbformat.write(nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("x = 1")]), src / f"{name}.ipynb")
    ran = lambda path, target, profile, timeout: (Path(target).parent.mkdir(parents=True, exist_ok=True),
                                                  Path(target).write_text("{}"), Path(target))[-1]
    monkeypatch.setattr(notebooks, "run_notebook", ran)   # the stamp, not papermill, is under test
    commit = {"now": "c0ffee"}
    monkeypatch.setattr(notebooks, "git_commit", lambda: commit["now"])
    devnull = open("/dev/null", "w")
    assert notebooks.fresh_run(out, folder=src) is None                       # nothing ran yet
    notebooks.run_all("smoke", out=out, folder=src, stream=devnull)
    stamp = notebooks.fresh_run(out, folder=src)
    assert stamp["git_commit"] == "c0ffee" and set(stamp["seconds"]) == {"01_a", "02_b"}
    commit["now"] = "beef"
    assert notebooks.fresh_run(out, folder=src) is None                       # another commit
    commit["now"] = "c0ffee-dirty"
    notebooks.run_all("smoke", out=out, folder=src, stream=devnull)
    assert notebooks.fresh_run(out, folder=src) is None                       # uncommitted changes
    commit["now"] = "c0ffee"
    notebooks.run_all("smoke", out=out, folder=src, only=["01"], stream=devnull)
    assert notebooks.fresh_run(out, folder=src) is None                       # only one chapter ran
    notebooks.run_all("smoke", out=out, folder=src, stream=devnull)
    assert notebooks.fresh_run(out, folder=src) is not None
    (out / "02_b.ipynb").unlink()
    assert notebooks.fresh_run(out, folder=src) is None                       # an executed copy is gone
    notebooks.run_all("smoke", out=out, folder=src, stream=devnull)
    nbformat.write(nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("x = 2")]), src / "02_b.ipynb")
    assert notebooks.fresh_run(out, folder=src) is None                       # a chapter changed since
    notebooks.run_all("smoke", out=out, folder=src, stream=devnull)
    nbformat.write(nbformat.v4.new_notebook(), src / "03_c.ipynb")
    assert notebooks.fresh_run(out, folder=src) is None                       # a chapter was added
    (out / "timings.json").write_text("{not json")
    assert notebooks.fresh_run(out, folder=src) is None


def test_runner_only_selects_and_rejects_unknown(tmp_path):
    assert [p.stem for p in notebooks.discover(ROOT / "notebooks", only=["01"])] == \
        [p.stem for p in NOTEBOOKS if p.stem.startswith("01_")]
    with pytest.raises(notebooks.NotebookError, match="no notebook"):
        notebooks.discover(ROOT / "notebooks", only=["no_such_chapter"])


def test_cli_reports_bad_selection_in_one_line(tmp_path, capsys):
    from adapgrasp_lite import cli

    rc = cli.main(["notebooks", "--profile", "smoke", "--out", str(tmp_path), "--only", "no_such_chapter"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and "no_such_chapter" in err[0]
    rc = cli.main(["notebooks", "--profile", "huge", "--out", str(tmp_path), "--only", "01"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and "unknown profile" in err[0]


HIDDEN = {"hide-input", "remove-input", "remove-cell"}
CODE_WIDTH = 79  # columns of a code line (PEP 8's limit): the chapter's column shows 79 without scrolling


def _code_cells(path):
    return [c for c in _cells(path) if c["cell_type"] == "code"]


def long_code_lines(nb: dict, width: int = CODE_WIDTH) -> list[tuple[int, int, str]]:
    """(cell index, line number from 1, line) of every code-cell line longer than `width` columns,
    collapsed cells too (a reader who opens one sees it scroll); Markdown cells are not code."""
    return [(i, k, line) for i, c in enumerate(nb["cells"]) if c["cell_type"] == "code"
            for k, line in enumerate("".join(c["source"]).splitlines(), 1) if len(line) > width]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_code_is_wrapped_at_79_columns(path):
    """Every code line of every code cell fits in CODE_WIDTH columns (issue 29: at a 1280 px window
    the old 90-120-column lines scrolled sideways in about 110 blocks)."""
    long = long_code_lines(json.loads(path.read_text()))
    assert not long, (f"{path.name}: {len(long)} code lines over {CODE_WIDTH} columns, the first: cell "
                      f"{long[0][0]} line {long[0][1]} ({len(long[0][2])} columns): {long[0][2].strip()[:60]!r}")


def test_the_column_check_finds_a_long_line_in_any_code_cell():
    line = "x = " + "1" * 76   # 80 columns
    assert len(line) == 80
    cell = lambda src, kind="code", tags=(): {"cell_type": kind, "source": src,
                                             "metadata": {"tags": list(tags)}}
    nb = {"cells": [cell(["ok = 1\n", line[:79] + "\n"]),                  # exactly 79: fits
                    cell([line], kind="markdown"),                          # prose is not code
                    cell(["a = 1\n", "b = 2\n", line], tags=["hide-input"])]}
    assert long_code_lines(nb) == [(2, 3, line)]
    assert long_code_lines({"cells": [cell([line[:79]])]}) == []


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_tables_and_figures_use_the_book_helpers(path):
    """Markdown goes through book.tables (an HTML table on the page), panel rows through plotting.panels."""
    src = "\n".join("".join(c["source"]) for c in _code_cells(path))
    assert "display(Markdown(" not in src, f"{path.name}: use tables.show(...) (raw Markdown renders as pipes)"
    for m in __import__("re").finditer(r"plt\.subplots\(\s*(\d+)\s*,\s*(\d+)", src):
        assert int(m.group(2)) <= 3, f"{path.name}: plt.subplots({m.group(1)}, {m.group(2)}): use plotting.panels"


def test_merge_parameters_leaves_one_cell_with_the_injected_values():
    nb = {"cells": [{"cell_type": "code", "metadata": {"tags": ["parameters", "remove-cell"]},
                     "source": ['profile = "book"']},
                    {"cell_type": "code", "metadata": {"tags": ["injected-parameters"]},
                     "source": ["# Parameters\n", 'profile = "smoke"\n']},
                    {"cell_type": "code", "metadata": {}, "source": ["print(profile)"]}]}
    out = notebooks.merge_parameters(nb)
    assert len(out["cells"]) == 2
    assert "".join(out["cells"][0]["source"]).strip().endswith('profile = "smoke"')
    assert out["cells"][0]["metadata"]["tags"] == ["parameters", "remove-cell"]
    assert notebooks.merge_parameters({"cells": []}) == {"cells": []}


MAX_CELL_LINES = 35   # was 25 at the old 90-120 columns; wrapping at 79 made cells up to 33 lines long
FROM_SCRATCH = ("01_", "02_", "04_", "05_", "06_", "07_")   # chapters that build their ideas by hand


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_cells_are_small_and_the_chapter_ends_with_exercises(path):
    """Code cells of at most MAX_CELL_LINES lines; the last section is '## Exercises' with 2-4
    numbered exercises (issue 20)."""
    cells = _cells(path)
    long = [(i, len("".join(c["source"]).splitlines())) for i, c in enumerate(cells)
            if c["cell_type"] == "code" and len("".join(c["source"]).splitlines()) > MAX_CELL_LINES]
    assert not long, f"{path.name}: cell {long[0][0]} has {long[0][1]} lines (at most {MAX_CELL_LINES})"
    md = [("".join(c["source"]), i) for i, c in enumerate(cells) if c["cell_type"] == "markdown"]
    sections = [(text, i) for text, i in md if __import__("re").search(r"^## Exercises\s*$", text, flags=8)]
    assert sections, f"{path.name}: no '## Exercises' section"
    text, i = sections[-1]
    assert all(c["cell_type"] == "markdown" for c in cells[i:]), f"{path.name}: code after the exercises"
    items = __import__("re").findall(r"^\d+\. ", text, flags=8)
    assert 2 <= len(items) <= 4, f"{path.name}: {len(items)} numbered exercises (2-4)"


@pytest.mark.parametrize("path", [p for p in NOTEBOOKS if p.name.startswith(FROM_SCRATCH)],
                         ids=[p.stem for p in NOTEBOOKS if p.name.startswith(FROM_SCRATCH)])
def test_ideas_are_built_from_scratch_and_checked_against_the_library(path):
    """Each of these chapters asserts that its hand-built computations equal the library's."""
    asserts = [line for c in _code_cells(path) for line in "".join(c["source"]).splitlines()
               if line.strip().startswith("assert ")]
    assert len(asserts) >= 2, f"{path.name}: {len(asserts)} assert(s) against the library"


def test_the_profile_summary_fits_the_page():
    from adapgrasp_lite.core import profiles

    for name in profiles.NAMES:
        text = profiles.get(name).summary()
        assert text.startswith(f"profile {name}: ") and all(len(line) <= 88 for line in text.splitlines())
        assert all(len(line) <= 40 for line in profiles.get(name).summary(40).splitlines())


# ---------------------------------------------------------------------------------------------
# Static checks of the chapters' Markdown (issue 29): fast, no execution. Each catches a defect
# that a reader saw on the rendered page, so that it cannot come back unnoticed.
import importlib
import inspect
import pkgutil
import re

BOOK_PAGES = sorted((ROOT / "book").glob("*.md"))
CHAPTERS = [p for p in NOTEBOOKS if re.match(r"\d\d_", p.name)]


def _markdown(path):
    """[(cell index, Markdown text)] of a notebook, or [(0, text)] of a static .md page."""
    if path.suffix == ".md":
        return [(0, path.read_text())]
    return [(i, "".join(c["source"])) for i, c in enumerate(_cells(path)) if c["cell_type"] == "markdown"]


def _without_code(text):
    """Markdown with fenced code blocks blanked (their lines kept, so line numbers hold)."""
    return re.sub(r"^(```|~~~).*?^\1", lambda m: "\n" * m.group(0).count("\n"), text, flags=re.S | re.M)


def _sections(path):
    """[(level-2 heading, cell index)] of a notebook in order."""
    return [(m.group(1).strip(), i) for i, text in _markdown(path)
            for m in re.finditer(r"^## (.+)$", _without_code(text), flags=re.M)]


@pytest.mark.parametrize("path", CHAPTERS, ids=[p.stem for p in CHAPTERS])
def test_the_chapter_ends_with_a_summary_then_its_exercises(path):
    """The section before '## Exercises' is '## Summary' (the key equation, the number to remember,
    what the next chapter uses: 3-8 lines), and it links on with a {doc} link."""
    heads = [h for h, _ in _sections(path)]
    assert heads[-2:] == ["Summary", "Exercises"], f"{path.name}: the last two sections are {heads[-2:]}"
    text = next(t for _, t in _markdown(path) if re.search(r"^## Summary\s*$", t, flags=re.M))
    body = _without_code(text.split("## Summary", 1)[1]).split("\n## ", 1)[0]
    lines = [line for line in body.splitlines() if line.strip()]
    assert 3 <= len(lines) <= 8, f"{path.name}: the Summary has {len(lines)} lines (3-8)"
    assert "{doc}`" in body, f"{path.name}: the Summary names no chapter with a {{doc}} link"


def _table_cells(row):
    """Cells of a Markdown table row as MyST (markdown-it) splits it: on every '|' not escaped as
    '\\|', in code spans and $...$ alike, less the outer pipes."""
    row = row.strip()
    row = row[1:] if row.startswith("|") else row
    row = row[:-1] if row.endswith("|") and not row.endswith("\\|") else row
    return re.split(r"(?<!\\)\|", row)


@pytest.mark.parametrize("path", NOTEBOOKS + BOOK_PAGES, ids=[p.stem for p in NOTEBOOKS + BOOK_PAGES])
def test_markdown_table_rows_have_the_header_cell_count(path):
    """A '|' inside a cell (|Δ| written with pipes) splits it: the row then has more cells than its
    header and the page shows a broken table (chapter 05's noise rules did)."""
    for i, text in _markdown(path):
        lines = _without_code(text).splitlines()
        for k in range(1, len(lines)):
            if not re.fullmatch(r"\s*\|?\s*:?-{3,}:?\s*(\|\s*:?-{3,}:?\s*)*\|?\s*", lines[k]):
                continue
            n = len(_table_cells(lines[k - 1]))
            assert len(_table_cells(lines[k])) == n, f"{path.name} cell {i}: delimiter row of {lines[k - 1]!r}"
            for row in lines[k + 1:]:
                if "|" not in row or not row.strip():
                    break
                assert len(_table_cells(row)) == n, \
                    f"{path.name} cell {i}: {len(_table_cells(row))} cells where the header has {n}: {row.strip()[:70]!r}"


# The widest display equation the text column shows whole. The column is 676 px at a 1280 px window
# (issue 29); MathJax sets display math at about 20 px per em there, so 34 em fill it. The width is
# an estimate from the LaTeX source (`display_width`: glyphs, operators with their spacing, fractions
# as their wider part, scripts at 70 %, each row of an aligned/multline/cases block on its own),
# calibrated on the rendered book: chapter 03's 29-em spring equation fits, chapter 01's 34-em
# corner equations and chapter 04's 49-em matching cost were cut. 30 em leaves the estimate's error.
MATH_WIDTH_EM = 30.0
_TOKEN = re.compile(r"\\[A-Za-z]+|\\.|[{}^_&]|\s+|.", re.S)
_FRAC = {"frac": 1.0, "dfrac": 1.0, "tfrac": 0.7, "binom": 1.0}
_ARG_AS_IS = {"text", "mathrm", "mathbf", "mathit", "mathsf", "mathcal", "operatorname",
              "textrm", "textit", "boldsymbol", "hat", "tilde", "bar", "vec", "widehat",
              "widetilde", "overline", "underline", "dot", "ddot", "mathbb", "tag"}
_ZERO = {"left", "right", "big", "Big", "bigg", "Bigg", "bigl", "bigr", "Bigl", "Bigr",
         "displaystyle", "textstyle", "limits", "nolimits", "notag", "nonumber"}
_SPACE = {"quad": 1.0, "qquad": 2.0, ",": 0.17, ":": 0.22, ";": 0.28, "!": -0.17, " ": 0.25}
_BIG = {"sum": 1.4, "prod": 1.4, "int": 1.0, "lim": 1.5}
_REL = {"le", "leq", "ge", "geq", "ne", "neq", "approx", "sim", "equiv", "mapsto", "to",
        "rightarrow", "leftarrow", "Rightarrow", "in", "notin", "subset", "times", "cdot",
        "pm", "mp", "propto", "ll", "gg", "bmod"}
_CASES = {"cases": 1.0, "pmatrix": 0.8, "bmatrix": 0.8, "vmatrix": 0.6}


def _tokens(tex):
    return [t for t in _TOKEN.findall(re.sub(r"(?<!\\)%.*", "", tex)) if not t.isspace()]


def _group(toks, i, scale):
    """Width (em) of the argument at toks[i]: a {group} or one token; returns (width, next i)."""
    if i >= len(toks):
        return 0.0, i
    if toks[i] == "{":
        return _seq(toks, i + 1, scale, stop="}")
    return _seq([toks[i]], 0, scale)[0], i + 1


def _seq(toks, i, scale, stop=None):
    """Width of a sequence up to `stop` (or the end), rows of environments taken as their widest."""
    rows, cells, w = [], [], 0.0
    while i < len(toks):
        t = toks[i]
        if t == stop:
            return max(rows + [sum(cells) + w]), i + 1
        i += 1
        name = t[1:] if t.startswith("\\") else None
        if t in ("^", "_"):
            a, i = _group(toks, i, scale * 0.7)
            w += a
        elif t == "{":
            a, i = _seq(toks, i, scale, stop="}")
            w += a
        elif t == "&":
            cells.append(w + 1.0 * scale); w = 0.0
        elif t == "\\\\":
            rows.append(sum(cells) + w); cells, w = [], 0.0
        elif name == "begin":
            env, i = _env_name(toks, i)
            a, i = _seq(toks, i, scale, stop=("\\end", env))
            w += a + _CASES.get(env.rstrip("*"), 0.0) * scale
        elif isinstance(stop, tuple) and t == "\\end":
            env, i = _env_name(toks, i)
            return max(rows + [sum(cells) + w]), i
        elif name in _FRAC:
            a, i = _group(toks, i, scale * _FRAC[name])
            b, i = _group(toks, i, scale * _FRAC[name])
            w += max(a, b) + 0.2 * scale
        elif name in _ARG_AS_IS:
            a, i = _group(toks, i, scale)
            w += a
        elif name == "sqrt":
            a, i = _group(toks, i, scale)
            w += a + 0.8 * scale
        elif name in ("label",):
            i = _group(toks, i, scale)[1]
        elif name in _ZERO:
            pass
        elif name in _SPACE:
            w += _SPACE[name] * scale
        elif name in _BIG:
            w += _BIG[name] * scale
        elif name in _REL:
            w += 1.3 * scale
        elif name in ("cdots", "ldots", "dots"):
            w += 1.2 * scale
        elif name is not None and len(name) > 1 and name in {"log", "ln", "exp", "min", "max",
                                                              "sin", "cos", "tan", "arg", "det", "mod"}:
            w += (0.5 * len(name) + 0.2) * scale
        elif name is not None:
            w += (0.6 if len(name) > 1 else 0.5) * scale    # a Greek letter, a symbol, \| or \{
        elif t in "=<>+-":
            w += 1.3 * scale                                 # the glyph and its spacing
        elif t in ",;":
            w += 0.45 * scale
        elif t in "()[]|.":
            w += 0.35 * scale
        else:
            w += (0.7 if t.isupper() else 0.5) * scale
    return max(rows + [sum(cells) + w]), i


def _env_name(toks, i):
    """The {name} after \\begin or \\end: (name, next i)."""
    j = toks.index("}", i)
    return "".join(toks[i + 1:j]), j + 1


def display_width(tex):
    """Estimated rendered width, in em, of the widest line of display math `tex`."""
    return _seq(_tokens(tex), 0, 1.0)[0]


def _display_math(text):
    """The LaTeX of each display equation: $$...$$ and top-level amsmath environments."""
    text = _without_code(text)
    found = [m.group(1) for m in re.finditer(r"\$\$(.+?)\$\$", text, flags=re.S)]
    rest = re.sub(r"\$\$.+?\$\$", "", text, flags=re.S)
    found += [m.group(0) for m in re.finditer(r"\\begin\{(align|equation|multline|gather)\*?\}.*?\\end\{\1\*?\}",
                                              rest, flags=re.S)]
    return found


def test_display_width_estimate_tells_wide_from_narrow():
    assert display_width(r"a + b") < display_width(r"a + b + c + d")
    assert display_width(r"\frac{x}{y}") < 1.5 < display_width(r"\mathrm{FGW}")
    wide = r"x_1 + x_2 + x_3 + x_4 + x_5 + x_6 + x_7 + x_8 + x_9 + x_{10} + x_{11} + x_{12} + x_{13}"
    wide += r" + x_{14} + x_{15} + x_{16}"
    assert display_width(wide) > MATH_WIDTH_EM
    split = r"\begin{aligned} " + wide.replace("+ x_7", r"\\ &+ x_7") + r" \end{aligned}"
    assert display_width(split) < min(MATH_WIDTH_EM, display_width(wide) - 5)


@pytest.mark.parametrize("path", NOTEBOOKS + BOOK_PAGES, ids=[p.stem for p in NOTEBOOKS + BOOK_PAGES])
def test_display_equations_fit_the_text_column(path):
    """No display equation is wider than MATH_WIDTH_EM: a wider one is cut at the column's edge
    (split it with aligned or multline)."""
    for i, text in _markdown(path):
        for tex in _display_math(text):
            w = display_width(tex)
            assert w <= MATH_WIDTH_EM, \
                f"{path.name} cell {i}: a display equation about {w:.0f} em wide (at most {MATH_WIDTH_EM:.0f}): " \
                f"{' '.join(tex.split())[:60]!r}"


# Modules the book's prose names by their conventional short name (CONTRIBUTING, Layers).
SHORT_NAMES = {"sim": "adapgrasp_lite.sim.physics", "experiments": "adapgrasp_lite.experiments.adapgrasp_sim",
               "model": "adapgrasp_lite.models.adapgrasp"}
FILE_SUFFIXES = {"json", "jsonl", "csv", "md", "png", "npy", "py", "pt", "yml", "yaml", "ipynb", "cff",
                 "sh", "txt", "urdf", "bib"}
_NAMED = re.compile(r"`([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)+)")


def _library_modules():
    """{last name component: [module names]} of every module of adapgrasp_lite, plus SHORT_NAMES."""
    import adapgrasp_lite

    out = {}
    for m in pkgutil.walk_packages(adapgrasp_lite.__path__, "adapgrasp_lite."):
        out.setdefault(m.name.rsplit(".", 1)[1], []).append(m.name)
    for short, name in SHORT_NAMES.items():
        out.setdefault(short, []).append(name)
    return out


def _imported_names(path):
    """{name: object} that the notebook's code cells import from adapgrasp_lite."""
    names = {}
    for c in _code_cells(path):
        src = "\n".join(line for line in "".join(c["source"]).splitlines() if not line.lstrip().startswith(("%", "!")))
        for node in ast.walk(ast.parse(src)):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("adapgrasp_lite"):
                for a in node.names:
                    mod = importlib.import_module(node.module)
                    names[a.asname or a.name] = getattr(mod, a.name, None) or \
                        importlib.import_module(f"{node.module}.{a.name}")
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("adapgrasp_lite"):
                        names[a.asname or "adapgrasp_lite"] = importlib.import_module(a.name if a.asname else "adapgrasp_lite")
    return names


def _lookup(obj, parts):
    """obj.parts[0].parts[1]... with submodules imported on the way; None where a part is missing."""
    for p in parts:
        if inspect.ismodule(obj) and hasattr(obj, "__path__") and \
                importlib.util.find_spec(f"{obj.__name__}.{p}") is not None:
            obj = importlib.import_module(f"{obj.__name__}.{p}")
        elif hasattr(obj, p):
            obj = getattr(obj, p)
        else:
            return None
    return obj


def _defines(module, name):
    """Whether `module` defines `name` itself (a def, class or assignment, not a re-export), or
    lists it in its __all__."""
    if name in getattr(module, "__all__", ()):
        return True  # a package's public names (`synth.UNSEEN_IDS`, CONTRIBUTING)
    if hasattr(module, "__path__") and importlib.util.find_spec(f"{module.__name__}.{name}") is not None:
        return True
    return _defines_in(module, name)


def _defines_in(module, name):
    return bool(re.search(rf"^(def |class )?{re.escape(name)}\b\s*(\(|:|=|\[)|^(def|class) {re.escape(name)}\b",
                          inspect.getsource(module), flags=re.M))


def _missing_library_names(path, modules):
    """Names `X.Y...` in the prose that do not exist in the library. X is the notebook's own import,
    `adapgrasp_lite`, or a module's short name; a short name the notebook does not import must
    define Y itself (`datasets.load_adapgrasp_label` names a function that `formats` defines)."""
    import adapgrasp_lite

    bound, bad = _imported_names(path), []
    for i, text in _markdown(path):
        for m in _NAMED.finditer(_without_code(text)):
            head, *parts = m.group(1).split(".")
            if parts[-1] in FILE_SUFFIXES:
                continue
            if head == "adapgrasp_lite" or head in bound:
                found = _lookup(adapgrasp_lite if head == "adapgrasp_lite" else bound[head], parts) is not None
            elif head in modules:
                found = any(_lookup(mod, parts[:1]) is not None and _defines(mod, parts[0])
                            and _lookup(mod, parts) is not None
                            for mod in map(importlib.import_module, modules[head]))
            else:
                continue  # not a library name (numpy, torch, a variable of the page)
            if not found:
                bad.append(f"cell {i}: `{m.group(1)}`")
    return bad


def test_library_name_check_catches_a_wrong_module(tmp_path):
    nb = {"cells": [{"cell_type": "code", "metadata": {}, "source": ["from adapgrasp_lite.data import formats"]},
                    {"cell_type": "markdown", "metadata": {}, "source": [
                        "`formats.load_adapgrasp_label(p)`, `datasets.load_adapgrasp_label`, "
                        "`grasp.no_such_function`, `np.argsort`, `results/book/report.json`, `run.json`"]}]}
    path = tmp_path / "99_probe.ipynb"
    path.write_text(json.dumps(nb))
    assert _missing_library_names(path, _library_modules()) == \
        ["cell 1: `datasets.load_adapgrasp_label`", "cell 1: `grasp.no_such_function`"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_prose_names_only_what_the_library_has(path):
    """Every `module.name` the prose names exists where it says (a renamed or moved function
    leaves the page naming nothing)."""
    bad = _missing_library_names(path, _library_modules())
    assert not bad, f"{path.name}: the prose names what the library does not have: {', '.join(bad)}"


_DOC = re.compile(r"\{doc\}`(?:[^`<]*<)?([^`>]+)>?`")
# A cross-reference written as plain text: "chapter 7", 'chapter "Losses"', "chapter *Judging a grasp*",
# "the first chapter", "the dataset chapter". ("This chapter" and "each chapter" name no other page.)
_PLAIN_REF = re.compile(r"\b[Cc]hapters?\s+(\d+|[\"“*])|\b(first|second|next|previous|last|dataset|execution)"
                        r" chapter\b|\bchapter on \w+|[\"“*](\w[^\"”*]{2,40})[\"”*]'s?\s+chapter\b")


def _pages():
    """Pages of _toc.yml, relative to the book root without suffix ('notebooks/04_matching')."""
    import yaml

    toc = yaml.safe_load((ROOT / "_toc.yml").read_text())
    return [toc["root"]] + [e["file"] for e in toc["chapters"]]


def _doc_target(path, target):
    """The page a {doc} link of `path` points to, relative to the book root, without suffix."""
    import posixpath

    base = "notebooks" if path.suffix == ".ipynb" else "book"
    return target.lstrip("/") if target.startswith("/") else posixpath.normpath(posixpath.join(base, target))


@pytest.mark.parametrize("path", NOTEBOOKS + BOOK_PAGES, ids=[p.stem for p in NOTEBOOKS + BOOK_PAGES])
def test_cross_references_are_doc_links_to_pages_of_the_book(path):
    """Another chapter is named only through a {doc} link (the reader can click it, and -n fails the
    build if it breaks), and every {doc} link names a page of _toc.yml."""
    pages = _pages()
    for i, text in _markdown(path):
        prose = _without_code(text)
        for m in _DOC.finditer(prose):
            assert _doc_target(path, m.group(1).strip()) in pages, f"{path.name} cell {i}: {m.group(0)} is no page"
        plain = _PLAIN_REF.search(re.sub(r"`[^`]*`", "", prose))
        assert not plain, f"{path.name} cell {i}: {plain.group(0)!r}: link the chapter with {{doc}}`NN_name`"


def test_plain_cross_reference_pattern():
    hits = ["see chapter 7", 'chapter "Losses"', "(chapter *Judging a grasp*)", "the first chapter",
            "the dataset chapter", "chapter on execution", "the chapter \"AdapGraspNet\"'s"]
    assert all(_PLAIN_REF.search(h) for h in hits[:-1])
    misses = ["This chapter builds", "each chapter", "the chapter linked from each row", "{doc}`04_matching`"]
    assert not any(_PLAIN_REF.search(m) for m in misses)


_DROPDOWN = re.compile(r"^\s*(:{3,}|`{3,})\{dropdown\}|^\s*(:{3,}|`{3,})\{admonition\}.*\n(\s*:.*\n)*\s*:class:.*dropdown",
                       flags=re.M)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_every_exercise_hides_its_answer_in_a_dropdown(path):
    """Each numbered exercise is followed by its answer in a dropdown (the reader predicts first)."""
    text = next(t for _, t in reversed(_markdown(path)) if re.search(r"^## Exercises\s*$", t, flags=re.M))
    text = text.split("## Exercises", 1)[1]
    items = re.split(r"^\d+\. ", text, flags=re.M)[1:]
    assert items, f"{path.name}: no numbered exercises"
    for n, item in enumerate(items, 1):
        assert len(_DROPDOWN.findall(item)) == 1, f"{path.name}: exercise {n} has no answer dropdown (or several)"
        question = _DROPDOWN.split(item)[0]
        assert question.strip(), f"{path.name}: exercise {n} is only an answer"


def _prints_and_tables_in_one_loop(source):
    """Whether a loop of the cell both prints and shows tables: the page (nb_merge_streams) gathers
    all the printed lines of a cell into one block above the tables, so that every label ends up
    over the first table (chapter 10's two annotation-error tables under one label)."""
    def calls(node):
        names = set()
        for n in ast.walk(node):
            if isinstance(n, ast.Call):
                f = n.func
                names.add(f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else "")
        return names

    src = "\n".join(line for line in source.splitlines() if not line.lstrip().startswith(("%", "!")))
    loops = [n for n in ast.walk(ast.parse(src)) if isinstance(n, (ast.For, ast.While))]
    return any("print" in calls(n) and calls(n) & {"show", "show_rows"} for n in loops)


def test_print_and_table_loop_is_caught():
    assert _prints_and_tables_in_one_loop('for v in "ab":\n    print(v)\n    tables.show(md[v])')
    assert not _prints_and_tables_in_one_loop('for v in "ab":\n    tables.show(md[v])\nprint("done")')


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_each_table_keeps_its_printed_label(path):
    bad = [i for i, c in enumerate(_cells(path)) if c["cell_type"] == "code"
           and _prints_and_tables_in_one_loop("".join(c["source"]))]
    assert not bad, f"{path.name}: cell {bad[0]} prints labels and shows tables in one loop (one cell per table)"
