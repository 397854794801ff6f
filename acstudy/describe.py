"""Descriptions of component params for people and editors: ``acstudy params`` and the
component schemas embedded in ``acstudy schema``.

A params field's unit is ``json_schema_extra={"unit": "..."}`` when given, else the first word
after a comma in its description that is a unit (``"Pulse period, s."`` -> s,
``"wall heat capacity C_w, J/K"`` -> J/K, ``"efficiency, -"`` -> - for dimensionless); units
are SI symbols (Pa, K, kg, m3, W, J, s, V ...) or rpm, %, with exponents (m2 or m^2) and
combined with / and * (``W/m2/K``, ``1/%^2``); a unit with spaces or parentheses needs the
explicit ``unit``.
"""

from __future__ import annotations

import copy
import re
import types
import typing
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel
from pydantic.fields import FieldInfo
from pydantic_core import PydanticUndefined

from acstudy.params import NAME_MAX_LENGTH, NAME_PATTERN, StudyPath
from acstudy.plugins import KINDS, Component, Registry

_ATOM = r"(?:[kmcM]?(?:Pa|g|m|W|J|s|K|L|Hz|N|rad|V)|rpm|bar|%|1|h|min)(?:\d|\^-?\d)?"
_UNIT = re.compile(rf"^(?:-|{_ATOM}(?:[/*]{_ATOM})*)$")
_DEFS = "#/$defs/"


@dataclass(frozen=True)
class FieldDoc:
    """One params field: dotted path (nested models flattened), type, unit, default, text."""

    path: str
    type: str
    unit: str
    default: str
    required: bool
    description: str


def field_unit(info: FieldInfo) -> str:
    """The field's unit: explicit ``unit`` schema extra, else the description's last part."""
    extra = info.json_schema_extra
    if isinstance(extra, dict) and "unit" in extra:
        return str(extra["unit"])
    text = re.sub(r"\([^)]*\)", "", info.description or "")  # "(Pa, K)" lists no unit
    for part in text.split(",")[1:]:
        words = part.split()
        if words and _UNIT.match(words[0].rstrip(".;)")):
            return words[0].rstrip(".;)")
    return ""


def type_name(annotation: Any, metadata: list[Any] = ()) -> str:
    """A short readable name of a params field's type (``ModelRef``, ``list[float]``, ...)."""
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        base, *extra = typing.get_args(annotation)
        if annotation == StudyPath:
            return "StudyPath"
        return type_name(base, extra)
    if origin is typing.Literal:
        return " | ".join(repr(a) for a in typing.get_args(annotation))
    if origin in (typing.Union, types.UnionType):
        return " | ".join(type_name(a) for a in typing.get_args(annotation))
    if origin is not None:
        args = ", ".join(type_name(a) for a in typing.get_args(annotation))
        return f"{getattr(origin, '__name__', str(origin))}[{args}]"
    if annotation is type(None):
        return "None"
    return getattr(annotation, "__name__", str(annotation))


def _default(info: FieldInfo) -> tuple[str, bool]:
    if info.default_factory is not None:
        value = info.default_factory()
        return (repr(value.model_dump()) if isinstance(value, BaseModel) else repr(value)), False
    if info.default is PydanticUndefined:
        return "", True
    value = info.default
    return (repr(value.model_dump()) if isinstance(value, BaseModel) else repr(value)), False


def _nested_model(annotation: Any) -> type[BaseModel] | None:
    return annotation if isinstance(annotation, type) and issubclass(annotation, BaseModel) \
        else None


def field_docs(model: type[BaseModel], prefix: str = "") -> list[FieldDoc]:
    """Every field of ``model``; fields that are params models themselves are expanded."""
    docs = []
    for name, info in model.model_fields.items():
        key = info.alias or name
        nested = _nested_model(info.annotation)
        if nested is not None:
            docs.extend(field_docs(nested, f"{prefix}{key}."))
            continue
        default, required = _default(info)
        docs.append(FieldDoc(f"{prefix}{key}", type_name(info.annotation, info.metadata),
                             field_unit(info), default, required, info.description or ""))
        for suffix, item in _contained_models(info.annotation):
            docs.extend(field_docs(item, f"{prefix}{key}{suffix}."))
    return docs


def _contained_models(annotation: Any) -> list[tuple[str, type[BaseModel]]]:
    """Params models inside a list ("[]"), dict ("[*]") or optional ("") field type."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    suffix = {list: "[]", tuple: "[]", dict: "[*]"}.get(origin, "")
    found = []
    for arg in args:
        if _nested_model(arg) is not None:
            found.append((suffix, arg))
        elif typing.get_origin(arg) is not None:
            found.extend((suffix + inner, model) for inner, model in _contained_models(arg))
    return found


def find_components(registry: Registry, name: str, kind: str | None = None) -> list[Component]:
    """The registered components called ``name`` (of ``kind`` if given)."""
    kinds = [kind] if kind else list(KINDS)
    return [registry.components[k][name] for k in kinds if name in registry.components[k]]


def params_text(component: Component) -> str:
    """Plain-text description of one component's params (``acstudy params NAME``)."""
    head = (f"{component.kind.replace('_', ' ')} {component.name!r} "
            f"({component.distribution} {component.version}): {component.summary}")
    try:
        params = component.params
    except Exception as exc:  # the plugin's params model does not import
        return f"{head}\nparams unavailable: {type(exc).__name__}: {exc}"
    if params is None:
        return f"{head}\nno params"
    lines = [head, f"params model: {params.__module__}.{params.__name__}"]
    doc = (params.__doc__ or "").strip()
    if doc and not doc.startswith(f"{params.__name__}("):
        lines.append(doc)
    fields = field_docs(params)
    if not fields:
        lines.append("no params")
        return "\n".join(lines)
    rows = [(f.path, f.type, f.unit, "(required)" if f.required else f.default,
             f.description) for f in fields]
    header = ("field", "type", "unit", "default", "description")
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(4)]
    for row in [header, *rows]:
        lines.append("  ".join(cell.ljust(w) for cell, w in zip(row, widths)) + "  " + row[4])
    return "\n".join(line.rstrip() for line in lines)


# JSON schema ---------------------------------------------------------------------------------

def _rebase_refs(node: Any, prefix: str) -> Any:
    if isinstance(node, dict):
        return {key: (_DEFS + prefix + value[len(_DEFS):]
                      if key == "$ref" and isinstance(value, str) and value.startswith(_DEFS)
                      else _rebase_refs(value, prefix)) for key, value in node.items()}
    if isinstance(node, list):
        return [_rebase_refs(item, prefix) for item in node]
    return node


def component_schema(component: Component, defs: dict[str, Any]) -> dict[str, Any]:
    """JSON schema of one component's params; its nested definitions go into ``defs``.

    A component whose params model cannot be imported gets an unconstrained schema saying why.
    """
    try:
        params = component.params
    except Exception as exc:  # a broken plugin must not break the whole schema
        return {"description": f"params unavailable: {type(exc).__name__}: {exc}"}
    if params is None:
        return {"type": "object", "additionalProperties": False}
    prefix = f"{component.kind}.{component.name}."
    schema = _rebase_refs(params.model_json_schema(), prefix)
    for name, definition in schema.pop("$defs", {}).items():
        defs[prefix + name] = definition
    return schema


def _branches(registry: Registry, kind: str, defs: dict[str, Any], key: str, inline: bool):
    """``if key == name then <params schema>`` per component of ``kind``.

    inline: the params sit beside ``key`` in the same table (signals), else under "params".
    """
    branches = []
    for name, component in sorted(registry.components[kind].items()):
        params = component_schema(component, defs)
        if inline:
            params = copy.deepcopy(params)
            params.setdefault("properties", {})[key] = {"const": name}
            params.setdefault("required", [])
            then = params
        else:
            then = {"properties": {"params": params}}
        branches.append({"if": {"properties": {key: {"const": name}}, "required": [key]},
                         "then": then})
    names = sorted(registry.components[kind])
    return branches, {"properties": {key: {"enum": names}}, "required": [key]}


def embed_components(schema: dict[str, Any], registry: Registry) -> dict[str, Any]:
    """``schema`` (the study file's) with every registered component's params schema: the
    plant's, each model's, estimator's and controller's ``params`` by their ``plugin``, each
    signal's table by its ``kind``, and the ``[metrics]`` table by metric name."""
    schema = copy.deepcopy(schema)
    defs = schema.setdefault("$defs", {})
    for kind, decl in (("plant", "PlantDecl"), ("model_builder", "ModelDecl"),
                       ("estimator", "EstimatorDecl"), ("controller", "ControllerByPlugin")):
        branches, names = _branches(registry, kind, defs, "plugin", inline=False)
        base = "ControllerDecl" if kind == "controller" else "ComponentDecl"
        defs[decl] = {"allOf": [{"$ref": _DEFS + base}, names, *branches]}
    branches, names = _branches(registry, "signal", defs, "kind", inline=True)
    defs["SignalDecl"] = {"type": "object", "allOf": [names, *branches]}
    metrics = {name: component_schema(c, defs)
               for name, c in sorted(registry.components["metric"].items())}
    defs["MetricsDecl"] = {"type": "object", "properties": metrics, "additionalProperties": False}

    top = schema["properties"]
    top["plant"] = {"$ref": _DEFS + "PlantDecl"}
    for key, decl in (("models", "ModelDecl"), ("estimators", "EstimatorDecl"),
                      ("controllers", "ControllerByPlugin")):
        top[key] = _with_values(top[key], {"$ref": _DEFS + decl})
    top["metrics"] = {"anyOf": [{"$ref": _DEFS + "MetricsDecl"}, {"type": "null"}],
                      "description": top["metrics"].get("description", "")}
    scenario = defs["ScenarioDecl"]["properties"]
    for group in ("references", "disturbances", "inputs"):
        scenario[group] = _with_values(scenario[group], {"$ref": _DEFS + "SignalDecl"})
    return schema


def _with_values(mapping: dict[str, Any], value: dict[str, Any]) -> dict[str, Any]:
    """A name -> table property whose tables follow ``value`` (its name patterns kept)."""
    mapping = dict(mapping)
    if "patternProperties" in mapping:
        mapping["patternProperties"] = {pattern: value for pattern in mapping["patternProperties"]}
    else:
        mapping["additionalProperties"] = value
    return mapping


def study_schema() -> dict[str, Any]:
    """JSON schema of the study file (component params are plugin-defined objects)."""
    from acstudy.study import StudyDecl
    schema = StudyDecl.model_json_schema(by_alias=True)
    _name_keys(schema)
    return schema


def _name_keys(node: Any) -> None:
    """Tables keyed by ``Name``: pydantic's ``patternProperties`` become ``propertyNames`` plus
    ``additionalProperties`` (the value schema), so every key gets the value schema."""
    if isinstance(node, dict):
        patterns = node.get("patternProperties")
        if patterns is not None and list(patterns) == [NAME_PATTERN]:
            node["additionalProperties"] = node.pop("patternProperties")[NAME_PATTERN]
            node["propertyNames"] = {"pattern": NAME_PATTERN, "maxLength": NAME_MAX_LENGTH}
        for value in node.values():
            _name_keys(value)
    elif isinstance(node, list):
        for value in node:
            _name_keys(value)
