"""Where acstudy keeps files outside a study's results."""

import os
from pathlib import Path

#: the environment variable naming the shared design cache (``off``: none)
DESIGN_CACHE_ENV = "ACSTUDY_DESIGN_CACHE"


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
