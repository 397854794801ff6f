"""The design models of a study, built in this process one step at a time while the workers
design and run (``acstudy.runner``): each pending design is queued as soon as the models it uses
(directly, through other models or through its estimators) are built, the designs that use no
model first, the others in study order; then every model's report fragment is written
(``models/<name>.md``, the report's model section, with its figures).

A model that cannot be built fails the designs that use it (their runs are recorded as failed,
the others go on); a report fragment that cannot be written is told and left out of the report.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from acstudy.atomic import atomic_write_text
from acstudy.cache import REPORT_SUFFIX, cached_report, result_path
from acstudy.progress import Event, duration
from acstudy.protocols import ReportingModel
from acstudy.workspace import Workspace


class ModelSteps:
    """``step()`` does the next step (one model built, or one report fragment written) and says
    whether steps are left; ``ready(task)`` is called with each design task whose models are
    built, ``broken(task, reason)`` with each one a model of which failed."""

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

    def step(self) -> bool:
        """Do the next step; False when none is left."""
        return next(self._steps, None) is not None

    def _all(self, designs: list[tuple[Any, set[str]]]) -> Iterator[bool]:
        order = self.ws.study.model_order()
        for task, models in designs:
            for name in (m for m in order if m in models):
                if name not in self._built and name not in self.errors:
                    self._build(name)
                    yield True
            failed = [self.errors[m] for m in order if m in models and m in self.errors]
            if failed:
                self._broken(task, "; ".join(failed))
            else:
                self._ready(task)
        for name in order:
            if name in self.errors or self._fragment_current(name):
                continue
            if name not in self._built:
                self._build(name)
                yield True
            if name not in self.errors:
                self._write_fragment(name)
                yield True

    def _stamp(self, name: str) -> str:
        return f"<!-- model {name} {self.ws.model_keys[name]} -->\n"

    def _fragment(self, name: str):
        return result_path(self.ws.out_dir, "models", f"{name}.md")

    def _fragment_current(self, name: str) -> bool:
        fragment = self._fragment(name)
        return fragment.is_file() and fragment.read_text().startswith(self._stamp(name))

    def _build(self, name: str) -> None:
        step = f"model {name}"
        self.say(Event(f"{step}: building (or loading from cache)", "step-started", name=step))
        begun = time.monotonic()
        try:
            self.ws.model(name)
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

    def _write_fragment(self, name: str) -> None:
        """The report fragment of a ReportingModel (none for another model)."""
        ws = self.ws
        try:
            model = ws.model(name)
            if not isinstance(model, ReportingModel):
                return
            shared = ws.shared_entry("models", name, ws.model_keys[name] + REPORT_SUFFIX)
            text = cached_report(ws.out_dir / "models", model.report, shared)
            atomic_write_text(self._fragment(name), self._stamp(name) + text)
        except Exception as exc:
            self._raise(exc)
            reason = f"model {name!r}: its report could not be written: " \
                     f"{type(exc).__name__}: {exc}"
            self.say(Event(reason, "step-failed", name=f"model {name} report", seconds=0.0,
                           reason=reason))
