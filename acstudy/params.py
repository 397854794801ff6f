"""Types for component params models, and the rules every study value follows.

- Names that become file names or keys (study, models, controllers, scenarios, signals) match
  ``NAME_PATTERN`` (``Name``).
- Numbers are finite: NaN is never accepted, and +-inf only in a field whose default is infinite
  (such as a limit that defaults to "none") or that declares ``Field(allow_inf_nan=True)``.
  ``non_finite_errors`` checks a validated params model for the study loader, so every plugin's
  params follow the rule without doing anything.
- Files named by a study (``StudyPath``) stay inside the study's folder.
- References (``ModelRef``, ``EstimatorRef``, ``OutputRef`` and the other ``SignalRef`` types)
  name what the study or its plant declares; the study validator finds them anywhere in a
  params model (nested models, lists, table keys and values) and checks them.
"""

from __future__ import annotations

import math
import os
import re
import types
import typing
from functools import cache
from pathlib import Path
from types import MappingProxyType
from typing import Annotated, Any

import numpy as np
from pydantic import AfterValidator, BaseModel, ValidationInfo, WithJsonSchema
from pydantic.fields import FieldInfo
from pydantic_core import core_schema

NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_]*(-[A-Za-z0-9_]+)*$"
NAME_MAX_LENGTH = 64
NAME_RULE = (f"a name is 1 to {NAME_MAX_LENGTH} letters, digits, '_' and '-', starting with a "
             "letter or digit, with '-' only between other characters and never doubled")

_NAME = re.compile(NAME_PATTERN)


def is_name(value: Any) -> bool:
    """Whether ``value`` is a string that follows ``NAME_RULE``."""
    return isinstance(value, str) and len(value) <= NAME_MAX_LENGTH and bool(
        _NAME.fullmatch(value))


def _check_name(value: str) -> str:
    if not is_name(value):
        raise ValueError(f"{shorten(value)} is not a valid name: {NAME_RULE}")
    return value


Name = Annotated[str, AfterValidator(_check_name), WithJsonSchema(
    {"type": "string", "pattern": NAME_PATTERN, "maxLength": NAME_MAX_LENGTH})]
"""A name that may become a file name or a key: see ``NAME_RULE``. Run ids join names with
``--``, which a name cannot contain, so different runs never share an id."""


def shorten(value: Any, limit: int = 60) -> str:
    """``repr(value)``, cut to about ``limit`` characters (for one-line error messages)."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


class Reference(str):
    """A params field type whose value (a ``str``) names something the study or its plant
    declares."""

    @classmethod
    def __get_pydantic_core_schema__(cls, source: Any, handler: Any) -> core_schema.CoreSchema:
        return core_schema.str_schema()


class ModelRef(Reference):
    """A params field typed ``ModelRef`` names a ``[models.NAME]`` section; the study validator
    checks it and the runner builds that model first and passes it in the component's context.

    ``ModelRef[Capability]`` also states what the model must provide (the capability Protocols
    of ``acstudy.protocols``: ``LpvGridModel``, ``PolytopicModel``, ``TrimScaledModel``):
    ``ModelRef[A, B]`` needs both, ``ModelRef[A | B]`` either. The validator refuses a model
    whose builder declares (``register(..., provides=...)``) that it lacks them.
    """

    #: per entry, the capability names of which the model must provide one
    needs: tuple[tuple[str, ...], ...] = ()

    def __class_getitem__(cls, capabilities: Any) -> type[ModelRef]:
        items = capabilities if isinstance(capabilities, tuple) else (capabilities,)
        return _model_ref(tuple(tuple(_capability_name(c) for c in _members(item))
                                for item in items))


def _members(item: Any) -> tuple[Any, ...]:
    return typing.get_args(item) if typing.get_origin(item) in (
        typing.Union, types.UnionType) else (item,)


def _capability_name(capability: Any) -> str:
    if not isinstance(capability, type):
        raise TypeError(f"ModelRef[...] takes capability classes such as LpvGridModel, got "
                        f"{capability!r}")
    return capability.__name__


@cache
def _model_ref(needs: tuple[tuple[str, ...], ...]) -> type[ModelRef]:
    name = f"ModelRef[{', '.join(' | '.join(alternatives) for alternatives in needs)}]"
    return type(name, (ModelRef,), {"needs": needs, "__qualname__": name,
                                    "__module__": __name__})


class EstimatorRef(Reference):
    """A controller params field typed ``EstimatorRef`` names an ``[estimators.NAME]`` section;
    the runner designs that estimator at the run's operating point, passes it in the
    controller's context and feeds it the measurements and applied inputs each sample."""


#: signal kind -> the ``PlantSignals`` group its names come from
SIGNAL_KINDS = MappingProxyType({"output": "outputs", "input": "inputs",
                                 "disturbance": "disturbances", "state": "states"})


class SignalRef(Reference):
    """Base of the params field types (or table key types) naming a signal of the plant of
    one ``kind``: ``OutputRef``, ``InputRef``, ``DrivenInputRef``, ``DisturbanceRef``,
    ``StateRef``. The study validator checks the name against the plant's signals; a union
    (``OutputRef | InputRef``) accepts either kind."""

    kind: str = ""
    driven: bool = False


class OutputRef(SignalRef):
    """Names an output of the plant."""

    kind = "output"


class InputRef(SignalRef):
    """Names an input of the plant."""

    kind = "input"


class DrivenInputRef(InputRef):
    """Names an input the component drives: one component's params may name each driven input
    once (two PID loops on one input are refused)."""

    driven = True


class DisturbanceRef(SignalRef):
    """Names a disturbance of the plant."""

    kind = "disturbance"


class StateRef(SignalRef):
    """Names a state of the plant."""

    kind = "state"


def _resolve_study_path(value: Path, info: ValidationInfo) -> Path:
    base = (info.context or {}).get("study_dir")
    path = Path(value)
    if base is not None:
        if path.is_absolute() or os.path.normpath(path).split(os.sep)[0] == "..":
            raise ValueError(f"{str(value)!r} is outside the study's folder: give a path "
                             "relative to the study file, inside its folder (copy or link the "
                             "file there)")
        path = Path(base) / path
    if path.is_dir():
        raise ValueError(f"{path} is a directory, not a file")
    if not path.exists():
        raise ValueError(f"file not found: {path}")
    if not path.is_file():
        raise ValueError(f"{path} is not a regular file")
    return path.resolve()


StudyPath = Annotated[Path, AfterValidator(_resolve_study_path)]
"""A params field typed ``StudyPath`` is a file path relative to the study file, inside the study's
folder (absolute paths and ``..`` are refused; links placed there are followed); it must be an
existing regular file."""


def _accepts(info: FieldInfo) -> tuple[bool, bool]:
    """(accepts +-inf, accepts NaN) for one params field."""
    declared = any(getattr(m, "allow_inf_nan", None) for m in info.metadata)
    default = info.default
    infinite_default = isinstance(default, float) and math.isinf(default)
    return declared or infinite_default, declared


def non_finite_errors(model: BaseModel, prefix: str = "") -> list[tuple[str, str]]:
    """(key path, message) for every non-finite number given in a validated params model.

    Only values given in the study are checked (defaults are the plugin's own); nested models,
    lists, tuples, dicts and numpy arrays are searched.
    """
    errors: list[tuple[str, str]] = []
    for name, info in type(model).model_fields.items():
        if name not in model.model_fields_set:
            continue
        key = info.alias if isinstance(info.alias, str) else name
        inf_ok, nan_ok = _accepts(info)
        _check_value(getattr(model, name), _join(prefix, key), inf_ok, nan_ok, errors)
    return errors


def _join(prefix: str, key: Any) -> str:
    return f"{prefix}.{key}" if prefix else str(key)


def _check_value(value: Any, path: str, inf_ok: bool, nan_ok: bool,
                 errors: list[tuple[str, str]]) -> None:
    if isinstance(value, BaseModel):
        errors.extend(non_finite_errors(value, path))
    elif isinstance(value, dict):
        for key, item in value.items():
            _check_value(item, _join(path, key), inf_ok, nan_ok, errors)
    elif isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            _check_value(item, _join(path, i), inf_ok, nan_ok, errors)
    elif isinstance(value, np.ndarray) and value.dtype.kind in "fc":
        bad = ~np.isfinite(value)
        if nan_ok:
            bad &= ~np.isnan(value)
        if inf_ok:
            bad &= ~np.isinf(value)
        if bad.any():
            index = tuple(int(i) for i in np.argwhere(bad)[0])
            errors.append((path, f"{value[index]} at index {index}: {_FINITE}"))
    elif isinstance(value, (float, np.floating)):
        if math.isnan(value) and not nan_ok:
            errors.append((path, f"got nan: {_FINITE}"))
        elif math.isinf(value) and not inf_ok:
            errors.append((path, f"got {value}: {_FINITE}"))


_FINITE = "numbers must be finite"
