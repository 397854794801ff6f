"""Where acstudy keeps files outside a study's results."""

import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from acstudy.atomic import atomic_write_text

#: the environment variable naming the shared design cache (``off``: none)
DESIGN_CACHE_ENV = "ACSTUDY_DESIGN_CACHE"
#: the folders of ``user_cache_dir()`` holding values computed from code and data alone (the
#: modules' import scans, fluid property tables, trim guesses): listed and pruned by
#: ``acstudy cache``, remade when missing
COMPUTED_FOLDERS = ("imports", "properties")
_DAY = 86400.0  # s


def user_cache_dir() -> Path:
    """Per-user cache (property tables, compiled code, designs): ``$ACSTUDY_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/acstudy``, else ``~/.cache/acstudy``. Created on first use."""
    root = os.environ.get("ACSTUDY_CACHE_DIR")
    if root:
        path = Path(root)
    else:
        base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
        path = Path(base) / "acstudy"
    path.mkdir(parents=True, exist_ok=True)
    return path


def cached_json(folder: str, key: str, compute: Callable[[], Any],
                valid: Callable[[Any], bool]) -> Any:
    """A JSON value kept as ``user_cache_dir()/folder/key.json``: read when it is there and
    ``valid(value)``, else ``compute()``, stored atomically and returned. A cache that cannot be
    made, read or written costs the computation only, never an error."""
    try:
        path = user_cache_dir() / folder / f"{key}.json"
    except OSError:
        return compute()
    try:
        value = json.loads(path.read_text())
        if valid(value):
            mark_used(path)
            return value
    except (OSError, ValueError):
        pass
    value = compute()
    try:
        atomic_write_text(path, json.dumps(value))
    except OSError:
        pass
    return value


def mark_used(path: Path) -> None:
    """Record now as the last use of the cached file ``path`` (its modification time), at most
    once a day; best effort."""
    try:
        if time.time() - path.stat().st_mtime > _DAY:
            os.utime(path)
    except OSError:
        pass


def compiled_dir() -> Path:
    """The compiled libraries (``acstudy.codegen``): ``user_cache_dir()/compiled``."""
    return user_cache_dir() / "compiled"


def design_cache_dir() -> Path | None:
    """The design models and controller and estimator designs every study of this user shares:
    ``$ACSTUDY_DESIGN_CACHE``, else ``user_cache_dir()/designs``; None when that variable is
    ``off`` (each results directory keeps its own designs only)."""
    root = os.environ.get(DESIGN_CACHE_ENV)
    if root == "off":
        return None
    return Path(root).expanduser().resolve() if root else user_cache_dir() / "designs"
