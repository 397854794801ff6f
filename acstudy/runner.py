"""Run a whole study: build and cache design models, design each controller once, run every
(controller x scenario x variant x seed) through ``acstudy.dispatch``, write the summary, the
report and the recording.

A run whose record matches its declaration hash, and whose trace is the one written (SHA-256),
is skipped on a rerun (unless ``force``). A run that fails is recorded with its reason; the
others go on. One ``acstudy run`` at a time holds a results directory (a lock), and removes the
temporaries an interrupted run left there.
"""

from __future__ import annotations

import errno
import time
from collections import deque
from collections.abc import Callable
from contextlib import closing
from pathlib import Path
from typing import Any

from acstudy import dispatch, execute
from acstudy.atomic import atomic_write_text, remove_stale_temps
from acstudy.blas import one_blas_thread
from acstudy.designs import Design, design_done, design_of, design_started, design_tasks
from acstudy.model_steps import ModelSteps
from acstudy.plugins import Registry, default_registry
from acstudy.progress import Event, duration, run_line
from acstudy.records import complete_record, failed_record, outputs_stamp, write_summary
from acstudy.results import lock_results
from acstudy.study import RunSpec, load_study, parse_toml
from acstudy.workers import WorkerPool
from acstudy.workspace import Workspace


def run_study(study_path: Path | str, out_root: Path | str, *, jobs: int = 1,
              scheduler: str | None = None,
              force: bool = False,
              progress: Callable[..., None] | None = None) -> int:
    """Run a study into ``out_root/<name>/``; returns 0 if every run is ok, else 1.

    Raises StudyError (nothing run) when the study file is invalid, ResultsBusy (nothing run)
    when another process holds the results directory, OSError when results cannot be written
    (files already there are left as they were). ``progress(message, done=None, total=None)``
    is told what happens (done/total count finished runs; the messages are
    ``acstudy.progress.Event``s, which also say what happened to a display). Everything runs on
    one BLAS thread per process (``acstudy.blas``).
    """
    say = progress or (lambda message, done=None, total=None: None)
    study_path, out_root = Path(study_path), Path(out_root)
    registry = default_registry()
    load_study(study_path, registry)  # full validation, plant signal names included
    data = parse_toml(study_path)
    study_path = study_path.resolve()
    out_dir = (out_root / data["name"]).resolve()
    with lock_results(out_dir):
        stale = remove_stale_temps(out_dir)
        if stale:
            say(f"removed {len(stale)} temporary files left by an interrupted run")
        with one_blas_thread():  # designs, runs and the workers started for them
            return _run_locked(data, study_path, out_dir, registry, jobs, scheduler, force,
                               say)


def _parallel(jobs: int, scheduler: str | None) -> int | None:
    """How many runs go at once (None: a remote cluster's, unknown here)."""
    if scheduler is None:
        return max(jobs, 1)
    return dispatch.local_workers(scheduler)


def progress_line(done: int, failed: int, total: int, parallel: int | None,
                  started: float) -> str:
    """``done/total, F failed, R running, about T left`` (the time left extrapolated from the
    mean wall time per finished run; ``started`` a time.monotonic() reading)."""
    remaining = total - done
    parts = [f"{done}/{total}", f"{failed} failed"]
    if parallel is not None:
        parts.append(f"{min(parallel, remaining)} running")
    if remaining:
        left = (time.monotonic() - started) / done * remaining
        parts.append(f"about {left / 60:.0f} min left" if left >= 90 else
                     f"about {left:.0f} s left")
    return ", ".join(parts)


_DISK_ERRORS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EIO)


def _raise_if_disk_error(exc: Exception) -> None:
    """A full or failing disk stops the study (it is not one component's failure)."""
    if isinstance(exc, OSError) and exc.errno in _DISK_ERRORS:
        raise exc


def _run_locked(data: dict[str, Any], study_path: Path, out_dir: Path, registry: Registry,
                jobs: int, scheduler: str | None, force: bool, say: Callable[..., None]) -> int:
    ws = Workspace(data, study_path, out_dir, registry)
    tasks_of = {spec.run_id: execute.RunTask(data, str(study_path), str(out_dir), spec.run_id)
                for spec in ws.study.runs}
    memo: dict[str, Any] = {}  # inline runs reuse this workspace
    if ws.study.runs:
        memo[tasks_of[ws.study.runs[0].run_id].workspace_key] = ws

    complete = {} if force else {spec.run_id: record for spec in ws.study.runs
                                 if (record := complete_record(ws, spec, out_dir)) is not None}
    # started now: its workers import, and build the study's workspace and plant, while the
    # models are built here
    pool = None
    if len(complete) < len(ws.study.runs):
        pool = dispatch.worker_pool(jobs, scheduler, tasks_of[ws.study.runs[0].run_id])
    try:
        return _run_rest(ws, data, out_dir, registry, jobs, scheduler, say, tasks_of, memo,
                         complete, pool)
    finally:
        if pool is not None:
            pool.close()


def _run_rest(ws: Workspace, data: dict[str, Any], out_dir: Path, registry: Registry,
              jobs: int, scheduler: str | None, say: Callable[..., None],
              tasks_of: dict[str, execute.RunTask], memo: dict[str, Any],
              complete: dict[str, dict[str, Any]], pool: WorkerPool | None) -> int:
    records: dict[str, dict[str, Any]] = {}
    to_run: list[tuple[RunSpec, Design]] = []
    for spec in ws.study.runs:
        if spec.run_id in complete:
            records[spec.run_id] = complete[spec.run_id]
        else:
            to_run.append((spec, (spec.controller, spec.scenario,
                                  ws.design_variant(spec.controller, spec.variant))))
    _design_and_run(ws, to_run, records, jobs, scheduler, say, tasks_of, memo, pool, out_dir)
    if pool is not None:
        pool.close()  # the workers' memory is free for the report

    ordered = [records[spec.run_id] for spec in ws.study.runs]
    say(Event("writing the summary (metrics, manifest)", "writing"))
    write_summary(ws, ordered, registry, out_dir)
    stamp = outputs_stamp(out_dir, registry)
    stamp_path = out_dir / "cache" / "outputs.stamp"
    if not (stamp_path.is_file() and stamp_path.read_text() == stamp
            and (out_dir / "recording.rrd").is_file() and (out_dir / "report.md").is_file()):
        from acstudy.report import build_report
        from acstudy.traces import write_recording
        say(Event("writing the report and the recording", "writing"))
        write_recording(out_dir)
        build_report(out_dir)
        atomic_write_text(stamp_path, stamp)
    return 0 if all(r["status"] == "ok" for r in ordered) else 1


def _design_and_run(ws: Workspace, to_run: list[tuple[RunSpec, Design]],
                    records: dict[str, dict[str, Any]], jobs: int, scheduler: str | None,
                    say: Callable[..., None], tasks_of: dict[str, execute.RunTask],
                    memo: dict[str, Any], pool: WorkerPool | None, out_dir: Path) -> None:
    """Every design ``to_run`` needs, each queued once its models are built here
    (``acstudy.model_steps``, while the workers compute) ahead of the runs queued, then each
    design's runs as soon as it is made, in one list of tasks (``acstudy.designs``); the
    records into ``records``."""
    parallel = _parallel(jobs, scheduler)
    tasks, reasons = design_tasks(ws, list(dict.fromkeys(design for _, design in to_run)), say)
    runs_of: dict[Design, list[RunSpec]] = {}
    for spec, design in to_run:
        if design in reasons:
            records[spec.run_id] = failed_record(ws, spec, reasons[design], out_dir)
        else:
            runs_of.setdefault(design, []).append(spec)
    queue: deque[execute.StudyTask] = deque()
    designing = len(tasks)

    def ready(task: execute.DesignTask) -> None:
        """Queued before every run (the designs hold up the rest of the study)."""
        queue.insert(sum(isinstance(t, execute.DesignTask) for t in queue), task)
        if not starts:  # a cluster starts them as it can: each is timed from its submission
            on_start(task)

    def broken(task: execute.DesignTask, reason: str) -> None:
        nonlocal designing
        designing -= 1
        for spec in runs_of[design_of(task)]:
            finished(spec, failed_record(ws, spec, reason, out_dir))
    models = ModelSteps(ws, [(task, ws.models_needed(runs_of[design_of(task)]))
                             for task in tasks], ready, broken, say, _raise_if_disk_error)
    total = sum(len(specs) for specs in runs_of.values())
    skipped = len(ws.study.runs) - total
    starts = scheduler is None  # in this process and on the pool: started events
    say(Event(f"{total} run{'' if total == 1 else 's'} to do ({skipped} already complete or "
              "failed before running)", "runs-started", total=total, parallel=parallel,
              starts=starts), done=0, total=total)
    started_at: dict[Any, float] = {}

    def on_start(task: execute.StudyTask) -> None:
        if isinstance(task, execute.DesignTask):
            started_at[design_of(task)] = time.monotonic()
            design_started(design_of(task), say)
        else:
            started_at[task.run_id] = time.monotonic()
            say(Event(f"run {task.run_id}: started", "run-started", run_id=task.run_id))
    done = failed = 0
    begun = time.monotonic()

    def finished(spec: RunSpec, record: dict[str, Any]) -> None:
        nonlocal done, failed
        records[spec.run_id] = record
        done, failed = done + 1, failed + (record["status"] != "ok")
        since = started_at.pop(spec.run_id, None)
        seconds = None if since is None or not starts else time.monotonic() - since
        say(Event(run_line(spec.run_id, record["status"], seconds, record.get("reason"))
                  + f" [{progress_line(done, failed, total, parallel, begun)}]",
                  "run-done", run_id=spec.run_id, status=record["status"],
                  reason=record.get("reason"), seconds=seconds, done=done, failed=failed,
                  total=total), done=done, total=total)
    specs = {spec.run_id: spec for design_runs in runs_of.values() for spec in design_runs}
    with closing(dispatch.execute(dispatch.execute_task, queue, jobs, scheduler, memo, say,
                                  pool, on_start, models.step)) as outcomes:  # closing stops
        for task, ok, value in outcomes:  # busy workers
            if isinstance(task, execute.DesignTask):
                design = design_of(task)
                reason = design_done(design, ok, value,
                                     time.monotonic() - started_at.pop(design), say,
                                     _raise_if_disk_error)
                designing -= 1
                if designing == 0:
                    ws.release_models()  # designs are cached: each run loads what it uses
                for spec in runs_of[design]:
                    if reason is None:
                        queue.append(tasks_of[spec.run_id])
                    else:
                        finished(spec, failed_record(ws, spec, reason, out_dir))
                continue
            spec = specs[task.run_id]
            if ok:
                record = value
            elif isinstance(value, OSError):  # results cannot be written: stop the study
                raise value
            else:  # the worker died, or the run could not even be set up
                record = failed_record(ws, spec, f"worker failed: {type(value).__name__}: "
                                                  f"{value}", out_dir)
            finished(spec, record)
