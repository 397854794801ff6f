"""The caches of built design models (a directory per model, with the SHA-256 of each file) and
of controller and estimator designs (arrays in an npz): the results directory's own, and the
design cache every study of a user shares (``acstudy.paths.design_cache_dir``).

A design is looked up in the results directory, then in the shared cache, and is made only when
neither has it; the results directory always gets its own copy (its files, written with the
results directory's umask), so it stays readable when the shared cache is pruned. A damaged or incomplete
entry reads as missing and is made again; every write is atomic. A process making a shared
entry holds its lock (``<entry>.lock``): another one that needs the same entry waits for it and
then loads it instead of making it too. The lock file's modification time is the entry's last
use.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from acstudy.atomic import (atomic_directory, atomic_path, atomic_write_bytes, atomic_write_text,
                            file_digest)
from acstudy.protocols import DesignModel

CHECKSUMS = ".complete"  # a cached entry's key, what it is, and the SHA-256 of each of its files
DESIGN_FILE = "design.npz"  # a shared controller or estimator design's arrays
LOCK_SUFFIX = ".lock"


def digest(*parts: Any) -> str:
    """A 16-hex-digit hash of JSON-able ``parts`` (keys sorted, other objects by ``str``)."""
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]


def result_path(out_dir: Path, *parts: str) -> Path:
    """``out_dir / parts``, refused (ValueError) unless it stays inside ``out_dir``: names are
    validated, this is the last check before anything is written."""
    path = Path(os.path.normpath(out_dir.joinpath(*parts)))
    if path == out_dir or not path.is_relative_to(os.path.normpath(out_dir)):
        raise ValueError(f"refusing to write {path}: outside the results directory {out_dir}")
    return path


# -- locks -----------------------------------------------------------------------------------
def _try_lock(handle) -> bool:
    """Lock ``handle``'s file exclusively if no other process holds it (``flock`` on POSIX,
    ``msvcrt.locking`` of its first byte on Windows); whether it is now held."""
    try:
        import fcntl
    except ImportError:
        import msvcrt
        handle.seek(0)
        lock = lambda: msvcrt.locking(handle.fileno(), msvcrt.LK_NBLCK, 1)  # noqa: E731
    else:
        lock = lambda: fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)  # noqa: E731
    try:
        lock()
    except OSError:
        return False
    return True


@contextmanager
def file_lock(path: Path, on_wait: Callable[[], None] | None = None,
              wait: bool = True) -> Iterator[bool]:
    """Hold the lock file ``path`` (created if need be) for the block, waiting while another
    process holds it (``on_wait()`` is called once when it must wait); with ``wait`` False,
    yields False at once instead of waiting. The lock goes with the process."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as handle:
        held = _try_lock(handle)
        if not held and wait:
            if on_wait is not None:
                on_wait()
            while not (held := _try_lock(handle)):
                time.sleep(0.2)
        yield held


def mark_used(lock: Path) -> None:
    """Record now as the last use of the entry whose lock file is ``lock`` (best effort)."""
    try:
        lock.touch()
    except OSError:
        pass


# -- entries ---------------------------------------------------------------------------------
def _write_checksums(directory: Path, key: str, **about: str) -> None:
    files = {str(p.relative_to(directory)): file_digest(p)
             for p in sorted(directory.rglob("*")) if p.is_file()}
    atomic_write_text(directory / CHECKSUMS,
                      json.dumps({"key": key, **about, "files": files}, indent=1))


def _checksums_hold(directory: Path) -> bool:
    """Whether a cached entry's directory is complete and undamaged (every file as written)."""
    try:
        recorded = json.loads((directory / CHECKSUMS).read_text())["files"]
        present = {str(p.relative_to(directory)) for p in directory.rglob("*") if p.is_file()}
        return present - {CHECKSUMS} == set(recorded) and all(
            file_digest(directory / name) == digest for name, digest in recorded.items())
    except (OSError, ValueError, KeyError, TypeError):
        return False


@dataclass(frozen=True)
class SharedEntry:
    """A design in the shared cache: ``root/kind/key/``, its lock ``root/kind/key.lock``.

    kind: "models", "controllers" or "estimators"; key: the design's provenance key (the
    results directory's own cache has it too); name and study: the component and the study
    that made it (shown by ``acstudy cache list``)."""

    root: Path
    kind: str
    key: str
    name: str
    study: str

    @property
    def directory(self) -> Path:
        return self.root / self.kind / self.key

    @property
    def lock(self) -> Path:
        return self.root / self.kind / f"{self.key}{LOCK_SUFFIX}"

    def tell_waiting(self) -> None:
        """Say on stderr that another process is making this entry (this one waits for it)."""
        print(f"acstudy: waiting for another process making {self.kind[:-1]} {self.name} "
              f"({self.key}) in {self.root}", file=sys.stderr, flush=True)

    def write_checksums(self, directory: Path) -> None:
        _write_checksums(directory, self.key, kind=self.kind, name=self.name, study=self.study)


def load_model(builder, directory: Path) -> DesignModel | None:
    """The model cached in ``directory``; None if there is none or it is damaged (rebuild)."""
    if not _checksums_hold(directory):
        return None
    try:
        return builder.load(directory)
    except Exception:  # written by older code, or a format the builder no longer reads
        return None


def store_model(model: DesignModel, directory: Path, key: str) -> None:
    """Save ``model`` into ``directory`` atomically, with its checksums."""
    with atomic_directory(directory) as tmp:
        model.save(tmp)
        _write_checksums(tmp, key)


def cached_model(builder, directory: Path, key: str, build: Callable[[], DesignModel],
                 shared: SharedEntry | None) -> DesignModel:
    """The model cached in the results directory's ``directory``, else in the ``shared``
    entry (copied into ``directory``), else ``build()`` (stored in both)."""
    model = load_model(builder, directory)
    if model is not None:
        if shared is not None and shared.lock.exists():  # (none: never shared)
            mark_used(shared.lock)
        return model
    if shared is None:
        model = build()
        store_model(model, directory, key)
        return model
    with file_lock(shared.lock, on_wait=shared.tell_waiting):
        model = load_model(builder, shared.directory)
        if model is None:
            model = build()
            with atomic_directory(shared.directory) as tmp:
                model.save(tmp)
                shared.write_checksums(tmp)
        with atomic_directory(directory) as tmp:
            for file in shared.directory.rglob("*"):
                if file.is_file():
                    copy = tmp / file.relative_to(shared.directory)
                    copy.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(file, copy)
        mark_used(shared.lock)
    return model


REPORT_FILE = "report.md"  # a shared model report's markdown, next to its figures
REPORT_SUFFIX = "-report"  # a model report's shared entry: the model's key with this suffix


def cached_report(directory: Path, make: Callable[[Path], str],
                  shared: SharedEntry | None) -> str:
    """The markdown of a model's report, its figures written into ``directory``: copied from
    the ``shared`` entry when it has them, else ``make(folder)`` (the model's ``report``,
    drawing its figures into ``folder``), stored there first. The figures of an unchanged
    model are drawn once per user, not once per results directory."""
    directory.mkdir(parents=True, exist_ok=True)
    if shared is None:
        return make(directory)
    with file_lock(shared.lock, on_wait=shared.tell_waiting):
        if not _checksums_hold(shared.directory):
            with atomic_directory(shared.directory) as tmp:
                atomic_write_text(tmp / REPORT_FILE, make(tmp))
                shared.write_checksums(tmp)
        for file in shared.directory.iterdir():
            if file.is_file() and file.name not in (REPORT_FILE, CHECKSUMS):
                with atomic_path(directory / file.name) as copy:
                    shutil.copyfile(file, copy)
        text = (shared.directory / REPORT_FILE).read_text()
        mark_used(shared.lock)
    return text


def _read_design(path: Path) -> dict[str, np.ndarray] | None:
    """A cached controller design; None if missing or damaged (zip CRCs are checked on read)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except FileNotFoundError:
        return None
    except Exception:  # truncated or corrupt: BadZipFile, EOFError, zlib.error, ValueError
        return None


def _write_design(path: Path, design: dict[str, np.ndarray]) -> None:
    buffer = io.BytesIO()
    np.savez(buffer, **design)
    atomic_write_bytes(path, buffer.getvalue())


def design_cache(path: Path, build: Callable[[], dict[str, np.ndarray]],
                 shared: SharedEntry | None = None) -> dict[str, np.ndarray]:
    """``build()``'s arrays, read from ``path`` when cached there, else from the ``shared``
    entry (copied to ``path``), else built and stored in both."""
    cached = _read_design(path)
    if cached is not None:
        if shared is not None and shared.lock.exists():  # (none: never shared)
            mark_used(shared.lock)
        return cached
    if shared is None:
        design = {k: np.asarray(v) for k, v in build().items()}
        _write_design(path, design)
        return design
    stored = shared.directory / DESIGN_FILE
    with file_lock(shared.lock, on_wait=shared.tell_waiting):
        design = _read_design(stored) if _checksums_hold(shared.directory) else None
        if design is None:
            design = {k: np.asarray(v) for k, v in build().items()}
            with atomic_directory(shared.directory) as tmp:
                _write_design(tmp / DESIGN_FILE, design)
                shared.write_checksums(tmp)
        with atomic_path(path) as copy:
            shutil.copyfile(stored, copy)
        mark_used(shared.lock)
    return design
