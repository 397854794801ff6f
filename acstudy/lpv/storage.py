"""Atomic npz + json files for models (never pickle): the storage the LPV models use, public
for plugins that store alongside them."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from acstudy.atomic import atomic_path


def _atomic_write(path: Path, write) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as handle:
        write(handle)


def write_npz(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Write numeric ``arrays`` to ``path`` atomically (object arrays are refused)."""
    checked = {}
    for key, value in arrays.items():
        array = np.asarray(value)
        if array.dtype == object:
            raise TypeError(f"array {key!r} has dtype object; only numeric arrays are stored")
        checked[key] = array
    _atomic_write(Path(path), lambda handle: np.savez(handle, **checked))


def read_npz(path: Path) -> dict[str, np.ndarray]:
    """Read every array of an npz file written by :func:`write_npz`."""
    with np.load(Path(path), allow_pickle=False) as data:
        return {key: data[key] for key in data.files}


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    """Write ``data`` as indented json to ``path`` atomically."""
    text = json.dumps(data, indent=2, sort_keys=True).encode()
    _atomic_write(Path(path), lambda handle: handle.write(text))


def read_json(path: Path) -> dict[str, Any]:
    return json.loads(Path(path).read_text())


def check_format(meta: Mapping[str, Any], kind: str, version: int, path: Path) -> None:
    """Raise ValueError unless ``meta`` declares ``kind`` at ``version``."""
    if meta.get("kind") != kind or meta.get("format") != version:
        raise ValueError(f"{path} is not a {kind} file of format {version} "
                         f"(found kind={meta.get('kind')!r}, format={meta.get('format')!r})")


def read_checked(directory: Path, stem: str, kind: str, version: int
                 ) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The json metadata (checked to declare ``kind`` at ``version``) and the arrays of a model
    saved as ``directory/stem.json`` + ``directory/stem.npz``."""
    directory = Path(directory)
    meta = read_json(directory / f"{stem}.json")
    check_format(meta, kind, version, directory / f"{stem}.json")
    return meta, read_npz(directory / f"{stem}.npz")
