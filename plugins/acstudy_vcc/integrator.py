"""Fixed-step stiff integrator in CasADi: 3-stage SDIRK (Alexander 1977; L-stable, stiffly
accurate, order 3) with simplified Newton iterations, for implicit systems

    E(x) xdot = F(x, z, u, d)      (rows of E for algebraic equations are zero)

with optional algebraic variables z. Stage unknowns w_i = [K_i; z_i] (K_i the stage derivative)
solve r(w_i) = E(X_i) K_i - F(X_i, z_i) = 0, X_i = x + h sum_{j<i} a_ij K_j + h gamma K_i;
E K is a directional derivative of the storages (``Cycle.residual``), never a matrix.

Mass conservation: the mass rows (exact time derivatives of mass storages m(x)) are solved in
integrated form, m(X_i) = m(x) + h sum_j a_ij G_j with G_j the stage flow imbalances, so the
step changes each storage by exactly h sum_j b_j G_j; the imbalances of the heat exchangers
(or zones) cancel, so the total charge is conserved to the Newton tolerance, not just to the
truncation error of the scheme.

Three functions share the scheme:

- ``newton_inverse(x, w, u, d)``: inverse of the Newton matrix dr/dw at (x, w) for the fast step;
- ``fast_step(x, w, u, d, N_inv)``: one sample in ``substeps`` steps with a given (possibly
  stale) Newton matrix inverse: every iteration is one residual and one matrix-vector product;
- ``robust_step(x, w, u, d)``: one sample in ``robust_substeps`` steps, a fresh Newton matrix
  at every stage, more iterations (used when the fast step does not converge).

Each returns (x_next, w_next, correction, rate): w = [K; z] of the last stage (the next sample's
start; zero at an equilibrium), correction = largest scaled last Newton correction
(h gamma |dK| / state scale, |dz| / 1e-2 kg/s), rate = largest ratio of the last two corrections
(the simulator refreshes the Newton matrix when it grows).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

GAMMA = 0.43586652150845899942
_B1 = -(6 * GAMMA**2 - 16 * GAMMA + 1) / 4
_B2 = (6 * GAMMA**2 - 20 * GAMMA + 5) / 4
SDIRK3_A = ((GAMMA, 0.0, 0.0), ((1 - GAMMA) / 2, GAMMA, 0.0), (_B1, _B2, GAMMA))
ALGEBRAIC_SCALE = 1e-2


class _Scheme:
    def __init__(self, residual: ca.Function, storage: ca.Function, storage_rows: tuple[int, ...],
                 nx: int, nz: int, nu: int, nd: int, h: float, state_scale: np.ndarray):
        self.nx, self.nz, self.h = nx, nz, h
        self.storage = storage
        wv = ca.MX.sym("wv", nx + nz)
        base = ca.MX.sym("base", nx)
        target = ca.MX.sym("target", storage.size1_out(0))
        u, d = ca.MX.sym("u", nu), ca.MX.sym("d", nd)
        X = base + h * GAMMA * wv[:nx]
        r = residual(X, wv[:nx], wv[nx:], u, d)
        # Mass rows in integrated form: (m(X_i) - target_i) / (h gamma) = flow imbalance(X_i).
        xs, vs = ca.MX.sym("xs", nx), ca.MX.sym("vs", nx)
        storage_rate = ca.Function("storage_rate", [xs, vs], [ca.jtimes(storage(xs), xs, vs)])
        rows = list(storage_rows)
        r[rows] = r[rows] - storage_rate(X, wv[:nx]) + (storage(X) - target) / (h * GAMMA)
        self.stage = ca.Function("stage_residual", [wv, base, target, u, d], [r])
        self.matrix = ca.Function("newton_matrix", [wv, base, target, u, d],
                                  [ca.jacobian(r, wv)])
        self.scale = ca.DM(np.r_[np.asarray(state_scale) / (h * GAMMA),
                                 np.full(nz, ALGEBRAIC_SCALE)])

    def inverse(self, x, w, u, d):
        J = self.matrix(w, x, self.storage(x), u, d)
        return ca.densify(ca.solve(J, ca.DM.eye(self.nx + self.nz), "qr"))

    def steps(self, x, w, u, d, J_inv, substeps: int, iterations: int):
        """``substeps`` steps; ``J_inv`` None: a fresh Newton matrix at every stage."""
        correction, rate = ca.MX(0.0), ca.MX(0.0)
        for _ in range(substeps):
            K, G = [], []
            stored = self.storage(x)
            for i in range(3):
                base, target = x, stored
                for j in range(i):
                    base = base + self.h * SDIRK3_A[i][j] * K[j]
                    target = target + self.h * SDIRK3_A[i][j] * G[j]
                stage_inv = self.inverse(base, w, u, d) if J_inv is None else J_inv
                previous = None
                for _ in range(iterations):
                    delta = ca.mtimes(stage_inv, self.stage(w, base, target, u, d))
                    w = w - delta
                    size = ca.mmax(ca.fabs(delta) / self.scale)
                    if previous is not None:
                        rate = ca.fmax(rate, size / (previous + 1e-300))
                    previous = size
                correction = ca.fmax(correction, previous)
                K.append(w[:self.nx])
                G.append((self.storage(base + self.h * GAMMA * K[i]) - target)
                         / (self.h * GAMMA))
            x = base + self.h * GAMMA * K[2]
        return x, w, correction, rate


def sdirk_functions(residual: ca.Function, storage: ca.Function, storage_rows: tuple[int, ...],
                    nx: int, nz: int, nu: int, nd: int, *, sample_time: float, substeps: int,
                    newton_iterations: int,
                    robust_substeps: int, robust_iterations: int,
                    state_scale: np.ndarray) -> list[ca.Function]:
    """[newton_inverse, fast_step, robust_step] for ``residual(x, xdot, z, u, d)``.

    ``storage(x)``: masses whose time derivatives are the residual rows ``storage_rows``.
    """
    x, w = ca.MX.sym("x", nx), ca.MX.sym("w", nx + nz)
    u, d = ca.MX.sym("u", nu), ca.MX.sym("d", nd)
    J_inv = ca.MX.sym("N_inv", nx + nz, nx + nz)
    fast = _Scheme(residual, storage, storage_rows, nx, nz, nu, nd, sample_time / substeps,
                   state_scale)
    robust = _Scheme(residual, storage, storage_rows, nx, nz, nu, nd,
                     sample_time / robust_substeps, state_scale)
    names_out = ["x_next", "w_next", "correction", "rate"]
    return [
        ca.Function("newton_inverse", [x, w, u, d], [fast.inverse(x, w, u, d)],
                    ["x", "w", "u", "d"], ["N_inv"]),
        ca.Function("fast_step", [x, w, u, d, J_inv],
                    list(fast.steps(x, w, u, d, J_inv, substeps, newton_iterations)),
                    ["x", "w", "u", "d", "N_inv"], names_out),
        ca.Function("robust_step", [x, w, u, d],
                    list(robust.steps(x, w, u, d, None, robust_substeps, robust_iterations)),
                    ["x", "w", "u", "d"], names_out),
    ]
