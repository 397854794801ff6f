"""What every report figure shares: its width, the controllers' colours as matplotlib takes
them, axis labels with display units, legends outside the axes."""

from __future__ import annotations

from matplotlib.axes import Axes

from acstudy.display import DisplayUnit

WIDTH = 7.0  # in


def rgb(color: tuple[int, int, int]) -> tuple[float, float, float]:
    """An 8-bit RGB colour as matplotlib's 0-1 floats."""
    return tuple(c / 255 for c in color)


def axis_label(signal: str, unit: DisplayUnit | None) -> str:
    return f"{signal} [{unit.unit}]" if unit is not None and unit.unit not in ("", "-") \
        else signal


def legend_outside(ax: Axes) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", frameon=False)
