"""The trim points a grid model was linearized at: operating-point values on the trim grid."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from acstudy import OperatingPoint, PlantSignals
from acstudy.lpv import GridLPV
from acstudy.lpv.storage import read_checked, write_json, write_npz

_KINDS = ("states", "inputs", "outputs", "disturbances")
_FORMAT = 1


@dataclass(frozen=True, eq=False)
class TrimRecord:
    """Operating points on the trim grid and the exact Jacobians there.

    model: the grid LPV model of the linearizations at the trim points (axes = trim grid);
    values: kind ("states", "inputs", "outputs", "disturbances") -> ``trim_shape + (k,)``
    plant values at each trim point; names / units: kind -> signal names / unit strings.
    """

    model: GridLPV
    values: dict[str, np.ndarray]
    names: dict[str, tuple[str, ...]]
    units: dict[str, tuple[str, ...]]

    @classmethod
    def from_points(cls, model: GridLPV, signals: PlantSignals,
                    points: list[OperatingPoint]) -> TrimRecord:
        """``points`` in C order over ``model``'s grid."""
        shape = model.grid_shape
        arrays = {"states": [p.state for p in points], "inputs": [p.inputs for p in points],
                  "outputs": [p.outputs for p in points],
                  "disturbances": [p.disturbances for p in points]}
        values = {kind: np.asarray(arrays[kind], dtype=float).reshape(
                      shape + (len(signals.names(kind)),)) for kind in _KINDS}
        return cls(model, values, {kind: signals.names(kind) for kind in _KINDS},
                   {kind: tuple(s.unit for s in getattr(signals, kind)) for kind in _KINDS})

    def value(self, name: str) -> np.ndarray:
        """Values of signal ``name`` (first kind that has it) over the trim grid."""
        for kind in _KINDS:
            if name in self.names[kind]:
                return self.values[kind][..., self.names[kind].index(name)]
        raise KeyError(f"no signal {name!r} in the trim record")

    def unit(self, name: str) -> str:
        for kind in _KINDS:
            if name in self.names[kind]:
                return self.units[kind][self.names[kind].index(name)]
        raise KeyError(f"no signal {name!r} in the trim record")

    def typical_variation(self) -> dict[str, float]:
        """Signal name -> its range over the trim points; the largest magnitude where the
        range is zero; 1 where both are zero. A scaling hint for the TP transformation."""
        result: dict[str, float] = {}
        for kind in _KINDS:
            flat = self.values[kind].reshape(-1, len(self.names[kind]))
            for name, column in zip(self.names[kind], flat.T):
                spread = float(np.ptp(column))
                magnitude = float(np.max(np.abs(column)))
                tiny = 1e-9 * max(magnitude, 1.0)
                result.setdefault(name, spread if spread > tiny else magnitude or 1.0)
        return result

    def save(self, directory: Path) -> None:
        """Write ``model/`` (the trim-grid GridLPV), ``trim.npz`` and ``trim.json``."""
        directory = Path(directory)
        self.model.save(directory / "model")
        write_npz(directory / "trim.npz", self.values)
        write_json(directory / "trim.json", {
            "kind": "TrimRecord", "format": _FORMAT,
            "names": {kind: list(self.names[kind]) for kind in _KINDS},
            "units": {kind: list(self.units[kind]) for kind in _KINDS}})

    @classmethod
    def load(cls, directory: Path) -> TrimRecord:
        directory = Path(directory)
        meta, values = read_checked(directory, "trim", "TrimRecord", _FORMAT)
        return cls(GridLPV.load(directory / "model"), {kind: values[kind] for kind in _KINDS},
                   {kind: tuple(meta["names"][kind]) for kind in _KINDS},
                   {kind: tuple(meta["units"][kind]) for kind in _KINDS})
