"""The results layout on disk, written atomically (temporary name in the same folder, then
``os.replace``), so an interrupted study never leaves a half-written file.

``DIR/<study>/``: study.toml, manifest.json, metrics.parquet, metrics.csv,
traces/<run_id>.parquet (column ``time`` s, then ``group/signal`` columns; schema metadata
``acstudy`` = JSON with run_id, controller, scenario, seed, status, units), runs/<run_id>.json
(one run's status and metrics, for resuming), models/<model>.md (design-model report parts),
cache/ (built models, controller designs), recording.rrd, report.md, figures/.
"""

from __future__ import annotations

import errno
import hashlib
import io
import json
import os
import platform
from collections.abc import Iterator
from contextlib import contextmanager
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from acstudy.atomic import atomic_write_bytes, atomic_write_text
from acstudy.plantsignals import roles_from_record, roles_record
from acstudy.simulate import RunTrace

KEY_PACKAGES = ("numpy", "scipy", "casadi", "cvxpy", "clarabel", "control", "slycot", "pandas",
                "pyarrow", "rerun-sdk", "pluggy", "pydantic", "CoolProp", "matplotlib")


def write_json(path: Path, data: Any) -> None:
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=False, default=_json_default)
                      + "\n")


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serializable: {type(value).__name__}")


def read_json(path: Path) -> Any:
    return json.loads(Path(path).read_text())


def write_parquet(path: Path, table: pa.Table) -> str:
    """Write ``table`` to ``path`` atomically; returns the file's SHA-256 (hex)."""
    buffer = io.BytesIO()
    pq.write_table(table, buffer)
    data = buffer.getvalue()
    atomic_write_bytes(path, data)
    return hashlib.sha256(data).hexdigest()


def write_trace(path: Path, trace: RunTrace, meta: dict[str, Any]) -> str:
    """One run's trace as parquet with ``meta`` (plus units) in the schema metadata; returns
    the file's SHA-256 (hex), which the run record keeps to detect a damaged trace."""
    arrays = {"time": trace.time, **trace.columns}
    table = pa.table({name: pa.array(np.asarray(values, dtype=np.float64))
                      for name, values in arrays.items()})
    metadata = {**meta, "units": {"time": "s", **trace.units},
                "roles": roles_record(trace.roles),
                "run": {"tracked": list(trace.tracked), "inputs": list(trace.inputs),
                        "outputs": list(trace.outputs), "sample_time": trace.sample_time,
                        "controller_seconds": trace.controller_seconds,
                        "controller_steps": trace.controller_steps,
                        "plant_seconds": trace.plant_seconds}}
    table = table.replace_schema_metadata({b"acstudy": json.dumps(metadata).encode()})
    return write_parquet(path, table)


def read_run_trace(path: Path) -> RunTrace | None:
    """The RunTrace written by ``write_trace`` (None for a trace without the "run" metadata;
    roles ``SignalRoles()`` for one written before traces carried them)."""
    table = pq.read_table(path)
    meta = json.loads(table.schema.metadata[b"acstudy"])
    if "run" not in meta:
        return None
    run = meta["run"]
    columns = {name: table.column(name).to_numpy() for name in table.column_names
               if name != "time"}
    units = {name: unit for name, unit in meta["units"].items() if name != "time"}
    return RunTrace(table.column("time").to_numpy(), columns, units, tuple(run["tracked"]),
                    tuple(run["inputs"]), tuple(run["outputs"]), run["sample_time"],
                    run["controller_seconds"], run["controller_steps"],
                    run.get("plant_seconds", 0.0),  # not recorded in older traces
                    roles_from_record(meta.get("roles")))


def write_metrics(directory: Path, table: pd.DataFrame) -> None:
    write_parquet(directory / "metrics.parquet", pa.Table.from_pandas(table, preserve_index=False))
    atomic_write_text(directory / "metrics.csv", table.to_csv(index=False))


LOCK_FILE = ".lock"


class ResultError(ValueError):
    """A results directory that is missing, is not one, or is damaged; the message names the
    file and what is wrong with it."""


class ResultsBusy(RuntimeError):
    """Another process holds the results directory."""


@contextmanager
def lock_results(directory: Path) -> Iterator[None]:
    """Hold ``directory``'s lock (``directory/.lock``, created if need be) for the block;
    raises ResultsBusy at once if another process holds it. The lock goes with the process,
    so a killed run never leaves the directory locked."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    handle = open(directory / LOCK_FILE, "a+")
    try:
        try:
            _lock(handle)
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES,
                                 errno.EDEADLK):
                raise
            try:  # Windows refuses to read the byte another process locked
                handle.seek(0)
                holder = handle.read().strip() or "unknown"
            except OSError:
                holder = "unknown"
            raise ResultsBusy(f"{directory}: in use by another acstudy process (pid {holder}); "
                              "wait for it to finish, or write elsewhere with -o") from None
        try:  # who holds it, for the message above (best effort: the disk may be full)
            handle.seek(0)
            handle.truncate()
            handle.write(str(os.getpid()))
            handle.flush()
        except OSError:
            pass
        yield
    finally:
        handle.close()


def _lock(handle) -> None:
    """Lock ``handle``'s file exclusively without waiting (OSError EWOULDBLOCK, EAGAIN, EACCES
    or EDEADLK when another process holds it): ``flock`` on POSIX, ``msvcrt.locking`` of its
    first byte on Windows; both locks go with the process."""
    try:
        import fcntl
    except ImportError:
        fcntl = None
    if fcntl is not None:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        return
    try:
        import msvcrt
    except ImportError:
        raise OSError(errno.ENOSYS, "cannot lock the results directory: this platform has "
                                    "neither fcntl (POSIX) nor msvcrt (Windows)") from None
    handle.seek(0)
    msvcrt.locking(handle.fileno(), msvcrt.LK_NBLCK, 1)


def package_versions(distributions: set[str]) -> dict[str, str]:
    """Versions of python, acstudy, the given plugin distributions and the key packages."""
    found = {"python": platform.python_version()}
    for name in ("acstudy", *sorted(distributions), *KEY_PACKAGES):
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            continue
    return found
