"""Executing one run or one design, wherever it is sent (``acstudy.dispatch`` sends lists of
them to this process, a pool of worker processes or a Dask cluster).

Workers receive declarations (the parsed study file and a run id), never built objects; each
builds its own ``Workspace`` (kept in its worker-local memo across the runs it is given, one at
a time), loads the cached models and designs, and writes its own trace and run record atomically.
A run that fails is recorded with its reason; the others go on. This module's source is part of
every run's hash (``acstudy.graph``); where the tasks go is not.
"""

from __future__ import annotations

import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from acstudy.blas import one_blas_thread
from acstudy.cache import digest, result_path
from acstudy.results import write_json, write_trace
from acstudy.simulate import RunFailure, simulate
from acstudy.workspace import Workspace


@dataclass(frozen=True)
class StudyTask:
    """What a worker receives: the parsed study, where it came from, where to write."""

    data: dict[str, Any]
    study_path: str
    out_dir: str

    @property
    def workspace_key(self) -> str:
        return digest(self.data, self.study_path, self.out_dir)


@dataclass(frozen=True)
class RunTask(StudyTask):
    """One run of the study."""

    run_id: str


@dataclass(frozen=True)
class DesignTask(StudyTask):
    """One controller's design for a scenario, on the variant it is designed on."""

    controller: str
    scenario: str
    variant: str


def workspace_for(task: StudyTask, memo: dict[str, Any]) -> Workspace:
    """The task's workspace from ``memo`` (one kept: the last study's), built when missing."""
    key = task.workspace_key
    if key not in memo:
        memo.clear()
        memo[key] = Workspace(task.data, Path(task.study_path), Path(task.out_dir))
    return memo[key]


def base_record(ws: Workspace, spec) -> dict[str, Any]:
    return {"run_id": spec.run_id, "controller": spec.controller, "scenario": spec.scenario,
            "variant": spec.variant, "seed": spec.seed, "hash": ws.run_hash(spec),
            "metrics_hash": ws.metrics_hash()}


def execute_run(task: RunTask, memo: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run one run in this process; returns (and writes) its record. Never raises for a run
    failure: the reason goes into the record. Raises OSError when the results cannot be written
    (a full disk): that stops the study. ``memo``: a dict kept across calls in one process.

    BLAS runs on one thread for the whole run (building the controller and estimators from
    their cached designs, the trim, the loop, the metrics), libraries the run loads included
    (``acstudy.blas``): a run's last digits do not depend on the executor (a pool worker, a Dask
    worker, this process) or on whether it is the first run of its process."""
    with one_blas_thread():
        return _execute_run(task, memo)


def _execute_run(task: RunTask, memo: dict[str, Any] | None) -> dict[str, Any]:
    ws = workspace_for(task, {} if memo is None else memo)
    spec = next(r for r in ws.study.runs if r.run_id == task.run_id)
    ws.release_models(ws.models_needed([spec]))  # a worker holds only the models this run uses
    out_dir = Path(task.out_dir)
    record = base_record(ws, spec) | {"trace": f"traces/{spec.run_id}.parquet"}
    trace = None
    try:
        setup = ws.setup(spec)
        point = ws.initial_point(spec.scenario, spec.variant)
        try:
            design_on = ws.design_variant(spec.controller, spec.variant)
            design_point = ws.initial_point(spec.scenario, design_on)
            estimators = ws.estimators(spec.controller, spec.scenario, design_point, design_on)
            controller = ws.controller(spec.controller, spec.scenario, design_point,
                                       estimators, design_on)
        except Exception as exc:
            raise RunFailure(f"controller {spec.controller!r} could not be built: "
                             f"{type(exc).__name__}: {exc}", 0.0) from exc
        outcome = simulate(ws.variant_plant(spec.variant), controller, setup, point, estimators)
        summary = getattr(controller, "design_summary", None)
        if summary is not None:  # after the run: the design exists whenever it was made
            record["design"] = {str(k): float(v) for k, v in summary().items()}
        digest = getattr(controller, "design_digest", None)
        if digest is not None:  # a hash of the design, equal where the design is reproduced
            record["design_digest"] = str(digest())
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
        meta = {k: record[k] for k in ("run_id", "controller", "scenario", "variant", "seed",
                                       "status")}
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


def execute_design(task: DesignTask, memo: dict[str, Any] | None = None) -> str | None:
    """Make (or load) the task's design into the results directory's design cache, on one BLAS
    thread as a run; None, or why the controller cannot be built (its initial point cannot be
    trimmed, the design fails). Raises OSError (a full disk is not the controller's failure)."""
    with one_blas_thread():
        ws = workspace_for(task, {} if memo is None else memo)
        try:
            ws.controller(task.controller, task.scenario, variant=task.variant)
        except RunFailure as exc:
            return str(exc)
        except OSError:
            raise
        except Exception as exc:
            return (f"controller {task.controller!r} could not be built: "
                    f"{type(exc).__name__}: {exc}")
    return None
