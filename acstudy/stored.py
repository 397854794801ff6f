"""A study's result directory read back: the manifest (checked to be one acstudy wrote), the
resolved declaration and the run traces, for the recording and the report (which are rebuilt
from these files alone)."""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from acstudy.display import MAX_SHOWN_VARIANTS, run_variant, shown_variants, variant_names
from acstudy.plantsignals import SignalRoles
from acstudy.results import ResultError
from acstudy.plantsignals import roles_from_record


@dataclass(frozen=True)
class Trace:
    """One run's trace file: time (s), signal columns ``group/signal``, units by column, the
    plant's signal roles (``SignalRoles()`` in a trace written before traces carried them)."""

    run: dict
    time: np.ndarray
    columns: dict[str, np.ndarray]
    units: dict[str, str]
    roles: SignalRoles = SignalRoles()

    @property
    def variant(self) -> str:
        return run_variant(self.run)

    def signals(self, group: str) -> list[str]:
        """Signal names of a group, in column order."""
        return [name.split("/", 1)[1] for name in self.columns if name.split("/", 1)[0] == group]


_RUN_FIELDS = MappingProxyType({"run_id": str, "controller": str, "scenario": str, "seed": int,
                                "status": str})


def load_manifest(result_dir: Path) -> dict:
    """The study's manifest.json, checked to be one acstudy wrote (ResultError if not)."""
    result_dir = Path(result_dir)
    if not result_dir.is_dir():
        what = "not a directory" if result_dir.exists() else "no such directory"
        raise ResultError(f"{result_dir}: {what}")
    path = result_dir / "manifest.json"
    if not path.is_file():
        raise ResultError(f"{path}: no manifest, not a study result directory")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ResultError(f"{path}: unreadable (damaged or truncated): {exc}") from None
    if not isinstance(manifest, dict):
        raise ResultError(f"{path}: expected a JSON object, found {type(manifest).__name__}")
    for key, kind in (("study", str), ("controllers", list), ("runs", list)):
        if not isinstance(manifest.get(key), kind):
            found = "nothing" if key not in manifest else type(manifest[key]).__name__
            raise ResultError(f"{path}: {key}: expected a {kind.__name__}, found {found}")
    if not isinstance(manifest.get("scenarios", {}), dict):
        raise ResultError(f"{path}: scenarios: expected an object")
    for index, run in enumerate(manifest["runs"]):
        if not isinstance(run, dict):
            raise ResultError(f"{path}: runs[{index}]: expected an object")
        for key, kind in _RUN_FIELDS.items():
            if not isinstance(run.get(key), kind) or isinstance(run.get(key), bool):
                raise ResultError(f"{path}: runs[{index}].{key}: expected a {kind.__name__}")
        if run["status"] not in ("ok", "failed"):
            raise ResultError(f"{path}: runs[{index}].status: expected 'ok' or 'failed'")
    return manifest


def read_trace(result_dir: Path, run: dict) -> Trace | None:
    """The trace of a manifest run; None for a failed run that left no trace file. ResultError
    when an ok run's trace is missing or a trace is damaged."""
    if run.get("trace") is None and run["status"] == "failed":  # failed before simulating
        return None
    path = Path(result_dir) / (run.get("trace") or f"traces/{run['run_id']}.parquet")
    if not path.is_file():
        if run["status"] == "failed":
            return None
        raise ResultError(f"{path}: trace of run {run['run_id']!r} is missing")
    try:
        table = pq.read_table(path)
        metadata = json.loads((table.schema.metadata or {}).get(b"acstudy", b"{}"))
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise ResultError(f"{path}: unreadable trace of run {run['run_id']!r} (damaged or "
                          f"truncated): {exc}") from None
    if "time" not in table.column_names:
        raise ResultError(f"{path}: no 'time' column")
    columns = {}
    for name in table.column_names:
        if name == "time":
            continue
        if "/" not in name:
            raise ResultError(f"{path}: column {name!r} is not named <group>/<signal>")
        columns[name] = table.column(name).to_numpy().astype(np.float64)
    time = table.column("time").to_numpy().astype(np.float64)
    metadata = metadata if isinstance(metadata, dict) else {}
    try:
        roles = roles_from_record(metadata.get("roles"))
    except ValueError as exc:
        raise ResultError(f"{path}: metadata acstudy.{exc}") from None
    return Trace(run=run, time=time, columns=columns, units=metadata.get("units", {}),
                 roles=roles)


def read_traces(result_dir: Path, manifest: dict) -> list[Trace]:
    """The traces of the manifest's runs that have one, in manifest order: of every run, or in
    a study of more than ``MAX_SHOWN_VARIANTS`` variants those of ``shown_variants`` (chosen by
    the J rows of metrics.parquet)."""
    overall = None
    if len(variant_names(manifest)) > MAX_SHOWN_VARIANTS:
        table = pq.read_table(result_dir / "metrics.parquet",
                              columns=["controller", "scenario", "variant", "metric", "value"])
        overall = table.to_pandas()
        overall = overall[overall["metric"] == "J"]
    shown = set(shown_variants(manifest, overall))
    traces = (read_trace(result_dir, run) for run in manifest["runs"]
              if run_variant(run) in shown)
    return [trace for trace in traces if trace is not None]


def read_declaration(result_dir: Path) -> dict:
    """The resolved study declaration (``study.toml``, defaults filled in); empty if absent."""
    path = Path(result_dir) / "study.toml"
    if not path.is_file():
        return {}
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ResultError(f"{path}: unreadable study declaration: {exc}") from None
