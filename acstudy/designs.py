"""The controller designs a study's pending runs need, each once (controller, scenario and the
variant it is designed on), as tasks for ``acstudy.dispatch`` beside the runs: the runner sends
them first and each design's runs once it is made, so the workers run the runs of the designs
made while others are still designing. Each design is written to the results directory's
design cache, where the runs find it.

The initial points the designs are made at are trimmed here first, one after another, so a
design's point, and so its cache key, does not depend on which worker made it.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from acstudy import execute
from acstudy.progress import Event, duration, first_line
from acstudy.simulate import RunFailure
from acstudy.workspace import Workspace

#: (controller, scenario, variant designed on)
Design = tuple[str, str, str]


def step_name(design: Design) -> str:
    controller, scenario, on = design
    return f"controller {controller} for {scenario}" + ("" if on == "nominal" else f" on {on}")


def design_of(task: execute.DesignTask) -> Design:
    return task.controller, task.scenario, task.variant


def design_tasks(ws: Workspace, designs: list[Design], say: Callable[..., None]
                 ) -> tuple[list[execute.DesignTask], dict[Design, str]]:
    """The tasks of the ``designs`` whose initial point is trimmed (here, in order), and why
    each other cannot be made (its failure told to ``say``)."""
    tasks, reasons = [], {}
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
    return tasks, reasons


def design_started(design: Design, say: Callable[..., None]) -> None:
    say(Event(f"{step_name(design)}: designing", "step-started", name=step_name(design)))


def design_done(design: Design, ok: bool, value, seconds: float, say: Callable[..., None],
                raise_if_disk_error: Callable[[Exception], None]) -> str | None:
    """The outcome of a design task (``execute.execute_design``'s return, or the exception
    ``ok`` False carries) told to ``say``: None, or why the controller cannot be built."""
    if not ok:
        raise_if_disk_error(value)
        value = (f"controller {design[0]!r} could not be built: "
                 f"{type(value).__name__}: {value}")
    name = step_name(design)
    if value is None:
        say(Event(f"{name}: designed in {duration(seconds)}", "step-done", name=name,
                  seconds=seconds))
    else:
        say(Event(f"{name}: failed after {duration(seconds)} ({first_line(value)})",
                  "step-failed", name=name, seconds=seconds, reason=value))
    return value
