"""The packages' structure (issue 23), by a static scan with :mod:`ast`:

* the import graphs run one way: every module's imports, module-level and function-local alike
  (relative imports resolved, lazy ``importlib`` loaders counted), have no cycle among a
  package's modules (the cycle is named), and no module imports an underscore name of another
  module of its package;
* no module grows past :data:`MAX_LINES` lines, no function past :data:`MAX_FUNCTION_LINES`,
  and no compiled (numba) function takes more than :data:`MAX_COMPILED_ARGS` arguments, but
  for the explicit allow-lists (which only shrink)."""

from __future__ import annotations

import ast
import itertools
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: The scanned packages.
PACKAGES = ("agents", "formation_env")
#: Most lines a module may have.
MAX_LINES = 500
#: Modules over :data:`MAX_LINES` today (module name: lines at most), to split.
BIG_MODULES: dict[str, int] = {}
#: Most lines a function (or method) may have, its docstring included.
MAX_FUNCTION_LINES = 60
#: Functions over :data:`MAX_FUNCTION_LINES` today ("module:function": lines at most).
LONG_FUNCTIONS: dict[str, int] = {}
#: Most arguments a compiled function (``@njit``, ``@jit``, ``@vectorize``) may take.
MAX_COMPILED_ARGS = 10
#: Compiled functions allowed more ("module:function": arguments), each with its reason.
MANY_ARGS: dict[str, int] = {
    # the hot path's Python boundary (advance_serial / advance_parallel): numba types each
    # argument at every call, and grouped tuples cost 0.35 us more per step than the same
    # arrays passed flat (7 % of a one-env step); it builds its records inside
    "formation_env.stepping:_advance_of.advance_": 19,
}
#: ``(module, imported module, name)`` of underscore names imported across modules today, to
#: remove (each is a name to make public or a helper to move).
KNOWN_PRIVATE_IMPORTS: set[tuple[str, str, str]] = set()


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


def _module_aliases(module: str, tree, known: set[str]) -> dict[str, str]:
    """Local name -> module of ``known`` that it names (``import a.b as S``, ``from a import
    b`` and ``from a import b as S``, at any depth)."""
    out = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.asname and alias.name in known:
                    out[alias.asname] = alias.name
        elif isinstance(node, ast.ImportFrom):
            base = _base(module, False, node)
            for alias in node.names:
                if f"{base}.{alias.name}" in known:
                    out[alias.asname or alias.name] = f"{base}.{alias.name}"
    return out


def private_imports(package: str, allowed=frozenset()) -> list[str]:
    """``module:line imports other._name`` for each underscore name (not dunder) of another
    scanned module that a module of ``package`` imports (``from other import _name``) or reads
    through a module alias (``other._name``), but for the ``(module, other, _name)`` of
    ``allowed``."""
    known = {m for pkg in PACKAGES for m in modules(pkg)}
    found = []
    for mod, path in modules(package).items():
        for target, name, line in imports(mod, path, known):
            if target in known and target != mod and name.startswith("_") \
                    and not name.startswith("__") and (mod, target, name) not in allowed:
                found.append(f"{mod}:{line} imports {target}.{name}")
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        aliases = _module_aliases(mod, tree, known)
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                    and node.value.id in aliases and node.attr.startswith("_") \
                    and not node.attr.startswith("__"):
                target = aliases[node.value.id]
                if target != mod and (mod, target, node.attr) not in allowed:
                    found.append(f"{mod}:{node.lineno} imports {target}.{node.attr}")
    return found


@pytest.mark.parametrize("package", PACKAGES)
def test_no_import_cycle(package):
    edges = graph(package)
    cycle = find_cycle(edges)
    assert cycle is None, f"import cycle in {package}/: {_describe(cycle, edges)}"


@pytest.mark.parametrize("package", PACKAGES)
def test_no_private_names_across_modules(package):
    assert private_imports(package, KNOWN_PRIVATE_IMPORTS) == []


def test_the_allow_lists_are_current():
    """Each allowed private import still exists (else: remove it from the list)."""
    found = set()
    for package in PACKAGES:
        known = set(modules(package))
        for mod, path in modules(package).items():
            for target, name, _ in imports(mod, path, known):
                found.add((mod, target, name))
    assert KNOWN_PRIVATE_IMPORTS <= found, KNOWN_PRIVATE_IMPORTS - found


@pytest.mark.parametrize("package", PACKAGES)
def test_no_big_module(package):
    lines = {m: len(p.read_text(encoding="utf-8").splitlines())
             for m, p in modules(package).items()}
    too_big = {m: n for m, n in lines.items() if n > BIG_MODULES.get(m, MAX_LINES)}
    assert too_big == {}, f"modules over {MAX_LINES} lines (split them): {too_big}"
    stale = {m: lines[m] for m in BIG_MODULES if m in lines and lines[m] <= MAX_LINES}
    assert stale == {}, f"shrink BIG_MODULES: these are no longer over {MAX_LINES}: {stale}"


_COMPILERS = {"njit", "jit", "vectorize", "guvectorize"}


def _is_compiler(node) -> bool:
    """``njit``, ``numba.njit``, ``njit(cache=True)``, ...: a numba compiler or its call."""
    node = node.func if isinstance(node, ast.Call) else node
    name = node.attr if isinstance(node, ast.Attribute) else getattr(node, "id", "")
    return name in _COMPILERS


def _defs(node, mod: str, prefix: str, wrapped: set[str]):
    for child in ast.iter_child_nodes(node):
        if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
            name = prefix + child.name
            a = child.args
            n_args = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs)
            compiled = child.name in wrapped or any(_is_compiler(d)
                                                    for d in child.decorator_list)
            yield f"{mod}:{name}", child.end_lineno - child.lineno + 1, compiled, n_args
            yield from _defs(child, mod, name + ".", wrapped)
        elif isinstance(child, ast.ClassDef):
            yield from _defs(child, mod, prefix + child.name + ".", wrapped)


def functions(package: str):
    """``("module:qualified.name", lines, compiled, arguments)`` of every function and method
    of ``package`` (nested ones included); ``compiled``: decorated with numba's ``njit``,
    ``jit``, ``vectorize`` or ``guvectorize``, or passed to one (``njit(f)``,
    ``njit(cache=True)(f)``)."""
    for mod, path in modules(package).items():
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        wrapped = {arg.id for node in ast.walk(tree) if isinstance(node, ast.Call)
                   and (_is_compiler(node.func) if isinstance(node.func, ast.Call)
                        else isinstance(node.func, ast.Name | ast.Attribute)
                        and _is_compiler(node.func))
                   for arg in node.args if isinstance(arg, ast.Name)}
        yield from _defs(tree, mod, "", wrapped)


@pytest.mark.parametrize("package", PACKAGES)
def test_no_long_function(package):
    found = {name: n for name, n, _, _ in functions(package)}
    too_long = {f: n for f, n in found.items() if n > LONG_FUNCTIONS.get(f, MAX_FUNCTION_LINES)}
    assert too_long == {}, f"functions over {MAX_FUNCTION_LINES} lines (split them): {too_long}"
    stale = {f: found[f] for f in LONG_FUNCTIONS
             if f.split(":")[0].startswith(package + ".") or f.split(":")[0] == package
             if f in found and found[f] <= MAX_FUNCTION_LINES}
    assert stale == {}, f"shrink LONG_FUNCTIONS: {stale}"


@pytest.mark.parametrize("package", PACKAGES)
def test_compiled_functions_take_few_arguments(package):
    """Compiled functions take named records (NamedTuples), not long lists of arrays."""
    found = {name: n for name, _, compiled, n in functions(package) if compiled}
    many = {f: n for f, n in found.items() if n > MANY_ARGS.get(f, MAX_COMPILED_ARGS)}
    assert many == {}, f"compiled functions over {MAX_COMPILED_ARGS} arguments: {many}"
    stale = {f: found[f] for f in MANY_ARGS
             if f.startswith(package + ".") and found.get(f, 0) <= MAX_COMPILED_ARGS}
    assert stale == {}, f"shrink MANY_ARGS: {stale}"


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
    monkeypatch.setitem(globals(), "PACKAGES", ("pkg",))
    assert private_imports("pkg") == ["pkg.b:3 imports pkg.a._hidden"]
    (pkg / "e.py").write_text("from pkg import a as A\n\ndef h():\n    return A._hidden\n")
    assert private_imports("pkg")[-1] == "pkg.e:4 imports pkg.a._hidden"


def test_the_scan_finds_long_and_compiled_functions(tmp_path, monkeypatch):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    body = "\n".join(f"    x{i} = {i}" for i in range(70))
    (pkg / "m.py").write_text(
        "from numba import njit\n\n@njit(cache=True)\ndef k(a, b, c, d, e, f, g, h, i, j, "
        "l):\n    return a\n\n"
        f"def long():\n{body}\n\n"
        "def make():\n    def inner(a, b, c, d, e, f, g, h, i, j, l):\n        return a\n"
        "    return njit(inner)\n")
    monkeypatch.setitem(globals(), "ROOT", tmp_path)
    got = {name: (n, compiled, args) for name, n, compiled, args in functions("pkg")}
    assert got["pkg.m:k"] == (2, True, 11)
    assert got["pkg.m:long"][0] == 71 and not got["pkg.m:long"][1]
    assert got["pkg.m:make.inner"][1:] == (True, 11)

