"""Bad input as ``FILE: key.path: message`` lines: the error classes, pydantic's validation
errors turned into (key path, message) pairs with did-you-mean hints, and the values pydantic's
lax mode would have coerced silently (a string or a bool for a number)."""

from __future__ import annotations

import datetime
import difflib
import json
import types
import typing
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ValidationError

from acstudy.params import shorten


class InputError(Exception):
    """Bad input (a study file, a command-line argument); ``errors`` are (key path, message)
    pairs, printed one per line as ``FILE: key.path: message``."""

    def __init__(self, file: Path | str, errors: list[tuple[str, str]]):
        self.file = str(file)
        self.errors = errors
        super().__init__("\n".join(
            f"{_one_line(self.file)}: {_one_line(path) or '(top level)'}: {_one_line(message)}"
            for path, message in errors))


class StudyError(InputError):
    """An invalid study file."""


def _one_line(text: str) -> str:
    return text if text.isprintable() else text.encode("unicode_escape").decode("ascii")


def pydantic_errors(exc: ValidationError, prefix: str = "",
                    model: type[BaseModel] | None = None,
                    data: Any = None) -> list[tuple[str, str]]:
    """(key path, message) per error; ``model`` (the validated class) names the keys an unknown
    key could have meant; ``data`` (what was validated, as read from TOML) locates the value
    given, so that the errors of a union's members on one scalar are one error at its key."""
    errors: list[tuple[str, str]] = []
    for err in exc.errors():
        loc = list(err["loc"])
        if loc and loc[-1] == "[key]":  # a table key (a name) failed: report it on its table
            loc = loc[:-2]
        given, depth = _at(data, loc, err.get("input"))
        path = ".".join(p for p in (prefix, ".".join(str(p) for p in loc[:depth])) if p)
        if err["type"] == "extra_forbidden":
            message = "unknown key" + suggestion(str(loc[-1]), _keys_at(model, loc[:-1]))
        elif err["type"] == "missing":
            message = "required key is missing"
        else:
            message = err["msg"]
            if "input" in err and err["type"] not in ("value_error", "assertion_error"):
                message += f" (got {_given(given)})"
        if depth == len(loc) or all(path != known for known, _ in errors):
            errors.append((path, message.removeprefix("Value error, ")))
    return errors


#: strict-mode errors of a scalar that lax mode converts: "600" or true for a number, "yes"
#: or 1 for a bool
_COERCED = ("float_type", "int_type", "bool_type")
_MISSING = object()


def coercion_errors(model: type[BaseModel], data: dict[str, Any], prefix: str,
                    context: dict[str, Any]) -> list[tuple[str, str]]:
    """(key path, message) for each value of ``data`` (a params table, as read from TOML) that
    ``model`` accepted only by lax conversion: a string, a bool or a TOML date or time for a
    number, anything but a bool for a bool. Checked in pydantic's strict mode on the JSON form,
    where arrays still fill tuples and strings paths; what else strict mode refuses (e.g. after a
    plugin's own before-validator) is not reported, as the lax validation accepted it."""
    try:
        model.model_validate_json(_json_text(data), strict=True, context=context)
    except ValidationError as exc:
        found: dict[str, str] = {}  # key path -> message (the first of a union's members)
        for err in exc.errors():
            given, depth = _at(data, list(err["loc"]), _MISSING)
            toml_scalar = isinstance(given, (str, bool, datetime.date, datetime.time))
            if err["type"] in _COERCED and (toml_scalar or (
                    err["type"] == "bool_type" and isinstance(given, (int, float)))):
                path = ".".join([prefix, *map(str, err["loc"][:depth])])
                found.setdefault(path, f"{err['msg']} (got {_given(given)})")
        return list(found.items())
    except Exception:  # a plugin validator that only copes with the Python form
        return []
    return []


def _json_text(data: Any) -> str:
    """``data`` (parsed TOML) as JSON, TOML dates and times as ISO 8601 strings; NaN and
    infinities as the literals pydantic reads."""
    def iso(value: Any) -> str:
        if isinstance(value, (datetime.date, datetime.time)):
            return value.isoformat()
        raise TypeError(f"not a TOML value: {value!r}")
    return json.dumps(data, default=iso)


def _at(data: Any, loc: list[Any], default: Any) -> tuple[Any, int]:
    """The value at ``loc`` in ``data`` and how many parts of ``loc`` lead to it: fewer when a
    scalar is reached first (the rest name a union's members, ``float`` in ``("kp",
    "float")``); (``default``, ``len(loc)``) when ``loc`` leads nowhere in ``data``."""
    for depth, part in enumerate(loc):
        if isinstance(data, dict) and part in data:
            data = data[part]
        elif isinstance(data, list) and isinstance(part, int) and 0 <= part < len(data):
            data = data[part]
        elif isinstance(data, (dict, list)) or data is None:
            return default, len(loc)
        else:
            return data, depth
    return data, len(loc)


def _given(value: Any) -> str:
    """A value as written in the study: TOML dates and times by their TOML kind."""
    if isinstance(value, datetime.datetime):
        return f"the TOML date-time {value.isoformat()}"
    if isinstance(value, datetime.date):
        return f"the TOML date {value.isoformat()}"
    if isinstance(value, datetime.time):
        return f"the TOML time {value.isoformat()}"
    return shorten(value)


def suggestion(word: str, known: list[str]) -> str:
    """" (did you mean 'x'?)" for a close match in ``known``, else the list when it is short."""
    match = _close(word, known)
    if match:
        return f" (did you mean {match[0]!r}?)"
    if 0 < len(known) <= 12:
        return f" (expected one of: {', '.join(known)})"
    return ""


def hint(word: str, known: Any) -> str:
    """" (did you mean 'x'?)" when ``known`` has a close match, else ""."""
    match = _close(word, list(known))
    return f" (did you mean {match[0]!r}?)" if match else ""


def _close(word: str, known: list[str]) -> list[str]:
    """The name of ``known`` that differs from ``word`` only in letter case, else the closest
    (difflib ratio >= 0.6), as a list of at most one."""
    same = [name for name in known if name.lower() == word.lower()]
    return same[:1] or difflib.get_close_matches(word, known, n=1, cutoff=0.6)


def _keys_at(model: Any, loc: list[Any]) -> list[str]:
    """The keys the pydantic model class ``model`` accepts at location ``loc``, if known."""
    node = model
    for part in loc:
        node = _strip(node)
        if isinstance(node, type) and issubclass(node, BaseModel):
            node = next((info.annotation for name, info in node.model_fields.items()
                         if part in (name, info.alias)), None)
        elif typing.get_origin(node) is dict:
            node = typing.get_args(node)[1]
        elif typing.get_origin(node) in (list, tuple) and typing.get_args(node):
            node = typing.get_args(node)[0]
        else:
            return []
    node = _strip(node)
    if isinstance(node, type) and issubclass(node, BaseModel):
        return [info.alias if isinstance(info.alias, str) else name
                for name, info in node.model_fields.items()]
    return []


def _strip(annotation: Any) -> Any:
    """``X`` from ``Annotated[X, ...]`` and ``X | None``."""
    while True:
        origin = typing.get_origin(annotation)
        if origin is Annotated:
            annotation = typing.get_args(annotation)[0]
        elif origin in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(annotation) if a is not type(None)]
            if len(args) != 1:
                return annotation
            annotation = args[0]
        else:
            return annotation
