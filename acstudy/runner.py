"""Run a whole study: build and cache design models, pre-design controllers, run every
(controller x scenario x seed) in this process, on worker processes or on a Dask cluster,
collect the results.

Workers receive declarations (the parsed study file and a run id), never built objects; each
rebuilds the plant, loads the cached models and controller designs, and writes its own trace and
run record atomically. A run whose record matches its declaration hash, and whose trace is
the one written (SHA-256), is skipped on a rerun (unless ``force``). A run that fails is
recorded with its reason; the others go on. One ``acstudy run`` at a time holds a results
directory (a lock), and removes the temporaries an interrupted run left there.
"""

from __future__ import annotations

import errno
import hashlib
import io
import json
import os
import traceback
from collections.abc import Callable, Iterator
from concurrent.futures import as_completed
from contextlib import closing
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import tomli_w

from acstudy.measurements import Measurements
from acstudy.metrics import COLUMNS, relative_table
from acstudy.plugins import Registry, default_registry
from acstudy.protocols import (BuildContext, ControllerContext, DesignModel, Estimator,
                               EstimatorContext, OperatingPoint, Plant, ReportingModel)
from acstudy.provenance import source_digest
from acstudy.atomic import (atomic_directory, atomic_write_bytes, atomic_write_text, file_digest,
                            remove_stale_temps)
from acstudy.results import (lock_results, package_versions, read_json, read_run_trace,
                             write_json,
                             write_metrics, write_trace)
from acstudy.signals import SignalContext
from acstudy.simulate import RunFailure, RunSetup, initial_point, simulate
from acstudy.study import RunSpec, Study, load_study, parse_toml, validate_study
from acstudy.workers import run_unordered

def _digest(*parts: Any) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]


class Workspace:
    """A study declaration made concrete: plant, cached models, controllers, run setups."""

    def __init__(self, data: dict[str, Any], study_path: Path, out_dir: Path,
                 registry: Registry | None = None):
        self.registry = registry or default_registry()
        self.data = data
        self.study: Study = validate_study(data, study_path, self.registry, check_plant=False)
        self.out_dir = out_dir
        self.resolved = self.study.resolved()
        decl = self.study.decl
        plant_component = self.registry.get("plant", decl.plant.plugin)
        self._plant_component = plant_component
        self._plant_key = _digest(self.resolved["plant"],
                                  self.registry.code_fingerprint(plant_component))
        self.model_keys: dict[str, str] = {}
        for name in self.study.model_order():
            component = self.registry.get("model_builder", decl.models[name].plugin)
            self.model_keys[name] = _digest(
                self.resolved["models"][name], self._plant_key,
                [self.model_keys[r] for r in self.study.model_refs.get(f"models.{name}", [])],
                self.registry.code_fingerprint(component))
        self._models: dict[str, DesignModel] = {}
        self._points: dict[str, OperatingPoint] = {}

    @cached_property
    def plant(self) -> Plant:
        """The plant, built on first use (a rerun with every run complete builds none)."""
        return self._plant_component.factory(self.study.params["plant"])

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
        directory = self.model_dir(name)
        model = _load_cached_model(builder, directory)
        if model is None:
            refs = {r: self.model(r) for r in self.study.model_refs.get(f"models.{name}", [])}
            model = builder.build(BuildContext(self.plant, refs))
            with atomic_directory(directory) as tmp:
                model.save(tmp)
                _write_checksums(tmp, self.model_keys[name])
        self._models[name] = model
        return model

    # -- controllers and estimators -------------------------------------------------------
    def initial_point(self, scenario: str) -> OperatingPoint:
        """The scenario's initial operating point (trimmed once per scenario); RunFailure."""
        if scenario not in self._points:
            setup = self.setup(RunSpec(f"initial--{scenario}", "", scenario, 0))
            self._points[scenario] = initial_point(self.plant, setup)
        return self._points[scenario]

    def measurements(self, scenario: str) -> Measurements:
        """The measurement model of ``scenario`` (sensed outputs, noise, derived ones)."""
        decl = self.study.decl.scenarios[scenario]
        return Measurements(self.plant.signals, decl.measured,
                            {name: n.std for name, n in decl.noise.items()})

    def measured(self, scenario: str) -> tuple[str, ...]:
        """The names of the measurement vector controllers and estimators receive."""
        return self.measurements(scenario).names

    def _design_key(self, section: str, name: str, scenario: str, plugin: str, kind: str,
                    point: OperatingPoint, *extra: Any) -> str:
        scenario_decl = self.study.decl.scenarios[scenario]
        refs = self.study.model_refs.get(f"{section}.{name}", [])
        return _digest(self.resolved[section][name], self._plant_key,
                       [self.model_keys[r] for r in refs], tuple(scenario_decl.references),
                       scenario_decl.sample_time, self.measured(scenario), _point_key(point),
                       self.registry.code_fingerprint(self.registry.get(kind, plugin)), *extra)

    def estimator(self, name: str, scenario: str, point: OperatingPoint) -> Estimator:
        """Estimator ``name`` designed at ``point`` (its design cached on disk)."""
        decl = self.study.decl.estimators[name]
        scenario_decl = self.study.decl.scenarios[scenario]
        measurements = self.measurements(scenario)
        noise = measurements.noise_at(point.outputs)
        key = self._design_key("estimators", name, scenario, decl.plugin, "estimator", point,
                               sorted(noise.items()))
        path = result_path(self.out_dir, "cache", "estimators", f"{name}-{key}.npz")
        refs = self.study.model_refs.get(f"estimators.{name}", [])
        context = EstimatorContext(
            plant=self.plant, signals=self.plant.signals, measured=measurements.names,
            noise_std=noise,
            models={r: self.model(r) for r in refs}, point=point,
            sample_time=scenario_decl.sample_time,
            design_cache=lambda build: _design_cache(path, build))
        component = self.registry.get("estimator", decl.plugin)
        return component.factory(self.study.params[f"estimators.{name}"], context)

    def estimators(self, controller: str, scenario: str,
                   point: OperatingPoint) -> dict[str, Estimator]:
        """The estimators controller ``controller`` names, designed at ``point``."""
        return {name: self.estimator(name, scenario, point)
                for name in self.study.estimator_refs.get(f"controllers.{controller}", [])}

    def controller_context(self, name: str, scenario: str, point: OperatingPoint | None = None,
                           estimators: dict[str, Estimator] | None = None) -> ControllerContext:
        """What controller ``name``'s factory gets for ``scenario`` at ``point`` (default: the
        scenario's initial point); its design cache is keyed by (declaration, models,
        operating point, estimators, code)."""
        point = self.initial_point(scenario) if point is None else point
        estimators = self.estimators(name, scenario, point) if estimators is None else estimators
        decl = self.study.decl.controllers[name]
        refs = self.study.model_refs.get(f"controllers.{name}", [])
        scenario_decl = self.study.decl.scenarios[scenario]
        key = self._design_key("controllers", name, scenario, decl.plugin, "controller", point,
                               [self.resolved["estimators"][e] for e in estimators])
        path = result_path(self.out_dir, "cache", "controllers", f"{name}-{key}.npz")
        return ControllerContext(
            plant=self.plant, signals=self.plant.signals,
            tracked=tuple(scenario_decl.references),
            models={r: self.model(r) for r in refs}, sample_time=scenario_decl.sample_time,
            design_cache=lambda build: _design_cache(path, build),
            measured=self.measured(scenario), point=point, estimators=estimators)

    def controller(self, name: str, scenario: str, point: OperatingPoint | None = None,
                   estimators: dict[str, Estimator] | None = None):
        """Controller ``name`` for ``scenario``, designed (or loaded from the design cache) at
        ``point``; see ``controller_context``."""
        component = self.registry.get("controller", self.study.decl.controllers[name].plugin)
        return component.factory(self.study.params[f"controllers.{name}"],
                                 self.controller_context(name, scenario, point, estimators))

    # -- runs ------------------------------------------------------------------------------
    def setup(self, spec: RunSpec) -> RunSetup:
        decl = self.study.decl.scenarios[spec.scenario]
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
                                       int(_digest(spec.scenario), 16) & 0xFFFFFFFF])
        return RunSetup(
            duration=decl.duration, sample_time=decl.sample_time,
            references=sources(decl.references),
            disturbances=sources(decl.disturbances),
            forced_inputs=sources(decl.inputs),
            noise_std={name: n.std for name, n in decl.noise.items()}, noise_seed=seed,
            initial=decl.initial, wall_time_limit=decl.wall_time_limit,
            measured=decl.measured)

    def run_hash(self, spec: RunSpec) -> str:
        """Hash of everything the run's trace depends on: declarations, seeds, the code of the
        plant, models, estimators, controller and signal kinds, and of the simulation loop."""
        refs = self.study.model_refs.get(f"controllers.{spec.controller}", [])
        component = self.registry.get("controller", self.study.decl.controllers[
            spec.controller].plugin)
        scenario = self.study.decl.scenarios[spec.scenario]
        kinds = sorted({signal["kind"] for group in (scenario.references,
                                                     scenario.disturbances, scenario.inputs)
                        for signal in group.values()})
        estimators = [(self.resolved["estimators"][name], [
            self.model_keys[r] for r in self.study.model_refs.get(f"estimators.{name}", [])],
            self.registry.code_fingerprint(self.registry.get(
                "estimator", self.study.decl.estimators[name].plugin)))
            for name in self.study.estimator_refs.get(f"controllers.{spec.controller}", [])]
        return _digest(self.resolved["controllers"][spec.controller],
                       self.resolved["scenarios"][spec.scenario],
                       self._plant_key, [self.model_keys[r] for r in refs], estimators,
                       self.study.decl.seed, spec.seed, self.registry.code_fingerprint(component),
                       [self.registry.code_fingerprint(self.registry.get("signal", kind))
                        for kind in kinds],
                       self.registry.modules_fingerprint("acstudy.simulate"),
                       source_digest("acstudy.runner"))

    def metrics_hash(self) -> str:
        """Hash of the metric set: names, params and code (metrics are computed from traces)."""
        return _digest(self.resolved["metrics"], {
            name: self.registry.code_fingerprint(self.registry.get("metric", name))
            for name in self.study.metric_names()})

    def metrics(self, trace) -> list[dict[str, Any]]:
        rows = []
        for name in self.study.metric_names():
            component = self.registry.get("metric", name)
            metric = component.factory(self.study.params[f"metrics.{name}"])
            rows.extend(vars(value) for value in metric(trace))
        return rows


def _point_key(point: OperatingPoint) -> list[list[float]]:
    """The operating point's numbers, for cache keys (repr round-trips every float)."""
    return [[repr(float(v)) for v in values]
            for values in (point.state, point.inputs, point.disturbances)]


def result_path(out_dir: Path, *parts: str) -> Path:
    """``out_dir / parts``, refused (ValueError) unless it stays inside ``out_dir``: names are
    validated, this is the last check before anything is written."""
    path = Path(os.path.normpath(out_dir.joinpath(*parts)))
    if path == out_dir or not path.is_relative_to(os.path.normpath(out_dir)):
        raise ValueError(f"refusing to write {path}: outside the results directory {out_dir}")
    return path


CHECKSUMS = ".complete"  # a cached model's key and the SHA-256 of each of its files


def _write_checksums(directory: Path, key: str) -> None:
    files = {str(p.relative_to(directory)): file_digest(p)
             for p in sorted(directory.rglob("*")) if p.is_file()}
    atomic_write_text(directory / CHECKSUMS, json.dumps({"key": key, "files": files}, indent=1))


def _checksums_hold(directory: Path) -> bool:
    """Whether a cached model directory is complete and undamaged (every file as written)."""
    try:
        recorded = json.loads((directory / CHECKSUMS).read_text())["files"]
        present = {str(p.relative_to(directory)) for p in directory.rglob("*") if p.is_file()}
        return present - {CHECKSUMS} == set(recorded) and all(
            file_digest(directory / name) == digest for name, digest in recorded.items())
    except (OSError, ValueError, KeyError, TypeError):
        return False


def _load_cached_model(builder, directory: Path) -> DesignModel | None:
    """The model cached in ``directory``; None if there is none or it is damaged (rebuild)."""
    if not _checksums_hold(directory):
        return None
    try:
        return builder.load(directory)
    except Exception:  # written by older code, or a format the builder no longer reads
        return None


def _read_design(path: Path) -> dict[str, np.ndarray] | None:
    """A cached controller design; None if missing or damaged (zip CRCs are checked on read)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except FileNotFoundError:
        return None
    except Exception:  # truncated or corrupt: BadZipFile, EOFError, zlib.error, ValueError
        return None


def _design_cache(path: Path, build: Callable[[], dict[str, np.ndarray]]):
    cached = _read_design(path)
    if cached is not None:
        return cached
    design = {k: np.asarray(v) for k, v in build().items()}
    buffer = io.BytesIO()
    np.savez(buffer, **design)
    atomic_write_bytes(path, buffer.getvalue())
    return design


@dataclass(frozen=True)
class RunTask:
    """What a worker receives: the parsed study, where it came from, which run, where to write."""

    data: dict[str, Any]
    study_path: str
    out_dir: str
    run_id: str


_WORKSPACES: dict[str, Workspace] = {}


def execute_run(task: RunTask) -> dict[str, Any]:
    """Run one run in this process; returns (and writes) its record. Never raises for a run
    failure: the reason goes into the record. Raises OSError when the results cannot be written
    (a full disk): that stops the study."""
    key = _digest(task.data, task.study_path, task.out_dir)
    if key not in _WORKSPACES:
        _WORKSPACES.clear()
        _WORKSPACES[key] = Workspace(task.data, Path(task.study_path), Path(task.out_dir))
    ws = _WORKSPACES[key]
    spec = next(r for r in ws.study.runs if r.run_id == task.run_id)
    out_dir = Path(task.out_dir)
    record: dict[str, Any] = {"run_id": spec.run_id, "controller": spec.controller,
                              "scenario": spec.scenario, "seed": spec.seed,
                              "hash": ws.run_hash(spec), "metrics_hash": ws.metrics_hash(),
                              "trace": f"traces/{spec.run_id}.parquet"}
    trace = None
    try:
        setup = ws.setup(spec)
        point = ws.initial_point(spec.scenario)
        try:
            estimators = ws.estimators(spec.controller, spec.scenario, point)
            controller = ws.controller(spec.controller, spec.scenario, point, estimators)
        except Exception as exc:
            raise RunFailure(f"controller {spec.controller!r} could not be built: "
                             f"{type(exc).__name__}: {exc}", 0.0) from exc
        outcome = simulate(ws.plant, controller, setup, point, estimators)
        summary = getattr(controller, "design_summary", None)
        if summary is not None:  # after the run: the design exists whenever it was made
            record["design"] = {str(k): float(v) for k, v in summary().items()}
        partition = getattr(controller, "switching_partition", None)
        if partition is not None:
            record["partition"] = partition().to_record()
        trace = outcome.trace
        record.update(status=outcome.status, reason=outcome.reason, failed_at=outcome.failed_at)
    except RunFailure as exc:
        record.update(status="failed", reason=str(exc), failed_at=exc.time)
    except Exception as exc:  # a bug in a plugin or the core: keep the traceback tail
        tail = traceback.format_exception(exc)[-3:]
        record.update(status="failed", reason=f"{type(exc).__name__}: {exc}\n{''.join(tail)}",
                      failed_at=None)
    rows: list[dict[str, Any]] = []
    if trace is not None:
        meta = {k: record[k] for k in ("run_id", "controller", "scenario", "seed", "status")}
        record["trace_sha256"] = write_trace(result_path(out_dir, record["trace"]), trace,
                                             meta)
        if len(trace.time) > 1:
            try:
                rows = ws.metrics(trace)
            except Exception as exc:
                record.update(status="failed", reason=f"metrics failed: {exc}")
    else:
        record["trace"] = None
    record["metrics"] = rows
    write_json(result_path(out_dir, "runs", f"{spec.run_id}.json"), record)
    return record


def _execute(tasks: list[RunTask], jobs: int, scheduler: str | None
             ) -> Iterator[tuple[RunTask, bool, Any]]:
    """Every task through ``execute_run``: in this process (``jobs`` 1), on a pool of worker
    processes, or on a Dask cluster; yields ``(task, True, record)`` or ``(task, False,
    exception)`` as each finishes."""
    if scheduler is not None:
        from distributed import Client
        with Client(scheduler) as client:
            executor = client.get_executor()
            futures = {executor.submit(execute_run, task): task for task in tasks}
            for future in as_completed(futures):
                error = future.exception()
                yield futures[future], error is None, error or future.result()
    elif jobs <= 1:
        for task in tasks:
            try:
                yield task, True, execute_run(task)
            except Exception as exc:  # KeyboardInterrupt stops the study at once
                yield task, False, exc
    else:
        yield from run_unordered(execute_run, tasks, jobs)


def run_study(study_path: Path, out_root: Path, *, jobs: int = 1, scheduler: str | None = None,
              force: bool = False,
              progress: Callable[..., None] | None = None) -> int:
    """Run a study into ``out_root/<name>/``; returns 0 if every run is ok, else 1.

    Raises StudyError (nothing run) when the study file is invalid, ResultsBusy (nothing run)
    when another process holds the results directory, OSError when results cannot be written
    (files already there are left as they were). ``progress(message, done=None, total=None)``
    is told what happens (done/total count finished runs).
    """
    say = progress or (lambda message, done=None, total=None: None)
    registry = default_registry()
    load_study(study_path, registry)  # full validation, plant signal names included
    data = parse_toml(study_path)
    study_path = study_path.resolve()
    out_dir = (out_root / data["name"]).resolve()
    with lock_results(out_dir):
        stale = remove_stale_temps(out_dir)
        if stale:
            say(f"removed {len(stale)} temporary files left by an interrupted run")
        return _run_locked(data, study_path, out_dir, registry, jobs, scheduler, force, say)


_DISK_ERRORS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EIO)


def _raise_if_disk_error(exc: Exception) -> None:
    """A full or failing disk stops the study (it is not one component's failure)."""
    if isinstance(exc, OSError) and exc.errno in _DISK_ERRORS:
        raise exc


def _run_locked(data: dict[str, Any], study_path: Path, out_dir: Path, registry: Registry,
                jobs: int, scheduler: str | None, force: bool, say: Callable[..., None]) -> int:
    ws = Workspace(data, study_path, out_dir, registry)
    if jobs <= 1 and scheduler is None:  # inline runs reuse this workspace
        _WORKSPACES.clear()
        _WORKSPACES[_digest(data, str(study_path), str(out_dir))] = ws

    complete = {} if force else {spec.run_id: record for spec in ws.study.runs
                                 if (record := complete_record(ws, spec, out_dir)) is not None}
    needed = _models_needed(ws, [s for s in ws.study.runs if s.run_id not in complete])
    model_errors: dict[str, str] = {}
    for model_name in ws.study.model_order():
        fragment = result_path(out_dir, "models", f"{model_name}.md")
        stamp = f"<!-- model {model_name} {ws.model_keys[model_name]} -->\n"
        current = fragment.is_file() and fragment.read_text().startswith(stamp)
        if current and model_name not in needed:
            continue
        say(f"model {model_name}: building (or loading from cache)")
        try:
            model = ws.model(model_name)
            if isinstance(model, ReportingModel) and not current:
                (out_dir / "models").mkdir(parents=True, exist_ok=True)
                atomic_write_text(fragment, stamp + model.report(out_dir / "models"))
        except Exception as exc:
            _raise_if_disk_error(exc)
            model_errors[model_name] = f"model {model_name!r} could not be built: " \
                                       f"{type(exc).__name__}: {exc}"
            say(model_errors[model_name])

    records: dict[str, dict[str, Any]] = {}
    pending: list[RunSpec] = []
    designed: dict[tuple[str, str], str | None] = {}
    for spec in ws.study.runs:
        if spec.run_id in complete:
            records[spec.run_id] = complete[spec.run_id]
            continue
        needs = ws.study.model_refs.get(f"controllers.{spec.controller}", [])
        broken = [model_errors[m] for m in needs if m in model_errors]
        if broken:
            records[spec.run_id] = _failed_record(ws, spec, "; ".join(broken), out_dir)
            continue
        pair = (spec.controller, spec.scenario)
        if pair not in designed:  # design once here so workers find it in the cache
            say(f"controller {spec.controller} for {spec.scenario}: designing")
            try:
                ws.controller(*pair)
                designed[pair] = None
            except RunFailure as exc:  # the initial point cannot be trimmed
                designed[pair] = str(exc)
            except Exception as exc:
                _raise_if_disk_error(exc)
                designed[pair] = (f"controller {spec.controller!r} could not be built: "
                                  f"{type(exc).__name__}: {exc}")
        if designed[pair] is not None:
            records[spec.run_id] = _failed_record(ws, spec, designed[pair], out_dir)
            continue
        pending.append(spec)

    skipped = len(ws.study.runs) - len(pending)
    say(f"{len(pending)} runs to do ({skipped} already complete or failed before running)",
        done=0, total=len(pending))
    specs = {spec.run_id: spec for spec in pending}
    tasks = [RunTask(data, str(study_path), str(out_dir), spec.run_id) for spec in pending]
    with closing(_execute(tasks, jobs, scheduler)) as outcomes:  # closing stops the workers
        for done, (task, ok, value) in enumerate(outcomes, start=1):
            spec = specs[task.run_id]
            if ok:
                record = value
            elif isinstance(value, OSError):  # results cannot be written: stop the study
                raise value
            else:  # the worker died, or the run could not even be set up
                record = _failed_record(ws, spec, f"worker failed: {type(value).__name__}: "
                                                  f"{value}", out_dir)
            records[spec.run_id] = record
            say(f"[{done}/{len(pending)}] {spec.run_id}: {record['status']}"
                + (f" ({record['reason']})" if record.get("reason") else ""),
                done=done, total=len(pending))

    ordered = [records[spec.run_id] for spec in ws.study.runs]
    _write_summary(ws, ordered, registry, out_dir)
    stamp = _outputs_stamp(out_dir, registry)
    stamp_path = out_dir / "cache" / "outputs.stamp"
    if not (stamp_path.is_file() and stamp_path.read_text() == stamp
            and (out_dir / "recording.rrd").is_file() and (out_dir / "report.md").is_file()):
        from acstudy.report import build_report
        from acstudy.traces import write_recording
        write_recording(out_dir)
        build_report(out_dir)
        atomic_write_text(stamp_path, stamp)
    return 0 if all(r["status"] == "ok" for r in ordered) else 1


def _models_needed(ws: Workspace, specs: list[RunSpec]) -> set[str]:
    """The design models the runs ``specs`` use, directly or through other components."""
    keys = [f"controllers.{s.controller}" for s in specs]
    keys += [f"estimators.{e}" for s in specs
             for e in ws.study.estimator_refs.get(f"controllers.{s.controller}", [])]
    needed: set[str] = set()
    while keys:
        for ref in ws.study.model_refs.get(keys.pop(), []):
            if ref not in needed:
                needed.add(ref)
                keys.append(f"models.{ref}")
    return needed


def _outputs_stamp(out_dir: Path, registry: Registry) -> str:
    """Hash of what the recording and the report are made from: manifest, metrics, model
    report parts, and the code that writes them."""
    digest = hashlib.sha256(registry.modules_fingerprint("acstudy.report",
                                                         "acstudy.traces").encode())
    for path in [out_dir / "manifest.json", out_dir / "metrics.csv",
                 *sorted((out_dir / "models").glob("*.md"))]:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def complete_record(ws: Workspace, spec: RunSpec, out_dir: Path) -> dict[str, Any] | None:
    """The stored record of ``spec`` if its trace is current (same run hash, status ok) and
    undamaged (the SHA-256 recorded when it was written), with its metrics recomputed from the
    stored trace when the metric set changed; else None (also for an unreadable record, or one
    whose trace path leaves the results directory)."""
    record_path = result_path(out_dir, "runs", f"{spec.run_id}.json")
    try:
        record = read_json(record_path)
        if record.get("hash") != ws.run_hash(spec) or record.get("status") != "ok" or \
                file_digest(result_path(out_dir, record["trace"])) != record["trace_sha256"]:
            return None
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    if record.get("metrics_hash") == ws.metrics_hash():
        return record
    trace = read_run_trace(out_dir / record["trace"])
    if trace is None:  # written before traces carried what metrics need: simulate again
        return None
    try:
        record["metrics"] = ws.metrics(trace)
    except Exception as exc:
        record.update(status="failed", reason=f"metrics failed: {exc}", metrics=[])
    record["metrics_hash"] = ws.metrics_hash()
    write_json(record_path, record)
    return record


def _failed_record(ws: Workspace, spec: RunSpec, reason: str, out_dir: Path) -> dict[str, Any]:
    record = {"run_id": spec.run_id, "controller": spec.controller, "scenario": spec.scenario,
              "seed": spec.seed, "hash": ws.run_hash(spec), "metrics_hash": ws.metrics_hash(),
              "trace": None, "status": "failed",
              "reason": reason, "failed_at": None, "metrics": []}
    write_json(result_path(out_dir, "runs", f"{spec.run_id}.json"), record)
    return record


def _write_summary(ws: Workspace, records: list[dict[str, Any]], registry: Registry,
                   out_dir: Path) -> None:
    rows = [{"run_id": r["run_id"], "controller": r["controller"], "scenario": r["scenario"],
             "seed": r["seed"], **m} for r in records for m in r["metrics"]]
    table = pd.DataFrame(rows, columns=[c for c in COLUMNS if c != "relative"])
    table["seed"] = table["seed"].astype("int64")
    table["value"] = table["value"].astype("float64")
    table = relative_table(table, ws.study.baseline, ws.study.decl.index)
    write_metrics(out_dir, table)
    decl = ws.study.decl
    distributions = {c.distribution for c in registry.all()}
    manifest = {
        "study": decl.name,
        "study_file": str(ws.study.path),
        "baseline": ws.study.baseline,
        "controllers": list(decl.run.controllers or decl.controllers),
        "scenarios": {name: {"tracked": list(s.references), "duration": s.duration,
                             "sample_time": s.sample_time}
                      for name, s in decl.scenarios.items()
                      if name in (decl.run.scenarios or decl.scenarios)},
        "runs": [{k: r.get(k) for k in ("run_id", "controller", "scenario", "seed", "status",
                                        "reason", "failed_at", "trace", "design",
                                        "partition")}
                 for r in records],
        "versions": package_versions(distributions),
        "hashes": {"study_file": hashlib.sha256(ws.study.path.read_bytes()).hexdigest(),
                   "models": ws.model_keys,
                   "runs": {r["run_id"]: r["hash"] for r in records}},
    }
    atomic_write_text(out_dir / "study.toml", tomli_w.dumps(_toml_safe(ws.resolved)))
    write_json(out_dir / "manifest.json", manifest)


def _toml_safe(value: Any) -> Any:
    """Drop None (TOML has no null) and turn tuples into lists, recursively."""
    if isinstance(value, dict):
        return {k: _toml_safe(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_toml_safe(v) for v in value if v is not None]
    return value

