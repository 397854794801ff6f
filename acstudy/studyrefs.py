"""Cross-references of a study, checked after each component's params validated.

Params fields (and table keys) typed ``ModelRef``, ``EstimatorRef`` or a ``SignalRef`` type
(``OutputRef``, ``InputRef``, ...) are found anywhere in a validated params model: nested
models, lists, tuples, table keys and values. A model reference must name a declared model, not
the component itself, without cycles, and one whose builder provides the capabilities the field
needs; an estimator reference a declared estimator; a driven input is driven from one place per
component; signal references and the scenarios' signal names must be signals of the plant.
"""

from __future__ import annotations

import types
import typing
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
from pydantic import BaseModel

from acstudy.clutch import ClutchError, Engagement, StartupError
from acstudy.errors import hint
from acstudy.measurements import MeasurementError, Measurements
from acstudy.params import SIGNAL_KINDS, EstimatorRef, ModelRef, Reference, SignalRef
from acstudy.variants import check_variants

if TYPE_CHECKING:
    from acstudy.plugins import Component

#: (key path, value, the reference types it may be: several for a union such as
#: ``OutputRef | InputRef``)
Found = tuple[str, str, tuple[type[Reference], ...]]


def references(model: BaseModel, prefix: str) -> list[Found]:
    """Every reference value given or defaulted in the validated params ``model``."""
    found: list[Found] = []
    _walk(type(model), model, prefix, found)
    return found


def _join(prefix: str, key: Any) -> str:
    return f"{prefix}.{key}" if prefix else str(key)


def _is_reference(annotation: Any) -> bool:
    return isinstance(annotation, type) and issubclass(annotation, Reference)


def _walk(annotation: Any, value: Any, path: str, found: list[Found]) -> None:
    if isinstance(value, BaseModel):
        for name, info in type(value).model_fields.items():
            key = info.alias if isinstance(info.alias, str) else name
            _walk(info.annotation, getattr(value, name), _join(path, key), found)
        return
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is Annotated:
        _walk(args[0], value, path, found)
    elif origin in (typing.Union, types.UnionType):
        kinds = tuple(a for a in args if _is_reference(a))
        if kinds and isinstance(value, str):
            found.append((path, value, kinds))
        for arg in args:
            if not _is_reference(arg):
                _walk(arg, value, path, found)
    elif _is_reference(annotation):
        if isinstance(value, str):
            found.append((path, value, (annotation,)))
    elif isinstance(value, dict) and len(args) == 2:
        for key, item in value.items():
            _walk(args[0], key, _join(path, key), found)
            _walk(args[1], item, _join(path, key), found)
    elif isinstance(value, (list, tuple, set, frozenset)) and args:
        for i, item in enumerate(value):
            arg = args[0] if len(args) == 1 or args[-1] is Ellipsis else args[min(i, len(args) - 1)]
            _walk(arg, item, _join(path, i), found)


def _of(kinds: tuple[type[Reference], ...], base: type[Reference]) -> bool:
    return issubclass(kinds[0], base)


def check_references(decl: Any, found: dict[str, list[Found]],
                     builders: dict[str, Component | None],
                     errors: list[tuple[str, str]]
                     ) -> tuple[dict[str, list[str]], dict[str, list[str]]]:
    """Check the model, estimator and driven-input references of each component (key
    ``SECTION.NAME`` -> its references); ``builders``: model name -> its builder component
    (None when unknown). Returns (model names, estimator names) each component references."""
    model_refs: dict[str, list[str]] = {}
    estimator_refs: dict[str, list[str]] = {}
    for key, entries in found.items():
        model_refs[key] = []
        if key.startswith("controllers."):
            estimator_refs[key] = []
        driven: dict[str, str] = {}
        for path, value, kinds in entries:
            if _of(kinds, ModelRef):
                if _check_model(decl, key, path, value, kinds[0], builders.get(value), errors):
                    model_refs[key].append(value)
            elif _of(kinds, EstimatorRef) and key in estimator_refs:
                if value not in decl.estimators:
                    declared = ", ".join(decl.estimators) or "none"
                    errors.append((path, f"names estimator {value!r}, which is not declared "
                                         f"(declared estimators: {declared})"
                                   + hint(value, decl.estimators)))
                else:
                    estimator_refs[key].append(value)
            elif _of(kinds, SignalRef) and any(k.driven for k in kinds):
                if value in driven:
                    errors.append((path, f"input {value!r} is already driven by "
                                         f"{driven[value]}: a component drives each input "
                                         "from one place"))
                driven.setdefault(value, path)
    return model_refs, estimator_refs


def _check_model(decl: Any, key: str, path: str, name: str, ref: type[ModelRef],
                 builder: Component | None, errors: list[tuple[str, str]]) -> bool:
    """Whether model reference ``name`` is usable; else its error is appended."""
    if name not in decl.models:
        declared = ", ".join(decl.models) or "none"
        errors.append((path, f"names model {name!r}, which is not declared (declared models: "
                             f"{declared})" + hint(name, decl.models)))
        return False
    if key == f"models.{name}":
        errors.append((path, "a model cannot use itself"))
        return False
    provides = getattr(builder, "provides", None)
    if provides is None:  # the builder declares nothing: not checked
        return True
    missing = [alternatives for alternatives in ref.needs
               if not set(alternatives) & set(provides)]
    if missing:
        needs = " and ".join(" or ".join(alternatives) for alternatives in missing)
        errors.append((path, f"names model {name!r} ({builder.name}), which provides "
                             f"{', '.join(provides) or 'no capability'}; this field needs "
                             f"{needs}"))
        return False
    return True


def check_cycles(refs: dict[str, list[str]], errors: list[tuple[str, str]]) -> None:
    """Models that reference each other in a cycle."""
    state: dict[str, int] = {}

    def visit(name: str, chain: list[str]) -> None:
        if state.get(name) == 2:
            return
        if state.get(name) == 1:
            errors.append((f"models.{name}", "models reference each other in a cycle: "
                           + " -> ".join(chain + [name])))
            return
        state[name] = 1
        for ref in refs.get(f"models.{name}", []):
            visit(ref, chain + [name])
        state[name] = 2
    for key in refs:
        if key.startswith("models."):
            visit(key.split(".", 1)[1], [])


def check_case_collisions(decl: Any, errors: list[tuple[str, str]]) -> None:
    """Names of one section must differ in more than letter case: their result files would
    collide on a case-insensitive file system."""
    for section in ("models", "estimators", "controllers", "scenarios"):
        seen: dict[str, str] = {}
        for name in getattr(decl, section):
            other = seen.setdefault(name.lower(), name)
            if other != name:
                errors.append((f"{section}.{name}", f"differs from {other!r} only in letter "
                               "case (their files would collide on case-insensitive file "
                               "systems)"))


def check_signal_names(decl: Any, component: Component, plant_params: Any,
                       found: list[Found], errors: list[tuple[str, str]]) -> None:
    """The scenarios' signal names and the params' signal references (``found``) against the
    signals of the plant ``component`` declares for ``plant_params``."""
    try:
        signals = component.plant_signals(plant_params)
    except Exception as exc:
        errors.append(("plant.params", f"the plant could not be built: {exc}"))
        return
    for path, value, kinds in found:
        if _of(kinds, SignalRef):
            allowed = [n for k in kinds for n in signals.names(SIGNAL_KINDS[k.kind])]
            if value not in allowed:
                what = " or ".join(dict.fromkeys(k.kind for k in kinds))
                errors.append((path, f"the plant has no {what} {value!r} (it has: "
                                     f"{', '.join(allowed)})" + hint(value, allowed)))
    outputs, inputs = signals.names("outputs"), signals.names("inputs")
    for scenario_name, scenario in decl.scenarios.items():
        for group, allowed, what in (("references", outputs, "output"),
                                     ("disturbances", signals.names("disturbances"),
                                      "disturbance"),
                                     ("inputs", inputs, "input"),
                                     ("noise", outputs, "output"),
                                     ("measured", outputs, "output"),
                                     ("initial", outputs + inputs, "output or input")):
            for name in (getattr(scenario, group) or {}):
                if name not in allowed:
                    errors.append((f"scenarios.{scenario_name}.{group}.{name}",
                                   f"the plant has no {what} {name!r} "
                                   f"(it has: {', '.join(allowed)})" + hint(name, allowed)))
        if scenario.clutch is not None or scenario.startup is not None:
            try:
                Engagement(signals, None if scenario.clutch is None else lambda t: t,
                           np.zeros(1), scenario.startup, list(scenario.references))
            except ClutchError as exc:
                key = "startup" if isinstance(exc, StartupError) or scenario.clutch is None \
                    else "clutch"
                errors.append((f"scenarios.{scenario_name}.{key}", str(exc)))
        try:
            Measurements(signals, None if scenario.measured is None else
                         [name for name in scenario.measured if name in outputs],
                         {name: n.std for name, n in scenario.noise.items() if name in outputs})
        except MeasurementError as exc:
            errors.append((f"scenarios.{scenario_name}.noise", str(exc)))
    check_variants(decl.variants, decl.uncertainty, signals, errors)
