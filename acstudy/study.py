"""Study files: TOML -> validated ``Study`` with its run matrix.

Validation has three layers, all reported together as ``FILE: key.path: message`` lines:
the study schema (unknown keys are errors), each component's ``params`` validated by its plugin's
own params model, and the cross-references (models named by ``ModelRef`` fields, the run matrix,
signal names against the plant's signals).
"""

from __future__ import annotations

import tomllib
import typing
from dataclasses import dataclass, field as dataclass_field
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from acstudy.metrics import DEFAULT_INDEX_WEIGHTS
from acstudy.params import ESTIMATOR_REF, MODEL_REF
from acstudy.plugins import Registry, UnknownComponent


class StudyError(Exception):
    """An invalid study file; ``errors`` are (key path, message) pairs."""

    def __init__(self, file: Path | str, errors: list[tuple[str, str]]):
        self.file = str(file)
        self.errors = errors
        super().__init__("\n".join(f"{self.file}: {path or '(top level)'}: {message}"
                                   for path, message in errors))


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", populate_by_name=True)


class ComponentDecl(_Strict):
    plugin: str = Field(description="Registered component name (see `acstudy plugins`).")
    params: dict[str, Any] = Field(default_factory=dict,
                                   description="Validated by the plugin's own params model.")
    description: str = ""


class ControllerDecl(ComponentDecl):
    baseline: bool = Field(False, description="Relative indices are taken against this one.")


class NoiseDecl(_Strict):
    std: float = Field(ge=0, description="Standard deviation of white Gaussian measurement "
                                         "noise, in the output's unit.")


SignalDecl = Annotated[dict[str, Any], Field(
    description='A signal: { kind = "<signal plugin>", <its params> }.')]


class ScenarioDecl(_Strict):
    description: str = ""
    duration: float = Field(gt=0, description="Simulated time, s.")
    sample_time: float = Field(gt=0, description="Controller sample time, s.")
    references: dict[str, SignalDecl] = Field(
        default_factory=dict, description="Tracked output -> reference signal.")
    disturbances: dict[str, SignalDecl] = Field(
        default_factory=dict, description="Disturbance -> signal (others stay nominal).")
    inputs: dict[str, SignalDecl] = Field(
        default_factory=dict, description="Inputs forced by the scenario, overriding the "
                                          "controller (e.g. engine-driven compressor speed).")
    noise: dict[str, NoiseDecl] = Field(default_factory=dict,
                                        description="Output -> measurement noise.")
    initial: dict[str, float] | None = Field(
        None, description="Trim targets of the initial point (default: references and forced "
                          "inputs at t = 0).")
    wall_time_limit: float | None = Field(None, gt=0, description="Per-run wall-time limit, s.")

    @model_validator(mode="after")
    def _sample_time(self):
        if self.sample_time > self.duration:
            raise ValueError(f"sample_time ({self.sample_time} s) exceeds duration "
                             f"({self.duration} s)")
        return self


class RunDecl(_Strict):
    controllers: list[str] | None = Field(None, description="Default: every controller.")
    scenarios: list[str] | None = Field(None, description="Default: every scenario.")
    seeds: list[int] = Field(default_factory=lambda: [0], min_length=1,
                             description="Noise seeds; each gives one run per pair.")


class StudyDecl(_Strict):
    schema_: Literal[1] = Field(alias="schema", description="Study file schema version.")
    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$",
                      description="Results go to DIR/<name>/.")
    description: str = ""
    seed: int = Field(0, description="Study seed, combined with each run's seed for noise.")
    plant: ComponentDecl
    models: dict[str, ComponentDecl] = Field(default_factory=dict)
    estimators: dict[str, ComponentDecl] = Field(
        default_factory=dict, description="Estimators, named by controllers' EstimatorRef "
                                          "params and designed at each run's operating point.")
    controllers: dict[str, ControllerDecl] = Field(min_length=1)
    scenarios: dict[str, ScenarioDecl] = Field(min_length=1)
    metrics: dict[str, dict[str, Any]] | None = Field(
        None, description="Metric -> its params (default: every registered metric).")
    index: dict[str, float] = Field(default_factory=lambda: dict(DEFAULT_INDEX_WEIGHTS),
                                    description="Weights of the overall relative index J.")
    run: RunDecl = Field(default_factory=RunDecl)


@dataclass(frozen=True)
class RunSpec:
    run_id: str
    controller: str
    scenario: str
    seed: int


@dataclass(frozen=True)
class Study:
    """A validated study: declaration, validated params per component, and the run matrix."""

    path: Path
    decl: StudyDecl
    params: dict[str, BaseModel | None]  # "plant", "models.X", "estimators.X", "controllers.X",
    # "metrics.X"
    model_refs: dict[str, list[str]]  # component key -> model names it references
    runs: tuple[RunSpec, ...]
    estimator_refs: dict[str, list[str]] = dataclass_field(default_factory=dict)
    # "controllers.X" -> estimator names it references

    @property
    def study_dir(self) -> Path:
        return self.path.parent

    @property
    def baseline(self) -> str | None:
        return next((n for n, c in self.decl.controllers.items() if c.baseline), None)

    def model_order(self) -> list[str]:
        """Model names so that each comes after the models it references."""
        order: list[str] = []

        def visit(name: str) -> None:
            if name not in order:
                for ref in self.model_refs.get(f"models.{name}", []):
                    visit(ref)
                order.append(name)
        for name in self.decl.models:
            visit(name)
        return order

    def metric_names(self) -> list[str]:
        return [key.split(".", 1)[1] for key in self.params if key.startswith("metrics.")]

    def resolved(self) -> dict[str, Any]:
        """The declaration with defaults filled in and params as the plugins validated them."""
        data = self.decl.model_dump(by_alias=True, exclude_none=True, mode="json")
        for key, params in self.params.items():
            if key.startswith("metrics."):
                continue
            if params is not None:
                target = data
                for part in key.split("."):
                    target = target[part]
                target["params"] = params.model_dump(mode="json", exclude_none=True)
        data["metrics"] = {key.split(".", 1)[1]: p.model_dump(mode="json", exclude_none=True)
                           for key, p in self.params.items()
                           if key.startswith("metrics.") and p is not None}
        return data


def _pydantic_errors(exc: ValidationError, prefix: str = "") -> list[tuple[str, str]]:
    errors = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"])
        path = ".".join(p for p in (prefix, loc) if p)
        if err["type"] == "extra_forbidden":
            message = "unknown key"
        elif err["type"] == "missing":
            message = "required key is missing"
        else:
            message = err["msg"]
            if "input" in err and err["type"] not in ("value_error", "assertion_error"):
                message += f" (got {err['input']!r})"
        errors.append((path, message.removeprefix("Value error, ")))
    return errors


def _model_ref_fields(params_model: type[BaseModel], marker: Any = MODEL_REF) -> list[str]:
    """Fields of ``params_model`` typed with ``marker`` (ModelRef, EstimatorRef)."""
    def marked(annotation: Any) -> bool:
        if annotation is marker:
            return True
        return any(marked(arg) for arg in typing.get_args(annotation)) or any(
            marked(m) for m in getattr(annotation, "__metadata__", ()))
    return [name for name, info in params_model.model_fields.items()
            if marker in info.metadata or marked(info.annotation)]


def _ref_values(validated: BaseModel, field: str) -> list[str]:
    value = getattr(validated, field)
    return [value] if isinstance(value, str) else list(value or [])


def _validate_params(registry: Registry, kind: str, decl_plugin: str, params: dict[str, Any],
                     key: str, study_dir: Path, errors: list[tuple[str, str]]):
    try:
        component = registry.get(kind, decl_plugin)
    except UnknownComponent as exc:
        errors.append((f"{key}.plugin", str(exc)))
        return None, None
    if component.params is None:
        if params:
            errors.append((f"{key}.params", f"{kind} {decl_plugin!r} takes no params"))
        return component, None
    try:
        return component, component.params.model_validate(
            params, context={"study_dir": study_dir})
    except ValidationError as exc:
        errors.extend(_pydantic_errors(exc, f"{key}.params"))
        return component, None


def _validate_signal(registry: Registry, decl: dict[str, Any], key: str, study_dir: Path,
                     errors: list[tuple[str, str]]) -> None:
    if "kind" not in decl:
        kinds = ", ".join(sorted(registry.components["signal"]))
        errors.append((f"{key}.kind", f"required key is missing (one of: {kinds})"))
        return
    params = {k: v for k, v in decl.items() if k != "kind"}
    _validate_params(registry, "signal", decl["kind"], params, key, study_dir, errors)


def parse_toml(path: Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as handle:
            return tomllib.load(handle)
    except FileNotFoundError:
        raise StudyError(path, [("", "file not found")]) from None
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(path, [("", f"TOML syntax error: {exc}")]) from None


def load_study(path: Path | str, registry: Registry, *, check_plant: bool = True) -> Study:
    """Read and validate a study file; raises StudyError listing every problem found.

    check_plant: build the plant to check signal names against its signals.
    """
    path = Path(path)
    return validate_study(parse_toml(path), path, registry, check_plant=check_plant)


def validate_study(data: dict[str, Any], path: Path, registry: Registry, *,
                   check_plant: bool = True) -> Study:
    """Validate a parsed study (``path`` locates relative files and names the file in errors)."""
    try:
        decl = StudyDecl.model_validate(data)
    except ValidationError as exc:
        raise StudyError(path, _pydantic_errors(exc)) from None
    errors: list[tuple[str, str]] = []
    study_dir = path.resolve().parent
    params: dict[str, BaseModel | None] = {}
    refs: dict[str, list[str]] = {}

    plant_component, params["plant"] = _validate_params(
        registry, "plant", decl.plant.plugin, decl.plant.params, "plant", study_dir, errors)
    estimator_refs: dict[str, list[str]] = {}
    for section, kind in (("models", "model_builder"), ("estimators", "estimator"),
                          ("controllers", "controller")):
        for name, comp in getattr(decl, section).items():
            key = f"{section}.{name}"
            component, validated = _validate_params(registry, kind, comp.plugin, comp.params,
                                                    key, study_dir, errors)
            params[key] = validated
            if validated is None:
                continue
            refs[key] = []
            for field in _model_ref_fields(type(validated)):
                value = getattr(validated, field)
                for ref in ([value] if isinstance(value, str) else (value or [])):
                    if ref not in decl.models:
                        declared = ", ".join(decl.models) or "none"
                        errors.append((f"{key}.params.{field}",
                                       f"names model {ref!r}, which is not declared "
                                       f"(declared models: {declared})"))
                    elif key == f"models.{ref}":
                        errors.append((f"{key}.params.{field}", "a model cannot use itself"))
                    else:
                        refs[key].append(ref)
            if section != "controllers":
                continue
            estimator_refs[key] = []
            for field in _model_ref_fields(type(validated), ESTIMATOR_REF):
                for ref in _ref_values(validated, field):
                    if ref not in decl.estimators:
                        declared = ", ".join(decl.estimators) or "none"
                        errors.append((f"{key}.params.{field}",
                                       f"names estimator {ref!r}, which is not declared "
                                       f"(declared estimators: {declared})"))
                    else:
                        estimator_refs[key].append(ref)
    _check_cycles(refs, errors)

    baselines = [n for n, c in decl.controllers.items() if c.baseline]
    if len(baselines) > 1:
        errors.append(("controllers", f"only one baseline allowed, got {', '.join(baselines)}"))

    metric_decls = decl.metrics if decl.metrics is not None else {
        name: {} for name in registry.components["metric"]}
    for name, metric_params in metric_decls.items():
        _, params[f"metrics.{name}"] = _validate_params(
            registry, "metric", name, metric_params, f"metrics.{name}", study_dir, errors)

    for scenario_name, scenario in decl.scenarios.items():
        for group in ("references", "disturbances", "inputs"):
            for signal_name, signal in getattr(scenario, group).items():
                _validate_signal(registry, signal,
                                 f"scenarios.{scenario_name}.{group}.{signal_name}",
                                 study_dir, errors)

    for section, chosen in (("controllers", decl.run.controllers),
                            ("scenarios", decl.run.scenarios)):
        declared = getattr(decl, section)
        for i, name in enumerate(chosen or []):
            if name not in declared:
                errors.append((f"run.{section}.{i}", f"{name!r} is not declared in "
                               f"[{section}] (declared: {', '.join(declared)})"))
    if len(set(decl.run.seeds)) != len(decl.run.seeds):
        errors.append(("run.seeds", "seeds must be unique"))

    if check_plant and plant_component is not None and params["plant"] is not None \
            and not errors:
        _check_signal_names(decl, plant_component, params["plant"], errors)
    if errors:
        raise StudyError(path, errors)

    runs = tuple(RunSpec(f"{c}--{s}--seed{seed}", c, s, seed)
                 for s in (decl.run.scenarios or list(decl.scenarios))
                 for c in (decl.run.controllers or list(decl.controllers))
                 for seed in decl.run.seeds)
    return Study(path, decl, params, refs, runs, estimator_refs)


def _check_cycles(refs: dict[str, list[str]], errors: list[tuple[str, str]]) -> None:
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


def _check_signal_names(decl: StudyDecl, component, plant_params, errors) -> None:
    try:
        signals = component.factory(plant_params).signals
    except Exception as exc:
        errors.append(("plant.params", f"the plant could not be built: {exc}"))
        return
    outputs, inputs = signals.names("outputs"), signals.names("inputs")
    for scenario_name, scenario in decl.scenarios.items():
        for group, allowed, what in (("references", outputs, "output"),
                                     ("disturbances", signals.names("disturbances"),
                                      "disturbance"),
                                     ("inputs", inputs, "input"),
                                     ("noise", outputs, "output"),
                                     ("initial", outputs + inputs, "output or input")):
            for name in (getattr(scenario, group) or {}):
                if name not in allowed:
                    errors.append((f"scenarios.{scenario_name}.{group}.{name}",
                                   f"the plant has no {what} {name!r} "
                                   f"(it has: {', '.join(allowed)})"))


def study_schema() -> dict[str, Any]:
    """JSON schema of the study file (component params are plugin-defined objects)."""
    return StudyDecl.model_json_schema(by_alias=True)
