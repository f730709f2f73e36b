"""Every chapter notebook runs in the smoke profile, and each has a papermill parameters cell."""
import ast
import json

import pytest

from adapgrasp_lite import notebooks
from conftest import ROOT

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
    assert values.get("profile") == "smoke", f"{path.name}: parameters cell must set profile = \"smoke\""


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_in_smoke_profile(path, tmp_path):
    out = notebooks.run_notebook(path, tmp_path / path.name, profile="smoke", timeout=600)
    cells = _cells(out)
    errors = [o for c in cells if c["cell_type"] == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors
    # papermill injected the profile after the parameters cell
    injected = [c for c in cells if "injected-parameters" in c.get("metadata", {}).get("tags", [])]
    assert injected and 'profile = "smoke"' in "".join(injected[0]["source"])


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
