"""Code fingerprints: a hash of the source a component actually runs.

A fingerprint covers the given modules and every module they import, transitively, inside the
followed packages (the core ``acstudy`` and the plugin packages). Imports are found statically
from the source (those inside functions included), so nothing is imported to fingerprint it,
and a module that is not reached does not count: editing ``acstudy/metrics.py`` changes the
fingerprint of the metrics, not that of a controller design. The data files of a plugin
package (tables it reads) count for its components.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
from collections.abc import Iterable, Iterator
from functools import cache
from pathlib import Path

from acstudy.paths import cached_json

CORE = "acstudy"


def package_dir(package: str) -> Path | None:
    """The folder of top-level package ``package``, found without importing it (looked up on
    every call: it follows ``sys.path``)."""
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations)))


def module_file(module: str) -> Path | None:
    """The source file of ``module`` (a package's ``__init__.py``), or None if not a module."""
    top, *rest = module.split(".")
    root = package_dir(top)
    if root is None:
        return None
    base = root.joinpath(*rest)
    for candidate in (base / "__init__.py", base.with_suffix(".py")):
        if candidate.is_file():
            return candidate
    return None


@cache
def _imports(module: str, path: Path, mtime_ns: int) -> tuple[str, ...]:
    """Absolute names of the modules (or module.attribute) ``module``'s source imports.

    Memoized: the tuple is a function of the file's content, which its path and modification
    time ``mtime_ns`` stand for in the key (an edited file gets a new key), and never changes
    once made. Across processes, ``user_cache_dir()/imports`` keeps it by a hash of the module's
    name and source (parsing is most of a fingerprint's cost: 0.5 s for a paper study's
    110 modules); a file there that cannot be read or written is parsed again, not reported."""
    source = path.read_bytes()
    key = hashlib.sha256(f"{module}\0{path.name}\0".encode() + source).hexdigest()[:32]
    return tuple(cached_json("imports", key, lambda: _parsed_imports(module, path, source),
                             lambda names: isinstance(names, list)
                             and all(isinstance(name, str) for name in names)))


def _parsed_imports(module: str, path: Path, source: bytes) -> tuple[str, ...]:
    tree = ast.parse(source, filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: list[str] = []
    for node in _statements(tree.body):
        if isinstance(node, ast.Import):
            found.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[:len(parts) - node.level + 1])
                base = ".".join(p for p in (base, node.module) if p)
            else:
                base = node.module or ""
            found.append(base)
            found.extend(f"{base}.{alias.name}" for alias in node.names)
    return tuple(found)


def _statements(nodes: list[ast.AST]) -> Iterator[ast.AST]:
    """Every statement of ``nodes`` and, depth first, of the blocks they hold (function and
    class bodies, branches, loops, handlers, match cases): where an import can stand, without
    visiting the expressions (ast.walk visits each node, about five times as many)."""
    for node in nodes:
        yield node
        for block in _BLOCKS:
            yield from _statements(getattr(node, block, ()))


_BLOCKS = ("body", "orelse", "finalbody", "handlers", "cases")


def module_closure(roots: Iterable[str], packages: Iterable[str]) -> list[str]:
    """``roots`` and every module they import, transitively, within ``packages`` (sorted).

    The parent packages of a module count too (their ``__init__`` runs first), but what a
    parent imports is followed only when the parent itself is imported by name.
    """
    followed = set(packages)
    seen: set[str] = set()
    expanded: set[str] = set()
    files: dict[str, Path | None] = {}  # module_file of each name met, looked up once
    todo = list(roots)
    while todo:
        name = todo.pop()
        parts = name.split(".")
        if parts[0] not in followed:
            continue
        for depth in range(1, len(parts) + 1):
            prefix = ".".join(parts[:depth])
            if prefix not in files:
                files[prefix] = module_file(prefix)
            path = files[prefix]
            if path is None:  # an attribute (``from x import name``), not a module
                break
            seen.add(prefix)
            if depth == len(parts) and prefix not in expanded:
                expanded.add(prefix)
                todo.extend(_imports(prefix, path, path.stat().st_mtime_ns))
    return sorted(seen)


def _data_digest(package: str) -> str:
    """Hash of the data files (not Python source) under ``package``'s folder, read on every
    call."""
    root = package_dir(package)
    digest = hashlib.sha256()
    if root is not None:
        for path in sorted(root.rglob("*")):
            if path.is_file() and path.suffix not in (".py", ".pyc") \
                    and "__pycache__" not in path.parts:
                digest.update(path.relative_to(root).as_posix().encode())
                digest.update(path.read_bytes())
    return digest.hexdigest()


def fingerprint(roots: Iterable[str], packages: Iterable[str], *salt: str) -> str:
    """Hash of the source of ``module_closure(roots, packages)``, the data files of the
    packages it reaches, and ``salt`` (distribution versions)."""
    digest = hashlib.sha256("\0".join(salt).encode())
    modules = module_closure(roots, packages)
    for module in modules:
        path = module_file(module)
        digest.update(module.encode())
        digest.update(path.read_bytes())
    for package in sorted({m.split(".")[0] for m in modules} - {CORE}):
        digest.update(_data_digest(package).encode())
    return digest.hexdigest()[:16]


def source_digest(*modules: str) -> str:
    """Hash of the source files of ``modules`` alone (not what they import)."""
    digest = hashlib.sha256()
    for module in modules:
        digest.update(module.encode())
        digest.update(module_file(module).read_bytes())
    return digest.hexdigest()[:16]
