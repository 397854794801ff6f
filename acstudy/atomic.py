"""Atomic file writes: write to a temporary name in the same folder, then ``os.replace``, so a
reader (or an interrupted run) never sees a half-written file.

Temporaries are named ``.<name>.<8 random characters>.tmp`` (directories too), so a process
killed mid-write leaves only such names, which :func:`remove_stale_temps` recognizes. Finished
files get the mode an ordinary ``open`` would give (``mode`` less the umask), not mkstemp's 0600.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

_TEMP_NAME = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.tmp$")


def _umasked(mode: int) -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mode & ~mask


@contextmanager
def atomic_path(path: Path, mode: int = 0o666) -> Iterator[Path]:
    """A temporary path next to ``path``, moved onto it if the block succeeds (removed if not).

    The block writes the file at the temporary path; its bytes are flushed to disk and its mode
    set to ``mode`` less the umask before it replaces ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise OSError(exc.errno, f"cannot write: {exc.strerror}", str(path)) from exc
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        try:
            yield tmp
            with open(tmp, "rb+") as handle:
                os.fsync(handle.fileno())
        except OSError as exc:  # name the file meant, not the temporary
            if exc.filename not in (None, str(tmp)):
                raise
            raise OSError(exc.errno, f"cannot write: {exc.strerror}", str(path)) from exc
        os.chmod(tmp, _umasked(mode))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write_bytes(path: Path, data: bytes, mode: int = 0o666) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path, mode) as tmp:
        with open(tmp, "wb") as handle:
            handle.write(data)


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


@contextmanager
def atomic_directory(path: Path) -> Iterator[Path]:
    """A temporary directory next to ``path``, moved onto it if the block succeeds (removed if
    not); a directory already at ``path`` is replaced."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"))
    try:
        yield tmp
        os.chmod(tmp, _umasked(0o777))
        if path.exists():
            old = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"))
            os.replace(path, old / path.name)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def is_temp_name(name: str) -> bool:
    """Whether ``name`` is a temporary of :func:`atomic_path` or :func:`atomic_directory`."""
    return bool(_TEMP_NAME.match(name))


def remove_stale_temps(directory: Path) -> list[Path]:
    """Remove the temporaries left under ``directory`` by interrupted atomic writes; returns
    them. Only safe while no other process writes there (hold the directory's lock)."""
    removed = []
    for root, dirs, files in os.walk(directory):
        for name in [*files, *dirs]:
            if is_temp_name(name):
                found = Path(root) / name
                if found.is_dir() and not found.is_symlink():
                    shutil.rmtree(found, ignore_errors=True)
                else:
                    found.unlink(missing_ok=True)
                removed.append(found)
        dirs[:] = [d for d in dirs if not is_temp_name(d)]
    return removed


def file_digest(path: Path) -> str:
    """SHA-256 (hex) of a file's bytes, recorded at write to detect a damaged file later."""
    with open(path, "rb") as handle:
        return hashlib.file_digest(handle, "sha256").hexdigest()
