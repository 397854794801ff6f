"""Where acstudy keeps files outside a study's results."""

import os
from pathlib import Path


def user_cache_dir() -> Path:
    """Per-user cache (property tables, compiled code): ``$ACSTUDY_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/acstudy``, else ``~/.cache/acstudy``. Created on first use."""
    root = os.environ.get("ACSTUDY_CACHE_DIR")
    if root:
        path = Path(root)
    else:
        base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
        path = Path(base) / "acstudy"
    path.mkdir(parents=True, exist_ok=True)
    return path
