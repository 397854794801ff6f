"""Parameter sweeps of a controller: one controller per point, for Pareto fronts.

``[controllers.NAME] sweep = { "dotted.path" = [v1, v2, ...], ... }`` declares a sweep of the
controller's params: point k sets every listed path (dotted paths into ``params``, as in
``[tune]``: ``"loops.0.tau_c"``, ``"control_weight.0"``) to its k-th value, so several paths move
together (a PID's tau_c of both loops scaled by one factor). Validation replaces NAME by the
controllers ``NAME-s1`` ... ``NAME-sN`` (N the length of the lists, declaration order), each with
its point's params; everything else (plugin, description, ``design_on``, a ``params_file``
already set over ``params``) is NAME's. A ``run.controllers`` entry NAME stands for its points.
Each point is a controller like any other: its design is cached under its own params, its runs
and metrics carry its name. ``Study.sweeps`` (and the resolved declaration's ``sweeps`` table,
kept in the results' study.toml) maps NAME to its swept paths and each point's values, which the
report's Pareto section (``acstudy.report_pareto``) reads. docs/pareto.md argues the choice.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from acstudy.params import NAME_MAX_LENGTH, shorten
from acstudy.tuning import get_path, set_path

#: most points one sweep may declare
MAX_POINTS = 50
#: the name of point k (1-based) of a sweep of controller NAME
POINT_NAME = "{family}-s{k}"

Errors = list[tuple[str, str]]


def point_name(family: str, k: int) -> str:
    return POINT_NAME.format(family=family, k=k)


def expand_sweeps(decl, validate_params: Callable[[str, dict[str, Any]], Errors],
                  errors: Errors) -> tuple[Any, dict[str, dict[str, Any]]]:
    """``decl`` (a ``StudyDecl``) with each swept controller replaced by its points, and the
    sweeps: NAME -> {"paths": [...], "points": {point name: {path: value}}}.
    ``validate_params(controller, params)`` gives the errors of a params table for that
    controller's plugin. A sweep with an error is reported in ``errors`` and not expanded (its
    controller stays, so its declared params are still validated as such)."""
    controllers: dict[str, Any] = {}
    sweeps: dict[str, dict[str, Any]] = {}
    declared = {name.lower() for name in decl.controllers}
    for name, comp in decl.controllers.items():
        points = None if comp.sweep is None else _points(decl, name, comp, declared,
                                                          validate_params, errors)
        if points is None:
            controllers[name] = comp
            continue
        sweeps[name] = {"paths": list(comp.sweep), "points": {}}
        for k, (values, params) in enumerate(points, start=1):
            point = point_name(name, k)
            sweeps[name]["points"][point] = values
            described = ", ".join(f"{path} = {shorten(v)}" for path, v in values.items())
            controllers[point] = comp.model_copy(update={
                "params": params, "sweep": None,
                "description": f"{comp.description} [sweep point {k}: {described}]".lstrip()})
    if not sweeps:
        return decl, sweeps
    run = decl.run
    if run.controllers is not None:
        listed = [p for c in run.controllers for p in (sweeps[c]["points"] if c in sweeps
                                                       else [c])]
        run = run.model_copy(update={"controllers": listed})
    return decl.model_copy(update={"controllers": controllers, "run": run}), sweeps


def _points(decl, name: str, comp, declared: set[str], validate_params,
            errors: Errors) -> list[tuple[dict[str, Any], dict[str, Any]]] | None:
    """Each point's (values, params) of controller ``name``'s sweep; None after appending
    what is wrong with it to ``errors``."""
    key = f"controllers.{name}.sweep"
    sweep: dict[str, list[Any]] = comp.sweep
    found: Errors = []
    if not sweep:
        found.append((key, "no parameter to sweep: give { \"dotted.path\" = [values] }"))
    lengths = {path: len(values) for path, values in sweep.items()}
    for path, n in lengths.items():
        if n < 2:
            found.append((f'{key}."{path}"', f"{n} value(s): a sweep needs at least 2"))
        elif n > MAX_POINTS:
            found.append((f'{key}."{path}"', f"{n} values: at most {MAX_POINTS} points"))
    if len(set(lengths.values())) > 1:
        listed = ", ".join(f'"{p}" {n}' for p, n in lengths.items())
        found.append((key, f"the lists are zipped (point k takes the k-th value of each), so "
                           f"they must have one length; got {listed}"))
    if comp.baseline:
        found.append((f"controllers.{name}.baseline", "the baseline cannot be swept (every "
                      "relative index is taken against one run of it): declare a second "
                      "controller with the same params and sweep that one"))
    if decl.tune is not None and name in decl.tune.parameters:
        found.append((f"tune.parameters.{name}", f"controller {name!r} is swept: tune one "
                      "controller, sweep another"))
    n = max(lengths.values(), default=0)
    longest = point_name(name, n)
    if len(longest) > NAME_MAX_LENGTH:
        found.append((key, f"its points' names ({longest!r}) would be longer than "
                           f"{NAME_MAX_LENGTH} characters: shorten the controller's name"))
    for k in range(1, n + 1):
        if point_name(name, k).lower() in declared:
            found.append((key, f"point {k} would be named {point_name(name, k)!r}, which is "
                               "already a declared controller"))
    if found:
        errors.extend(found)
        return None
    if validate_params(name, comp.params):
        return None  # its declared params are refused: reported as such
    for path, values in sweep.items():
        declared_here = True
        try:
            get_path(comp.params, path)
        except KeyError as exc:
            declared_here = False  # a key left at its default, if set_path can place it
            try:
                set_path(comp.params, path, values[0])
            except KeyError:
                part = exc.args[0]
                what = f"item {part}" if isinstance(part, int) else f"key {part!r}"
                found.append((f'{key}."{path}"', f"not in the params of controller {name!r} "
                                                 f"(no {what})"))
                continue
        for i, value in enumerate(values):
            refused = validate_params(name, set_path(comp.params, path, value))
            if refused:
                found.append((f'{key}."{path}".{i}', f"controller {name!r} refuses "
                              f"{shorten(value)}: {refused[0][0]}: {refused[0][1]}"))
                if not declared_here:
                    break  # an unknown key: once is enough
    if found:
        errors.extend(found)
        return None
    points = []
    for k in range(n):
        values = {path: sweep[path][k] for path in sweep}
        params = comp.params
        for path, value in values.items():
            params = set_path(params, path, value)
        points.append((values, params))
        refused = validate_params(name, params) if len(sweep) > 1 else []
        if refused:  # each value is accepted alone, not this combination
            listed = ", ".join(f"{p} = {shorten(v)}" for p, v in values.items())
            found.append((key, f"point {k + 1} ({listed}) is refused: {refused[0][0]}: "
                               f"{refused[0][1]}"))
    if found:
        errors.extend(found)
        return None
    return points
