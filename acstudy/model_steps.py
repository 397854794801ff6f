"""The design models of a study, built in this process one step at a time while the workers
design and run (``acstudy.runner``): each pending design is queued as soon as the models it uses
(directly, through other models or through its estimators) are built, the designs that use no
model first, the others in study order; then every model's report fragment is written
(``models/<name>.md``, the report's model section, with its figures).

Each model is built, and each fragment written, in a background thread: a step waits for it at
most ``POLL`` seconds, so that the caller hands out the workers' results and tasks meanwhile (a
model takes up to a few seconds to build; the workers would wait for it). An interrupted study
exits once the model being built is built and cached (the thread cannot be stopped halfway).

A model that cannot be built fails the designs that use it (their runs are recorded as failed,
the others go on); a report fragment that cannot be written is told and left out of the report.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Generator, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor, wait
from typing import Any

from acstudy.atomic import atomic_write_text
from acstudy.cache import REPORT_SUFFIX, cached_report, result_path
from acstudy.progress import Event, duration
from acstudy.protocols import ReportingModel
from acstudy.workspace import Workspace

POLL = 0.05  # s: the longest a step waits for the background thread


class ModelSteps:
    """``step()`` advances the steps (models built and report fragments written in the
    background) until a design is queued or failed, a fragment is written, or ``POLL`` s
    have passed, and says whether steps are left;
    ``ready(task)`` is called with each design task whose models are built, ``broken(task,
    reason)`` with each one a model of which failed. Every callback, and ``say``, is called
    in the thread that calls ``step``."""

    def __init__(self, ws: Workspace, designs: Sequence[tuple[Any, set[str]]],
                 ready: Callable[[Any], None], broken: Callable[[Any, str], None],
                 say: Callable[..., None],
                 raise_if_disk_error: Callable[[Exception], None]) -> None:
        """``designs``: (design task, the names of the models it uses) pairs."""
        self.ws, self.say, self._raise = ws, say, raise_if_disk_error
        self._ready, self._broken = ready, broken
        self.errors: dict[str, str] = {}
        self._built: set[str] = set()
        self._steps = self._all(sorted(designs, key=lambda d: bool(d[1])))
        self._thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="acstudy-models")

    def step(self) -> bool:
        """Advance the steps (see the class doc); False when none is left."""
        if next(self._steps, None) is not None:
            return True
        self._thread.shutdown()
        return False

    def _in_background(self, fn: Callable[..., Any], *args: Any) -> Generator[bool, None, Any]:
        """``fn(*args)`` in the background thread, yielding every ``POLL`` s until it returns;
        its value (or its exception, raised here)."""
        future = self._thread.submit(fn, *args)
        while not wait([future], timeout=POLL).done:
            yield True
        return future.result()

    def _all(self, designs: list[tuple[Any, set[str]]]) -> Iterator[bool]:
        order = self.ws.study.model_order()
        for task, models in designs:
            for name in (m for m in order if m in models):
                if name not in self._built and name not in self.errors:
                    yield from self._build(name)
            failed = [self.errors[m] for m in order if m in models and m in self.errors]
            if failed:
                self._broken(task, "; ".join(failed))
            else:
                self._ready(task)
            yield True
        for name in order:
            if name in self.errors or self._fragment_current(name):
                continue
            if name not in self._built:
                yield from self._build(name)
            if name not in self.errors:
                yield from self._write_fragment(name)
                yield True

    def _stamp(self, name: str) -> str:
        return f"<!-- model {name} {self.ws.model_keys[name]} -->\n"

    def _fragment(self, name: str):
        return result_path(self.ws.out_dir, "models", f"{name}.md")

    def _fragment_current(self, name: str) -> bool:
        fragment = self._fragment(name)
        return fragment.is_file() and fragment.read_text().startswith(self._stamp(name))

    def _build(self, name: str) -> Generator[bool, None, None]:
        step = f"model {name}"
        self.say(Event(f"{step}: building (or loading from cache)", "step-started", name=step))
        begun = time.monotonic()
        try:
            yield from self._in_background(self.ws.model, name)
        except Exception as exc:
            self._raise(exc)
            self.errors[name] = f"model {name!r} could not be built: {type(exc).__name__}: {exc}"
            self.say(Event(self.errors[name], "step-failed", name=step,
                           seconds=time.monotonic() - begun, reason=self.errors[name]))
            return
        self._built.add(name)
        seconds = time.monotonic() - begun
        self.say(Event(f"{step}: ready in {duration(seconds)}", "step-done", name=step,
                       seconds=seconds))

    def _write_fragment(self, name: str) -> Generator[bool, None, None]:
        """The report fragment of a ReportingModel (none for another model)."""
        try:
            yield from self._in_background(self._fragment_text, name)
        except Exception as exc:
            self._raise(exc)
            reason = f"model {name!r}: its report could not be written: " \
                     f"{type(exc).__name__}: {exc}"
            self.say(Event(reason, "step-failed", name=f"model {name} report", seconds=0.0,
                           reason=reason))

    def _fragment_text(self, name: str) -> None:
        ws = self.ws
        model = ws.model(name)
        if isinstance(model, ReportingModel):
            shared = ws.shared_entry("models", name, ws.model_keys[name] + REPORT_SUFFIX)
            text = cached_report(ws.out_dir / "models", model.report, shared)
            atomic_write_text(self._fragment(name), self._stamp(name) + text)
