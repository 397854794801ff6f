"""Plugin manager: entry-point discovery, per-plugin isolation, the component registry.

Every module registered under the ``acstudy`` entry-point group is a plugin, loaded on its own:
one that fails to import, implements a misspelled hook, or raises in a hook is recorded as broken
(with its distribution and the error); its other hooks and the other plugins still load. The
core registers its own signal and metric kinds through the same hooks, as distribution
``acstudy``.

Loading is lazy where the plugin allows it:

- a distribution that declares its component names under the groups ``acstudy.plants``,
  ``acstudy.model_builders``, ``acstudy.controllers``, ``acstudy.signals``, ``acstudy.metrics``
  (entry point ``component-name = "plugin_module"``) is imported only when one of them is used
  or everything is listed;
- ``register`` accepts ``"module:attribute"`` strings for the factory, the params model and a
  plant's ``signals`` function, imported when first needed.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from functools import cache, cached_property
from importlib.metadata import entry_points, version
from types import MappingProxyType, ModuleType
from typing import Any

import pluggy
from pydantic import BaseModel

from acstudy import hookspecs
from acstudy.provenance import CORE, fingerprint

GROUP = "acstudy"

#: component kind -> hook that registers it
KINDS = MappingProxyType({
    "plant": "acstudy_register_plants",
    "model_builder": "acstudy_register_model_builders",
    "controller": "acstudy_register_controllers",
    "estimator": "acstudy_register_estimators",
    "signal": "acstudy_register_signals",
    "metric": "acstudy_register_metrics",
})

#: component kind -> entry-point group declaring the names a plugin registers
DECLARATION_GROUPS = MappingProxyType({kind: f"{GROUP}.{kind}s" for kind in KINDS})

#: core modules that register built-in components
CORE_PLUGINS = ("acstudy.signals", "acstudy.metrics", "acstudy.metrics_wear",
                "acstudy.metrics_startup", "acstudy.metrics_stop")


def _resolve(reference: Any) -> Any:
    """``"package.module:attribute"`` imported and looked up; anything else as it is."""
    if not isinstance(reference, str):
        return reference
    module, _, attribute = reference.partition(":")
    value: Any = importlib.import_module(module)
    for part in attribute.split(".") if attribute else ():
        value = getattr(value, part)
    return value


@dataclass(frozen=True)
class Component:
    """One registered component: ``factory`` builds it, ``params`` validates its study table.

    A plant may also give ``signals(params) -> PlantSignals``, so its signal names can be checked
    without building it; a model builder ``provides``, the names of the capability Protocols
    its models satisfy (None: not declared, so not checked), so ``ModelRef[...]`` needs can be.
    """

    kind: str
    name: str
    factory_ref: Any
    params_ref: Any
    summary: str
    plugin: str
    distribution: str
    version: str
    module: str
    signals_ref: Any = None
    provides: tuple[str, ...] | None = None

    @cached_property
    def factory(self) -> Any:
        return _resolve(self.factory_ref)

    @cached_property
    def params(self) -> type[BaseModel] | None:
        params = _resolve(self.params_ref)
        if params is not None and not (isinstance(params, type)
                                       and issubclass(params, BaseModel)):
            raise TypeError(f"params of {self.name!r} must be a pydantic BaseModel subclass")
        return params

    def plant_signals(self, params: BaseModel | None):
        """The plant's signals for ``params``: from ``signals`` if given, else a built plant."""
        if self.signals_ref is not None:
            return _resolve(self.signals_ref)(params)
        return self.factory(params).signals

    def resolve(self, *, code: bool = True) -> None:
        """Import what the component's references name: the params model, and with ``code``
        the factory and signals function (raises what the import raises)."""
        _ = self.params
        if code:
            _ = self.factory
            if self.signals_ref is not None:
                _resolve(self.signals_ref)

    def source_modules(self) -> set[str]:
        """The modules defining the factory and the params model."""
        modules = {_defining_module(self.factory_ref, self.module)}
        if self.params_ref is not None:
            modules.add(_defining_module(self.params_ref, self.module))
        if self.signals_ref is not None:
            modules.add(_defining_module(self.signals_ref, self.module))
        return modules


@dataclass(frozen=True)
class BrokenPlugin:
    """A plugin (or one registration) that could not be loaded, and why; ``kinds`` are the
    component kinds it may be missing (all, when its import failed)."""

    plugin: str
    distribution: str
    version: str
    error: str
    kinds: tuple[str, ...] = tuple(KINDS)


class UnknownComponent(KeyError):
    """No (working) component of that kind and name is registered."""

    def __str__(self) -> str:
        return str(self.args[0])


@dataclass(frozen=True)
class _Plugin:
    """An entry point of the ``acstudy`` group, loaded or not yet."""

    name: str
    module: str
    distribution: str
    version: str


@dataclass
class Registry:
    """All registered components by kind and name, plus the broken plugins."""

    _components: dict[str, dict[str, Component]] = field(
        default_factory=lambda: {kind: {} for kind in KINDS})
    broken: list[BrokenPlugin] = field(default_factory=list)
    conflicts: dict[tuple[str, str], str] = field(default_factory=dict)
    #: (kind, name) -> the not yet imported plugin that declares it
    declared: dict[tuple[str, str], _Plugin] = field(default_factory=dict)
    _pending: dict[str, _Plugin] = field(default_factory=dict)
    _failed: dict[tuple[str, str], BrokenPlugin] = field(default_factory=dict)
    _manager: pluggy.PluginManager | None = None
    _fingerprints: dict[tuple[str, str], str] = field(default_factory=dict, repr=False)

    @property
    def components(self) -> dict[str, dict[str, Component]]:
        """Every component by kind and name (imports the plugins not loaded yet)."""
        self.load_all()
        return self._components

    def load_all(self) -> None:
        for plugin in list(self._pending.values()):
            self._load(plugin)

    def names(self, kind: str) -> list[str]:
        """Names of the components of ``kind``, declared or registered (imports only the
        plugins that do not declare their names)."""
        return sorted({n for k, n in self.declared if k == kind} | set(self._components[kind]))

    def get(self, kind: str, name: str, *, code: bool = False) -> Component:
        """The component ``name`` of ``kind`` with its params model imported (with ``code``
        also its factory); UnknownComponent says why not."""
        plugin = self.declared.get((kind, name))
        if plugin is not None and plugin.name in self._pending:
            self._load(plugin)
        elif plugin is None and name not in self._components[kind]:
            self.load_all()  # a plugin may register more than it declares
        if (kind, name) in self.conflicts:
            raise UnknownComponent(self.conflicts[(kind, name)])
        component = self._components[kind].get(name)
        if component is None and (kind, name) not in self._failed:
            raise UnknownComponent(self._unknown_message(kind, name))
        try:
            if component is not None:
                component.resolve(code=code)
        except Exception as exc:
            broken = BrokenPlugin(component.plugin, component.distribution, component.version,
                                  f"importing {kind.replace('_', ' ')} {name!r} failed: "
                                  f"{type(exc).__name__}: {exc}", ())
            del self._components[kind][name]
            self.broken.append(broken)
            self._failed[(kind, name)] = broken
        if (kind, name) in self._failed:
            broken = self._failed[(kind, name)]
            raise UnknownComponent(
                f"{kind.replace('_', ' ')} {name!r} belongs to plugin {broken.plugin} "
                f"({broken.distribution} {broken.version}), which is installed but broken: "
                f"{broken.error}")
        return component

    def _unknown_message(self, kind: str, name: str) -> str:
        label = kind.replace("_", " ")
        declared = self.declared.get((kind, name))
        if declared is not None:
            errors = [b.error for b in self.broken if b.plugin == declared.name and kind in b.kinds]
            if errors:
                return (f"{label} {name!r} belongs to plugin {declared.name} "
                        f"({declared.distribution} {declared.version}), which is installed "
                        f"but broken: {'; '.join(errors)}")
        suspects = [b for b in self.broken if kind in b.kinds]
        if declared is None and suspects:
            reasons = "; ".join(f"{b.plugin} ({b.distribution} {b.version}): {b.error}"
                                for b in suspects)
            self.load_all()
            known = ", ".join(sorted(self._components[kind])) or "none"
            return (f"no {label} plugin named {name!r} (installed: {known}); installed but "
                    f"broken, and may provide it: {reasons}")
        if declared is not None:
            return (f"plugin {declared.name} ({declared.distribution} {declared.version}) "
                    f"declares {label} {name!r} but does not register it")
        self.load_all()
        known = ", ".join(sorted(self._components[kind])) or "none"
        return f"no {label} plugin named {name!r} (installed: {known})"

    def all(self) -> list[Component]:
        self.load_all()
        return [c for kind in KINDS for c in self._components[kind].values()]

    def check(self) -> list[BrokenPlugin]:
        """Import every component's code; the broken plugins found (before and now)."""
        for component in self.all():
            try:
                self.get(component.kind, component.name, code=True)
            except UnknownComponent:
                pass
        return self.broken

    def failed_components(self) -> set[tuple[str, str]]:
        """(kind, name) of the registered components whose code failed to import."""
        return set(self._failed)

    def code_fingerprint(self, component: Component) -> str:
        """Hash of the source the component runs: the modules of its factory and params
        model and all they import in the core and the plugin packages, with the versions of
        acstudy and the component's distribution."""
        key = (component.kind, component.name)
        if key not in self._fingerprints:
            self._fingerprints[key] = fingerprint(
                sorted(component.source_modules()), self.packages(), _dist_version(CORE),
                component.distribution, component.version)
        return self._fingerprints[key]

    def modules_fingerprint(self, *modules: str) -> str:
        """Hash of the source of core ``modules`` and all they import."""
        return fingerprint(modules, self.packages(), _dist_version(CORE))

    def packages(self) -> set[str]:
        """Top-level packages whose source fingerprints follow: the core and every plugin's."""
        modules = [c.module for kind in KINDS for c in self._components[kind].values()]
        modules += [p.module for p in self._pending.values()]
        return {CORE} | {m.split(".")[0] for m in modules}

    # -- loading -----------------------------------------------------------------------------
    def _load(self, plugin: _Plugin) -> None:
        self._pending.pop(plugin.name, None)
        try:
            module = importlib.import_module(plugin.module)
        except Exception as exc:
            self.broken.append(BrokenPlugin(plugin.name, plugin.distribution, plugin.version,
                                            f"import failed: {type(exc).__name__}: {exc}"))
            return
        self.register_module(module, plugin.name, plugin.distribution, plugin.version)

    def register_module(self, module: ModuleType, plugin: str, distribution: str,
                        dist_version: str) -> None:
        """Run ``module``'s hooks; each hook that raises is recorded and skipped alone."""
        pm = self._manager
        misspelled = sorted(n for n in vars(module) if n.startswith("acstudy_")
                            and callable(getattr(module, n)) and n not in KINDS.values()
                            and hasattr(getattr(module, n), "acstudy_impl"))
        for name in misspelled:
            self.broken.append(BrokenPlugin(
                plugin, distribution, dist_version,
                f"unknown hook {name!r} (hooks: {', '.join(KINDS.values())})"))
        try:
            pm.register(module, name=plugin)
        except Exception as exc:  # invalid hookimpl signature
            self.broken.append(BrokenPlugin(plugin, distribution, dist_version, str(exc)))
            return
        for kind, hook_name in KINDS.items():
            staged: list[Component] = []

            def register(name: str, factory: Any, *, params: Any = None, summary: str = "",
                         signals: Any = None, provides: Any = None,
                         _kind: str = kind) -> None:
                if not (callable(factory) or _is_reference(factory)):
                    raise TypeError(f"factory for {name!r} is not callable")
                if not (params is None or _is_reference(params) or (
                        isinstance(params, type) and issubclass(params, BaseModel))):
                    raise TypeError(f"params for {name!r} must be a pydantic BaseModel subclass")
                if signals is not None and _kind != "plant":
                    raise TypeError(f"signals= is for plants ({name!r} is a {_kind})")
                if provides is not None and _kind != "model_builder":
                    raise TypeError(f"provides= is for model builders ({name!r} is a {_kind})")
                staged.append(Component(_kind, name, factory, params, summary, plugin,
                                        distribution, dist_version, module.__name__, signals,
                                        None if provides is None else _capabilities(provides)))

            for impl in getattr(pm.hook, hook_name).get_hookimpls():
                if impl.plugin is not module:
                    continue
                try:
                    impl.function(register=register)
                except Exception as exc:
                    self.broken.append(BrokenPlugin(
                        plugin, distribution, dist_version,
                        f"{hook_name} raised {type(exc).__name__}: {exc}", (kind,)))
                    staged = []
            for component in staged:
                self._add(component)

    def _add(self, component: Component) -> None:
        key = (component.kind, component.name)
        existing = self._components[component.kind].get(component.name)
        owner = (existing.distribution, existing.plugin) if existing is not None else None
        declarer = self.declared.get(key)
        if owner is None and declarer is not None and declarer.name != component.plugin:
            owner = (declarer.distribution, declarer.name)
        if owner is not None:
            message = (f"{component.kind.replace('_', ' ')} {component.name!r} is registered "
                       f"by both {owner[0]} ({owner[1]}) and "
                       f"{component.distribution} ({component.plugin})")
            self.conflicts[key] = message
            self.broken.append(BrokenPlugin(component.plugin, component.distribution,
                                            component.version, message, ()))
            return
        self._components[component.kind][component.name] = component


def _capabilities(provides: Any) -> tuple[str, ...]:
    """Capability names from classes or names of ``acstudy.protocols`` classes."""
    from acstudy import protocols
    names = []
    for item in (provides,) if isinstance(provides, (str, type)) else provides:
        if isinstance(item, type):
            names.append(item.__name__)
        elif isinstance(item, str) and isinstance(getattr(protocols, item, None), type):
            names.append(item)
        else:
            raise TypeError(f"provides= takes capability classes or names of acstudy's "
                            f"(LpvGridModel, PolytopicModel, TrimScaledModel), got {item!r}")
    return tuple(names)


def _is_reference(value: Any) -> bool:
    return isinstance(value, str) and ":" in value


def _defining_module(reference: Any, default: str) -> str:
    if isinstance(reference, str):
        return reference.partition(":")[0]
    module = getattr(reference, "__module__", None)
    if module is None:  # functools.partial and other callables without a module
        module = getattr(getattr(reference, "func", None), "__module__", None)
    return module or default


def load_registry(extra: tuple[tuple[str, ModuleType], ...] = ()) -> Registry:
    """Discover every plugin (importing those that do not declare their components);
    ``extra`` adds (name, module) pairs (for tests)."""
    pm = pluggy.PluginManager(GROUP)
    pm.add_hookspecs(hookspecs)
    registry = Registry(_manager=pm)
    core_version = _dist_version(CORE)
    plugins = []
    for ep in sorted(entry_points(group=GROUP), key=lambda e: e.name):
        plugins.append(_Plugin(ep.name, ep.value.partition(":")[0],
                               ep.dist.name if ep.dist else "?",
                               ep.dist.version if ep.dist else "?"))
    by_module = {(p.distribution, p.module): p for p in plugins}
    for kind, group in DECLARATION_GROUPS.items():
        for ep in entry_points(group=group):
            plugin = by_module.get((ep.dist.name if ep.dist else "?", ep.value))
            if plugin is not None:
                registry.declared[(kind, ep.name)] = plugin
                registry._pending[plugin.name] = plugin
    for name in CORE_PLUGINS:
        registry.register_module(importlib.import_module(name), name, CORE, core_version)
    for plugin in plugins:
        if plugin.name not in registry._pending:
            registry._load(plugin)
    for name, module in extra:
        registry.register_module(module, name, "(extra)", "0")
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
