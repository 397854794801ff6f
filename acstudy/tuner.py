"""``acstudy tune``: each controller's free parameters chosen by one protocol (docs/tuning.md).

An evaluation of a candidate (one value per free parameter) runs it in closed loop on every
training scenario x seed of ``[tune]``, through the executors of ``acstudy run`` (this process,
``-j N`` worker processes or a Dask cluster), in the study's results directory so the design
models, trims and designs are shared with the study's own runs. Its objective is J (relative to
the baseline's runs on the same scenario and seed) averaged over those runs; it is feasible when
every run succeeds and meets every constraint. scipy's differential evolution proposes one
population per generation and the whole population is evaluated in parallel; constraints are
handled by its feasibility rules (Lampinen): a feasible candidate beats an infeasible one, two
infeasible ones compare by their violations.

What is written to ``OUT/<name>/tuning/``: per controller ``<controller>.toml`` (a params file:
its chosen values, for ``params_file``), ``history.parquet`` and ``history.csv`` (every
evaluation: params, J, constraint values, feasibility), ``summary.json``.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from contextlib import ExitStack, closing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from acstudy import dispatch, execute
from acstudy.atomic import atomic_write_text
from acstudy.cache import result_path
from acstudy.errors import StudyError
from acstudy.metrics import relative_table
from acstudy.plugins import default_registry
from acstudy.simulate import RunFailure
from acstudy.study import Study
from acstudy.tuning import TuneDecl, get_path, params_file_text, set_path, write_tuning
from acstudy.workers import WorkerPool
from acstudy.workspace import Workspace

#: the folder of a results directory that ``acstudy tune`` writes
TUNING_DIR = "tuning"


class TuningError(RuntimeError):
    """Tuning cannot go on: the baseline fails on a training run (nothing to be relative to)."""


@dataclass(frozen=True)
class Evaluation:
    """One candidate's training runs: J (mean over runs, NaN when undefined), each
    constraint's worst compared number and its violation (>= 0), its failed runs and the
    first reason."""

    params: dict[str, float]
    J: float
    constraints: tuple[float, ...]
    violations: tuple[float, ...]
    failed: int
    reason: str

    @property
    def feasible(self) -> bool:
        return self.failed == 0 and math.isfinite(self.J) and not any(self.violations)


@dataclass(frozen=True)
class Tuned:
    """A controller's outcome: its chosen values (dotted path -> value), their J, whether they
    meet every constraint, evaluations spent, and the params file written (None when no
    candidate was feasible)."""

    controller: str
    params: dict[str, float]
    J: float
    feasible: bool
    evaluations: int
    file: Path | None


@dataclass(frozen=True)
class Tuning:
    """What ``acstudy.tune`` returns: the tuning folder, every evaluation, each outcome."""

    directory: Path
    history: pd.DataFrame
    tuned: dict[str, Tuned]


class Evaluator:
    """Runs candidate params of one controller on the training scenarios, against a reference
    (the baseline, as declared or as tuned)."""

    def __init__(self, study: Study, data: dict[str, Any], out_dir: Path, jobs: int,
                 scheduler: str | None, say: Callable[[str], None],
                 pool: WorkerPool | None = None):
        self.study, self.data, self.out_dir, self.pool = study, data, out_dir, pool
        self.tune: TuneDecl = study.decl.tune
        self.jobs, self.scheduler, self.say = jobs, scheduler, say
        self.reference = study.baseline
        self.reference_params = study.decl.controllers[self.reference].params
        self.reference_rows: list[dict[str, Any]] = []
        self.count = 0
        self.study_registry = default_registry()

    def _declaration(self, name: str, params: dict[str, Any]) -> dict[str, Any]:
        decl = self.study.decl.controllers[name]
        return decl.model_dump(exclude_none=True, exclude={"params_file", "baseline"}) | {
            "params": params}

    def _runs(self, controller: str, candidates: dict[str, dict[str, Any]]
              ) -> dict[str, list[dict[str, Any]]]:
        """Run ``candidates`` (name -> params of ``controller``) on every training scenario x
        seed; their records, per name."""
        tune = self.tune
        data = {k: v for k, v in self.data.items()
                if k not in ("tune", "variants", "uncertainty", "run")}
        data["controllers"] = {self.reference: self._declaration(self.reference,
                                                                 self.reference_params)}
        data["controllers"].update({n: self._declaration(controller, p)
                                    for n, p in candidates.items()})
        data["scenarios"] = {s: self.data["scenarios"][s] for s in tune.scenarios}
        data["run"] = {"controllers": list(candidates), "scenarios": list(tune.scenarios),
                       "seeds": list(tune.seeds), "variants": ["nominal"]}
        ws = Workspace(data, self.study.path, self.out_dir)
        specs = list(ws.study.runs)
        for model in ws.study.model_order():  # built once here, loaded by every worker
            if model in ws.models_needed(specs):
                ws.model(model)
        ws.release_models()
        for scenario in tune.scenarios:  # trimmed once here, not by every worker
            try:
                ws.initial_point(scenario)
            except RunFailure:
                pass  # each run records it
        (self.out_dir / "cache").mkdir(parents=True, exist_ok=True)  # what Dask workers check
        tasks = [execute.RunTask(data, str(self.study.path), str(self.out_dir), s.run_id)
                 for s in specs]
        memo = {tasks[0].workspace_key: ws}
        done: dict[str, dict[str, Any]] = {}
        outcomes = dispatch.execute(execute.execute_run, tasks, self.jobs, self.scheduler, memo,
                                    self.say, self.pool)
        with closing(outcomes):  # closing stops busy workers
            for task, ok, value in outcomes:
                if not ok:
                    if isinstance(value, OSError):
                        raise value
                    value = {"run_id": task.run_id, "status": "failed", "metrics": [],
                             "reason": f"worker failed: {type(value).__name__}: {value}"}
                done[task.run_id] = value
                for part in ("runs", f"{task.run_id}.json"), ("traces",
                                                             f"{task.run_id}.parquet"):
                    result_path(self.out_dir, *part).unlink(missing_ok=True)
        records: dict[str, list[dict[str, Any]]] = {n: [] for n in candidates}
        for spec in specs:  # in run order, whatever order the workers finished in
            records[spec.controller].append(done[spec.run_id] | {"scenario": spec.scenario,
                                                                 "seed": spec.seed})
        return records

    def set_reference(self, params: dict[str, Any]) -> None:
        """Run the reference with ``params`` on the training runs; TuningError when one
        fails."""
        self.reference_params = params
        name = f"{self.reference[:50].rstrip('-')}-reference"
        records = self._runs(self.reference, {name: params})[name]
        bad = [r for r in records if r["status"] != "ok"]
        if bad:
            raise TuningError(f"the baseline {self.reference!r} fails on training run "
                             f"{bad[0]['run_id']}: {bad[0].get('reason')}")
        self.reference_rows = [self._row(r, m) | {"controller": self.reference}
                               for r in records for m in r["metrics"]]
        self._check_constraints()

    def _check_constraints(self) -> None:
        table = pd.DataFrame(self.reference_rows)
        errors = []
        for i, c in enumerate(self.tune.constraints):
            bounded = c.runs(table)
            rows = bounded[bounded["metric"] == c.metric]
            if rows.empty:
                errors.append((f"tune.constraints.{i}.metric", f"no metric {c.metric!r} in "
                               f"the training runs it bounds (they have: "
                               f"{', '.join(sorted(set(bounded['metric'])))})"))
            elif c.signal is not None and not (rows["signal"] == c.signal).any():
                errors.append((f"tune.constraints.{i}.signal", f"metric {c.metric!r} has no "
                               f"signal {c.signal!r} (it has: "
                               f"{', '.join(sorted(set(rows['signal'])))})"))
        if errors:
            raise StudyError(self.study.path, errors)

    def _refused(self, controller: str, params: dict[str, Any]) -> str:
        """Why the controller's plugin refuses ``params`` ('' when it accepts them)."""
        from pydantic import ValidationError
        model = self.study_registry.get("controller",
                                        self.study.decl.controllers[controller].plugin).params
        try:
            model.model_validate(params, context={"study_dir": self.study.study_dir})
        except (ValidationError, ValueError) as exc:
            return f"params refused: {exc}".replace("\n", " ")
        return ""

    @staticmethod
    def _row(record: dict[str, Any], metric: dict[str, Any]) -> dict[str, Any]:
        return {"run_id": record["run_id"], "scenario": record["scenario"],
                "variant": "nominal", "seed": record["seed"], **metric}

    def evaluate(self, controller: str, candidates: list[dict[str, float]]
                 ) -> list[Evaluation]:
        """Each candidate (dotted path -> value) of ``controller`` over the training runs."""
        base = self.study.decl.controllers[controller].params
        names = []
        for _ in candidates:
            self.count += 1
            names.append(f"{controller[:50].rstrip('-')}-e{self.count:05d}")
        params, refused = {}, {}
        for name, values in zip(names, candidates):
            params[name] = base
            for dotted, value in values.items():
                params[name] = set_path(params[name], dotted, value)
            reason = self._refused(controller, params[name])
            if reason:  # a combination of values the plugin's own validators refuse
                refused[name] = [{"run_id": name, "status": "failed", "metrics": [],
                                  "reason": reason}]
                del params[name]
        records = (self._runs(controller, params) if params else {}) | refused
        rows = [self._row(r, m) | {"controller": n} for n in names for r in records[n]
                for m in r["metrics"]]
        table = relative_table(pd.DataFrame(self.reference_rows + rows, columns=[
            "run_id", "controller", "scenario", "variant", "seed", "metric", "signal", "unit",
            "value"]), self.reference, self.study.decl.index)
        return [self._evaluation(values, records[n], table[table["controller"] == n])
                for n, values in zip(names, candidates)]

    def _evaluation(self, values, records, table: pd.DataFrame) -> Evaluation:
        failed = [r for r in records if r["status"] != "ok"]
        J = table.loc[table["metric"] == "J", "value"]
        j = float(J.mean()) if len(J) == len(records) and not failed else math.nan
        worst = []
        for c in self.tune.constraints:
            rows = c.rows(table)
            worst.append(c.worst(rows["value"], rows["relative"]))
        reason = (f"{failed[0]['run_id']}: {failed[0].get('reason')}" if failed else
                  "" if math.isfinite(j) else "J undefined")
        return Evaluation(dict(values), j, tuple(w for w, _ in worst),
                          tuple(v for _, v in worst), len(failed), reason)


class Search:
    """One controller's free parameters as the optimizer's vector (log10 where declared), its
    evaluations cached by vector so constraints and objective share one batch of runs."""

    def __init__(self, evaluator: Evaluator, controller: str):
        self.evaluator, self.controller = evaluator, controller
        self.free = evaluator.tune.parameters[controller]
        self.cache: dict[bytes, Evaluation] = {}
        self.order: list[tuple[int, Evaluation]] = []  # (generation, evaluation)
        self.generation = 0

    def bounds(self) -> list[tuple[float, float]]:
        return [(math.log10(r.low), math.log10(r.high)) if r.log else (r.low, r.high)
                for r in self.free.values()]

    def values(self, x: np.ndarray) -> dict[str, float]:
        return {dotted: float(10.0 ** v if r.log else v)
                for (dotted, r), v in zip(self.free.items(), x)}

    def start(self) -> np.ndarray | None:
        """The declared values as the first candidate, when each is given and in range."""
        params = self.evaluator.study.decl.controllers[self.controller].params
        x = []
        for dotted, r in self.free.items():
            try:
                value = get_path(params, dotted)
            except KeyError:
                return None
            if value is None or not r.low <= value <= r.high:
                return None
            x.append(math.log10(value) if r.log else float(value))
        return np.array(x)

    def _batch(self, columns: np.ndarray) -> None:
        new = [x for x in columns.T if x.tobytes() not in self.cache]
        new = list({x.tobytes(): x for x in new}.values())
        if not new:
            return
        begun = time.monotonic()
        evaluations = self.evaluator.evaluate(self.controller, [self.values(x) for x in new])
        for x, evaluation in zip(new, evaluations):
            self.cache[x.tobytes()] = evaluation
            self.order.append((self.generation, evaluation))
        best = self.best()
        self.evaluator.say(
            f"{self.controller}: generation {self.generation}, {len(new)} evaluations in "
            f"{time.monotonic() - begun:.1f} s; best J "
            + (f"{best.J:.4g}" if best is not None else "- (none feasible yet)"))
        self.generation += 1

    def violations(self, columns: np.ndarray) -> np.ndarray:
        """(1 + constraints) x S: failed runs, then each constraint's violation. The solver's
        sizing probe (one vector before the first generation) gets zeros, not a run."""
        size = 1 + len(self.evaluator.tune.constraints)
        if columns.ndim == 1:
            known = self.cache.get(columns.tobytes())
            return np.zeros(size) if known is None else self._violation(known)
        self._batch(columns)
        return np.column_stack([self._violation(self.cache[x.tobytes()]) for x in columns.T])

    @staticmethod
    def _violation(e: Evaluation) -> np.ndarray:
        """The failed runs' count (1 for an undefined J), then each constraint's violation."""
        runs = e.failed if e.failed else float(not math.isfinite(e.J))
        return np.array([float(runs), *e.violations])

    def objective(self, columns: np.ndarray) -> np.ndarray:
        self._batch(columns)
        return np.array([self.cache[x.tobytes()].J for x in columns.T])

    def best(self) -> Evaluation | None:
        """The feasible evaluation of least J (the first of equals), None without one."""
        feasible = [e for _, e in self.order if e.feasible]
        return min(feasible, key=lambda e: e.J) if feasible else None

    def run(self, seed: int) -> None:
        from scipy.optimize import NonlinearConstraint, differential_evolution
        tune = self.evaluator.tune
        population = tune.population(self.controller)
        generations = tune.budget // population
        differential_evolution(
            self.objective, self.bounds(), maxiter=generations - 1, popsize=tune.popsize,
            tol=0.0, atol=0.0, polish=False, rng=seed, x0=self.start(), init="latinhypercube",
            updating="deferred", vectorized=True,
            constraints=NonlinearConstraint(self.violations, -np.inf, 0.0))


def history_rows(controller: str, search: Search, constraints) -> list[dict[str, Any]]:
    """One row per evaluation: controller, evaluation, generation, param.PATH, J, feasible,
    failed_runs, reason, per constraint its worst number (``constraint.LABEL``) and violation
    (``violation.LABEL``), best_J (the least feasible J so far)."""
    rows, best = [], math.inf
    for n, (generation, e) in enumerate(search.order, start=1):
        if e.feasible:
            best = min(best, e.J)
        row = {"controller": controller, "evaluation": n, "generation": generation,
               **{f"param.{k}": v for k, v in e.params.items()}, "J": e.J,
               "feasible": e.feasible, "failed_runs": e.failed, "reason": e.reason}
        for c, worst, violation in zip(constraints, e.constraints, e.violations):
            row.update({f"constraint.{c.label}": worst, f"violation.{c.label}": violation})
        rows.append(row | {"best_J": best if math.isfinite(best) else math.nan})
    return rows


def tune_study(study: Study, data: dict[str, Any], out_dir: Path, jobs: int,
               scheduler: str | None, say: Callable[[str], None],
               pool: WorkerPool | None = None) -> Tuning:
    """Tune every controller of ``study.decl.tune`` (the baseline first: the others are then
    measured against it as tuned) and write ``out_dir/tuning/`` after each; ``pool``: the
    worker processes every generation runs on (as ``dispatch.execute``)."""
    tune = study.decl.tune
    evaluator = Evaluator(study, data, out_dir, jobs, scheduler, say, pool)
    order = sorted(tune.parameters, key=lambda n: n != study.baseline)
    say(f"baseline {study.baseline} on the training runs")
    evaluator.set_reference(evaluator.reference_params)
    folder = out_dir / TUNING_DIR
    tuned: dict[str, Tuned] = {}
    rows: list[dict[str, Any]] = []
    scored = list(study.decl.run.scenarios or study.decl.scenarios)
    for name in order:
        search = Search(evaluator, name)
        search.run(study.decl.seed)
        rows += history_rows(name, search, tune.constraints)
        best = search.best()
        file = None
        if best is not None:
            file = folder / f"{name}.toml"
            record = {"study": study.decl.name, "controller": name,
                      "training_scenarios": list(tune.scenarios), "scored_scenarios": scored,
                      "seeds": list(tune.seeds), "reference": study.baseline,
                      "J": best.J, "evaluations": len(search.order), "budget": tune.budget,
                      "optimizer": tune.optimizer}
            atomic_write_text(file, params_file_text(best.params, record))
            if name == study.baseline:
                params = study.decl.controllers[name].params
                for dotted, value in best.params.items():
                    params = set_path(params, dotted, value)
                evaluator.set_reference(params)
        tuned[name] = Tuned(name, dict(best.params) if best else {},
                            best.J if best else math.nan, best is not None,
                            len(search.order), file)
        say(f"{name}: " + (f"J {best.J:.4g} after {len(search.order)} evaluations, "
                           f"params in {file}" if best else
                           f"no feasible candidate in {len(search.order)} evaluations"))
        write_tuning(folder, pd.DataFrame(rows), tuned, study, scored)  # kept if interrupted
    return Tuning(folder, pd.DataFrame(rows), tuned)


def tune(study: str | os.PathLike, out: str | os.PathLike | None = None, jobs: int = 1,
         scheduler: str | None = None, *, progress: Callable[[str], None] | None = None
         ) -> Tuning:
    """Tune the controllers ``[tune]`` of the study file ``study`` declares, into
    ``out/<name>/tuning/`` (``out`` default ``results``, the study's results directory: its
    cached models and designs are shared with ``acstudy run``). ``jobs``, ``scheduler``: as
    ``acstudy.run``; ``progress(message)`` is told each generation. Raises StudyError when the
    study is invalid or declares no ``[tune]`` (nothing run), ``acstudy.ResultsBusy`` when
    another process holds the results directory, TuningError when the baseline fails on a
    training run."""
    from acstudy.api import DEFAULT_OUT
    from acstudy.atomic import remove_stale_temps
    from acstudy.blas import one_blas_thread
    from acstudy.results import lock_results
    from acstudy.study import parse_toml, validate_study
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs: expected a number of worker processes >= 1, got {jobs!r}")
    path = Path(study).resolve()
    data = parse_toml(path)
    # a tuning starts from the declared params: the tuned controllers' files are its output
    # (a malformed section is left for the validation to report)
    tune_table, controllers = data.get("tune"), data.get("controllers")
    freed = tune_table.get("parameters") if isinstance(tune_table, dict) else None
    if isinstance(freed, dict) and isinstance(controllers, dict):
        for name in freed:
            if isinstance(controllers.get(name), dict):
                controllers[name].pop("params_file", None)
    validated = validate_study(data, path, default_registry())
    if validated.decl.tune is None:
        raise StudyError(path, [("tune", "no [tune] section: nothing to tune")])
    out_dir = (Path(DEFAULT_OUT if out is None else out) / validated.decl.name).resolve()
    say = progress or (lambda message: None)
    with lock_results(out_dir), ExitStack() as stack:
        remove_stale_temps(out_dir)
        stack.enter_context(one_blas_thread())
        workers = None if scheduler is None else dispatch.local_workers(scheduler)
        if workers is not None:  # one cluster for every generation: its workers stay warm
            from distributed import LocalCluster
            cluster = stack.enter_context(LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True,
                dashboard_address=":0"))
            say(f"local Dask cluster of {workers} workers, dashboard {cluster.dashboard_link}")
            scheduler = cluster.scheduler_address
        pool = dispatch.worker_pool(jobs, scheduler)  # one pool for every generation
        if pool is not None:
            stack.enter_context(pool)
        return tune_study(validated, data, out_dir, jobs, scheduler, say, pool)
