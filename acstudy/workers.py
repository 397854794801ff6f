"""A pool of worker processes for ``acstudy run -j N`` that survives the death of a worker.

Each worker runs one call at a time. A worker that dies (killed, out of memory, a crash in a
plugin's C code) fails only the call it was running, with :class:`WorkerDied`, and is replaced;
the other calls go on. Workers exit when the process that started them dies (Linux
``PR_SET_PDEATHSIG``, and a thread that polls the parent pid elsewhere), so killing ``acstudy``
leaves no orphan computing on.
"""

from __future__ import annotations

import ctypes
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
        except (EOFError, OSError):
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


def run_unordered(fn: Callable[[Any, dict], Any], tasks: Iterable[Any], jobs: int
                  ) -> Iterator[tuple[Any, bool, Any]]:
    """Run ``fn(task, memo)`` for every task on ``jobs`` worker processes (spawned; ``memo`` a
    dict each worker keeps across its calls, for what they share); yields
    ``(task, True, result)`` or ``(task, False, exception)`` as each finishes. A dead worker's
    task yields a :class:`WorkerDied`. Closing the iterator stops the workers."""
    context = get_context("spawn")
    queue = deque(tasks)
    workers: list[_Worker] = []

    def start() -> _Worker:
        ours, theirs = context.Pipe()
        process = context.Process(target=_serve, args=(theirs, os.getpid()), daemon=True,
                                  name="acstudy-worker")
        process.start()
        theirs.close()
        return _Worker(process, ours)

    try:
        while queue or any(w.busy for w in workers):
            while queue and len(workers) < jobs:
                workers.append(start())
            for worker in workers:
                if queue and not worker.busy:
                    worker.task = queue.popleft()
                    worker.connection.send((fn, worker.task))
                    worker.busy = True
            busy = [w for w in workers if w.busy]
            ready = set(wait([w.connection for w in busy] + [w.process.sentinel for w in busy]))
            for worker in busy:
                if worker.connection in ready:
                    try:
                        ok, value = worker.connection.recv()
                    except (EOFError, OSError):
                        pass  # died while replying: handled as a dead worker below
                    else:
                        worker.busy = False
                        yield worker.task, ok, value
                        continue
                if worker.process.sentinel in ready or not worker.process.is_alive():
                    worker.process.join()
                    code = worker.process.exitcode
                    how = f"signal {-code}" if code is not None and code < 0 else f"code {code}"
                    workers.remove(worker)
                    worker.connection.close()
                    yield worker.task, False, WorkerDied(f"worker process exited ({how})")
    finally:
        _stop(workers)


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
