"""The study report's controller tables: every controller's chosen parameters in their units
(the study's params with the units of the controller's params schema; the design figures its
runs recorded, ``DesignSummary``, or without them the small arrays of its cached design, e.g.
a PID's gains per loop), and per scenario the designs' gammas side by side."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from acstudy.describe import field_docs
from acstudy.plugins import default_registry
from acstudy.report_tables import number
from acstudy.tables import markdown_table

DESIGN_DIR = "cache/controllers"  # a controller's cached designs: NAME-<16 hex>.npz
MAX_DESIGN_VALUES = 8  # larger cached arrays (matrices, banks) are not parameters to print
# a unit written in words in a params description: "input unit / output unit", "its unit / s"
_WORDED_UNIT = re.compile(r"(input|output|its) unit(?:\s*/\s*(input|output) unit)?"
                          r"(?:\s*(/\s*s(?:\^\d)?|per second))?")


def _schema(plugin: str) -> dict[str, tuple[str, str]]:
    """Params field path (``loops[].ti``) -> (unit, description) of a controller plugin; {}
    when the plugin is not installed here (the report is rebuilt from files alone)."""
    try:
        params = default_registry().get("controller", plugin).params
        return {f.path: (f.unit, f.description) for f in field_docs(params)} if params else {}
    except Exception:  # unknown or broken plugin: the values without units
        return {}


def _unit(field: tuple[str, str] | None, signals: dict[str, str],
          entry: dict[str, str]) -> str:
    """A field's unit, or the one its description words through the signals it applies to
    (``entry``: "output", "input" or "its" -> signal name)."""
    if field is None:
        return ""
    unit, description = field
    if unit:
        return unit
    for part in description.split(",")[1:]:
        match = _WORDED_UNIT.match(part.strip())
        if match and match.group(1) in entry:
            first = signals.get(entry[match.group(1)], "")
            second = signals.get(entry.get(match.group(2) or "", ""), "")
            if first and (second or not match.group(2)):
                per = (match.group(3) or "").replace(" ", "").replace("persecond", "/s")
                return first + (f"/{second}" if second else "") + per
    return ""


def _entry_label(entry: dict) -> tuple[str, dict[str, str]]:
    """A list entry of tables by the signals it pairs (``y1 -> v1``), with those signals."""
    signals = {k: entry[k] for k in ("output", "input") if isinstance(entry.get(k), str)}
    label = " -> ".join(signals.values()) or str(entry.get("name", ""))
    return label, signals


def _flatten(value, path: str, field: str, schema: dict, entry: dict[str, str]):
    """(shown path, schema field path, value, signals) of every scalar or list of scalars
    under ``value``: a table keyed by signal names (``surfaces.pe``, ``rate_limits.Nc``) names
    the signal its values apply to ("its"; "output" for a tracked output's entry)."""
    if isinstance(value, dict):
        models = any(k.startswith(f"{field}[*]") for k in schema)  # a table of params models
        numbers = field in schema and not any(k.startswith(f"{field}.") for k in schema)
        for key, item in value.items():
            if models or numbers:  # keyed by signal name
                child, signals = f"{field}[*]" if models else field, {"its": key, "output": key}
            else:  # a nested params model
                child, signals = f"{field}.{key}" if field else key, {}
            yield from _flatten(item, f"{path}.{key}" if path else key, child, schema,
                                {**entry, **signals})
    elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
        for index, item in enumerate(value):  # the entry's signals are in its label
            label, signals = _entry_label(item)
            rest = {k: v for k, v in item.items() if k not in signals}
            yield from _flatten(rest, f"{path}[{label or index}]", f"{field}[]", schema,
                                {**entry, **signals})
    else:
        yield path, field, value, entry


def _cell(value) -> str:
    if isinstance(value, bool) or value is None:
        return str(value).lower()
    if isinstance(value, (int, float)):
        return number(float(value))
    if isinstance(value, list):
        return "[" + ", ".join(_cell(v) for v in value) + "]"
    return str(value)


def _numeric(value) -> bool:
    items = value if isinstance(value, list) else [value]
    return bool(items) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                               for v in items)


def _declared_rows(params: dict, schema: dict, signals: dict[str, str]) -> list[list[str]]:
    rows = []
    for path, field, value, entry in _flatten(params, "", "", schema, {}):
        unit = _unit(schema.get(field), signals, entry) if _numeric(value) else ""
        rows.append([path, _cell(value), unit or "—", "study"])
    return rows


def _cached_designs(result_dir: Path, controller: str) -> list[dict[str, np.ndarray]]:
    """The distinct small numeric arrays (scalars and vectors of at most ``MAX_DESIGN_VALUES``)
    of the controller's readable cached designs, those shaped like the first."""
    designs: list[dict[str, np.ndarray]] = []
    for path in sorted(Path(result_dir, DESIGN_DIR).glob(f"{controller}-*.npz")):
        if not re.fullmatch(rf"{re.escape(controller)}-[0-9a-f]{{16}}", path.stem):
            continue  # another controller's whose name starts with this one's
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files if data[k].dtype.kind in "fiu"
                          and data[k].ndim <= 1 and data[k].size <= MAX_DESIGN_VALUES}
        except Exception:  # damaged: the run rebuilds it, the report leaves it out
            continue
        shape = {k: v.shape for k, v in arrays.items()}
        if arrays and (not designs or shape == {k: v.shape for k, v in designs[0].items()}) \
                and not any(all(np.array_equal(v, d[k]) for k, v in arrays.items())
                            for d in designs):
            designs.append(arrays)
    return designs


def _cached_rows(result_dir: Path, controller: str, params: dict, schema: dict,
                 signals: dict[str, str]) -> list[list[str]]:
    """The small arrays of the controller's cached designs, a vector as long as a list of
    tables in the params (e.g. loops) one row per entry, labelled like it; over several
    designs (e.g. one per operating point or variant) the range of each value."""
    designs = _cached_designs(result_dir, controller)
    if not designs:
        return []
    lists = {k: v for k, v in params.items()
             if isinstance(v, list) and v and all(isinstance(e, dict) for e in v)}
    source = "design" if len(designs) == 1 else f"{len(designs)} cached designs"
    rows = []
    for name, first in designs[0].items():
        stacked = np.array([np.ravel(d[name]) for d in designs], dtype=float)
        cells = [number(lo) if lo == hi else f"{number(lo)} to {number(hi)}"
                 for lo, hi in zip(stacked.min(axis=0), stacked.max(axis=0))]
        entries = [(n, e) for n, e in lists.items() if len(e) == first.size]
        if first.ndim == 1 and entries:
            list_name, items = entries[0]
            for item, cell in zip(items, cells):
                label, pair = _entry_label(item)
                unit = _unit(schema.get(f"{list_name}[].{name}"), signals, pair)
                rows.append([f"{name} [{label}]", cell, unit or "—", source])
        else:
            rows.append([name, cells[0] if first.ndim == 0 else "[" + ", ".join(cells) + "]",
                         "—", source])
    return rows


_BRACKETED_UNIT = re.compile(r"^(.*) \[([^\]]+)\]$")  # "pe: layer phi [Pa]"


def _summary_rows(runs: list[dict], controller: str) -> list[list[str]]:
    """The design figures the controller's runs recorded (``DesignSummary``; a unit in
    brackets at a figure's end goes to the unit column): once when every scenario's first
    run recorded the same, else per scenario."""
    firsts: dict[str, dict] = {}
    for run in runs:
        if run["controller"] == controller and run.get("design"):
            firsts.setdefault(run["scenario"], run["design"])
    same = len({tuple(sorted(d.items())) for d in firsts.values()}) == 1
    rows = []
    for scenario, design in firsts.items():
        for key, value in design.items():
            match = _BRACKETED_UNIT.match(key)
            name, unit = match.groups() if match else (key, "—")
            rows.append([name, number(value), unit,
                         "design figure" + ("" if same else f", `{scenario}`")])
        if same:
            break
    return rows


def parameters_section(result_dir: Path, manifest: dict, declaration: dict,
                       signals: dict[str, str]) -> list[str]:
    """Markdown lines: per controller, its params as the study gave them (defaults filled in)
    with their units, then the design figures its runs recorded or, without any, its cached
    designs' small arrays. ``signals``: signal name -> SI unit (the traces')."""
    declared = declaration.get("controllers") or {}
    first_point = {point: next(iter(sweep["points"]))
                   for sweep in (declaration.get("sweeps") or {}).values()
                   for point in sweep["points"]}
    out, rows_of = [], {}
    for controller in manifest["controllers"]:
        spec = declared.get(controller) or {}
        params = spec.get("params") or {}
        schema = _schema(spec.get("plugin", ""))
        rows = _declared_rows(params, schema, signals)
        designed = _summary_rows(manifest["runs"], controller)
        rows += designed or _cached_rows(result_dir, controller, params, schema, signals)
        rows_of[controller] = rows
        baseline = " (baseline)" if controller == manifest.get("baseline") else ""
        out += ["", f"### `{controller}`: plugin `{spec.get('plugin', '?')}`{baseline}", ""]
        first = first_point.get(controller, controller)
        if first != controller and first in rows_of:  # a later point of a sweep
            shared = {tuple(row) for row in rows_of[first]}
            rows = [row for row in rows if tuple(row) not in shared]
            out += [f"As `{first}` but for these rows:", ""]
        out += [markdown_table(["parameter", "value", "unit", "from"], rows,
                               ["l", "r", "l", "l"]) if rows else "No params."]
    if not out:
        return []
    return ["", "## Controllers", "",
            "Each controller's params as the study set them (defaults filled in), with the "
            "unit of its params schema (— where it has none: a name, a count, a "
            "dimensionless number or a value the schema gives no unit); then the design "
            "figures its runs recorded or, for a controller that records none, the values of "
            "its cached design (a vector as long as a list in its params, one row per entry).",
            *out]


def design_table(runs: list[dict]) -> list[str]:
    """Per controller whose runs of a scenario record a ``gamma`` or a design digest
    (``design_digest``: equal digests, equal designs): its gamma, over the largest where two
    or more report one, and its digest (first seed)."""
    designs: dict[str, dict[str, float]] = {}
    digests: dict[str, str] = {}
    for run in runs:
        if run.get("design") and run["controller"] not in designs:
            designs[run["controller"]] = run["design"]
            if run.get("design_digest"):
                digests[run["controller"]] = run["design_digest"]
    designs = {c: d for c, d in designs.items() if "gamma" in d or c in digests}
    if not designs:
        return []
    reference = _gamma_reference(designs)
    header = ["controller", "gamma"]
    if reference is not None:
        header.append(f"gamma / gamma of `{reference}`")
    header += ["digest"] if digests else []
    rows = []
    for c, d in designs.items():
        row = [f"`{c}`", number(d["gamma"]) if "gamma" in d else "—"]
        if reference is not None:
            row.append(number(d["gamma"] / designs[reference]["gamma"], ".3f")
                       if _positive_number(d.get("gamma")) else "—")
        rows.append(row + ([f"`{digests[c]}`" if c in digests else "—"] if digests else []))
    return ["", "### Controller designs", "",
            "The design figures are under Controllers; the gammas side by side:", "",
            markdown_table(header, rows, ["l"] + ["r"] * (len(header) - 1))]


def _positive_number(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value) and value > 0


def _gamma_reference(designs: dict[str, dict[str, float]]) -> str | None:
    """The controller with the largest positive finite gamma when two or more report one, else
    None."""
    gammas = {c: d["gamma"] for c, d in designs.items() if _positive_number(d.get("gamma"))}
    return max(gammas, key=gammas.get) if len(gammas) >= 2 else None
