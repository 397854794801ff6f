"""Plugin manager: entry-point discovery, per-plugin isolation, the component registry.

Every module registered under the ``acstudy`` entry-point group is loaded on its own: one that
fails to import, implements a misspelled hook, or raises while registering is recorded as broken
(with its distribution and the error) and the others still load. The core registers its own
signal and metric kinds through the same hooks, as distribution ``acstudy``.
"""

from __future__ import annotations

import hashlib
import importlib
from dataclasses import dataclass, field
from functools import cache
from importlib.metadata import entry_points, version
from pathlib import Path
from types import ModuleType
from typing import Any

import pluggy
from pydantic import BaseModel

from acstudy import hookspecs

GROUP = "acstudy"

#: component kind -> hook that registers it
KINDS = {
    "plant": "acstudy_register_plants",
    "model_builder": "acstudy_register_model_builders",
    "controller": "acstudy_register_controllers",
    "estimator": "acstudy_register_estimators",
    "signal": "acstudy_register_signals",
    "metric": "acstudy_register_metrics",
}

#: core modules that register built-in components
CORE_PLUGINS = ("acstudy.signals", "acstudy.metrics")


@dataclass(frozen=True)
class Component:
    """One registered component: ``factory`` builds it, ``params`` validates its study table."""

    kind: str
    name: str
    factory: Any
    params: type[BaseModel] | None
    summary: str
    plugin: str
    distribution: str
    version: str
    module: str


@dataclass(frozen=True)
class BrokenPlugin:
    """A plugin (or one registration) that could not be loaded, and why."""

    plugin: str
    distribution: str
    version: str
    error: str


class UnknownComponent(KeyError):
    """No component of that kind and name is registered."""

    def __str__(self) -> str:
        return str(self.args[0])


@dataclass
class Registry:
    """All registered components by kind and name, plus the broken plugins."""

    components: dict[str, dict[str, Component]] = field(
        default_factory=lambda: {kind: {} for kind in KINDS})
    broken: list[BrokenPlugin] = field(default_factory=list)
    conflicts: dict[tuple[str, str], str] = field(default_factory=dict)

    def get(self, kind: str, name: str) -> Component:
        """The component ``name`` of ``kind``; UnknownComponent names the available ones."""
        if (kind, name) in self.conflicts:
            raise UnknownComponent(self.conflicts[(kind, name)])
        try:
            return self.components[kind][name]
        except KeyError:
            known = ", ".join(sorted(self.components[kind])) or "none"
            raise UnknownComponent(
                f"no {kind.replace('_', ' ')} plugin named {name!r} (installed: {known})") from None

    def all(self) -> list[Component]:
        return [c for kind in KINDS for c in self.components[kind].values()]

    def code_fingerprint(self, component: Component) -> str:
        """Hash of the component's distribution version and the source of its package."""
        return _package_fingerprint(component.module.split(".")[0], component.version)


@cache
def _package_fingerprint(package: str, dist_version: str) -> str:
    digest = hashlib.sha256(dist_version.encode())
    module = importlib.import_module(package)
    root = Path(module.__file__).parent
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _register_module(registry: Registry, pm: pluggy.PluginManager, module: ModuleType,
                     plugin: str, distribution: str, dist_version: str) -> None:
    try:
        pm.register(module, name=plugin)
        pm.check_pending()
    except Exception as exc:  # misspelled hook or invalid hookimpl signature
        if pm.is_registered(module):
            pm.unregister(module)
        registry.broken.append(BrokenPlugin(plugin, distribution, dist_version, str(exc)))
        return
    staged: list[Component] = []

    for kind, hook_name in KINDS.items():
        def register(name: str, factory: Any, *, params: type[BaseModel] | None = None,
                     summary: str = "", _kind: str = kind) -> None:
            if not callable(factory):
                raise TypeError(f"factory for {name!r} is not callable")
            if params is not None and not (isinstance(params, type)
                                           and issubclass(params, BaseModel)):
                raise TypeError(f"params for {name!r} must be a pydantic BaseModel subclass")
            staged.append(Component(_kind, name, factory, params, summary, plugin,
                                    distribution, dist_version, module.__name__))

        for impl in getattr(pm.hook, hook_name).get_hookimpls():
            if impl.plugin is module:
                try:
                    impl.function(register=register)
                except Exception as exc:
                    pm.unregister(module)
                    registry.broken.append(BrokenPlugin(
                        plugin, distribution, dist_version,
                        f"{hook_name} raised {type(exc).__name__}: {exc}"))
                    return
    for component in staged:
        existing = registry.components[component.kind].get(component.name)
        if existing is not None:
            message = (f"{component.kind.replace('_', ' ')} {component.name!r} is registered "
                       f"by both {existing.distribution} ({existing.plugin}) and "
                       f"{component.distribution} ({component.plugin})")
            registry.conflicts[(component.kind, component.name)] = message
            registry.broken.append(BrokenPlugin(plugin, distribution, dist_version, message))
            continue
        registry.components[component.kind][component.name] = component


def load_registry(extra: tuple[tuple[str, ModuleType], ...] = ()) -> Registry:
    """Discover and load every plugin; ``extra`` adds (name, module) pairs (for tests)."""
    pm = pluggy.PluginManager(GROUP)
    pm.add_hookspecs(hookspecs)
    registry = Registry()
    core_version = _dist_version("acstudy")
    for name in CORE_PLUGINS:
        _register_module(registry, pm, importlib.import_module(name), name, "acstudy",
                         core_version)
    for ep in sorted(entry_points(group=GROUP), key=lambda e: e.name):
        distribution = ep.dist.name if ep.dist else "?"
        dist_version = ep.dist.version if ep.dist else "?"
        try:
            module = ep.load()
        except Exception as exc:
            registry.broken.append(BrokenPlugin(ep.name, distribution, dist_version,
                                                f"import failed: {type(exc).__name__}: {exc}"))
            continue
        _register_module(registry, pm, module, ep.name, distribution, dist_version)
    for name, module in extra:
        _register_module(registry, pm, module, name, "(extra)", "0")
    return registry


def _dist_version(name: str) -> str:
    try:
        return version(name)
    except Exception:
        return "0.0.0"


@cache
def default_registry() -> Registry:
    """The registry of installed plugins, loaded once per process."""
    return load_registry()
