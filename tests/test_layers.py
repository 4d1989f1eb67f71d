"""The package's imports point one way: down the layers, without cycles.

Every ``import`` / ``from ... import`` of ``torchrl_daecrit`` modules is read
with :mod:`ast` (module-level, function-level and ``TYPE_CHECKING`` imports,
relative and absolute), and each module is mapped to a layer:

    core: the package root and the top-level modules of :data:`CORE`
    -> envs, attacks, sensing, defenses, models, planning (siblings)
    -> evaluation, viz
    -> training
    -> cli

A module may import its own group and any lower layer. Two different groups
of one layer may import each other only where :data:`ALLOWED_SAME_LAYER` says
so (in that direction); there is no upward import and no import cycle between
modules. Importing ``a.b.c`` also runs ``a.b/__init__.py``, so that package
counts as imported too (unless it is a package of the importer itself).
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = "torchrl_daecrit"
PKG_DIR = Path(__file__).resolve().parents[1] / PKG
#: Top-level modules of the core layer (the package root ``torchrl_daecrit`` is core too).
CORE = frozenset({"actions", "checkpoint_io", "errors", "geometry", "gym_registration", "keys",
                  "provenance", "ray_runtime", "resources", "reward", "stateful_transform"})
#: Layer of every group (a subpackage, ``cli`` or ``core``).
LAYERS = {"core": 0, "envs": 1, "attacks": 1, "sensing": 1, "defenses": 1, "models": 1, "planning": 1,
          "evaluation": 2, "viz": 2, "training": 3, "cli": 4}
#: ``(importer, imported)`` groups of one layer that may import each other, in that direction.
#: Kept minimal: every pair listed here must be in use (test_allowed_same_layer_pairs_are_used).
ALLOWED_SAME_LAYER = frozenset({("evaluation", "viz"), ("planning", "models")})


# --------------------------------------------------------------------------- the walker
def module_name(path: Path, root: Path = PKG_DIR) -> str:
    """``torchrl_daecrit/a/b.py`` -> ``torchrl_daecrit.a.b``; a package's ``__init__.py`` -> the package."""
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(name: str, source: str, is_package: bool, modules: set[str]) -> set[tuple[str, int]]:
    """``(imported module, line)`` of every import of ``PKG`` in ``source`` (anywhere in the file).

    ``from X import y`` names the module ``X.y`` when that is a module of
    ``modules``, else ``X``. Relative imports are resolved against ``name``.
    """
    found: set[tuple[str, int]] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found |= {(a.name, node.lineno) for a in node.names if a.name.split(".")[0] == PKG}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                if not base:
                    raise AssertionError(f"{name}:{node.lineno}: relative import above the package")
                target = ".".join([*base, *([node.module] if node.module else [])])
            else:
                target = node.module or ""
            if target.split(".")[0] != PKG:
                continue
            for a in node.names:
                sub = f"{target}.{a.name}"
                found.add((sub if sub in modules else target, node.lineno))
    return found


def import_graph(root: Path = PKG_DIR) -> dict[str, set[tuple[str, int]]]:
    """``module -> {(imported module, line)}`` of every module under ``root``, parent packages included."""
    paths = {module_name(p, root): p for p in sorted(root.rglob("*.py"))}
    modules = set(paths)
    graph: dict[str, set[tuple[str, int]]] = {}
    for name, path in paths.items():
        edges = set()
        for target, line in imports_of(name, path.read_text(), path.name == "__init__.py", modules):
            parts = target.split(".")
            for k in range(1, len(parts) + 1):  # a.b.c runs a/__init__.py and a/b/__init__.py too
                pkg = ".".join(parts[:k])
                if k == len(parts) or not (name == pkg or name.startswith(pkg + ".")):
                    edges.add((pkg, line))
        graph[name] = {(t, line) for t, line in edges if t != name}
    return graph


def group(module: str) -> str | None:
    """The layer group of a module: ``core``, a subpackage's name, ``cli``, or ``None`` (unmapped)."""
    parts = module.split(".")
    if parts == [PKG] or (len(parts) == 2 and parts[1] in CORE):
        return "core"
    return parts[1] if len(parts) > 1 and parts[1] in LAYERS and parts[1] != "core" else None


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components of ``graph`` (node -> successors)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    comps: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            comps.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return comps


@pytest.fixture(scope="module")
def graph() -> dict[str, set[tuple[str, int]]]:
    g = import_graph()
    # the walk found the package (not an empty or wrong folder)
    assert len(g) > 50 and f"{PKG}.evaluation.sweep" in {t for t, _ in g[f"{PKG}.cli"]}
    return g


def _edges(graph):
    """``(module, imported, line)``; a parent package imported on the same line as its submodule is left
    out (the submodule's edge names the same import)."""
    for m in sorted(graph):
        for t, line in sorted(graph[m]):
            if not any(u.startswith(t + ".") and ln == line for u, ln in graph[m]):
                yield m, t, line


# --------------------------------------------------------------------------- the walker itself
def test_walker_sees_every_import_form(tmp_path):
    root = tmp_path / PKG
    (root / "sub").mkdir(parents=True)
    (root / "__init__.py").write_text("from .core_mod import x\n")
    (root / "core_mod.py").write_text("x = 1\n")
    (root / "other.py").write_text("")
    (root / "sub" / "__init__.py").write_text("from . import leaf\nfrom .. import other\n")
    (root / "sub" / "leaf.py").write_text(
        "import os\n"
        "import torchrl_daecrit.other\n"
        "from .. import x\n"
        "from ..core_mod import x as y\n"
        "from . import helper\n"
        "def f():\n"
        "    from torchrl_daecrit.sub import leaf2\n"
        "class C:\n"
        "    def g(self):\n"
        "        import torchrl_daecrit.sub.leaf2 as L\n")
    (root / "sub" / "leaf2.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                                           "    from ..other import z\n")
    g = import_graph(root)
    leaf = f"{PKG}.sub.leaf"
    assert g[leaf] == {(f"{PKG}.other", 2), (PKG, 3), (f"{PKG}.core_mod", 4), (f"{PKG}.sub", 5),
                       (f"{PKG}.sub.leaf2", 7), (f"{PKG}.sub.leaf2", 10)}
    assert g[f"{PKG}.sub"] == {(f"{PKG}.sub.leaf", 1), (f"{PKG}.other", 2)}
    assert g[f"{PKG}.sub.leaf2"] == {(f"{PKG}.other", 3)}
    # a.b.c from outside a.b runs a/b/__init__.py: the package counts as imported
    (root / "top.py").write_text("def h():\n    from .sub.leaf2 import q\n")
    assert import_graph(root)[f"{PKG}.top"] == {(f"{PKG}.sub", 2), (f"{PKG}.sub.leaf2", 2)}
    comps = strongly_connected({m: {t for t, _ in e} for m, e in g.items()})
    assert [f"{PKG}.sub", f"{PKG}.sub.leaf"] in comps  # sub imports leaf, leaf imports `from . import helper`


def test_every_module_has_a_layer(graph):
    unmapped = sorted(m for m in graph if group(m) is None)
    assert not unmapped, f"modules with no layer (add them to CORE or LAYERS in {Path(__file__).name}): {unmapped}"


# --------------------------------------------------------------------------- the rules
def test_no_import_cycles(graph):
    succ = {m: {t for t, _ in e} for m, e in graph.items()}
    cycles = [c for c in strongly_connected(succ) if len(c) > 1]
    lines = []
    for comp in cycles:
        inside = [f"{m}:{line} -> {t}" for m, t, line in _edges(graph) if m in comp and t in comp]
        lines.append(" | ".join(inside))
    assert not cycles, "import cycles:\n  " + "\n  ".join(lines)


def test_no_module_imports_a_higher_layer(graph):
    bad = [f"{m}:{line} -> {t} ({group(m)} -> {group(t)})" for m, t, line in _edges(graph)
           if group(m) and group(t) and LAYERS[group(m)] < LAYERS[group(t)]]
    assert not bad, "upward imports:\n  " + "\n  ".join(bad)


def test_same_layer_groups_import_each_other_only_where_allowed(graph):
    bad = [f"{m}:{line} -> {t} ({group(m)} -> {group(t)})" for m, t, line in _edges(graph)
           if group(m) and group(t) and group(m) != group(t) and LAYERS[group(m)] == LAYERS[group(t)]
           and (group(m), group(t)) not in ALLOWED_SAME_LAYER]
    assert not bad, "imports between groups of one layer (not in ALLOWED_SAME_LAYER):\n  " + "\n  ".join(bad)


def test_allowed_same_layer_pairs_are_used(graph):
    used = {(group(m), group(t)) for m, t, _ in _edges(graph)}
    assert all(LAYERS[a] == LAYERS[b] for a, b in ALLOWED_SAME_LAYER)
    assert ALLOWED_SAME_LAYER <= used, f"unused ALLOWED_SAME_LAYER pairs: {sorted(ALLOWED_SAME_LAYER - used)}"
