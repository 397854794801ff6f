"""What ``acstudy run`` shows while a study runs, and at its end.

The runner reports through ``progress(message, done=None, total=None)``. Its messages are
:class:`Event` objects: ``str`` (the message a log shows) that also carry what happened, so a
display can follow the steps (models built, controllers designed) and the runs without parsing
text. Kinds and their fields (times in s, ``time.monotonic()`` differences):

- ``step-started`` ``name``; ``step-done`` ``name``, ``seconds``; ``step-failed`` ``name``,
  ``seconds``, ``reason``: a model built (or loaded from the cache), a controller designed;
- ``runs-started`` ``total`` (runs to do), ``parallel`` (runs at once, None when unknown),
  ``starts`` (whether ``run-started`` events follow: not on a Dask cluster, which picks the
  order itself);
- ``run-started`` ``run_id``; ``run-done`` ``run_id``, ``status``, ``reason``, ``seconds``
  (None without ``run-started``), ``done``, ``failed``, ``total``;
- ``writing``: the summary, report and recording are being written.

Any other message is a plain ``str``. Two displays: :class:`PlainDisplay` (one line per message
with the time since the start, for a pipe, CI or a log file) and :class:`LiveDisplay` (rich, on
a terminal: the steps and runs in progress with their elapsed times, the runs' bar, the time
left). The simulated time of a running run is not shown: the per-sample loop reports nothing.
From Python, as ``acstudy run`` does::

    with console_display() as show:
        results = acstudy.run("studies/lti-demo.toml", progress=show)
    show.finish(results)  # every failed run's reason, and the summary line
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any, TextIO


class Event(str):
    """A progress message (its text) with what happened: ``kind`` and ``fields``."""

    kind: str
    fields: Mapping[str, Any]

    def __new__(cls, text: str, kind: str, **fields: Any) -> Event:
        event = super().__new__(cls, text)
        event.kind, event.fields = kind, MappingProxyType(fields)
        return event


def first_line(text: str | None) -> str:
    """The first line of a reason (a failure's traceback tail stays in the run record)."""
    return (text or "").strip().split("\n", 1)[0]


def duration(seconds: float) -> str:
    """``8.1 s``, ``12 s``, ``3.5 min``."""
    if seconds < 10:
        return f"{seconds:.1f} s"
    return f"{seconds:.0f} s" if seconds < 90 else f"{seconds / 60:.1f} min"


def run_line(run_id: str, status: str, seconds: float | None, reason: str | None) -> str:
    """``run ID: ok in 2.1 s``, ``run ID: failed after 0.3 s (the reason's first line)``."""
    took = "" if seconds is None else f" {'in' if status == 'ok' else 'after'} {duration(seconds)}"
    reason = first_line(reason)
    return f"run {run_id}: {status}{took}" + (f" ({reason})" if reason else "")


def time_left(started: float, done: int, total: int, now: float) -> float | None:
    """s left, from the mean wall time per finished run since ``started`` (None before one)."""
    return (now - started) / done * (total - done) if done else None


def outcome_lines(results) -> list[str]:
    """One line per failed run (its id and the first line of its reason), then
    ``N runs: K ok, F failed; report: PATH``."""
    failed = results.failed
    lines = [f"failed {run_id}: {first_line(reason)}" for run_id, reason in failed.items()]
    total = len(results.runs)
    report = results.directory / "report.md"
    try:
        report = report.relative_to(Path.cwd())
    except ValueError:
        pass
    return [*lines, f"{total} runs: {total - len(failed)} ok, {len(failed)} failed; "
                    f"report: {report}"]


class PlainDisplay:
    """``[  12.3 s] message``, one line per message (its first line), on ``file``."""

    def __init__(self, file: TextIO):
        self.file, self.started = file, time.monotonic()

    def __call__(self, message: str, done: int | None = None, total: int | None = None):
        elapsed = time.monotonic() - self.started
        print(f"[{elapsed:6.1f} s] {first_line(message)}", file=self.file, flush=True)

    def __enter__(self) -> PlainDisplay:
        return self

    def __exit__(self, *exc_info) -> None:
        pass

    def finish(self, results) -> None:
        for line in outcome_lines(results):
            print(line, file=self.file, flush=True)


class LiveDisplay:
    """A rich live display on ``console`` (a terminal): finished steps and runs as lines
    above; below, each step and run in progress with its elapsed time, and the runs' bar with
    done, failed, running and the time left."""

    REFRESH = 4  # per s

    def __init__(self, console):
        from rich.live import Live
        self.console, self.started = console, time.monotonic()
        self.steps: dict[str, float] = {}  # in progress: name -> when it started
        self.running: dict[str, float] = {}  # run id -> when it started
        self.runs: dict[str, Any] | None = None  # the runs-started fields, then the counts
        self.writing: str | None = None  # what is being written at the end
        self.live = Live(console=console, get_renderable=self._render, transient=True,
                         refresh_per_second=self.REFRESH,
                         redirect_stdout=sys.stdout.isatty())  # else stdout stays where it goes

    def __enter__(self) -> LiveDisplay:
        self.live.start()
        return self

    def __exit__(self, *exc_info) -> None:
        self.live.stop()

    def __call__(self, message: str, done: int | None = None, total: int | None = None):
        now = time.monotonic()
        kind = getattr(message, "kind", None)
        fields = getattr(message, "fields", {})
        if kind == "step-started":
            self.steps[fields["name"]] = now
            self.live.refresh()
            return
        if kind in ("step-done", "step-failed"):
            self.steps.pop(fields["name"], None)
        elif kind == "runs-started":
            self.runs = {**fields, "done": 0, "failed": 0, "since": now}
        elif kind == "run-started":
            self.running[fields["run_id"]] = now
            self.live.refresh()
            return
        elif kind == "run-done":
            self.running.pop(fields["run_id"], None)
            if self.runs is not None:
                self.runs.update(done=fields["done"], failed=fields["failed"])
            message = run_line(fields["run_id"], fields["status"], fields["seconds"],
                               fields["reason"])  # the counts are on the bar
        elif kind == "writing":
            self.steps.pop(self.writing, None)
            self.writing = str(message)
            self.steps[self.writing] = now
        self.live.refresh()  # before the line: a print redraws the last rendering below it
        self._line(message, kind, fields, now)

    def _line(self, message: str, kind: str | None, fields: Mapping[str, Any], now: float):
        from rich.text import Text
        failed = kind == "step-failed" or (kind == "run-done" and fields["status"] != "ok")
        mark = {"step-done": ("✓ ", "green"), "run-done": ("✓ ", "green")}.get(kind, ("", ""))
        if failed:
            mark = ("✗ ", "bold red")
        text = Text(f"[{now - self.started:6.1f} s] ", style="dim")
        text.append(mark[0], style=mark[1])
        text.append(first_line(message), style="red" if failed else "")
        self.console.print(text, highlight=False)

    def _render(self):
        from rich.console import Group
        from rich.progress_bar import ProgressBar
        from rich.spinner import Spinner
        from rich.table import Table
        from rich.text import Text
        now = time.monotonic()
        grid = Table.grid(padding=(0, 1))
        grid.add_column(no_wrap=True)
        grid.add_column(no_wrap=True, justify="right", style="cyan")
        for name, since in tuple(self.steps.items()):  # the refresh thread reads these
            grid.add_row(Spinner("dots", text=name), duration(now - since))
        parts: list[Any] = [grid]
        if self.runs is not None:
            done, total, failed = self.runs["done"], self.runs["total"], self.runs["failed"]
            running: int | None = len(self.running)
            if not self.runs["starts"]:  # on a Dask cluster: as many as it runs at once
                parallel = self.runs["parallel"]
                running = None if parallel is None else min(parallel, total - done)
            left = time_left(self.runs["since"], done, total, now)
            bar = Table.grid(padding=(0, 1))
            bar.add_row(Text("runs", style="bold"),
                        ProgressBar(total=max(total, 1), completed=done, width=30),
                        Text(f"{done}/{total}"),
                        Text(f"{failed} failed", style="red" if failed else "dim"),
                        Text("" if running is None else f"{running} running"),
                        Text("" if left is None or done == total
                             else f"about {duration(left)} left", style="cyan"))
            parts.append(bar)
            runs = Table.grid(padding=(0, 1))
            runs.add_column(no_wrap=True)
            runs.add_column(no_wrap=True, justify="right", style="cyan")
            for run_id, since in tuple(self.running.items()):
                runs.add_row(Spinner("dots", text=run_id), duration(now - since))
            parts.append(runs)
        return Group(*parts)

    def finish(self, results) -> None:
        from rich.text import Text
        for line in outcome_lines(results):
            failed = line.startswith("failed ")
            self.console.print(Text(line, style="red" if failed else "bold"), highlight=False)


def console_display(file: TextIO | None = None) -> PlainDisplay | LiveDisplay:
    """The live display when ``file`` (default stderr) is a terminal, else plain lines (also
    with FORCE_COLOR set: a log gets lines, not a redrawn screen)."""
    from rich.console import Console
    stream = sys.stderr if file is None else file
    console = Console(file=stream)
    if getattr(stream, "isatty", lambda: False)() and not console.is_dumb_terminal:
        return LiveDisplay(console)
    return PlainDisplay(stream)
