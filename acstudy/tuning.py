"""The ``[tune]`` section of a study file and the params files it produces.

``[tune]`` declares, per controller, free parameters as dotted paths into its ``params``
(``"loops.0.tau_c"``: key ``loops``, item 0, key ``tau_c``) with their ranges; the training
scenarios (declared in ``[scenarios]``, never among the scenarios the study runs and ranks);
the noise seeds of the training runs; the constraints every training run must meet; the budget
of closed-loop evaluations per controller. ``acstudy.tune`` runs the optimizer.

A params file (``[controllers.NAME] params_file = "tuned/pid.toml"``, relative to the study
file, inside its folder) holds a ``[params]`` table of dotted paths and values, set over the
controller's declared ``params`` before its plugin validates them; a ``[tuning]`` table beside
it records where the values came from and is not read. ``write_tuning`` writes the tuning
folder's history and summary.
"""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, WithJsonSchema, model_validator

from acstudy.errors import hint
from acstudy.params import Name, shorten

#: where a params file keeps its values, and its record of where they came from
PARAMS_TABLE, RECORD_TABLE = "params", "tuning"
INCLUDED_DIR = "included"  # results folder of the included params files (and their history)


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)


class RangeDecl(_Strict):
    low: float = Field(description="Lower end of the range, in the parameter's unit.")
    high: float = Field(description="Upper end of the range, in the parameter's unit.")
    log: bool = Field(False, description="Search log10 of the parameter (both ends > 0).")

    @model_validator(mode="before")
    @classmethod
    def _pair(cls, value: Any) -> Any:
        if isinstance(value, list):
            if len(value) != 2:
                raise ValueError(f"expected [low, high], got {len(value)} numbers")
            return {"low": value[0], "high": value[1]}
        return value

    @model_validator(mode="after")
    def _ordered(self):
        if not self.low < self.high:
            raise ValueError(f"empty range: low ({self.low:g}) must be below high "
                             f"({self.high:g})")
        if self.log and self.low <= 0:
            raise ValueError(f"log = true needs low > 0 (got {self.low:g})")
        return self


Range = Annotated[RangeDecl, WithJsonSchema({
    "description": "[low, high], or { low, high, log = true }.",
    "anyOf": [{"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2},
              {"type": "object", "required": ["low", "high"], "additionalProperties": False,
               "properties": {"low": {"type": "number"}, "high": {"type": "number"},
                              "log": {"type": "boolean"}}}]})]


class ConstraintDecl(_Strict):
    metric: str = Field(description="Metric name as in metrics.parquet (e.g. min_SH, IAVU).")
    signal: str | None = Field(None, description="Its signal (default: every signal the "
                                                 "metric has).")
    min: float | None = Field(None, description="The value must be >= this, metric's unit.")
    max: float | None = Field(None, description="The value must be <= this, metric's unit.")
    min_relative: float | None = Field(None, description="value / the baseline's value on "
                                                         "the same run must be >= this, -.")
    max_relative: float | None = Field(None, description="value / the baseline's value on "
                                                         "the same run must be <= this, -.")
    scenarios: list[Name] | None = Field(None, description="The training scenarios it bounds "
                                         "(default: every one).")

    @model_validator(mode="after")
    def _one_bound(self):
        given = [k for k in ("min", "max", "min_relative", "max_relative")
                 if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of min, max, min_relative, max_relative "
                             f"(got {', '.join(given) or 'none'})")
        return self

    @property
    def bound(self) -> tuple[str, float]:
        """(the bound's key, its value)."""
        return next((k, v) for k in ("min", "max", "min_relative", "max_relative")
                    if (v := getattr(self, k)) is not None)

    @property
    def label(self) -> str:
        """``metric[.signal].bound``: its column in the tuning history."""
        return ".".join([self.metric] + ([self.signal] if self.signal else []) + [self.bound[0]])

    def runs(self, table):
        """The rows of a metrics table (a scenario column) of the training runs it bounds."""
        return table if self.scenarios is None else table[table["scenario"].isin(
            self.scenarios)]

    def rows(self, table):
        """The rows of a metrics table (metric, signal, scenario columns) it bounds."""
        table = self.runs(table)
        keep = table["metric"] == self.metric
        if self.signal is not None:
            keep &= table["signal"] == self.signal
        return table[keep]

    def worst(self, values, relatives) -> tuple[float, float]:
        """(the worst compared number over one candidate's runs and signals, its violation
        >= 0): the value, or its ratio to the baseline's for a relative bound; an undefined
        number (NaN) is the worst and violates by 1."""
        key, bound = self.bound
        compared = np.asarray(relatives if key.endswith("_relative") else values, float)
        if not len(compared) or not np.isfinite(compared).all():
            return math.nan, 1.0
        if key.startswith("min"):
            worst = float(compared.min())
            return worst, max(0.0, bound - worst)
        worst = float(compared.max())
        return worst, max(0.0, worst - bound)


class TuneDecl(_Strict):
    parameters: dict[Name, dict[str, Range]] = Field(
        min_length=1, description="Controller -> dotted path into its params -> range.")
    scenarios: list[Name] = Field(min_length=1, description="Training scenarios: declared in "
                                  "[scenarios], not among those the study runs and ranks.")
    seeds: list[Annotated[int, Field(ge=0, lt=2**32)]] = Field(
        default_factory=lambda: [0], min_length=1,
        description="Noise seeds of the training runs.")
    constraints: list[ConstraintDecl] = Field(
        default_factory=list, description="What every training run of a candidate must meet.")
    budget: int = Field(ge=1, description="Closed-loop evaluations per controller (each one "
                                          "runs every training scenario x seed).")
    optimizer: Literal["differential-evolution"] = Field(
        "differential-evolution", description="scipy.optimize.differential_evolution, seeded "
                                              "by the study seed.")
    popsize: int = Field(5, ge=1, description="Population = popsize x free parameters "
                                              "(at least 5).")

    def population(self, controller: str) -> int:
        return max(5, self.popsize * len(self.parameters[controller]))


# -- dotted paths -----------------------------------------------------------------------------
def _steps(path: str) -> list[str | int]:
    return [int(p) if p.isdigit() else p for p in path.split(".")]


def get_path(data: Any, path: str) -> Any:
    """The value at dotted ``path`` in nested dicts and lists; KeyError naming the part that
    is missing."""
    node = data
    for step in _steps(path):
        if isinstance(node, dict) and isinstance(step, str) and step in node:
            node = node[step]
        elif isinstance(node, list) and isinstance(step, int) and step < len(node):
            node = node[step]
        else:
            raise KeyError(step)
    return node


def set_path(data: dict[str, Any], path: str, value: Any) -> dict[str, Any]:
    """A deep copy of ``data`` with ``value`` at dotted ``path`` (missing table keys are
    created, list items must exist); KeyError naming the part that is missing."""
    out = copy.deepcopy(data)
    node: Any = out
    steps = _steps(path)
    for i, step in enumerate(steps):
        last = i == len(steps) - 1
        if isinstance(node, list) and isinstance(step, int) and step < len(node):
            if last:
                node[step] = value
            node = node[step]
        elif isinstance(node, dict) and isinstance(step, str):
            if last:
                node[step] = value
            else:
                node = node.setdefault(step, {})
        else:
            raise KeyError(step)
    return out


# -- params files ---------------------------------------------------------------------------
def read_params_file(path: Path) -> dict[str, Any]:
    """The ``[params]`` table (dotted path -> value) of a params file; ValueError saying what
    is wrong."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot be read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: TOML syntax error: {exc}") from None
    unknown = [k for k in data if k not in (PARAMS_TABLE, RECORD_TABLE)]
    if unknown or not isinstance(data.get(PARAMS_TABLE), dict):
        raise ValueError(f"{path}: expected a [{PARAMS_TABLE}] table of dotted paths and "
                         f"values (and optionally [{RECORD_TABLE}])"
                         + (f", got key {unknown[0]!r}" if unknown else ""))
    return data[PARAMS_TABLE]


def params_file_text(values: dict[str, float], record: dict[str, Any]) -> str:
    """A params file holding ``values`` (dotted path -> value) and ``record``."""
    import tomli_w
    return ("# written by `acstudy tune`; name it in the controller's declaration as\n"
            "# params_file = \"<this file, relative to the study file>\"\n"
            + tomli_w.dumps({PARAMS_TABLE: values, RECORD_TABLE: record}))


def include_params_files(decl, study_dir: Path, errors: list[tuple[str, str]]) -> None:
    """Set each controller's ``params_file`` values over its declared ``params`` (in place on
    ``decl.controllers``); errors at ``controllers.NAME.params_file``."""
    from acstudy.params import _resolve_study_path
    for name, comp in list(decl.controllers.items()):
        if comp.params_file is None:
            continue
        key = f"controllers.{name}.params_file"
        try:
            path = _resolve_study_path(Path(comp.params_file), _Context(study_dir))
            values = read_params_file(path)
        except ValueError as exc:
            errors.append((key, str(exc)))
            continue
        params = comp.params
        for dotted, value in values.items():
            try:
                params = set_path(params, dotted, value)
            except KeyError as exc:
                errors.append((key, f"{path}: params.{dotted!r}: no {exc.args[0]!r} in the "
                                    f"declared params of controller {name!r}"))
        decl.controllers[name] = comp.model_copy(update={"params": params})


class _Context:
    """What a pydantic validator's ``info`` gives ``_resolve_study_path``."""

    def __init__(self, study_dir: Path):
        self.context = {"study_dir": study_dir}


# -- validation -----------------------------------------------------------------------------
def tune_errors(decl, validate_params) -> list[tuple[str, str]]:
    """(key, message) of what is wrong with ``decl.tune`` given the validated study
    declaration; ``validate_params(controller, params)`` returns the errors of a candidate
    params table (so a range whose ends the plugin refuses is reported)."""
    tune: TuneDecl | None = decl.tune
    if tune is None:
        return []
    errors: list[tuple[str, str]] = []
    if not any(c.baseline for c in decl.controllers.values()):
        errors.append(("tune", "needs a baseline controller: J is relative to it"))
    scored = decl.run.scenarios or list(decl.scenarios)
    for key, listed in (("tune.scenarios", tune.scenarios), ("tune.seeds", tune.seeds)):
        if len(set(listed)) != len(listed):
            errors.append((key, "listed twice: each must be unique"))
    for i, name in enumerate(tune.scenarios):
        key = f"tune.scenarios.{i}"
        if name not in decl.scenarios:
            errors.append((key, f"{name!r} is not declared in [scenarios]"
                           + hint(name, list(decl.scenarios))))
        elif name in scored:
            errors.append((key, f"{name!r} is also scored (run.scenarios): training scenarios "
                                "must be held out; list the scored ones in run.scenarios"))
    for i, c in enumerate(tune.constraints):
        for j, name in enumerate(c.scenarios or []):
            if name not in tune.scenarios:
                errors.append((f"tune.constraints.{i}.scenarios.{j}", f"{name!r} is not a "
                               "training scenario (tune.scenarios)"
                               + hint(name, list(tune.scenarios))))
    for name, free in tune.parameters.items():
        key = f"tune.parameters.{name}"
        if name not in decl.controllers:
            errors.append((key, f"{name!r} is not declared in [controllers]"
                           + hint(name, list(decl.controllers))))
            continue
        if not free:
            errors.append((key, "no free parameters"))
        params = decl.controllers[name].params
        if validate_params(name, params):
            continue  # its declared params are refused: reported as such
        for dotted, span in free.items():
            path_key = f'{key}."{dotted}"'
            try:
                current = get_path(params, dotted)
            except KeyError as exc:
                current = None
                if not _creatable(params, dotted):
                    part = exc.args[0]
                    what = f"item {part}" if isinstance(part, int) else f"key {part!r}"
                    errors.append((path_key, f"not in the params of controller {name!r} (no "
                                             f"{what})"))
                    continue
            if current is not None and (isinstance(current, bool)
                                        or not isinstance(current, (int, float))):
                errors.append((path_key, f"is {shorten(current)}, not a number"))
                continue
            inside = span.low + 0.37 * (span.high - span.low)  # not round: int fields fail
            for value in (span.low, inside, span.high):
                refused = validate_params(name, set_path(params, dotted, value))
                if refused:
                    errors.append((path_key, f"controller {name!r} refuses {value:g}: "
                                             f"{refused[0][0]}: {refused[0][1]}"))
                    break
    budget = tune.budget
    for name in tune.parameters:
        if name in decl.controllers and budget < tune.population(name):
            errors.append(("tune.budget", f"{budget} evaluations are fewer than one "
                           f"generation of controller {name!r} ({tune.population(name)})"))
    return errors


def _creatable(params: dict[str, Any], dotted: str) -> bool:
    """Whether ``set_path`` can place a value at ``dotted`` (a missing key under an existing
    table or list item: a param left at its default)."""
    try:
        set_path(params, dotted, 0.0)
        return True
    except KeyError:
        return False


def write_tuning(folder: Path, history, tuned: dict, study, scored: list[str]) -> None:
    """history.parquet, history.csv (``history`` a DataFrame) and summary.json of the tuning
    folder; ``tuned``: controller -> its ``acstudy.tuner.Tuned``."""
    import pyarrow as pa

    from acstudy.atomic import atomic_write_text
    from acstudy.results import write_json, write_parquet
    tune = study.decl.tune
    write_parquet(folder / "history.parquet", pa.Table.from_pandas(history,
                                                                   preserve_index=False))
    atomic_write_text(folder / "history.csv", history.to_csv(index=False))
    write_json(folder / "summary.json", {
        "study": study.decl.name, "baseline": study.baseline,
        "training_scenarios": list(tune.scenarios), "scored_scenarios": scored,
        "seeds": list(tune.seeds), "budget": tune.budget, "optimizer": tune.optimizer,
        "seed": study.decl.seed,
        "constraints": [c.model_dump(exclude_none=True) for c in tune.constraints],
        "controllers": {n: {"params": t.params, "J": t.J if t.feasible else None,
                            "feasible": t.feasible, "evaluations": t.evaluations,
                            "file": None if t.file is None else t.file.name}
                        for n, t in tuned.items()}})
