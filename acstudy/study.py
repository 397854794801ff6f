"""Study files: TOML -> validated ``Study`` with its run matrix.

Validation has three layers, all reported together as ``FILE: key.path: message`` lines:
the study schema (strict types, unknown keys are errors), each component's ``params``
validated by its plugin's own params model (and refused where only lax conversion accepted a
value: a string or a bool for a number, see ``acstudy.errors.coercion_errors``), and the
cross-references (``acstudy.studyrefs``: models, estimators and plant signals named by params,
the run matrix, signal names against the plant's signals). The rules of ``acstudy.params`` hold
throughout: names that become file names or keys are ``Name``s, numbers are finite, files stay
inside the study's folder. Reading the file: ``acstudy.studyfile``; error formatting:
``acstudy.errors``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field as dataclass_field
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (BaseModel, ConfigDict, Field, ValidationError, field_validator,
                      model_validator)

from acstudy.clutch import StartupDecl
from acstudy.errors import InputError, StudyError, coercion_errors, hint, pydantic_errors
from acstudy.limits import LimitDecl, build_signal, limit_errors
from acstudy.metrics import DEFAULT_INDEX_WEIGHTS, index_errors
from acstudy.params import Name, non_finite_errors, shorten
from acstudy.plugins import Component, Registry, UnknownComponent
from acstudy.studyfile import MAX_DEPTH, parse_toml, schema_change, too_deep
from acstudy.studyrefs import (Found, check_case_collisions, check_cycles, check_references,
                               check_signal_names, references)
from acstudy.criteria import RobustnessDecl
from acstudy.run_on import RunOnDecl, run_on_errors, runs_here
from acstudy.sweeps import expand_sweeps
from acstudy.tuning import TuneDecl, include_params_files, tune_errors
from acstudy.variants import (NOMINAL, UNCERTAINTY, UncertaintyDecl, VariantDecl,
                              check_variant_names, merged_params, sample_names)

__all__ = ["InputError", "RunSpec", "Study", "StudyDecl", "StudyError", "load_study",
           "parse_toml", "validate_study"]

#: most samples (duration / sample_time + 1) one run may have
MAX_SAMPLES = 1_000_000
#: seeds are in [0, SEED_LIMIT): each is one 32-bit word of the noise generator's seed
SEED_LIMIT = 2**32


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", populate_by_name=True, allow_inf_nan=False,
                              strict=True)


Seed = Annotated[int, Field(ge=0, lt=SEED_LIMIT)]


class ComponentDecl(_Strict):
    plugin: str = Field(description="Registered component name (see `acstudy plugins`).")
    params: dict[str, Any] = Field(default_factory=dict,
                                   description="Validated by the plugin's own params model.")
    description: str = ""


class ControllerDecl(ComponentDecl):
    baseline: bool = Field(False, description="Relative indices are taken against this one.")
    design_on: Literal["nominal", "variant"] = Field(
        "nominal", description="Design on the nominal plant and scenario (a controller does "
                               "not know the true plant), or on each run's variant.")
    params_file: str | None = Field(
        None, description="A params file (acstudy tune writes them) relative to the study "
                          "file, inside its folder: its dotted paths and values are set over "
                          "params.")
    sweep: dict[str, list[Any]] | None = Field(
        None, description="Dotted path into params -> values (lists of one length, zipped): "
                          "one controller NAME-sK per point k (acstudy.sweeps).")
    run_on: RunOnDecl | None = Field(
        None, description="Only these of the study's scenarios and seeds (acstudy.run_on); "
                          "the controller is then not ranked across scenarios.")


class NoiseDecl(_Strict):
    std: float = Field(ge=0, description="Standard deviation of white Gaussian measurement "
                                         "noise, in the output's unit.")


SignalDecl = Annotated[dict[str, Any], Field(
    description='A signal: { kind = "<signal plugin>", <its params> }.')]


class ScenarioDecl(_Strict):
    description: str = ""
    duration: float = Field(gt=0, description="Simulated time, s.")
    sample_time: float = Field(gt=0, description=f"Controller sample time, s (at most "
                                                 f"{MAX_SAMPLES} samples per run).")
    references: dict[Name, SignalDecl] = Field(
        default_factory=dict, description="Tracked output -> reference signal.")
    disturbances: dict[Name, SignalDecl] = Field(
        default_factory=dict, description="Disturbance -> signal (others stay nominal).")
    inputs: dict[Name, SignalDecl] = Field(
        default_factory=dict, description="Inputs forced by the scenario, overriding the "
                                          "controller (e.g. engine-driven compressor speed).")
    limits: dict[Name, LimitDecl] = Field(
        default_factory=dict, description="Input -> time-varying bounds narrowing its static "
                                          "range (e.g. compressor speed below the engine's; "
                                          "acstudy.limits).")
    noise: dict[Name, NoiseDecl] = Field(default_factory=dict,
                                        description="Output -> measurement noise.")
    clutch: SignalDecl | None = Field(
        None, description="The plant clutch's schedule: engaged where >= 0.5, released below "
                          "(a plant declaring a clutch only; docs/protocols.md).")
    startup: StartupDecl | None = Field(None, description="Start-up strategy of a plant with "
                                        "a clutch (docs/protocols.md, acstudy.clutch).")
    initial: dict[Name, float] | None = Field(
        None, description="Trim targets of the initial point (default: references and forced "
                          "inputs at t = 0).")
    wall_time_limit: float | None = Field(None, gt=0, description="Per-run wall-time limit, s.")
    measured: list[str] | None = Field(
        None, description="Outputs sensed in this scenario (default: the plant's sensors); "
                          "controllers and estimators receive only these and what the plant "
                          "derives from them.")

    @model_validator(mode="after")
    def _sample_time(self):
        if self.sample_time > self.duration:
            raise ValueError(f"sample_time ({self.sample_time} s) exceeds duration "
                             f"({self.duration} s)")
        samples = self.duration / self.sample_time + 1
        if samples > MAX_SAMPLES:
            raise ValueError(f"duration / sample_time gives {samples:.3g} samples per run, more "
                             f"than the {MAX_SAMPLES} allowed")
        return self


class RunDecl(_Strict):
    controllers: list[str] | None = Field(None, min_length=1,
                                          description="Default: every controller.")
    scenarios: list[str] | None = Field(None, min_length=1,
                                        description="Default: every scenario.")
    seeds: list[Seed] = Field(default_factory=lambda: [0], min_length=1,
                              description="Noise seeds in [0, 2**32); each gives one run per "
                                          "pair.")
    variants: list[str] | None = Field(
        None, min_length=1, description=f"Variants to run: {NOMINAL!r}, declared names, "
                                        f"{UNCERTAINTY!r} for every sample (default: all).")


class StudyDecl(_Strict):
    schema_: Literal[1, 2] = Field(alias="schema", description="Study file schema version: 2 "
                                   "(1 is still read, with a warning naming what changed).")
    name: Name = Field(description="Results go to DIR/<name>/.")
    description: str = ""
    seed: Seed = Field(0, description="Study seed in [0, 2**32), combined with each run's seed "
                                      "for noise.")
    plant: ComponentDecl
    models: dict[Name, ComponentDecl] = Field(default_factory=dict)
    estimators: dict[Name, ComponentDecl] = Field(
        default_factory=dict, description="Estimators, named by controllers' EstimatorRef "
                                          "params and designed at each run's operating point.")
    controllers: dict[Name, ControllerDecl] = Field(min_length=1)
    scenarios: dict[Name, ScenarioDecl] = Field(min_length=1)
    metrics: dict[str, dict[str, Any]] | None = Field(
        None, description="Metric -> its params (default: every registered metric).")
    index: dict[str, Annotated[float, Field(ge=0)]] = Field(
        default_factory=lambda: dict(DEFAULT_INDEX_WEIGHTS),
        description="Metric -> weight (>= 0, not all 0) in the overall relative "
                    "index J; compressor_work puts energy in J (docs/metrics.md).")
    variants: dict[Name, VariantDecl] = Field(
        default_factory=dict, description="Declared plant variants (acstudy.variants).")
    uncertainty: UncertaintyDecl | None = Field(
        None, description="Sampled plant variants mc000 ... (acstudy.variants).")
    robustness: RobustnessDecl = Field(
        default_factory=RobustnessDecl, description="What counts as a failed run in the "
                                                    "report's robustness section.")
    tune: TuneDecl | None = Field(None, description="Free parameters, training scenarios, "
                                  "constraints and budget of `acstudy tune` (acstudy.tuning).")
    run: RunDecl = Field(default_factory=RunDecl)

    @field_validator("index")
    @classmethod
    def _some_weight(cls, index: dict[str, float]) -> dict[str, float]:
        if index and not any(index.values()):
            raise ValueError("at least one weight must be positive")
        return index


@dataclass(frozen=True)
class RunSpec:
    run_id: str
    controller: str
    scenario: str
    seed: int
    variant: str = NOMINAL


def run_id(controller: str, scenario: str, variant: str, seed: int) -> str:
    """``CONTROLLER--SCENARIO--seedN``, with ``--VARIANT`` before the seed unless nominal."""
    parts = [controller, scenario] + ([] if variant == NOMINAL else [variant])
    return "--".join(parts + [f"seed{seed}"])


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
    sweeps: dict[str, dict[str, Any]] = dataclass_field(default_factory=dict)
    # swept controller -> {"paths": [...], "points": {point: {path: value}}} (acstudy.sweeps)
    variant_params: dict[str, BaseModel] = dataclass_field(default_factory=dict)
    # variant -> its plant's params (the study's with its plant_params), for those declaring any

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
        if self.sweeps:
            data["sweeps"] = self.sweeps
        return data


def _validate_params(registry: Registry, kind: str, decl_plugin: str, params: dict[str, Any],
                     key: str, study_dir: Path, errors: list[tuple[str, str]], *,
                     plugin_key: str | None = None, params_key: str | None = None):
    """Find the component and validate its params; errors are reported at ``plugin_key``
    (default ``KEY.plugin``) and under ``params_key`` (default ``KEY.params``)."""
    plugin_key = plugin_key or f"{key}.plugin"
    params_key = params_key or f"{key}.params"
    try:
        component = registry.get(kind, decl_plugin)
    except UnknownComponent as exc:
        known = registry.components[kind]
        errors.append((plugin_key, str(exc) + ("" if decl_plugin in known
                                               else hint(decl_plugin, known))))
        return None, None
    if component.params is None:
        if params:
            errors.append((params_key, f"{kind} {decl_plugin!r} takes no params"))
        return component, None
    context = {"study_dir": study_dir}
    try:
        validated = component.params.model_validate(params, context=context)
    except ValidationError as exc:
        errors.extend(pydantic_errors(exc, params_key, component.params, params))
        return component, None
    except Exception as exc:  # a plugin validator that raised something else than ValueError
        errors.append((params_key, f"invalid: {type(exc).__name__}: {exc}"))
        return component, None
    refused = coercion_errors(component.params, params, params_key, context) + \
        non_finite_errors(validated, params_key)
    errors.extend(refused)
    return component, None if refused else validated


def _validate_signal(registry: Registry, decl: dict[str, Any], key: str, study_dir: Path,
                     errors: list[tuple[str, str]]) -> None:
    if "kind" not in decl:
        kinds = ", ".join(sorted(registry.components["signal"]))
        errors.append((f"{key}.kind", f"required key is missing (one of: {kinds})"))
        return
    if not isinstance(decl["kind"], str):
        errors.append((f"{key}.kind", f"must be a signal kind name (got {shorten(decl['kind'])})"))
        return
    params = {k: v for k, v in decl.items() if k != "kind"}
    _validate_params(registry, "signal", decl["kind"], params, key, study_dir, errors,
                     plugin_key=f"{key}.kind", params_key=key)


def load_study(path: Path | str, registry: Registry, *, check_plant: bool = True) -> Study:
    """Read and validate a study file; raises StudyError listing every problem found.

    check_plant: build the plant to check signal names against its signals.
    """
    path = Path(path)
    return validate_study(parse_toml(path), path, registry, check_plant=check_plant)


def validate_study(data: dict[str, Any], path: Path, registry: Registry, *,
                   check_plant: bool = True) -> Study:
    """Validate a parsed study (``path`` locates relative files and names the file in errors)."""
    if too_deep(data):
        raise StudyError(path, [("", f"tables or arrays nested more than {MAX_DEPTH} deep")])
    version = data.get("schema")
    change = schema_change(version) if type(version) is int else None
    old_schema = [("schema", change)] if change else []  # told with any error
    try:
        decl = StudyDecl.model_validate(data)
    except ValidationError as exc:
        raise StudyError(path, pydantic_errors(exc, model=StudyDecl, data=data)
                         + old_schema) from None
    errors: list[tuple[str, str]] = []
    check_case_collisions(decl, errors)
    study_dir = path.resolve().parent
    include_params_files(decl, study_dir, errors)
    errors.extend(run_on_errors(decl))

    def candidate_errors(name: str, candidate: dict[str, Any]) -> list[tuple[str, str]]:
        refused: list[tuple[str, str]] = []
        _validate_params(registry, "controller", decl.controllers[name].plugin, candidate,
                         f"controllers.{name}", study_dir, refused)
        return refused
    decl, sweeps = expand_sweeps(decl, candidate_errors, errors)
    params: dict[str, BaseModel | None] = {}
    found: dict[str, list[Found]] = {}  # component key -> the references in its params
    builders: dict[str, Component | None] = {}  # model name -> its builder

    plant_component, params["plant"] = _validate_params(
        registry, "plant", decl.plant.plugin, decl.plant.params, "plant", study_dir, errors)
    variant_params: dict[str, BaseModel] = {}
    for name, variant in decl.variants.items():
        if variant.plant_params and params["plant"] is not None:
            _, validated = _validate_params(
                registry, "plant", decl.plant.plugin,
                merged_params(decl.plant.params, variant.plant_params), f"variants.{name}",
                study_dir, errors, params_key=f"variants.{name}.plant_params")
            if validated is not None:
                variant_params[name] = validated
    for section, kind in (("models", "model_builder"), ("estimators", "estimator"),
                          ("controllers", "controller")):
        for name, comp in getattr(decl, section).items():
            key = f"{section}.{name}"
            component, validated = _validate_params(registry, kind, comp.plugin, comp.params,
                                                    key, study_dir, errors)
            params[key] = validated
            if section == "models":
                builders[name] = component
            if validated is not None:
                found[key] = references(validated, f"{key}.params")
    refs, estimator_refs = check_references(decl, found, builders, errors)
    errors.extend(tune_errors(decl, candidate_errors))
    check_cycles(refs, errors)

    baselines = [n for n, c in decl.controllers.items() if c.baseline]
    if len(baselines) > 1:
        errors.append(("controllers", f"only one baseline allowed, got {', '.join(baselines)}"))

    metric_decls = decl.metrics if decl.metrics is not None else {
        name: {} for name in registry.components["metric"]}
    for name, metric_params in metric_decls.items():
        key = f"metrics.{name}"
        _, params[key] = _validate_params(registry, "metric", name, metric_params, key,
                                          study_dir, errors, plugin_key=key, params_key=key)
        if params[key] is not None:  # signals named by metric params, checked with the rest
            found[key] = references(params[key], key)
    errors.extend(index_errors(decl.index, metric_decls))

    for scenario_name, scenario in decl.scenarios.items():
        for group in ("references", "disturbances", "inputs"):
            for signal_name, signal in getattr(scenario, group).items():
                _validate_signal(registry, signal,
                                 f"scenarios.{scenario_name}.{group}.{signal_name}",
                                 study_dir, errors)
        if scenario.clutch is not None:
            _validate_signal(registry, scenario.clutch, f"scenarios.{scenario_name}.clutch",
                             study_dir, errors)
        for input_name, limit in scenario.limits.items():
            for side, signal in limit.signals().items():
                _validate_signal(registry, signal,
                                 f"scenarios.{scenario_name}.limits.{input_name}.{side}",
                                 study_dir, errors)

    for section, chosen in (("controllers", decl.run.controllers),
                            ("scenarios", decl.run.scenarios)):
        declared = getattr(decl, section)
        for i, name in enumerate(chosen or []):
            if name not in declared:
                errors.append((f"run.{section}.{i}", f"{shorten(name)} is not declared in "
                               f"[{section}] (declared: {', '.join(declared)})"
                               + hint(name, declared)))
            elif name in chosen[:i]:
                errors.append((f"run.{section}.{i}", f"{name!r} is listed twice"))
    if len(set(decl.run.seeds)) != len(decl.run.seeds):
        errors.append(("run.seeds", "seeds must be unique"))
    check_variant_names(decl.variants, decl.uncertainty, decl.run.variants, errors)

    if check_plant and plant_component is not None and params["plant"] is not None \
            and not errors:
        check_signal_names(decl, plant_component, params["plant"],
                           [ref for refs_of in found.values() for ref in refs_of], errors)
        if not errors:
            signals = plant_component.plant_signals(params["plant"])
            for scenario_name, scenario in decl.scenarios.items():
                errors.extend(limit_errors(f"scenarios.{scenario_name}", scenario, signals,
                                           lambda d: build_signal(registry, d, study_dir)))
    if errors:
        raise StudyError(path, errors + old_schema)
    if change:
        warnings.warn(f"{path}: schema {decl.schema_} is read for one more release; {change}",
                      FutureWarning, stacklevel=2)

    variants: list[str] = []
    for name in decl.run.variants or [NOMINAL, *decl.variants] + (
            [UNCERTAINTY] if decl.uncertainty else []):
        variants += sample_names(decl.uncertainty.samples) if name == UNCERTAINTY else [name]
    runs = tuple(RunSpec(run_id(c, s, v, seed), c, s, seed, v)
                 for s in (decl.run.scenarios or list(decl.scenarios))
                 for c in (decl.run.controllers or list(decl.controllers))
                 for v in variants
                 for seed in decl.run.seeds
                 if runs_here(decl.controllers[c], s, seed))
    return Study(path, decl, params, refs, runs, estimator_refs, sweeps, variant_params)
