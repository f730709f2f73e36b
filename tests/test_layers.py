"""The package's architecture, enforced: every module sits in one layer and imports only its own
layer or those below (function-level imports included), and no two modules import each other,
directly or round a longer loop.

The layers are the package's folders (LAYERS, lowest first, as CONTRIBUTING.md describes); a new
module goes into the lowest layer whose modules it needs. The graph is read from the source with `ast` (every
`from . import x` / `from .x import y` / `from adapgrasp_lite.x import y`, wherever it appears).
"""
from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

from conftest import ROOT

PKG = ROOT / "src" / "adapgrasp_lite"
# The layers, lowest first: each is a folder of the package (cli is the one top-level module).
LAYERS = ["util", "core", "policy", "sim", "data", "models", "training", "experiments", "book", "cli"]


def layer(module: str) -> int:
    """The layer of a dotted module name below adapgrasp_lite: its folder."""
    return LAYERS.index(module.split(".")[0])




def modules() -> dict[str, Path]:
    """{dotted name below adapgrasp_lite ('' for the package itself): file}."""
    out = {}
    for f in PKG.rglob("*.py"):
        parts = f.relative_to(PKG).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


def imports_of(name: str, path: Path, known) -> set[str]:
    """The package modules that module `name` imports anywhere in its source."""
    pkg = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found = set()
    for n in ast.walk(ast.parse(path.read_text())):
        if isinstance(n, ast.ImportFrom):
            if n.level:
                base = pkg[:len(pkg) - (n.level - 1)] if n.level > 1 else pkg
                mod = ".".join(base + ([n.module] if n.module else []))
            elif n.module and n.module.split(".")[0] == "adapgrasp_lite":
                mod = n.module[len("adapgrasp_lite"):].lstrip(".")
            else:
                continue
            for a in n.names:
                sub = f"{mod}.{a.name}" if mod else a.name
                target = sub if sub in known else mod
                if target in known and target != name:
                    found.add(target)
        elif isinstance(n, ast.Import):
            for a in n.names:
                if a.name.startswith("adapgrasp_lite."):
                    t = a.name[len("adapgrasp_lite."):]
                    if t in known and t != name:
                        found.add(t)
    return found


@functools.lru_cache(maxsize=1)
def graph() -> dict[str, set[str]]:
    mods = modules()
    return {m: imports_of(m, f, mods) for m, f in mods.items() if m}


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_cycle_finder_finds_a_loop():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_the_import_graph_is_read_from_the_source():
    g = graph()
    assert "models.checkpoint" in g["training.train"]                  # module-level imports
    assert "models.registry" in g["models.checkpoint"]
    assert "data.synth" in g["training.artifacts"]                    # a function-level import


def test_no_import_cycle():
    found = cycles(graph())
    assert not found, f"import cycles: {found}"


def test_every_module_is_in_a_layer():
    stray = sorted(m for m in graph() if m.split(".")[0] not in LAYERS)
    assert not stray, f"modules outside the layer folders {LAYERS}: {stray}"


@pytest.mark.parametrize("module", sorted(m for m in modules() if m))
def test_imports_go_down_only(module):
    g = graph()
    up = sorted(t for t in g[module] if layer(t) > layer(module))
    assert not up, (f"{module} ({LAYERS[layer(module)]}) imports from higher layers: "
                    + ", ".join(f"{t} ({LAYERS[layer(t)]})" for t in up))


MAX_LINES = 400


@pytest.mark.parametrize("module", sorted(m for m in modules() if m))
def test_a_long_module_says_why(module):
    """No module over MAX_LINES lines unless its docstring says why it is kept as one."""
    path = modules()[module]
    n = len(path.read_text().splitlines())
    doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    assert n <= MAX_LINES or "Kept as one module" in doc, (
        f"{module}: {n} lines; split it by concept or say in its docstring why it is kept as one module")
