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
CODE_WIDTH = 90  # characters of a code line the book's text column shows without cutting it


def _code_cells(path):
    return [c for c in _cells(path) if c["cell_type"] == "code"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_shown_code_fits_the_page(path):
    """Code the page shows keeps its lines short; plumbing with long lines is collapsed (hide-input)."""
    long_lines = [(i, line) for i, c in enumerate(_cells(path)) if c["cell_type"] == "code"
                  and not HIDDEN & set(c.get("metadata", {}).get("tags", []))
                  for line in "".join(c["source"]).splitlines() if len(line) > CODE_WIDTH]
    assert not long_lines, f"{path.name}: cell {long_lines[0][0]} shows a {len(long_lines[0][1])}-character line"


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


MAX_CELL_LINES = 25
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
