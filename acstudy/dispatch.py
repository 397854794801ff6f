"""Sending runs and designs (``acstudy.execute``) to where they are computed: this process, a
pool of worker processes (``acstudy.workers``) or a Dask cluster, as one list whose tasks
start in their order and may be added to while the results come in (a design's runs, once it
is made).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from acstudy import execute as execution  # the function execute is this module's
from acstudy.execute import StudyTask
from acstudy.workers import WorkerPool, run_unordered


def execute_task(task: StudyTask, memo: dict[str, Any] | None = None) -> Any:
    """``acstudy.execute.execute_design`` of a ``DesignTask``, ``execute_run`` of a
    ``RunTask``: one task list can hold both."""
    if isinstance(task, execution.DesignTask):
        return execution.execute_design(task, memo)
    return execution.execute_run(task, memo)


class WorkerSetupError(RuntimeError):
    """A Dask worker that cannot run a task: it does not see the study or its results."""


def _on_dask_worker(fn: Callable[[Any, dict], Any], task: StudyTask) -> Any:
    """``fn(task, memo)`` (``execute_run``, ``execute_design``) on a Dask worker, with a memo
    kept on that worker. The worker reads the study's folder and the results directory (the
    cached designs and models) at the paths the client gave, and writes there: a shared file
    system."""
    from distributed import get_worker
    worker = get_worker()
    for path, what in ((Path(task.study_path).parent, "the study's folder"),
                       (Path(task.out_dir) / "cache", "the results directory's cache")):
        if not path.is_dir():
            raise WorkerSetupError(
                f"Dask worker {worker.address} does not see {what} {path}: workers need the "
                "study's folder and the results directory at the same absolute paths as the "
                "client (a shared file system), and the same package versions")
    if not hasattr(worker, "acstudy_memo"):
        worker.acstudy_memo = {}
    return fn(task, worker.acstudy_memo)


LOCAL_PREFIX = "local:"


def local_workers(scheduler: str) -> int | None:
    """N of ``local:N`` (a LocalCluster of N worker processes), else None; ValueError for a
    malformed one."""
    if not scheduler.startswith(LOCAL_PREFIX):
        return None
    count = scheduler[len(LOCAL_PREFIX):]
    if not (count.isdigit() and 1 <= int(count) <= 256):
        raise ValueError(f"{scheduler!r}: expected local:N with N a number of workers, 1-256")
    return int(count)


def _on_dask(fn: Callable[[Any, dict], Any], tasks: deque[StudyTask], scheduler: str,
             say: Callable[[str], None]) -> Iterator[tuple[StudyTask, bool, Any]]:
    from distributed import Client, LocalCluster, as_completed
    workers = local_workers(scheduler)
    with ExitStack() as stack:
        if workers is not None:
            cluster = stack.enter_context(LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True,
                dashboard_address=":0"))
            say(f"local Dask cluster of {workers} workers, dashboard {cluster.dashboard_link}")
            client = stack.enter_context(Client(cluster))
        else:
            client = stack.enter_context(Client(scheduler))
        futures: dict[Any, StudyTask] = {}
        finished = as_completed()

        def submit_queued() -> None:
            while tasks:
                task = tasks.popleft()
                future = client.submit(_on_dask_worker, fn, task, pure=False)
                futures[future] = task
                finished.add(future)
        submit_queued()
        for future in finished:
            error = future.exception()
            yield futures.pop(future), error is None, error or future.result()
            submit_queued()


def warm_up(task: StudyTask | None, memo: dict[str, Any]) -> None:
    """What every worker of a pool does first, while the main process goes on: import the
    core and every installed plugin; given one of a study's tasks, also build that study's
    workspace and nominal plant (the imports of its components, its code fingerprints, the
    plant's anchor), kept in ``memo`` for the study's tasks."""
    from acstudy.plugins import default_registry
    default_registry().load_all()
    if task is not None:
        execution.workspace_for(task, memo).plant


def worker_pool(jobs: int, scheduler: str | None,
                study_task: StudyTask | None = None) -> WorkerPool | None:
    """The pool of worker processes ``execute`` uses for ``jobs`` > 1 without a scheduler
    (started now, warming up for ``study_task``'s study when given), else None; close it after
    the last ``execute``."""
    return WorkerPool(jobs, warm_up, study_task) if scheduler is None and jobs > 1 else None


def execute(fn: Callable[[Any, dict], Any], tasks: Iterable[StudyTask], jobs: int,
            scheduler: str | None, memo: dict[str, Any],
            say: Callable[[str], None] = lambda message: None,
            pool: WorkerPool | None = None,
            on_start: Callable[[StudyTask], None] = lambda task: None,
            idle: Callable[[], bool] = lambda: False,
            ) -> Iterator[tuple[StudyTask, bool, Any]]:
    """``fn(task, memo)`` (``execute_run``, ``execute_design`` or ``execute_task``) for every
    task, in their order: in this process (``jobs`` 1, reusing ``memo``), on a pool of worker
    processes (``pool``, kept by the caller across calls, or one started for this call), or on
    a Dask cluster (``scheduler`` an address, or ``local:N`` for a LocalCluster started here);
    yields ``(task, True, result)`` or ``(task, False, exception)`` as each finishes. ``tasks``
    given as a deque may grow while the results are read (a design's runs, once it is made).
    ``on_start(task)`` is called as a task starts, in this process and on the pool (a Dask
    cluster picks the order itself). ``idle()`` is this process's own work in steps, which may
    add tasks: called until it returns False, on a pool while no result is waiting, else
    before any task starts."""
    queue = tasks if isinstance(tasks, deque) else deque(tasks)
    if scheduler is not None or jobs <= 1:
        while idle():
            pass
    if scheduler is not None:
        yield from _on_dask(fn, queue, scheduler, say)
    elif jobs <= 1:
        while queue:
            task = queue.popleft()
            on_start(task)
            try:
                result = fn(task, memo)
            except Exception as exc:  # KeyboardInterrupt stops the study at once
                yield task, False, exc
            else:
                yield task, True, result
    elif pool is not None:
        yield from pool.run_unordered(fn, queue, on_start, idle)
    else:
        yield from run_unordered(fn, queue, jobs, on_start, idle)
