"""The results directory's caches: built design models (a directory per model, with the
SHA-256 of each file) and controller and estimator designs (one npz per design). A damaged or
incomplete entry reads as missing and is built again; every write is atomic."""

from __future__ import annotations

import hashlib
import io
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from acstudy.atomic import atomic_directory, atomic_write_bytes, atomic_write_text, file_digest
from acstudy.protocols import DesignModel

CHECKSUMS = ".complete"  # a cached model's key and the SHA-256 of each of its files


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


def _write_checksums(directory: Path, key: str) -> None:
    files = {str(p.relative_to(directory)): file_digest(p)
             for p in sorted(directory.rglob("*")) if p.is_file()}
    atomic_write_text(directory / CHECKSUMS, json.dumps({"key": key, "files": files}, indent=1))


def _checksums_hold(directory: Path) -> bool:
    """Whether a cached model directory is complete and undamaged (every file as written)."""
    try:
        recorded = json.loads((directory / CHECKSUMS).read_text())["files"]
        present = {str(p.relative_to(directory)) for p in directory.rglob("*") if p.is_file()}
        return present - {CHECKSUMS} == set(recorded) and all(
            file_digest(directory / name) == digest for name, digest in recorded.items())
    except (OSError, ValueError, KeyError, TypeError):
        return False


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


def _read_design(path: Path) -> dict[str, np.ndarray] | None:
    """A cached controller design; None if missing or damaged (zip CRCs are checked on read)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except FileNotFoundError:
        return None
    except Exception:  # truncated or corrupt: BadZipFile, EOFError, zlib.error, ValueError
        return None


def design_cache(path: Path, build: Callable[[], dict[str, np.ndarray]]):
    """``build()``'s arrays, read from ``path`` when cached there, else built and stored."""
    cached = _read_design(path)
    if cached is not None:
        return cached
    design = {k: np.asarray(v) for k, v in build().items()}
    buffer = io.BytesIO()
    np.savez(buffer, **design)
    atomic_write_bytes(path, buffer.getvalue())
    return design
