"""Study files: TOML -> validated ``Study`` with its run matrix.

Validation has three layers, all reported together as ``FILE: key.path: message`` lines:
the study schema (unknown keys are errors), each component's ``params`` validated by its plugin's
own params model, and the cross-references (models named by ``ModelRef`` fields, the run matrix,
signal names against the plant's signals). The rules of ``acstudy.params`` hold throughout: names
that become file names or keys are ``Name``s, numbers are finite, files stay inside the study's
folder.
"""

from __future__ import annotations

import difflib
import tomllib
import types
import typing
from dataclasses import dataclass, field as dataclass_field
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (BaseModel, ConfigDict, Field, ValidationError, field_validator,
                      model_validator)

from acstudy.measurements import MeasurementError, Measurements
from acstudy.metrics import DEFAULT_INDEX_WEIGHTS
from acstudy.params import (ESTIMATOR_REF, MODEL_REF, NAME_MAX_LENGTH, NAME_PATTERN, Name,
                            non_finite_errors, shorten)
from acstudy.plugins import Registry, UnknownComponent
from acstudy.variants import (NOMINAL, UNCERTAINTY, UncertaintyDecl, VariantDecl,
                              check_variant_names, check_variants, sample_names)


#: most samples (duration / sample_time + 1) one run may have
MAX_SAMPLES = 1_000_000
#: seeds are in [0, SEED_LIMIT): each is one 32-bit word of the noise generator's seed
SEED_LIMIT = 2**32
#: largest study file read, bytes, and deepest nesting of tables and arrays accepted
MAX_STUDY_BYTES = 8 * 2**20
MAX_DEPTH = 32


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


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", populate_by_name=True, allow_inf_nan=False)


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
    noise: dict[Name, NoiseDecl] = Field(default_factory=dict,
                                        description="Output -> measurement noise.")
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
    schema_: Literal[1] = Field(alias="schema", description="Study file schema version.")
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
        description="Weights (>= 0, not all 0) of the overall relative index J.")
    variants: dict[Name, VariantDecl] = Field(
        default_factory=dict, description="Declared plant variants (acstudy.variants).")
    uncertainty: UncertaintyDecl | None = Field(
        None, description="Sampled plant variants mc000 ... (acstudy.variants).")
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


def _pydantic_errors(exc: ValidationError, prefix: str = "",
                     model: type[BaseModel] | None = None) -> list[tuple[str, str]]:
    """(key path, message) per error; ``model`` (the validated class) names the keys an unknown
    key could have meant."""
    errors = []
    for err in exc.errors():
        loc = list(err["loc"])
        if loc and loc[-1] == "[key]":  # a table key (a name) failed: report it on its table
            loc = loc[:-2]
        path = ".".join(p for p in (prefix, ".".join(str(p) for p in loc)) if p)
        if err["type"] == "extra_forbidden":
            message = "unknown key" + _suggestion(str(loc[-1]), _keys_at(model, loc[:-1]))
        elif err["type"] == "missing":
            message = "required key is missing"
        else:
            message = err["msg"]
            if "input" in err and err["type"] not in ("value_error", "assertion_error"):
                message += f" (got {shorten(err['input'])})"
        errors.append((path, message.removeprefix("Value error, ")))
    return errors


def _suggestion(word: str, known: list[str]) -> str:
    """" (did you mean 'x'?)" for a close match in ``known``, else the list when it is short."""
    match = difflib.get_close_matches(word, known, n=1, cutoff=0.6)
    if match:
        return f" (did you mean {match[0]!r}?)"
    if 0 < len(known) <= 12:
        return f" (expected one of: {', '.join(known)})"
    return ""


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
                                               else _hint(decl_plugin, known))))
        return None, None
    if component.params is None:
        if params:
            errors.append((params_key, f"{kind} {decl_plugin!r} takes no params"))
        return component, None
    try:
        validated = component.params.model_validate(params, context={"study_dir": study_dir})
    except ValidationError as exc:
        errors.extend(_pydantic_errors(exc, params_key, component.params))
        return component, None
    except Exception as exc:  # a plugin validator that raised something else than ValueError
        errors.append((params_key, f"invalid: {type(exc).__name__}: {exc}"))
        return component, None
    non_finite = non_finite_errors(validated, params_key)
    errors.extend(non_finite)
    return component, None if non_finite else validated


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


def parse_toml(path: Path | str) -> dict[str, Any]:
    """The parsed study file; StudyError when it cannot be read or is not TOML."""
    path = Path(path)

    def refuse(message: str) -> StudyError:
        return StudyError(path, [("", message)])
    try:
        if path.is_dir():
            raise refuse("is a directory, not a study file")
        if not path.exists():
            raise refuse("file not found")
        if not path.is_file():
            raise refuse("is not a regular file")
        with open(path, "rb") as handle:
            raw = handle.read(MAX_STUDY_BYTES + 1)
    except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the path
        raise refuse(f"cannot be read: {getattr(exc, 'strerror', None) or exc}") from None
    if len(raw) > MAX_STUDY_BYTES:
        raise refuse(f"larger than {MAX_STUDY_BYTES // 2**20} MiB: not a study file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise refuse(f"not UTF-8 text (byte {raw[exc.start]:#04x} at offset {exc.start})") \
            from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise refuse(f"TOML syntax error: {exc}") from None
    except RecursionError:
        raise refuse(f"tables or arrays nested more than {MAX_DEPTH} deep") from None
    except ValueError as exc:  # e.g. an integer with more digits than Python converts
        raise refuse(f"TOML value error: {exc}") from None
    return data


def _too_deep(data: Any) -> bool:
    stack = [(data, 0)]
    while stack:
        value, depth = stack.pop()
        if depth > MAX_DEPTH:
            return True
        if isinstance(value, dict):
            stack.extend((v, depth + 1) for v in value.values())
        elif isinstance(value, list):
            stack.extend((v, depth + 1) for v in value)
    return False


def load_study(path: Path | str, registry: Registry, *, check_plant: bool = True) -> Study:
    """Read and validate a study file; raises StudyError listing every problem found.

    check_plant: build the plant to check signal names against its signals.
    """
    path = Path(path)
    return validate_study(parse_toml(path), path, registry, check_plant=check_plant)


def validate_study(data: dict[str, Any], path: Path, registry: Registry, *,
                   check_plant: bool = True) -> Study:
    """Validate a parsed study (``path`` locates relative files and names the file in errors)."""
    if _too_deep(data):
        raise StudyError(path, [("", f"tables or arrays nested more than {MAX_DEPTH} deep")])
    try:
        decl = StudyDecl.model_validate(data)
    except ValidationError as exc:
        raise StudyError(path, _pydantic_errors(exc, model=StudyDecl)) from None
    errors: list[tuple[str, str]] = []
    _check_case_collisions(decl, errors)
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
                                       f"(declared models: {declared})"
                                       + _hint(ref, decl.models)))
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
                                       f"(declared estimators: {declared})"
                                       + _hint(ref, decl.estimators)))
                    else:
                        estimator_refs[key].append(ref)
    _check_cycles(refs, errors)

    baselines = [n for n, c in decl.controllers.items() if c.baseline]
    if len(baselines) > 1:
        errors.append(("controllers", f"only one baseline allowed, got {', '.join(baselines)}"))

    metric_decls = decl.metrics if decl.metrics is not None else {
        name: {} for name in registry.components["metric"]}
    for name, metric_params in metric_decls.items():
        key = f"metrics.{name}"
        _, params[key] = _validate_params(registry, "metric", name, metric_params, key,
                                          study_dir, errors, plugin_key=key, params_key=key)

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
                errors.append((f"run.{section}.{i}", f"{shorten(name)} is not declared in "
                               f"[{section}] (declared: {', '.join(declared)})"
                               + _hint(name, declared)))
            elif name in chosen[:i]:
                errors.append((f"run.{section}.{i}", f"{name!r} is listed twice"))
    if len(set(decl.run.seeds)) != len(decl.run.seeds):
        errors.append(("run.seeds", "seeds must be unique"))
    check_variant_names(decl.variants, decl.uncertainty, decl.run.variants, errors)

    if check_plant and plant_component is not None and params["plant"] is not None \
            and not errors:
        _check_signal_names(decl, plant_component, params["plant"], errors)
    if errors:
        raise StudyError(path, errors)

    variants: list[str] = []
    for name in decl.run.variants or [NOMINAL, *decl.variants] + (
            [UNCERTAINTY] if decl.uncertainty else []):
        variants += sample_names(decl.uncertainty.samples) if name == UNCERTAINTY else [name]
    runs = tuple(RunSpec(run_id(c, s, v, seed), c, s, seed, v)
                 for s in (decl.run.scenarios or list(decl.scenarios))
                 for c in (decl.run.controllers or list(decl.controllers))
                 for v in variants
                 for seed in decl.run.seeds)
    return Study(path, decl, params, refs, runs, estimator_refs)


def _hint(word: str, known: Any) -> str:
    """" (did you mean 'x'?)" when ``known`` has a close match, else ""."""
    match = difflib.get_close_matches(word, list(known), n=1, cutoff=0.6)
    return f" (did you mean {match[0]!r}?)" if match else ""


def _check_case_collisions(decl: StudyDecl, errors: list[tuple[str, str]]) -> None:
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
        signals = component.plant_signals(plant_params)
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
                                     ("measured", outputs, "output"),
                                     ("initial", outputs + inputs, "output or input")):
            for name in (getattr(scenario, group) or {}):
                if name not in allowed:
                    errors.append((f"scenarios.{scenario_name}.{group}.{name}",
                                   f"the plant has no {what} {name!r} "
                                   f"(it has: {', '.join(allowed)})" + _hint(name, allowed)))
        try:
            Measurements(signals, None if scenario.measured is None else
                         [name for name in scenario.measured if name in outputs],
                         {name: n.std for name, n in scenario.noise.items() if name in outputs})
        except MeasurementError as exc:
            errors.append((f"scenarios.{scenario_name}.noise", str(exc)))
    check_variants(decl.variants, decl.uncertainty, signals, errors)


def study_schema() -> dict[str, Any]:
    """JSON schema of the study file (component params are plugin-defined objects)."""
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
