"""The code's shape, read from the source with ast (nothing is imported): no import cycle among
the modules of the core or of one plugin package (imports inside functions and under
``TYPE_CHECKING`` count; modules imported by name at run time, with importlib, are not seen), no
core module over 450 lines, the core never imports a plugin, and no module-level name of the
core bound to a mutable container: constants are tuples, frozensets or read-only mappings
(``types.MappingProxyType``) of immutable values."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "acstudy"
PLUGINS = ROOT / "plugins"
MAX_LINES = 450
#: calls that build a mutable container
MUTABLE_CALLS = frozenset({"dict", "list", "set", "bytearray", "defaultdict", "OrderedDict",
                           "Counter", "deque", "ChainMap"})
#: calls that freeze their argument: immutable when what they are given holds immutables
FREEZING_CALLS = frozenset({"MappingProxyType", "frozenset", "tuple"})
#: module-level names that are mutable by the language's convention (``from m import *``)
CONVENTIONAL = frozenset({"__all__"})
PLUGIN_PACKAGES = sorted(p.name for p in PLUGINS.iterdir() if (p / "__init__.py").is_file())


def modules(root: Path) -> dict[str, Path]:
    """Dotted module name -> source file, for the package at ``root``."""
    found = {}
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(root.parent).with_suffix("").parts
        found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def imports(name: str, path: Path) -> list[tuple[str, tuple[str, ...]]]:
    """What module ``name`` (source ``path``) imports anywhere in its source, relative imports
    resolved: (module, names) per statement, names empty for ``import module``."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            out += [(alias.name, ()) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[:len(parts) - node.level + 1] + ([base] if base else []))
            out.append((base, tuple(alias.name for alias in node.names)))
    return out


def graph(root: Path) -> dict[str, set[str]]:
    """Module -> the modules of the same package it imports: ``from m import x`` is an edge
    to the submodule m.x when there is one, else to m."""
    known = modules(root)
    edges = {}
    for name, path in known.items():
        targets = set()
        for module, names in imports(name, path):
            subs = {f"{module}.{n}" for n in names} & known.keys()
            targets |= subs
            if len(subs) < len(names) or not names:
                targets.add(module)
        edges[name] = (targets & known.keys()) - {name}
    return edges


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))
    for v in sorted(edges):
        visit(v)
    return out


def _called(node: ast.Call) -> str:
    return node.func.attr if isinstance(node.func, ast.Attribute) else \
        getattr(node.func, "id", "")


def mutable(node: ast.expr) -> bool:
    """Whether the expression builds a mutable container, or a tuple, frozenset or read-only
    mapping holding one."""
    if isinstance(node, (ast.Dict, ast.List, ast.Set, ast.DictComp, ast.ListComp, ast.SetComp)):
        return True
    if isinstance(node, ast.Tuple):
        return any(mutable(e) for e in node.elts)
    if isinstance(node, ast.Call):
        name = _called(node)
        if name in MUTABLE_CALLS:
            return True
        if name in FREEZING_CALLS:
            inner = []
            for arg in node.args:
                if isinstance(arg, ast.Dict):
                    inner += arg.values
                elif isinstance(arg, (ast.List, ast.Set)):
                    inner += arg.elts
                elif isinstance(arg, (ast.DictComp, ast.ListComp, ast.SetComp)):
                    inner.append(arg.value if isinstance(arg, ast.DictComp) else arg.elt)
                elif isinstance(arg, ast.Call) and _called(arg) in MUTABLE_CALLS:
                    inner += [*arg.args, *(k.value for k in arg.keywords)]
                else:
                    inner.append(arg)
            return any(mutable(e) for e in inner)
    return False


def module_bindings(path: Path) -> list[tuple[str, int, ast.expr]]:
    """(name, line, value) of every assignment at module level (inside if/try/with blocks too,
    not in functions or classes)."""
    out, todo = [], list(ast.parse(path.read_text(), filename=str(path)).body)
    while todo:
        node = todo.pop(0)
        if isinstance(node, (ast.If, ast.Try, ast.With)):
            todo += [*node.body, *getattr(node, "orelse", []), *getattr(node, "finalbody", []),
                     *(s for h in getattr(node, "handlers", []) for s in h.body)]
        elif isinstance(node, ast.Assign):
            out += [(ast.unparse(t), node.lineno, node.value) for t in node.targets]
        elif isinstance(node, (ast.AnnAssign, ast.AugAssign)) and node.value is not None:
            out.append((ast.unparse(node.target), node.lineno, node.value))
    return out


# -- the scanner itself, on sources with known answers -------------------------------------
def write_package(tmp_path: Path, files: dict[str, str]) -> Path:
    for relative, text in files.items():
        path = tmp_path / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return tmp_path / "pkg"


def test_scanner_finds_cycles_through_relative_function_level_and_type_checking_imports(
        tmp_path):
    root = write_package(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/a.py": "from .sub import b\n",
        "pkg/sub/__init__.py": "",
        "pkg/sub/b.py": "def f():\n    from ..c import g\n",
        "pkg/c.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import pkg.a\n",
        "pkg/d.py": "import pkg.a\n",   # into the cycle, not on it
    })
    assert graph(root)["pkg.a"] == {"pkg.sub.b"}
    assert graph(root)["pkg.sub.b"] == {"pkg.c"}
    assert cycles(graph(root)) == [["pkg.a", "pkg.c", "pkg.sub.b"]]


def test_scanner_accepts_a_package_importing_its_own_submodules(tmp_path):
    root = write_package(tmp_path, {
        "pkg/__init__.py": "from pkg.a import f\nfrom . import b\n",
        "pkg/a.py": "from pkg.b import g\n",
        "pkg/b.py": "import math\n",
    })
    assert graph(root) == {"pkg": {"pkg.a", "pkg.b"}, "pkg.a": {"pkg.b"}, "pkg.b": set()}
    assert cycles(graph(root)) == []


def test_mutable_bindings_are_told_from_frozen_ones(tmp_path):
    path = tmp_path / "m.py"
    path.write_text("""
import collections, types
A = {"x": 1}
B = [1, 2]
C = collections.defaultdict(list)
D = types.MappingProxyType({"x": (1, 2)})
E = types.MappingProxyType({"x": [1, 2]})
F = frozenset({1, 2})
G = (1, [2])
H: dict = {}
J = types.MappingProxyType(dict(x=1, y=(2,)))
L = frozenset([1, 2])
M = types.MappingProxyType({k: [k] for k in "ab"})
if True:
    I = set()
__all__ = ["A"]
def f():
    local = {}
class K:
    attribute = {}
""")
    found = {name for name, _, value in module_bindings(path) if mutable(value)}
    assert found == {"A", "B", "C", "E", "G", "H", "I", "M", "__all__"}


# -- the rules -------------------------------------------------------------------------------
def test_no_import_cycle_in_the_core():
    found = cycles(graph(CORE))
    assert not found, "import cycles: " + "; ".join(" <-> ".join(c) for c in found)


@pytest.mark.parametrize("package", PLUGIN_PACKAGES)
def test_no_import_cycle_in_a_plugin_package(package):
    found = cycles(graph(PLUGINS / package))
    assert not found, "import cycles: " + "; ".join(" <-> ".join(c) for c in found)


def test_no_core_module_over_450_lines():
    long = [f"{path.relative_to(ROOT)}: {n} lines" for path in modules(CORE).values()
            if (n := len(path.read_text().splitlines())) > MAX_LINES]
    assert not long, f"over {MAX_LINES} lines: " + ", ".join(long)


def test_the_core_never_imports_a_plugin():
    found = [f"{path.relative_to(ROOT)} imports {module}"
             for name, path in modules(CORE).items() for module, _ in imports(name, path)
             if module.split(".")[0] in PLUGIN_PACKAGES]
    assert not found, "; ".join(found)


def test_no_module_level_mutable_container_in_the_core():
    found = [f"{path.relative_to(ROOT)}:{line} {name}"
             for path in modules(CORE).values()
             for name, line, value in module_bindings(path)
             if name not in CONVENTIONAL and mutable(value)]
    assert not found, "module-level mutable containers: " + ", ".join(found)
