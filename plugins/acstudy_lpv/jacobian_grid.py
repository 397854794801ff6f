"""Model builder "jacobian-grid": trim + Jacobian linearization on a grid, then resampling."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from acstudy import BuildContext, Linearization, OperatingPoint, Plant, PlantError
from acstudy.lpv import GridLPV
from acstudy_lpv.grid_model import JacobianGridModel
from acstudy_lpv.trim_record import TrimRecord


class JacobianGridParams(BaseModel):
    """Params of the "jacobian-grid" model builder."""

    model_config = ConfigDict(extra="forbid")

    scheduling: list[str] = Field(
        default_factory=lambda: ["pe", "SH"], min_length=1,
        description="scheduling signals: plant outputs, one per plant input (they are the trim "
                    "targets); their order is the order of the grid dimensions")
    trim: dict[str, tuple[float, float, int]] = Field(
        default_factory=lambda: {"pe": (180e3, 220e3, 6), "SH": (2.0, 15.0, 3)},
        description="per scheduling signal [lower, upper, points] of the trim grid, in the "
                    "signal's unit (Pa, K, ...); every grid point is trimmed and linearized")
    dense: dict[str, int] = Field(
        default_factory=lambda: {"pe": 30, "SH": 5},
        description="per scheduling signal the number of points of the dense grid the model "
                    "is interpolated onto (evenly spaced over the trim range; a signal not "
                    "named keeps its trim grid); the default applies to pe and SH when they "
                    "are scheduling signals")
    disturbances: dict[str, float] | None = Field(
        default=None,
        description="disturbance values for the trim (SI units); unnamed disturbances take "
                    "the plant's nominal values")
    interpolation: Literal["linear", "cubic"] = Field(
        default="linear",
        description="interpolation between trim points (resampling) and between dense grid "
                    "points (evaluation)")

    @model_validator(mode="after")
    def _consistent(self) -> JacobianGridParams:
        if len(set(self.scheduling)) != len(self.scheduling):
            raise ValueError(f"scheduling names repeat: {self.scheduling}")
        if set(self.trim) != set(self.scheduling):
            raise ValueError(f"trim must give a [lower, upper, points] range for exactly the "
                             f"scheduling signals {self.scheduling}, got {sorted(self.trim)}")
        for name, (lower, upper, points) in self.trim.items():
            if not lower < upper or points < 2:
                raise ValueError(f"trim.{name} = [{lower}, {upper}, {points}] needs "
                                 f"lower < upper and at least 2 points")
        if "dense" not in self.model_fields_set:
            self.dense = {name: n for name, n in self.dense.items() if name in self.scheduling}
        unknown = set(self.dense) - set(self.scheduling)
        if unknown:
            raise ValueError(f"dense names {sorted(unknown)} are not scheduling signals "
                             f"{self.scheduling}")
        for name, points in self.dense.items():
            if points < self.trim[name][2]:
                raise ValueError(f"dense.{name} = {points} is coarser than the trim grid "
                                 f"({self.trim[name][2]} points): resampling would discard "
                                 f"linearizations")
        return self


def _check_plant(params: JacobianGridParams, plant: Plant) -> None:
    signals = plant.signals
    inputs, outputs = signals.names("inputs"), signals.names("outputs")
    if len(params.scheduling) != len(inputs):
        raise ValueError(f"jacobian-grid: {len(params.scheduling)} scheduling signals "
                         f"{params.scheduling} for {len(inputs)} plant inputs {list(inputs)}: "
                         f"the trim needs exactly one target per input")
    for name in params.scheduling:
        if name not in outputs:
            raise ValueError(f"jacobian-grid: scheduling signal {name!r} is not a plant output "
                             f"(outputs: {', '.join(outputs)})")
    known = signals.names("disturbances")
    unknown = set(params.disturbances or {}) - set(known)
    if unknown:
        raise ValueError(f"jacobian-grid: unknown disturbances {sorted(unknown)} "
                         f"(the plant has {', '.join(known)})")


def _describe(targets: dict[str, float]) -> str:
    return ", ".join(f"{name} = {value:g}" for name, value in targets.items())


def _trim_and_linearize(plant: Plant, targets: dict[str, float],
                        disturbances: dict[str, float] | None
                        ) -> tuple[OperatingPoint, Linearization]:
    point = plant.trim(targets, disturbances)
    for name, value in targets.items():
        if not np.isclose(point[name], value, rtol=1e-6, atol=1e-9):
            raise PlantError(f"trim returned {name} = {point[name]:g}")
    return point, plant.linearize(point)


def _grid_model(axes: dict[str, np.ndarray], plant: Plant, linearizations: list[Linearization],
                method: str) -> GridLPV:
    states = tuple(s.name for s in linearizations[0].states)
    descriptor = linearizations[0].E is not None
    for lin in linearizations[1:]:
        if tuple(s.name for s in lin.states) != states or (lin.E is not None) != descriptor:
            raise ValueError("jacobian-grid: the plant's linearizations use different state "
                             "coordinates (or descriptor forms) at different trim points; "
                             "interpolating them would be meaningless")
    shape = tuple(axis.size for axis in axes.values())

    def field(name: str) -> np.ndarray:
        blocks = [np.asarray(getattr(lin, name), dtype=float) for lin in linearizations]
        return np.stack(blocks).reshape(shape + blocks[0].shape)

    signals = plant.signals
    md = len(signals.disturbances)
    return GridLPV(axes, field("A"), field("B"), field("C"), field("D"),
                   Bd=field("Bd") if md else None, Dd=field("Dd") if md else None,
                   E=field("E") if descriptor else None, state_names=states,
                   input_names=signals.names("inputs"), output_names=signals.names("outputs"),
                   disturbance_names=signals.names("disturbances"), method=method)


class JacobianGridBuilder:
    """Trims the plant at every trim-grid point (targets = the scheduling values), linearizes
    there, and interpolates the Jacobians onto the dense grid."""

    def __init__(self, params: JacobianGridParams):
        self.params = params

    def build(self, context: BuildContext) -> JacobianGridModel:
        params, plant = self.params, context.plant
        _check_plant(params, plant)
        axes = {name: np.linspace(params.trim[name][0], params.trim[name][1],
                                  int(params.trim[name][2])) for name in params.scheduling}
        points, linearizations, failures = [], [], []
        for index in np.ndindex(tuple(axis.size for axis in axes.values())):
            targets = {name: float(axes[name][i]) for name, i in zip(axes, index)}
            try:
                point, lin = _trim_and_linearize(plant, targets, params.disturbances)
            except PlantError as exc:
                failures.append(f"[{_describe(targets)}]: {exc}")
                continue
            points.append(point)
            linearizations.append(lin)
        if failures:
            raise PlantError(f"jacobian-grid: {len(failures)} of {len(failures) + len(points)} "
                             f"trim points failed (a rectangular grid needs every point): "
                             + "; ".join(failures))
        trim_model = _grid_model(axes, plant, linearizations, params.interpolation)
        dense = trim_model.resample(params.dense)
        return JacobianGridModel(dense, TrimRecord.from_points(trim_model, plant.signals,
                                                               points))

    def load(self, directory: Path) -> JacobianGridModel:
        return JacobianGridModel.load(directory)


def make_jacobian_grid(params: JacobianGridParams) -> JacobianGridBuilder:
    return JacobianGridBuilder(params)
