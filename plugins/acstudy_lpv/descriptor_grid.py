"""Model builder "descriptor-grid": E(p), A(p), B(p), C(p) of a descriptor plant's Jacobian
linearizations on the trim grid (E is never inverted), with a report of E(p) over the grid."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from acstudy import BuildContext, Plant
from acstudy.lpv import GridLPV
from acstudy_lpv.descriptor_grid_params import DescriptorGridParams
from acstudy_lpv.figures import markdown_table, number
from acstudy_lpv.grid_model import JacobianGridModel
from acstudy_lpv.jacobian_grid import JacobianGridBuilder
from acstudy_lpv.trim_record import TrimRecord

_OFF_GRID = 13  # off-grid points per scheduling signal of the report's interpolation check


class DescriptorGridModel(JacobianGridModel):
    """A jacobian-grid model in descriptor form; ``equivalence``: the largest relative
    difference between its explicit form and the study plant's linearization at the trim
    points (None when the study plant is the descriptor plant)."""

    def __init__(self, grid: GridLPV, trim: TrimRecord, equivalence: float | None):
        super().__init__(grid, trim)
        self.equivalence = equivalence

    def save(self, directory: Path) -> None:
        super().save(directory)
        (Path(directory) / "descriptor.json").write_text(
            json.dumps({"equivalence": self.equivalence}))

    @classmethod
    def load(cls, directory: Path) -> DescriptorGridModel:
        base = JacobianGridModel.load(directory)
        meta = json.loads((Path(directory) / "descriptor.json").read_text())
        return cls(base, base.trim, meta["equivalence"])

    def report(self, directory: Path) -> str:
        """The jacobian-grid report plus E(p) per trim point (rank, conditioning on its range
        with the pencil equilibrated, index) and the stability of interpolated frozen systems
        off the grid, descriptor form (E, A interpolated) against explicit form (E^-1 A
        interpolated)."""
        from acstudy.synthesis.descriptor import admissibility
        trim = self.trim.model
        rows = []
        for k, index in enumerate(np.ndindex(trim.grid_shape)):
            adm = admissibility(trim.E[index], trim.A[index])
            rows.append([str(k + 1)] + [number(axis[i]) for axis, i in
                                        zip(trim.axes.values(), index)]
                        + [f"{adm.rank_E} of {adm.n}", number(adm.cond_E),
                           "-" if adm.index is None else str(adm.index),
                           number(adm.max_real)])
        header = ["#", *self.names, "rank E", "cond E (range, equilibrated)", "index",
                  "slowest pole [1/s]"]
        explicit, descriptor = self._off_grid_unstable()
        lines = [super().report(directory), "Descriptor form E(p) dx/dt = A(p) x + B(p) u at "
                 "the trim points (E not inverted; index 1: impulse-free with algebraic "
                 "variables):", "", markdown_table(header, rows),
                 f"Interpolated frozen systems on {_OFF_GRID} x {_OFF_GRID} off-grid points: "
                 f"unstable at {100 * descriptor:.0f} % with E(p), A(p) interpolated, at "
                 f"{100 * explicit:.0f} % with the explicit E^-1 A interpolated."]
        if self.equivalence is not None:
            lines.append(f"Explicit form against the study plant's linearizations at the trim "
                         f"points: largest relative difference {self.equivalence:.2g}.")
        return "\n".join(lines) + "\n"

    def _off_grid_unstable(self) -> tuple[float, float]:
        """Fractions of off-grid points with an unstable frozen system: explicit, descriptor."""
        from acstudy.synthesis.descriptor import admissibility
        trim = self.trim.model
        shape = trim.grid_shape
        std = [trim.frozen(point) for point in trim.grid_points()]
        explicit = GridLPV(trim.axes, np.stack([np.asarray(s.A) for s in std]).reshape(
            shape + std[0].A.shape), np.stack([np.asarray(s.B) for s in std]).reshape(
            shape + std[0].B.shape), np.stack([np.asarray(s.C) for s in std]).reshape(
            shape + std[0].C.shape), np.stack([np.asarray(s.D) for s in std]).reshape(
            shape + std[0].D.shape))
        mesh = np.meshgrid(*[np.linspace(lo, hi, _OFF_GRID + 2)[1:-1]
                             for lo, hi in trim.bounds.values()], indexing="ij")
        points = np.stack([m.ravel() for m in mesh], axis=1)
        exp = np.mean([np.linalg.eigvals(explicit.evaluate(p).A).real.max() >= 0
                       for p in points])
        des = np.mean([not admissibility(m.E, m.A).stable
                       for m in (trim.evaluate(p) for p in points)])
        return float(exp), float(des)


class DescriptorGridBuilder(JacobianGridBuilder):
    """jacobian-grid on the descriptor plant (the study's, or ``params.plant``)."""

    params: DescriptorGridParams

    @threadpool_limits.wrap(limits=1, user_api="blas")
    def build(self, context: BuildContext) -> DescriptorGridModel:
        plant = context.plant if self.params.plant is None else self._plant()
        model = super().build(BuildContext(plant, context.models))
        if model.E is None:
            raise ValueError("descriptor-grid: the plant's linearizations are not in descriptor "
                             "form (Linearization.E is None); name a descriptor plant with "
                             "params.plant, e.g. \"vcc-descriptor\"")
        gap = None if plant is context.plant else self._equivalence(context.plant, model.trim)
        return DescriptorGridModel(model, model.trim, gap)

    def _plant(self) -> Plant:
        from acstudy.plugins import default_registry
        component = default_registry().get("plant", self.params.plant, code=True)
        params = component.params.model_validate(self.params.plant_params) \
            if component.params is not None else None
        return component.factory(params)

    def _equivalence(self, study_plant: Plant, trim: TrimRecord) -> float:
        """Largest relative difference of [A B] between the descriptor grid's explicit form
        and the study plant's linearization, over the trim points; ValueError over 1e-3."""
        worst = 0.0
        grid = trim.model
        for point in grid.grid_points():
            targets = dict(zip(grid.names, map(float, point)))
            lin = study_plant.linearize(study_plant.trim(targets, self.params.disturbances))
            if lin.E is not None or len(lin.states) != grid.frozen(point).nstates:
                raise ValueError("descriptor-grid: the study plant's linearization is not the "
                                 "explicit form of the descriptor plant's (different states)")
            ours = grid.frozen(point)
            mine = np.hstack([np.asarray(ours.A), np.asarray(ours.B)])
            theirs = np.hstack([lin.A, lin.B])
            worst = max(worst, float(np.abs(mine - theirs).max() / np.abs(theirs).max()))
        if worst > 1e-3:
            raise ValueError(f"descriptor-grid: plant {self.params.plant!r} is not the study "
                             f"plant in descriptor form: their linearizations differ by "
                             f"{worst:.3g} (relative) at the trim points; check plant_params")
        return worst

    def load(self, directory: Path) -> DescriptorGridModel:
        return DescriptorGridModel.load(directory)


def make_descriptor_grid(params: DescriptorGridParams) -> DescriptorGridBuilder:
    return DescriptorGridBuilder(params)
