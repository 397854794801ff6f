"""A study declaration made concrete: the plant and its variants, cached design models,
estimators and controllers, and the setup of each run.

Design models and controller and estimator designs are cached in the results directory and in
the design cache every study of the user shares (``acstudy.cache``), under their provenance key
(``acstudy.graph``): a second study declaring the same design loads it.

Controllers and estimators are designed on the nominal plant and scenario (a controller does not
know the true plant) unless the controller declares ``design_on = "variant"``. Every run starts
from its own plant's trim at its scenario's initial targets; the controller and estimators are
reset there (a bumpless start from the inputs that hold the plant).
"""

from __future__ import annotations

import os
import warnings
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from acstudy.cache import SharedEntry, cached_model, design_cache, digest, result_path
from acstudy.graph import StudyGraph
from acstudy.measurements import Measurements
from acstudy.paths import DESIGN_CACHE_ENV, design_cache_dir
from acstudy.plugins import Registry, default_registry
from acstudy.protocols import (BuildContext, ControllerContext, DesignModel, Estimator,
                               EstimatorContext, OperatingPoint, Plant, PlantError)
from acstudy.signals import SignalContext
from acstudy.simulate import RunFailure, RunSetup, initial_point
from acstudy.study import NoiseDecl, RunSpec, ScenarioDecl, Study, validate_study
from acstudy.variants import NOMINAL, Variant, study_variants


def _writable(root: Path | None) -> Path | None:
    """``root``, or None (with a warning) when it cannot be created or written."""
    if root is None:
        return None
    try:
        root.mkdir(parents=True, exist_ok=True)
        if os.access(root, os.W_OK | os.X_OK):
            return root
    except OSError:
        pass
    warnings.warn(f"{root}: the shared design cache cannot be written; designs stay in the "
                  f"results directory (set ${DESIGN_CACHE_ENV} to another folder, or to off)",
                  RuntimeWarning, stacklevel=3)
    return None


class Workspace:
    """Builds what the runs of a study need, each once, on first use. ``shared_cache``: also
    look designs up in (and add them to) the shared design cache, if there is one."""

    def __init__(self, data: dict[str, Any], study_path: Path, out_dir: Path,
                 registry: Registry | None = None, shared_cache: bool = True):
        self.registry = registry or default_registry()
        self.shared_root = _writable(design_cache_dir()) if shared_cache else None
        self.data = data
        with warnings.catch_warnings():  # an old schema was told once, when the study was loaded
            warnings.simplefilter("ignore", FutureWarning)
            self.study: Study = validate_study(data, study_path, self.registry,
                                               check_plant=False)
        self.out_dir = out_dir
        self.resolved = self.study.resolved()
        decl = self.study.decl
        self._plant_component = self.registry.get("plant", decl.plant.plugin)
        signals = None
        if decl.uncertainty is not None:  # sampling needs the nominal values, not a plant
            signals = self._plant_component.plant_signals(self.study.params["plant"])
        self.variants: dict[str, Variant] = {v.name: v for v in study_variants(
            decl.variants, decl.uncertainty, decl.run.variants, signals, decl.seed)}
        self.variants.setdefault(NOMINAL, Variant(NOMINAL, "nominal"))
        self.graph = StudyGraph(self.study, self.registry, self.variants)
        self.model_keys = self.graph.model_keys
        self._plants: dict[str, Plant] = {}
        self._models: dict[str, DesignModel] = {}
        self._points: dict[tuple[str, str], OperatingPoint] = {}

    # -- plants ----------------------------------------------------------------------------
    @cached_property
    def plant(self) -> Plant:
        """The nominal plant, built on first use (a rerun with every run complete builds none)."""
        return self._plant_component.factory(self.study.params["plant"])

    def variant_plant(self, variant: str) -> Plant:
        """The plant of ``variant``: built from its plant params if it declares any (else the
        nominal plant), with its parameter values (``with_parameters``, no new build)."""
        spec = self.variants[variant]
        if not (spec.plant or spec.plant_params):
            return self.plant
        if variant not in self._plants:
            plant = self.plant
            if spec.plant_params:
                plant = self._built_variant(variant)
            if spec.plant:
                vary = getattr(plant, "with_parameters", None)
                if vary is None:
                    raise RunFailure(f"variant {variant!r} sets plant parameters, but plant "
                                     f"{self.study.decl.plant.plugin!r} has no "
                                     f"with_parameters", 0.0)
                try:
                    plant = vary(spec.plant)
                except PlantError as exc:
                    raise RunFailure(f"variant {variant!r}: {exc}", 0.0) from exc
            self._plants[variant] = plant
        return self._plants[variant]

    def _built_variant(self, variant: str) -> Plant:
        """The plant built from ``variant``'s plant params; RunFailure when it cannot be built
        or its signals differ from the nominal plant's."""
        try:
            plant = self._plant_component.factory(self.study.variant_params[variant])
        except PlantError as exc:
            raise RunFailure(f"variant {variant!r}: {exc}", 0.0) from exc
        for group in ("states", "inputs", "outputs", "disturbances"):
            mine, nominal = plant.signals.names(group), self.plant.signals.names(group)
            if mine != nominal:
                raise RunFailure(f"variant {variant!r}: its plant_params change the plant's "
                                 f"{group} ({', '.join(mine)} instead of "
                                 f"{', '.join(nominal)}); a variant must keep the signals", 0.0)
        return plant

    # -- design models -------------------------------------------------------------------
    def model_dir(self, name: str) -> Path:
        return result_path(self.out_dir, "cache", "models", f"{name}-{self.model_keys[name]}")

    def model(self, name: str) -> DesignModel:
        """The built model ``name``, loaded from the cache or built (and cached) now."""
        if name in self._models:
            return self._models[name]
        decl = self.study.decl.models[name]
        builder = self.registry.get("model_builder", decl.plugin).factory(
            self.study.params[f"models.{name}"])
        key = self.model_keys[name]

        def build() -> DesignModel:
            refs = {r: self.model(r) for r in self.study.model_refs.get(f"models.{name}", [])}
            return builder.build(BuildContext(self.plant, refs))
        model = cached_model(builder, self.model_dir(name), key, build,
                             self.shared_entry("models", name, key))
        self._models[name] = model
        return model

    def shared_entry(self, kind: str, name: str, key: str) -> SharedEntry | None:
        """Where the shared design cache keeps design ``key`` of ``kind`` ("models",
        "controllers", "estimators"); None without a shared cache."""
        if self.shared_root is None:
            return None
        return SharedEntry(self.shared_root, kind, key, name, self.study.decl.name)

    def models_needed(self, specs: list[RunSpec]) -> set[str]:
        """The design models the runs ``specs`` use, directly or through other components."""
        keys = [f"controllers.{s.controller}" for s in specs]
        keys += [f"estimators.{e}" for s in specs
                 for e in self.study.estimator_refs.get(f"controllers.{s.controller}", [])]
        needed: set[str] = set()
        while keys:
            for ref in self.study.model_refs.get(keys.pop(), []):
                if ref not in needed:
                    needed.add(ref)
                    keys.append(f"models.{ref}")
        return needed

    def release_models(self, keep: set[str] = frozenset()) -> None:
        """Forget the built models not in ``keep`` (they load again from the cache if used)."""
        built = list(self._models.items())  # acstudy.model_steps' thread may add one meanwhile
        self._models = {name: m for name, m in built if name in keep}

    # -- scenarios under a variant ---------------------------------------------------------
    def scenario(self, name: str, variant: str = NOMINAL) -> ScenarioDecl:
        """Scenario ``name`` as ``variant`` changes it: its constant disturbance levels replace
        the scenario's signals, its noise and initial targets override the scenario's."""
        decl = self.study.decl.scenarios[name]
        v = self.variants[variant]
        if not (v.disturbances or v.noise or v.initial is not None):
            return decl
        disturbances = dict(decl.disturbances)
        disturbances.update({d: {"kind": "constant", "value": value}
                             for d, value in v.disturbances.items()})
        noise = dict(decl.noise)
        noise.update({o: NoiseDecl(std=std) for o, std in v.noise.items()})
        return decl.model_copy(update={"disturbances": disturbances, "noise": noise,
                                       "initial": decl.initial if v.initial is None
                                       else v.initial})

    def initial_point(self, scenario: str, variant: str = NOMINAL) -> OperatingPoint:
        """The run's initial operating point on its plant: trimmed once per study (stored in
        the results directory's cache, so workers trim each variant once between them);
        RunFailure when it cannot be trimmed."""
        if (scenario, variant) not in self._points:
            key = digest(self.graph.key("plant"), self.graph.key("variant", variant),
                         self.graph.key("scenario", scenario))
            path = result_path(self.out_dir, "cache", "points", f"{scenario}-{key}.npz")

            def trim() -> dict[str, np.ndarray]:
                setup = self.setup(RunSpec(f"initial--{scenario}", "", scenario, 0, variant))
                point = initial_point(self.variant_plant(variant), setup)
                return {"state": point.state, "inputs": point.inputs,
                        "disturbances": point.disturbances, "outputs": point.outputs,
                        "mode": np.array("" if point.mode is None else point.mode)}
            arrays = design_cache(path, trim)
            mode = str(arrays["mode"])
            self._points[scenario, variant] = OperatingPoint(
                self.plant.signals, arrays["state"], arrays["inputs"], arrays["disturbances"],
                arrays["outputs"], mode or None)
        return self._points[scenario, variant]

    def measurements(self, scenario: str, variant: str = NOMINAL) -> Measurements:
        """The measurement model of ``scenario`` (sensed outputs, noise, derived ones)."""
        decl = self.scenario(scenario, variant)
        return Measurements(self.plant.signals, decl.measured,
                            {name: n.std for name, n in decl.noise.items()},
                            self.variants[variant].bias)

    def measured(self, scenario: str) -> tuple[str, ...]:
        """The names of the measurement vector controllers and estimators receive."""
        return self.measurements(scenario).names

    # -- controllers and estimators -------------------------------------------------------
    def design_variant(self, controller: str, variant: str) -> str:
        """The variant ``controller`` is designed on for a run on ``variant``."""
        on = self.study.decl.controllers[controller].design_on
        return variant if on == "variant" else NOMINAL

    def estimator(self, name: str, scenario: str, point: OperatingPoint,
                  variant: str = NOMINAL) -> Estimator:
        """Estimator ``name`` designed at ``point`` on ``variant``'s plant (cached on disk)."""
        decl = self.study.decl.estimators[name]
        measurements = self.measurements(scenario, variant)
        noise = measurements.noise_at(point.outputs)
        key = self.graph.design_key("estimator", name, scenario, measurements.names, point,
                                    None if variant == NOMINAL else variant,
                                    sorted(noise.items()))
        path = result_path(self.out_dir, "cache", "estimators", f"{name}-{key}.npz")
        shared = self.shared_entry("estimators", name, key)
        refs = self.study.model_refs.get(f"estimators.{name}", [])
        plant = self.variant_plant(variant)
        context = EstimatorContext(
            plant=plant, signals=plant.signals, measured=measurements.names, noise_std=noise,
            models={r: self.model(r) for r in refs}, point=point,
            sample_time=self.study.decl.scenarios[scenario].sample_time,
            design_cache=lambda build: design_cache(path, build, shared))
        component = self.registry.get("estimator", decl.plugin)
        return component.factory(self.study.params[f"estimators.{name}"], context)

    def estimators(self, controller: str, scenario: str, point: OperatingPoint,
                   variant: str = NOMINAL) -> dict[str, Estimator]:
        """The estimators controller ``controller`` names, designed at ``point``."""
        return {name: self.estimator(name, scenario, point, variant)
                for name in self.study.estimator_refs.get(f"controllers.{controller}", [])}

    def controller_context(self, name: str, scenario: str, point: OperatingPoint | None = None,
                           estimators: dict[str, Estimator] | None = None,
                           variant: str = NOMINAL) -> ControllerContext:
        """What controller ``name``'s factory gets for ``scenario`` on ``variant``'s plant at
        ``point`` (default: the run's initial point); its design cache is keyed by
        (declaration, models, estimators, code, operating point, variant)."""
        point = self.initial_point(scenario, variant) if point is None else point
        if estimators is None:
            estimators = self.estimators(name, scenario, point, variant)
        refs = self.study.model_refs.get(f"controllers.{name}", [])
        scenario_decl = self.study.decl.scenarios[scenario]
        measured = self.measured(scenario)
        key = self.graph.design_key("controller", name, scenario, measured, point,
                                    None if variant == NOMINAL else variant)
        path = result_path(self.out_dir, "cache", "controllers", f"{name}-{key}.npz")
        shared = self.shared_entry("controllers", name, key)
        plant = self.variant_plant(variant)
        return ControllerContext(
            plant=plant, signals=plant.signals, tracked=tuple(scenario_decl.references),
            models={r: self.model(r) for r in refs}, sample_time=scenario_decl.sample_time,
            design_cache=lambda build: design_cache(path, build, shared),
            measured=measured, point=point, estimators=estimators)

    def controller(self, name: str, scenario: str, point: OperatingPoint | None = None,
                   estimators: dict[str, Estimator] | None = None, variant: str = NOMINAL):
        """Controller ``name`` for ``scenario``, designed (or loaded from the design cache) at
        ``point`` on ``variant``'s plant; see ``controller_context``."""
        component = self.registry.get("controller", self.study.decl.controllers[name].plugin)
        return component.factory(self.study.params[f"controllers.{name}"],
                                 self.controller_context(name, scenario, point, estimators,
                                                         variant))

    # -- runs ------------------------------------------------------------------------------
    def setup(self, spec: RunSpec) -> RunSetup:
        decl = self.scenario(spec.scenario, spec.variant)
        context = SignalContext(self.study.study_dir)

        def sources(group: dict[str, dict[str, Any]]):
            built = {}
            for signal_name, signal in group.items():
                component = self.registry.get("signal", signal["kind"])
                params = component.params.model_validate(
                    {k: v for k, v in signal.items() if k != "kind"},
                    context={"study_dir": self.study.study_dir}) if component.params else None
                built[signal_name] = component.factory(params, context)
            return built
        seed = np.random.SeedSequence([self.study.decl.seed, spec.seed,  # < 2**32 each
                                       int(digest(spec.scenario), 16) & 0xFFFFFFFF])
        return RunSetup(
            duration=decl.duration, sample_time=decl.sample_time,
            references=sources(decl.references),
            disturbances=sources(decl.disturbances),
            forced_inputs=sources(decl.inputs),
            noise_std={name: n.std for name, n in decl.noise.items()}, noise_seed=seed,
            initial=decl.initial, wall_time_limit=decl.wall_time_limit,
            measured=decl.measured, bias=dict(self.variants[spec.variant].bias),
            clutch=None if decl.clutch is None else sources({"clutch": decl.clutch})["clutch"],
            startup=decl.startup,
            limits={name: sources(limit.signals()) for name, limit in decl.limits.items()})

    def run_hash(self, spec: RunSpec) -> str:
        return self.graph.run_hash(spec)

    def metrics_hash(self) -> str:
        return self.graph.metrics_hash()

    def metrics(self, trace) -> list[dict[str, Any]]:
        rows = []
        for name in self.study.metric_names():
            component = self.registry.get("metric", name)
            metric = component.factory(self.study.params[f"metrics.{name}"])
            rows.extend(vars(value) for value in metric(trace))
        return rows
