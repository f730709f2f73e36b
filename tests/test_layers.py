"""The package's architecture, enforced: every module sits in one layer and imports only its own
layer or those below (function-level imports included), and no two modules import each other,
directly or round a longer loop.

LAYERS is the map CONTRIBUTING.md describes; a new module must be added to it, in the lowest
layer whose modules it needs. The graph is read from the source with `ast` (every
`from . import x` / `from .x import y` / `from adapgrasp_lite.x import y`, wherever it appears).
"""
from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

from conftest import ROOT

PKG = ROOT / "src" / "adapgrasp_lite"
# lowest first
LAYERS = [
    ("util", {"fileio", "errors", "plotting", "project"}),
    ("core", {"grasp", "geometry", "camera", "metrics", "profiles", "synth.catalogue"}),
    ("policy", {"execution", "safety"}),
    ("sim", {"bullet", "sim"}),
    ("data", {"datasets", "synth", "synth.scene", "synth.annotate", "synth.generator", "synth.stats",
              "synth.validate"}),
    # a model, its losses and matching, the recipe its config carries (schedule keys), the registry of
    # models by name and the checkpoint format that rebuilds them
    ("models", {"matching", "losses", "denoising", "model", "model.adapgrasp", "model.backbone", "model.config",
                "model.deformable_attention", "model.heads", "model.layers", "model.transformer", "baselines",
                "baselines.detector", "baselines.maps", "baselines.nets", "schedule", "registry", "checkpoint"}),
    ("training", {"evaluate", "train", "results", "artifacts"}),
    ("experiments", {"experiments", "clutter", "arm", "reproduce"}),
    ("book", {"book", "book.tables", "book.report", "notebooks"}),
    ("cli", {"cli"}),
]
LAYER_OF = {m: i for i, (_, mods) in enumerate(LAYERS) for m in mods}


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
    assert "checkpoint" in g["train"] and "registry" in g["checkpoint"]  # module-level imports
    assert "synth" in g["artifacts"]                                       # a function-level import


def test_no_import_cycle():
    found = cycles(graph())
    assert not found, f"import cycles: {found}"


def test_every_module_has_a_layer():
    missing = sorted(set(graph()) - set(LAYER_OF))
    assert not missing, f"modules in no layer of tests/test_layers.py (and CONTRIBUTING.md): {missing}"


@pytest.mark.parametrize("module", sorted(LAYER_OF))
def test_imports_go_down_only(module):
    g = graph()
    if module not in g:
        pytest.fail(f"{module} is in LAYERS but not in the package")
    up = sorted(t for t in g[module] if LAYER_OF.get(t, -1) > LAYER_OF[module])
    assert not up, (f"{module} ({LAYERS[LAYER_OF[module]][0]}) imports from higher layers: "
                    + ", ".join(f"{t} ({LAYERS[LAYER_OF[t]][0]})" for t in up))
