"""Designing the controllers a study's pending runs need, each once (controller, scenario and
the variant it is designed on), before the runs and where the runs go: in this process
(``jobs`` 1), on the worker pool, or on the Dask cluster. Each design is written to the results
directory's design cache, where the runs find it.

The initial points the designs are made at are trimmed here first, one after another, so a
design's point, and so its cache key, does not depend on which worker made it.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from contextlib import closing
from typing import Any

from acstudy import execute
from acstudy.progress import Event, duration, first_line
from acstudy.simulate import RunFailure
from acstudy.workers import WorkerPool
from acstudy.workspace import Workspace

#: (controller, scenario, variant designed on)
Design = tuple[str, str, str]


def step_name(design: Design) -> str:
    controller, scenario, on = design
    return f"controller {controller} for {scenario}" + ("" if on == "nominal" else f" on {on}")


def _design(task: execute.DesignTask) -> Design:
    return task.controller, task.scenario, task.variant


def design_all(ws: Workspace, designs: list[Design], jobs: int, scheduler: str | None,
               memo: dict[str, Any], parallel: int | None, say: Callable[..., None],
               raise_if_disk_error: Callable[[Exception], None],
               pool: WorkerPool | None = None) -> dict[Design, str | None]:
    """Every design in ``designs`` made (or loaded from the cache); design -> None, or why the
    controller cannot be built. ``parallel``: designs at once (None: a remote cluster's);
    ``pool``: the worker processes to design on (as ``execute.execute``)."""
    reasons: dict[Design, str | None] = {}
    tasks: list[execute.DesignTask] = []
    for design in designs:
        controller, scenario, on = design
        begun = time.monotonic()
        try:
            ws.initial_point(scenario, on)
        except RunFailure as exc:  # the initial point cannot be trimmed
            reasons[design] = str(exc)
            name, seconds = step_name(design), time.monotonic() - begun
            say(Event(f"{name}: designing", "step-started", name=name))
            say(Event(f"{name}: failed after {duration(seconds)} ({first_line(str(exc))})",
                      "step-failed", name=name, seconds=seconds, reason=str(exc)))
            continue
        tasks.append(execute.DesignTask(ws.data, str(ws.study.path), str(ws.out_dir),
                                        controller, scenario, on))
    waiting, started_at = deque(_design(task) for task in tasks), {}

    def start_next() -> None:
        design = waiting.popleft()
        started_at[design] = time.monotonic()
        say(Event(f"{step_name(design)}: designing", "step-started", name=step_name(design)))
    for _ in range(len(waiting) if parallel is None else min(parallel, len(waiting))):
        start_next()
    with closing(execute.execute(execute.execute_design, tasks, jobs, scheduler, memo,
                                 say, pool)) as outcomes:
        for task, ok, value in outcomes:
            design = _design(task)
            if not ok:
                raise_if_disk_error(value)
                value = (f"controller {design[0]!r} could not be built: "
                         f"{type(value).__name__}: {value}")
            reasons[design] = value
            seconds = time.monotonic() - started_at.pop(design)
            name = step_name(design)
            if value is None:
                say(Event(f"{name}: designed in {duration(seconds)}", "step-done", name=name,
                          seconds=seconds))
            else:
                say(Event(f"{name}: failed after {duration(seconds)} ({first_line(value)})",
                          "step-failed", name=name, seconds=seconds, reason=value))
            if waiting:
                start_next()
    return reasons
