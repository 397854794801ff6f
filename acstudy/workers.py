"""A pool of worker processes for ``acstudy run -j N`` that survives the death of a worker.

Each worker runs one call at a time. A worker that dies (killed, out of memory, a crash in a
plugin's C code) fails only the call it was running, with :class:`WorkerDied`, and is replaced;
the other calls go on. Workers exit when the process that started them dies (Linux
``PR_SET_PDEATHSIG``, and a thread that polls the parent pid elsewhere), so killing ``acstudy``
leaves no orphan computing on.
"""

from __future__ import annotations

import ctypes
import gc
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from multiprocessing import get_context
from multiprocessing.connection import Connection, wait
from typing import Any

PARENT_POLL = 0.5  # s, the fallback check that the parent is alive
_PR_SET_PDEATHSIG = 1


class WorkerDied(RuntimeError):
    """The worker process running a call exited before returning its result."""


def _exit_with_parent(parent: int) -> None:
    """Make this process exit as soon as ``parent`` is gone."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass

    def poll() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL)
        os._exit(1)
    if os.getppid() != parent:  # died before the death signal was armed
        os._exit(1)
    threading.Thread(target=poll, name="parent-watch", daemon=True).start()


def _serve(connection: Connection, parent: int) -> None:
    """A worker's loop: receive (fn, arg), call ``fn(arg, memo)`` with a dict the worker keeps
    across its calls, send back (True, result) or (False, exception)."""
    _exit_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides what Ctrl-C does
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))  # clean up temps
    memo: dict = {}
    while True:
        try:
            fn, arg = connection.recv()
        except (EOFError, OSError):  # the pool is closed: its close waits for this exit,
            gc.freeze()  # left unscanned by the exit's collections (0.7 s for a study's two)
            return
        try:
            reply = (True, fn(arg, memo))
        except Exception as exc:
            reply = (False, exc)
        try:
            connection.send(reply)
        except Exception as exc:  # the result or exception does not pickle
            connection.send((False, RuntimeError(f"{type(exc).__name__}: {exc}")))


@dataclass
class _Worker:
    process: Any
    connection: Connection
    task: Any = None
    busy: bool = False


_WARMING = object()  # the task of a worker still running the pool's warm-up call


class WorkerPool:
    """``jobs`` worker processes (spawned at once) kept across calls of
    :meth:`run_unordered`, each with the ``memo`` it keeps across its calls; a context
    manager: leaving it stops the workers. ``warm_up(warm_task, memo)``, when given, runs on
    every worker as soon as it starts (imports, plugin discovery, what the tasks to come share),
    while the caller goes on; what it raises is dropped (the tasks meet it again)."""

    def __init__(self, jobs: int, warm_up: Callable[[Any, dict], Any] | None = None,
                 warm_task: Any = None):
        self.jobs, self.warm_up, self.warm_task = jobs, warm_up, warm_task
        self._context = get_context("spawn")
        self._workers: list[_Worker] = []
        self._fill(warm=True)

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def close(self) -> None:
        """Stop every worker (a busy one is terminated)."""
        _stop(self._workers)
        self._workers.clear()

    def _fill(self, warm: bool = False) -> None:
        """Start workers up to ``jobs`` (a replacement is not warmed up: a warm-up that kills
        its worker fails the tasks instead of restarting forever)."""
        while len(self._workers) < self.jobs:
            ours, theirs = self._context.Pipe()
            process = self._context.Process(target=_serve, args=(theirs, os.getpid()),
                                            daemon=True, name="acstudy-worker")
            process.start()
            theirs.close()
            worker = _Worker(process, ours)
            if warm and self.warm_up is not None:
                ours.send((self.warm_up, self.warm_task))
                worker.task, worker.busy = _WARMING, True
            self._workers.append(worker)

    def run_unordered(self, fn: Callable[[Any, dict], Any], tasks: Iterable[Any],
                      on_start: Callable[[Any], None] = lambda task: None,
                      idle: Callable[[], bool] | None = None
                      ) -> Iterator[tuple[Any, bool, Any]]:
        """Run ``fn(task, memo)`` for every task on the workers, in their order; yields
        ``(task, True, result)`` or ``(task, False, exception)`` as each finishes.
        ``on_start(task)`` is called as a task goes to a worker. ``tasks`` given as a deque may
        grow while the results are read (a task appended is run after those before it). A
        dead worker's task yields a :class:`WorkerDied` and the worker is replaced. Closing the
        iterator early terminates the workers still running its tasks (they are replaced).
        ``idle()``, this process's own work in steps (it may add tasks), is called whenever no
        result is waiting, until it returns False."""
        queue = tasks if isinstance(tasks, deque) else deque(tasks)
        workers = self._workers
        pending = idle is not None
        try:
            while queue or pending or any(w.busy and w.task is not _WARMING for w in workers):
                self._fill()
                for worker in workers:
                    if queue and not worker.busy:
                        worker.task = queue.popleft()
                        on_start(worker.task)
                        worker.connection.send((fn, worker.task))
                        worker.busy = True
                busy = [w for w in workers if w.busy]
                ready = set(wait([w.connection for w in busy]
                                 + [w.process.sentinel for w in busy],
                                 timeout=0 if pending else None))
                if pending and not ready:
                    pending = idle()
                    continue
                for worker in busy:
                    if worker.connection in ready:
                        try:
                            ok, value = worker.connection.recv()
                        except (EOFError, OSError):
                            pass  # died while replying: handled as a dead worker below
                        else:
                            task, worker.task, worker.busy = worker.task, None, False
                            if task is not _WARMING:  # a failed warm-up shows in the tasks
                                yield task, ok, value
                            continue
                    if worker.process.sentinel in ready or not worker.process.is_alive():
                        worker.process.join()
                        code = worker.process.exitcode
                        how = f"signal {-code}" if code is not None and code < 0 \
                            else f"code {code}"
                        workers.remove(worker)
                        worker.connection.close()
                        if worker.task is not _WARMING:
                            yield worker.task, False, WorkerDied(
                                f"worker process exited ({how})")
        finally:
            stale = [w for w in workers if w.busy and w.task is not _WARMING]
            _stop(stale)
            for worker in stale:
                workers.remove(worker)


def run_unordered(fn: Callable[[Any, dict], Any], tasks: Iterable[Any], jobs: int,
                  on_start: Callable[[Any], None] = lambda task: None,
                  idle: Callable[[], bool] | None = None
                  ) -> Iterator[tuple[Any, bool, Any]]:
    """``WorkerPool(jobs).run_unordered(fn, tasks, on_start, idle)`` on a pool of its own,
    stopped after."""
    with WorkerPool(jobs) as pool:
        yield from pool.run_unordered(fn, tasks, on_start, idle)


def _stop(workers: list[_Worker]) -> None:
    for worker in workers:
        worker.connection.close()  # an idle worker sees EOF and returns
        if worker.busy and worker.process.is_alive():
            worker.process.terminate()
    for worker in workers:
        worker.process.join(5.0)
        if worker.process.is_alive():
            worker.process.kill()
            worker.process.join()
