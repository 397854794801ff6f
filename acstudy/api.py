"""Working from Python: run a study, check one, and read a results directory back.

    import acstudy
    results = acstudy.run("studies/lti-demo.toml", out="results")
    J = results.metrics.query("metric == 'J'").pivot_table(index="controller",
                                                           columns="scenario", values="value")
    trace = results.trace("pid-simc--steps--seed0")   # indexed by time, s
    trace.attrs["units"]["output/y1"]                  # 'V'

A study is given as a path (``str`` or ``os.PathLike``), as TOML text (a ``str`` holding a
newline) or as a dict (the parsed study). TOML text and dicts are written to the study's results
folder as ``OUT/<name>/source.toml``, the file that ``acstudy run`` reruns and the manifest
records; files the study names (a ``table`` CSV, the lti plant's ``.npz``) are then relative to
that folder, as they are to a study file's folder. Units are SI as stored (Pa, K, kg/s, W, s)
except the actuators' own (rpm, %); every trace column's unit is in ``.attrs["units"]``.
"""

from __future__ import annotations

import os
import tomllib
from collections.abc import Callable, Mapping, Sequence
from functools import cached_property
from pathlib import Path
from typing import Any

import pandas as pd

from acstudy.display import NOMINAL, run_variant
from acstudy.errors import StudyError, suggestion
from acstudy.results import ResultError, lock_results
from acstudy.stored import load_manifest, read_trace

__all__ = ["Results", "load", "run", "validate"]

#: where a study given as TOML text or as a dict is written, in its results folder
SOURCE_FILE = "source.toml"
#: the results root when none is given (as ``acstudy run``)
DEFAULT_OUT = Path("results")
#: how a study given as TOML text or as a dict is named in error messages
TEXT_LABEL, DICT_LABEL = "<string>", "<dict>"
RUN_COLUMNS = ("run_id", "controller", "scenario", "variant", "seed", "status", "reason")

StudyInput = str | os.PathLike | Mapping[str, Any]


def run(study: StudyInput, out: str | os.PathLike | None = None, jobs: int = 1,
        scheduler: str | None = None, force: bool = False, *,
        progress: Callable[..., None] | None = None) -> Results:
    """Run ``study`` into ``out/<name>/`` (``out`` default ``results``, as ``acstudy run``);
    returns its Results, also when some runs failed (``Results.failed`` has their reasons).

    ``jobs``: worker processes (>= 1); ``scheduler``: a Dask scheduler address
    ``tcp://HOST:PORT`` or ``local:N``; ``force``: rerun completed runs; ``progress(message,
    done=None, total=None)`` is told what happens (done/total count finished runs). A study
    given as TOML text or a dict is first written to ``out/<name>/source.toml`` (files it names
    are relative to that folder). Raises StudyError when the study is invalid (nothing run or
    written), ``acstudy.ResultsBusy`` when another process holds the results directory, OSError
    when results cannot be written."""
    from acstudy.atomic import atomic_write_text
    from acstudy.runner import run_study
    from acstudy.studyfile import parse_toml
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs: expected a number of worker processes >= 1, got {jobs!r}")
    out = DEFAULT_OUT if out is None else Path(out)
    if _is_path(study):
        path = Path(study)
    else:
        _, path, text = _checked(study, out)
        with lock_results(path.parent):  # never under a study another process is running
            if not (path.is_file() and path.read_text(encoding="utf-8") == text):
                atomic_write_text(path, text)
    run_study(path, out, jobs=jobs, scheduler=scheduler, force=force, progress=progress)
    return Results(out / parse_toml(path)["name"])


def validate(study: StudyInput, out: str | os.PathLike | None = None) -> tuple[str, ...]:
    """The run ids of ``study`` (controller x scenario x variant x seed, in run order) if it is
    valid; else StudyError, whose str is what ``acstudy validate`` prints: one line
    ``FILE: key.path: message`` per problem (FILE ``<string>`` or ``<dict>`` for a study given
    as TOML text or a dict, checked as written to ``out/<name>/``, see ``run``)."""
    from acstudy.plugins import default_registry
    from acstudy.study import load_study
    if _is_path(study):
        validated = load_study(Path(study), default_registry())
    else:
        validated, _, _ = _checked(study, DEFAULT_OUT if out is None else Path(out))
    return tuple(spec.run_id for spec in validated.runs)


def load(directory: str | os.PathLike) -> Results:
    """The results ``acstudy run`` wrote in ``directory`` (``OUT/<study name>``); ResultError
    when it is missing, not a results directory, or its manifest is damaged."""
    return Results(directory)


def _is_path(study: StudyInput) -> bool:
    """A path-like, or a str without a newline (TOML text of a study has several lines)."""
    return isinstance(study, os.PathLike) or (isinstance(study, str) and "\n" not in study)


def _checked(study: StudyInput, out: Path):
    """(the validated Study, ``out/<name>/source.toml``, its TOML text) of a study given as
    TOML text or a dict; StudyError naming ``<string>`` or ``<dict>``."""
    if isinstance(study, Mapping):
        label, data, text = DICT_LABEL, dict(study), None
    elif isinstance(study, str):
        label, data, text = TEXT_LABEL, _parse_text(study), study
    else:
        raise TypeError(f"study: expected a path, TOML text or a dict, got "
                        f"{type(study).__name__}")
    from acstudy.params import is_name
    from acstudy.plugins import default_registry
    from acstudy.study import validate_study
    name = data.get("name")
    path = (out / name if is_name(name) else out) / SOURCE_FILE
    try:
        validated = validate_study(data, path, default_registry())
        return validated, path, _toml_text(data) if text is None else text
    except StudyError as exc:
        raise StudyError(label, exc.errors) from None


def _parse_text(text: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(TEXT_LABEL, [("", f"TOML syntax error: {exc}")]) from None
    except (RecursionError, ValueError) as exc:  # nesting, or an integer too long to convert
        raise StudyError(TEXT_LABEL, [("", f"TOML value error: {exc}")]) from None


def _toml_text(data: dict[str, Any]) -> str:
    import tomli_w
    try:
        return tomli_w.dumps(data)
    except TypeError as exc:  # e.g. a numpy number: TOML has no such type
        raise StudyError(DICT_LABEL, [("", f"cannot be written as TOML: {exc} (give Python "
                                           "str, int, float, bool, list and dict values)")])


class Results:
    """A study's results directory read back. Tables are pandas DataFrames; metric values are
    in their ``unit`` column's unit, trace columns in ``.attrs["units"]``."""

    def __init__(self, directory: str | os.PathLike):
        self.directory = Path(directory).resolve()
        self._manifest = load_manifest(self.directory)

    def __repr__(self) -> str:
        return (f"Results({str(self.directory)!r}: {len(self._manifest['runs'])} runs, "
                f"{len(self.failed)} failed)")

    @cached_property
    def metrics(self) -> pd.DataFrame:
        """metrics.parquet: one row per run, metric and signal; columns run_id, controller,
        scenario, variant, seed, metric, signal, unit, value, relative (value / the baseline's
        on the same scenario, variant and seed; NaN without a baseline). Metric ``J``, the
        overall relative index, has value = relative."""
        path = self.directory / "metrics.parquet"
        try:
            return pd.read_parquet(path)
        except FileNotFoundError:
            raise ResultError(f"{path}: missing (rerun the study to write it)") from None
        except Exception as exc:  # pyarrow's errors on a damaged file
            raise ResultError(f"{path}: unreadable (damaged or truncated): {exc}") from None

    @property
    def relative(self) -> pd.DataFrame | None:
        """The relative indices (rows of ``metrics`` with a relative value; columns run_id,
        controller, scenario, variant, seed, metric, signal, relative, dimensionless), None in
        a study without a baseline."""
        if self._manifest.get("baseline") is None:
            return None
        rows = self.metrics[self.metrics["relative"].notna()]
        return rows.drop(columns=["unit", "value"]).reset_index(drop=True)

    @cached_property
    def runs(self) -> pd.DataFrame:
        """One row per run in run order: run_id, controller, scenario, variant, seed, status
        ("ok" or "failed"), reason (missing, NaN, for an ok run)."""
        rows = [{**{k: run.get(k) for k in RUN_COLUMNS}, "variant": run_variant(run)}
                for run in self._manifest["runs"]]
        return pd.DataFrame(rows, columns=list(RUN_COLUMNS))

    @property
    def failed(self) -> dict[str, str]:
        """run id -> reason, for every failed run (empty when all ran)."""
        return {run["run_id"]: run.get("reason") or "" for run in self._manifest["runs"]
                if run["status"] != "ok"}

    def trace(self, run_id: str) -> pd.DataFrame:
        """One run's logged signals: index ``time`` (s), columns ``group/signal`` (output,
        measurement, reference, input, command, disturbance, state, internal); ``.attrs
        ["units"]`` maps every column (and "time") to its unit. A failed run's trace ends where
        it failed; ValueError for a run that failed before simulating."""
        run = self._run(run_id)
        stored = read_trace(self.directory, run)
        if stored is None:
            raise ValueError(f"run {run_id!r} has no trace: it failed before simulating "
                             f"({run.get('reason')})")
        frame = pd.DataFrame(stored.columns, index=pd.Index(stored.time, name="time"))
        frame.attrs["units"] = {"time": "s",
                                **{column: stored.units.get(column, "") for column in frame}}
        return frame

    def design(self, controller: str, scenario: str | None = None) -> dict[str, float]:
        """What the controller's plugin reports of its design (its ``design_summary()``, as
        each run record's "design" keeps it: e.g. an H-inf design's gamma, an SMC's surface
        poles), for its design on the nominal plant at ``scenario``'s initial point. Empty for a
        controller whose plugin reports none (the PID's gains are its params, see the study).
        ``scenario`` may be left out when every scenario gives the same design."""
        self._check_name("controller", controller, self._manifest["controllers"])
        if scenario is not None:
            self._check_name("scenario", scenario, list(self._manifest.get("scenarios", {})))
        runs = [r for r in self._manifest["runs"] if r["controller"] == controller
                and scenario in (None, r["scenario"]) and r.get("design")]
        nominal = [r for r in runs if run_variant(r) == NOMINAL]
        designs: dict[str, dict[str, float]] = {}
        for r in nominal or runs:
            designs.setdefault(r["scenario"], r["design"])
        distinct = {tuple(sorted(d.items())) for d in designs.values()}
        if len(distinct) > 1:
            raise ValueError(f"controller {controller!r} has different designs on scenarios "
                             f"{', '.join(designs)}: pass scenario=")
        return dict(next(iter(designs.values()), {}))

    def controller(self, name: str, scenario: str):
        """Controller ``name`` as the runs of ``scenario`` on the nominal plant used it, rebuilt
        through its plugin from the design cache (``cache/``) of this directory, e.g.
        ``results.controller("hinf", "steps").to_statespace(p)``. Its design is never made
        again: ResultError when the cached design, or a design model it needs, is missing (as
        when the study file, the controller's declaration or the code changed since the runs:
        a design is cached under a hash of them), or when the rebuilt design is not the one the
        runs recorded. Its estimators are built as a run builds them."""
        import dataclasses

        from acstudy.cache import load_model
        from acstudy.studyfile import parse_toml
        from acstudy.workspace import Workspace
        self._check_name("controller", name, self._manifest["controllers"])
        self._check_name("scenario", scenario, list(self._manifest.get("scenarios", {})))
        path = self._study_file()
        ws = Workspace(parse_toml(path), path, self.directory, shared_cache=False)
        spec = next((s for s in ws.study.runs if s.controller == name
                     and s.scenario == scenario), None)
        if spec is None:
            raise ResultError(f"{path}: no longer runs controller {name!r} on scenario "
                              f"{scenario!r} (rerun the study)")
        for model in sorted(ws.models_needed([spec])):
            builder = ws.registry.get("model_builder", ws.study.decl.models[model].plugin
                                      ).factory(ws.study.params[f"models.{model}"])
            if load_model(builder, ws.model_dir(model)) is None:
                raise ResultError(f"{ws.model_dir(model)}: design model {model!r} of "
                                  f"controller {name!r} is not cached (missing or damaged; "
                                  "rerun the study to build it)")

        def missing():
            raise ResultError(f"{self.directory / 'cache' / 'controllers'}: no cached design "
                              f"of controller {name!r} for scenario {scenario!r} (its "
                              "declaration, design models or code changed since the runs, or "
                              "the cache was removed; rerun the study to design it)")
        context = ws.controller_context(name, scenario)
        cached = dataclasses.replace(context, design_cache=lambda build: context.design_cache(
            missing))
        component = ws.registry.get("controller", ws.study.decl.controllers[name].plugin)
        controller = component.factory(ws.study.params[f"controllers.{name}"], cached)
        recorded = {r["design_digest"] for r in self._manifest["runs"]
                    if r["controller"] == name and r["scenario"] == scenario
                    and run_variant(r) == NOMINAL and r.get("design_digest")}
        digest = getattr(controller, "design_digest", None)
        if recorded and digest is not None and digest() not in recorded:
            raise ResultError(f"{self.directory}: the cached design of controller {name!r} "
                              f"for scenario {scenario!r} is not the one its runs recorded "
                              "(rerun the study)")
        return controller

    def plot(self, run_ids: str | Sequence[str] | None = None, *, controller: str | None = None,
             scenario: str | None = None, signals: Sequence[str] | None = None):
        """A matplotlib Figure (no pyplot, safe without a display): one panel per signal, one
        line per run, the reference dashed where an output has one, in the stored units.

        Runs: ``run_ids`` (one or several), or those of ``controller`` and/or ``scenario``.
        ``signals``: column names (``output/y1``) or signal names (``y1``: the output, else the
        first group that has it); default the tracked outputs of the runs' scenarios."""
        from matplotlib.figure import Figure
        frames = {r["run_id"]: self.trace(r["run_id"]) for r in self._select(
            run_ids, controller, scenario) if r.get("trace")}
        if not frames:
            raise ValueError("none of the chosen runs has a trace (each failed before "
                             "simulating)")
        if signals is None:
            scenarios = dict.fromkeys(self._run(i)["scenario"] for i in frames)
            signals = list(dict.fromkeys(
                s for name in scenarios
                for s in self._manifest.get("scenarios", {}).get(name, {}).get("tracked", [])))
        columns = [self._column(name, frames) for name in signals]
        if not columns:
            raise ValueError("signals: nothing to plot (give signal names)")
        figure = Figure(figsize=(8.0, 0.6 + 2.2 * len(columns)), layout="constrained")
        axes = figure.subplots(len(columns), 1, sharex=True, squeeze=False)[:, 0]
        units = next(iter(frames.values())).attrs["units"]
        for ax, column in zip(axes, columns):
            reference = "reference/" + column.split("/", 1)[1]
            for index, (run_id, frame) in enumerate(frames.items()):
                color = f"C{index % 10}"
                if column in frame:
                    ax.plot(frame.index, frame[column], color=color, lw=1.0, label=run_id)
                if column.startswith("output/") and reference in frame:
                    ax.plot(frame.index, frame[reference], color=color, lw=0.8, ls="--")
            ax.set_ylabel(f"{column} [{units.get(column, '')}]")
            ax.grid(True, alpha=0.3)
        axes[-1].set_xlabel("time [s]")
        axes[0].legend(fontsize="small", loc="best")
        return figure

    def report(self) -> str:
        """The text of report.md (rebuilt by ``acstudy report DIR``)."""
        path = self.directory / "report.md"
        if not path.is_file():
            raise ResultError(f"{path}: missing (rebuild it with: acstudy report "
                              f"{self.directory})")
        return path.read_text(encoding="utf-8")

    # -- helpers ---------------------------------------------------------------------------
    def _study_file(self) -> Path:
        """The study file the runs were made from: as the manifest names it, or this
        directory's source.toml for a study given as TOML text or a dict (which moves with
        the directory)."""
        path = Path(self._manifest.get("study_file", ""))
        if path.is_file():
            return path
        if path.name == SOURCE_FILE and (self.directory / SOURCE_FILE).is_file():
            return self.directory / SOURCE_FILE
        raise ResultError(f"{path}: the study file of {self.directory} is missing (needed to "
                          "rebuild its controllers)")

    def _run(self, run_id: str) -> dict:
        for run in self._manifest["runs"]:
            if run["run_id"] == run_id:
                return run
        known = [r["run_id"] for r in self._manifest["runs"]]
        raise KeyError(f"no run {run_id!r} in {self.directory}"
                       + suggestion(run_id, known))

    def _check_name(self, what: str, name: str, known: list[str]) -> None:
        if name not in known:
            raise KeyError(f"no {what} {name!r} in {self.directory}" + suggestion(name, known))

    def _select(self, run_ids, controller, scenario) -> list[dict]:
        if run_ids is not None:
            return [self._run(i) for i in ([run_ids] if isinstance(run_ids, str) else run_ids)]
        if controller is None and scenario is None:
            raise ValueError("choose runs: give run_ids, controller= or scenario=")
        if controller is not None:
            self._check_name("controller", controller, self._manifest["controllers"])
        if scenario is not None:
            self._check_name("scenario", scenario, list(self._manifest.get("scenarios", {})))
        return [r for r in self._manifest["runs"] if controller in (None, r["controller"])
                and scenario in (None, r["scenario"])]

    @staticmethod
    def _column(name: str, frames: Mapping[str, pd.DataFrame]) -> str:
        present = list(dict.fromkeys(c for frame in frames.values() for c in frame))
        if name in present:
            return name
        for group in ("output", "input", "disturbance", "measurement", "command", "state",
                      "internal", "reference"):
            if f"{group}/{name}" in present:
                return f"{group}/{name}"
        raise ValueError(f"signals: no column {name!r} in the chosen runs' traces"
                         + suggestion(name, present))
