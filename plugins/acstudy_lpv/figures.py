"""Figure and table helpers for the model reports (matplotlib Agg, no global state)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from acstudy import atomic_path


def new_figure(width: float, height: float) -> Figure:
    figure = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def save_png(figure: Figure, directory: Path, name: str) -> str:
    """Write ``figure`` as ``directory/name`` (png, 120 dpi, atomically); returns ``name`` for
    links."""
    with atomic_path(directory / name) as tmp:
        figure.savefig(tmp, format="png", dpi=120)
    return name


def digest(*arrays: np.ndarray) -> str:
    """8 hex digits identifying the content, to keep figure names of different models apart."""
    sha = hashlib.sha1()
    for array in arrays:
        sha.update(np.ascontiguousarray(array, dtype=float).tobytes())
    return sha.hexdigest()[:8]


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    """A markdown table; every column but the first is right-aligned."""
    rule = ["---"] + ["---:"] * (len(header) - 1)
    return "\n".join("| " + " | ".join(line) + " |" for line in [header, rule, *rows])


def number(value: float) -> str:
    return f"{value:.4g}"
