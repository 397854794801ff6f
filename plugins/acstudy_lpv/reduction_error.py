"""How far a reduced grid LPV model is from the full linearizations it came from.

At each grid point of the full model, on the channels
the reduced model keeps, both scaled by the typical signal magnitudes used for the reduction
(G_s = diag(1/s_y) G diag(s_u)):

- relative H-inf error ``||G_s - G_r,s||_inf / ||G_s||_inf`` (:func:`acstudy.synthesis.hinf_norm`);
- step-response error: the largest deviation between the unit-step responses of every scaled
  input channel over 5 slowest time constants, relative to the largest full response;
- DC gain error ``max |G_s(0) - G_r,s(0)| / max |G_s(0)|``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import control
import numpy as np

from acstudy.lpv import GridLPV
from acstudy_lpv.figures import markdown_table, new_figure, number

STEP_SAMPLES = 400
"""Samples of each step response."""


@dataclass(frozen=True)
class ReductionErrors:
    """points (k, N) in the scheduling names' order; hinf, step, dc: (k,) relative errors."""

    names: tuple[str, ...]
    points: np.ndarray
    hinf: np.ndarray
    step: np.ndarray
    dc: np.ndarray

    def arrays(self) -> dict[str, np.ndarray]:
        return {"error_points": self.points, "error_hinf": self.hinf,
                "error_step": self.step, "error_dc": self.dc}

    def meta(self) -> dict:
        return {"error_names": list(self.names)}

    @classmethod
    def from_stored(cls, meta: Mapping, arrays: Mapping[str, np.ndarray]) -> ReductionErrors:
        return cls(tuple(meta["error_names"]), arrays["error_points"], arrays["error_hinf"],
                   arrays["error_step"], arrays["error_dc"])

    def table(self) -> str:
        header = ["#"] + list(self.names) + ["rel. H-inf error", "step error", "DC error"]
        rows = [[str(k + 1)] + [number(v) for v in point]
                + [number(self.hinf[k]), number(self.step[k]), number(self.dc[k])]
                for k, point in enumerate(self.points)]
        return markdown_table(header, rows)

    def figure(self, hankel: np.ndarray, names: Sequence[str], grid_points: np.ndarray):
        """Hankel singular values (normalized, every grid point) and the errors per point."""
        figure = new_figure(10.0, 3.6)
        left, right = figure.subplots(1, 2)
        flat = hankel.reshape(-1, hankel.shape[-1])
        flat = flat / flat[:, :1]
        for row in flat:
            left.semilogy(np.arange(1, flat.shape[1] + 1), row, color="0.6", lw=0.6)
        left.set_xlabel("index")
        left.set_ylabel("σ_i / σ_1")
        left.set_title(f"Hankel singular values ({len(flat)} grid points)")
        index = np.arange(1, len(self.points) + 1)
        right.semilogy(index, self.hinf, "o-", label="relative H-inf")
        right.semilogy(index, self.step, "s-", label="step response")
        right.semilogy(index, np.maximum(self.dc, 1e-16), "^-", label="DC gain")
        right.set_xticks(index[::max(1, len(index) // 12)])
        right.set_xlabel("point (" + ", ".join(names) + ", C order)")
        right.set_title("reduction error against the full linearizations")
        right.legend(fontsize="small")
        return figure


def _scaled(system: control.StateSpace, su: np.ndarray, sy: np.ndarray) -> control.StateSpace:
    return control.ss(system.A, system.B * su, system.C / sy[:, None],
                      system.D / sy[:, None] * su)


def _step_responses(system: control.StateSpace, dt: float) -> np.ndarray:
    """Unit-step responses of every input at t = k dt, k < STEP_SAMPLES: (k, outputs, inputs).

    Exact at the samples: x_{k+1} = Ad x_k + Bd with the zero-order-hold pair (Ad, Bd) of one
    dt (a unit step is constant over every interval).
    """
    sampled = system.sample(dt, method="zoh")
    Ad, Bd, C, D = (np.asarray(M, dtype=float)
                    for M in (sampled.A, sampled.B, sampled.C, sampled.D))
    x, y = np.zeros(Bd.shape), np.empty((STEP_SAMPLES, C.shape[0], Bd.shape[1]))
    for k in range(STEP_SAMPLES):
        y[k] = C @ x + D
        x = Ad @ x + Bd
    return y


def _step_error(full: control.StateSpace, reduced: control.StateSpace) -> float:
    slowest = np.min(np.abs(np.linalg.eigvals(full.A).real))
    dt = 5.0 / max(slowest, 1e-6) / (STEP_SAMPLES - 1)
    y_full, y_red = _step_responses(full, dt), _step_responses(reduced, dt)
    return float(np.max(np.abs(y_full - y_red)) / np.max(np.abs(y_full)))


def reduction_errors(full: GridLPV, reduced: GridLPV,
                     scales: Mapping[str, float]) -> ReductionErrors:
    """Errors of ``reduced`` against ``full`` at every grid point of ``full`` (the reduced model
    interpolated there)."""
    rows = [full.output_names.index(name) for name in reduced.output_names]
    columns = (list(range(full.dims.n_inputs))
               + [full.dims.n_inputs + full.disturbance_names.index(name)
                  for name in reduced.disturbance_names])
    su = np.array([scales.get(name, 1.0)
                   for name in reduced.input_names + reduced.disturbance_names])
    sy = np.array([scales.get(name, 1.0) for name in reduced.output_names])
    from acstudy.synthesis import hinf_norm  # cvxpy comes with it: import when building
    points = full.grid_points()
    hinf, step, dc = (np.empty(len(points)) for _ in range(3))
    for k, point in enumerate(points):
        g = full.frozen(point, disturbances=True)
        g = _scaled(control.ss(g.A, g.B[:, columns], g.C[rows], g.D[np.ix_(rows, columns)]),
                    su, sy)
        r = _scaled(reduced.frozen(point, disturbances=True), su, sy)
        hinf[k] = hinf_norm(g - r) / hinf_norm(g)
        step[k] = _step_error(g, r)
        dc_full = control.dcgain(g)
        dc[k] = np.max(np.abs(dc_full - control.dcgain(r))) / np.max(np.abs(dc_full))
    return ReductionErrors(full.names, points, hinf, step, dc)
