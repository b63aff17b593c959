"""The packages' import graphs run one way (issue 23): a static scan with :mod:`ast` of every
module's imports, module-level and function-local alike (relative imports resolved), that fails
on any cycle among a package's modules and names it; no module imports an underscore name of
another module of its package; and no module of ``agents/`` grows past :data:`MAX_LINES`
lines, but for the explicit allow-list :data:`BIG_MODULES` (which only shrinks)."""

from __future__ import annotations

import ast
import itertools
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Most lines a module of ``agents/`` may have.
MAX_LINES = 600
#: Modules of ``agents/`` over :data:`MAX_LINES` today (module name: lines at most), to split.
BIG_MODULES: dict[str, int] = {
    "agents.optimal": 700,  # the fuel floor; being edited in parallel (issue 23)
}
#: ``(module, imported module, name)`` of underscore names imported across modules today, to
#: remove (each is a name to make public or a helper to move).
KNOWN_PRIVATE_IMPORTS = {
    # agents/mpc.py and agents/controllers.py are being edited in parallel (issue 23)
    ("agents.mpc", "agents.controllers", "_ModelBasedController"),
}


def modules(package: str) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` file of ``package`` (a folder of ROOT)."""
    out = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _base(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    """The absolute module an ``from ... import`` names (relative levels resolved)."""
    if not node.level:
        return node.module or ""
    parts = module.split(".")
    if not is_package:
        parts.pop()
    parts = parts[:len(parts) - (node.level - 1)]
    return ".".join(parts + ([node.module] if node.module else []))


def imports(module: str, path: Path, known: set[str]) -> list[tuple[str, str, int]]:
    """(imported module, imported name or "", line) for every import in ``path``, at any depth
    (functions, methods, ``if`` blocks), each resolved to a module of ``known`` where it is one:
    ``from pkg import mod`` imports the module ``pkg.mod``. A call whose first argument is the
    name of a module of ``known`` (``importlib.import_module("agents.envs")``, the lazy
    loaders ``_lazy("agents.envs", "make_venv")``) counts as importing it."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    is_package = path.name == "__init__.py"
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(alias.name, "", node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _base(module, is_package, node)
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                if sub in known:
                    out.append((sub, "", node.lineno))
                else:
                    out.append((base, alias.name, node.lineno))
        elif isinstance(node, ast.Call) and node.args \
                and isinstance(node.args[0], ast.Constant) and node.args[0].value in known:
            out.append((node.args[0].value, "", node.lineno))
    return out


def graph(package: str) -> dict[str, dict[str, int]]:
    """Module -> {module of the same package it imports: first line}; a package's
    ``__init__`` is not an edge of its own modules (importing ``pkg.mod`` runs it first)."""
    mods = modules(package)
    known = set(mods)
    edges: dict[str, dict[str, int]] = {m: {} for m in mods}
    for mod, path in mods.items():
        for target, _name, line in imports(mod, path, known):
            if target in known and target != mod and not mod.startswith(target + "."):
                edges[mod].setdefault(target, line)
    return edges


def find_cycle(edges: dict[str, dict[str, int]]) -> list[str] | None:
    """One cycle of ``edges`` as [a, b, ..., a], or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node):
        state[node] = 1
        stack.append(node)
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                return [*stack[stack.index(nxt):], nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(edges):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def _describe(cycle: list[str], edges) -> str:
    return " -> ".join(f"{a} (line {edges[a][b]})" for a, b in itertools.pairwise(cycle)) \
        + f" -> {cycle[-1]}"


def private_imports(package: str, allowed=frozenset()) -> list[str]:
    """``module:line imports other._name`` for each underscore name (not dunder) imported from
    another module of ``package``, but for the ``(module, other, _name)`` of ``allowed``."""
    mods = modules(package)
    known = set(mods)
    found = []
    for mod, path in mods.items():
        for target, name, line in imports(mod, path, known):
            if target in known and target != mod and name.startswith("_") \
                    and not name.startswith("__") and (mod, target, name) not in allowed:
                found.append(f"{mod}:{line} imports {target}.{name}")
    return found


_FORMATION_ENV = pytest.param(
    "formation_env", marks=pytest.mark.xfail(
        strict=False, reason="formation_env/ is being restructured in parallel (issue 23): its "
                             "cycles and private imports are the other engineer's to remove"))


@pytest.mark.parametrize("package", ["agents", _FORMATION_ENV])
def test_no_import_cycle(package):
    edges = graph(package)
    cycle = find_cycle(edges)
    assert cycle is None, f"import cycle in {package}/: {_describe(cycle, edges)}"


@pytest.mark.parametrize("package", ["agents", _FORMATION_ENV])
def test_no_private_names_across_modules(package):
    assert private_imports(package, KNOWN_PRIVATE_IMPORTS) == []


def test_the_allow_lists_are_current():
    """Each allowed private import still exists (else: remove it from the list)."""
    found = set()
    for mod, path in modules("agents").items():
        for target, name, _ in imports(mod, path, set(modules("agents"))):
            found.add((mod, target, name))
    assert KNOWN_PRIVATE_IMPORTS <= found, KNOWN_PRIVATE_IMPORTS - found


def test_no_big_module_in_agents():
    lines = {m: len(p.read_text(encoding="utf-8").splitlines())
             for m, p in modules("agents").items()}
    too_big = {m: n for m, n in lines.items() if n > BIG_MODULES.get(m, MAX_LINES)}
    assert too_big == {}, f"modules over {MAX_LINES} lines (split them): {too_big}"
    stale = {m: lines.get(m) for m, n in BIG_MODULES.items() if lines.get(m, 0) <= MAX_LINES}
    assert stale == {}, f"shrink BIG_MODULES: these are no longer over {MAX_LINES}: {stale}"


def test_the_scan_finds_cycles_and_private_names(tmp_path, monkeypatch):
    """The checker itself: a function-local, relative import closes a cycle, and an
    underscore name is found."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg.b import thing\n")
    (pkg / "b.py").write_text("def f():\n    from . import a\n    from .a import _hidden\n")
    (pkg / "c.py").write_text("import importlib\nm = importlib.import_module('pkg.d')\n")
    (pkg / "d.py").write_text("def g():\n    from pkg import c\n")
    monkeypatch.setitem(globals(), "ROOT", tmp_path)
    edges = graph("pkg")
    assert find_cycle(edges) == ["pkg.a", "pkg.b", "pkg.a"]
    assert edges["pkg.c"] == {"pkg.d": 2} and edges["pkg.d"] == {"pkg.c": 2}
    assert private_imports("pkg") == ["pkg.b:3 imports pkg.a._hidden"]
