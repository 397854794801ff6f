"""Model builder "jacobian-grid": trim + Jacobian linearization on a grid, then resampling."""

from __future__ import annotations

from threadpoolctl import threadpool_limits

from pathlib import Path

import numpy as np

from acstudy import BuildContext, Linearization, OperatingPoint, Plant, PlantError
from acstudy.lpv import GridLPV
from acstudy_lpv.grid_model import JacobianGridModel
from acstudy_lpv.jacobian_grid_params import JacobianGridParams
from acstudy_lpv.trim_record import TrimRecord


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

    @threadpool_limits.wrap(limits=1, user_api="blas")  # the same rounding on any thread count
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
