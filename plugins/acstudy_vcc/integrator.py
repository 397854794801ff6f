"""Fixed-step stiff integrators in CasADi for implicit systems

    E(x) xdot = F(x, z, u, d)      (rows of E for algebraic equations are zero)

given as a residual r(x, v, z, u, d) = E(x) v - F, affine in (v, z). Two schemes:

- ``exponential_functions``: the exponential time-differencing scheme ETD2RK (Cox & Matthews
  2002) on xdot = g(x) with a linear part L (the Jacobian dg/dx, reused across samples until it
  is stale) and a projection onto the charge manifold after every step (Hairer, Lubich &
  Wanner, Geometric Numerical Integration, IV.4). The fast path of the vcc plants.
- ``sdirk_functions``: 3-stage SDIRK with simplified Newton iterations (below). The robust
  fallback of the exponential scheme.

Exponential scheme. g(x) solves r(x, g, z) = 0 for (g, z) (one linear solve); with
N(x) = g(x) - L x and phi_1(A) = (e^A - I) / A, phi_2(A) = (e^A - I - A) / A^2:

    a = x + h phi_1(h L) g(x),    x_next = a + h phi_2(h L) (N(a) - N(x))

exact for a linear system with L its matrix (so the one-sample response of the simulator is the
zero-order-hold response of the linearization, however stiff), second order for any L (the
stale part of L stays in N). ``rate`` = h |N(a) - N(x)| / |a - x| (scaled max norms), about
h |dg/dx - L| plus the curvature of g over the step, measures how stiff the part left in N is:
the simulator refreshes L when it grows. The projection
x <- x + S^2 q lambda (q = dM/dx, S the state scales, M the total of ``storage``) solves
M(x) = M_0 by Newton in lambda, so the total charge is an invariant of the integrator up to
round-off, whatever the scheme's truncation error.

SDIRK scheme: 3-stage SDIRK (Alexander 1977; L-stable, stiffly accurate, order 3) with
simplified Newton iterations. Stage unknowns w_i = [K_i; z_i] (K_i the stage derivative) solve
r(w_i) = E(X_i) K_i - F(X_i, z_i) = 0, X_i = x + h sum_{j<i} a_ij K_j + h gamma K_i;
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

Storages of a parametric model: ``storage(x)``, or ``storage(x, theta)`` where theta (the
model's varying parameters, e.g. an efficiency that moves a zone's mean enthalpy) is the last
``storage.size1_in(1)`` entries of the argument d of the residual; ``charge`` and
``charge_projection`` then take theta as their last argument too.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.linalg

GAMMA = 0.43586652150845899942
_B1 = -(6 * GAMMA**2 - 16 * GAMMA + 1) / 4
_B2 = (6 * GAMMA**2 - 20 * GAMMA + 5) / 4
SDIRK3_A = ((GAMMA, 0.0, 0.0), ((1 - GAMMA) / 2, GAMMA, 0.0), (_B1, _B2, GAMMA))
ALGEBRAIC_SCALE = 1e-2


def _stored(storage: ca.Function, x, d):
    """``storage(x)``, or ``storage(x, theta)`` with theta the last entries of d (module
    docstring)."""
    return storage(x) if storage.n_in() == 1 else \
        storage(x, d[d.shape[0] - storage.size1_in(1):])


def _parameter_args(storage: ca.Function) -> list[ca.MX]:
    """[theta] for a storage of (x, theta), else []."""
    return [] if storage.n_in() == 1 else [ca.MX.sym("theta", storage.size1_in(1))]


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
        theta = _parameter_args(storage)
        storage_rate = ca.Function("storage_rate", [xs, vs] + theta,
                                   [ca.jtimes(storage(xs, *theta), xs, vs)])
        rows = list(storage_rows)
        rate_args = [X, wv[:nx]] + ([d[nd - theta[0].shape[0]:]] if theta else [])
        r[rows] = r[rows] - storage_rate(*rate_args) + \
            (_stored(storage, X, d) - target) / (h * GAMMA)
        self.stage = ca.Function("stage_residual", [wv, base, target, u, d], [r])
        self.matrix = ca.Function("newton_matrix", [wv, base, target, u, d],
                                  [ca.jacobian(r, wv)])
        self.scale = ca.DM(np.r_[np.asarray(state_scale) / (h * GAMMA),
                                 np.full(nz, ALGEBRAIC_SCALE)])

    def inverse(self, x, w, u, d):
        J = self.matrix(w, x, _stored(self.storage, x, d), u, d)
        return ca.densify(ca.solve(J, ca.DM.eye(self.nx + self.nz), "qr"))

    def steps(self, x, w, u, d, J_inv, substeps: int, iterations: int):
        """``substeps`` steps; ``J_inv`` None: a fresh Newton matrix at every stage."""
        correction, rate = ca.MX(0.0), ca.MX(0.0)
        for _ in range(substeps):
            K, G = [], []
            stored = _stored(self.storage, x, d)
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
                G.append((_stored(self.storage, base + self.h * GAMMA * K[i], d) - target)
                         / (self.h * GAMMA))
            x = base + self.h * GAMMA * K[2]
        return x, w, correction, rate


def sdirk_functions(residual: ca.Function, storage: ca.Function, storage_rows: tuple[int, ...],
                    nx: int, nz: int, nu: int, nd: int, *, sample_time: float, substeps: int,
                    newton_iterations: int,
                    robust_substeps: int, robust_iterations: int,
                    state_scale: np.ndarray) -> list[ca.Function]:
    """[newton_inverse, fast_step, robust_step] for ``residual(x, xdot, z, u, d)``.

    ``storage(x)`` (or ``storage(x, theta)``, module docstring): masses whose time derivatives
    are the residual rows ``storage_rows``.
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


STEP_PROJECTION_ITERATIONS = 1  # Newton steps onto M(x) = M_0 after an exponential step
# (its charge error is ~1e-8 relative, so one quadratic step leaves round-off)
PROJECTION_ITERATIONS = 3  # ... after a robust step (charge off by up to its Newton tolerance)
MOTION_FLOOR = 1e-8  # scaled state change of a step below which the rate is not measured
MERGED = {"cse": True}  # CasADi: merge common subexpressions of an inlined graph (the rows' AD
#                         repeats the property splines: rates ~30 % cheaper, dg/dx ~5x)


def _options(merge: bool) -> dict:
    """The options of a function whose graph is inlined when ``merge`` (``MERGED``)."""
    return MERGED if merge else {}


def _rates(residual: ca.Function, system: ca.Function | None, nx: int, nz: int, nu: int,
           nd: int, h: float, merge: bool = False) -> tuple[ca.Function, ca.Function]:
    """(x, u, d) -> w = [g; z] and (x, u, d) -> h L = h dg/dx.

    r(x, w) = M(x) w - b(x) is affine in w = [v; z], so w = M^-1 b is one linear solve, with M
    and b from ``system(x, z, u, d) -> (E, F)`` (M = [E, -dF/dz], b = F(z = 0): about one
    residual's cost) or else by AD of ``residual`` (about twice that); dg/dx by AD of
    ``residual`` (only at a refresh: a full Jacobian costs ~10 residuals). ``merge``: both
    graphs inlined with their common subexpressions merged (``MERGED``; dg/dx ~5x cheaper).
    """
    x, u, d = ca.MX.sym("x", nx), ca.MX.sym("u", nu), ca.MX.sym("d", nd)
    if system is not None:
        z = ca.MX.sym("z", nz)
        E, F = system.call([x, z, u, d], merge, False)
        E, b, F_z = ca.substitute([E, F, ca.jacobian(F, z)], [z], [ca.DM.zeros(nz)])
        matrix = ca.horzcat(E, -F_z) if nz else E
    else:
        names, r = residual.name_in(), residual.name_out(0)
        affine = residual.factory("affine_residual", names,
                                  [r, f"jac:{r}:{names[1]}", f"jac:{r}:{names[2]}"])
        r0, r_v, r_z = affine(x, ca.DM.zeros(nx), ca.DM.zeros(nz), u, d)
        matrix, b = ca.horzcat(r_v, r_z), -r0
    sol = ca.solve(matrix, b, "qr")
    rate = ca.Function("rate", [x, u, d], [sol], _options(merge))
    w = ca.MX.sym("w", nx + nz)
    r_x = ca.jacobian(residual.call([x, w[:nx], w[nx:], u, d], merge, False)[0], x)
    jac = -h * ca.solve(matrix, ca.substitute(r_x, w, sol), "qr")[:nx, :]
    return rate, ca.Function("rate_jacobian", [x, u, d], [ca.densify(jac)], ["x", "u", "d"],
                             ["hL"], _options(merge))


def _projection(name: str, storage: ca.Function, nx: int, state_scale: np.ndarray,
                iterations: int, merge: bool = False) -> ca.Function:
    """(x, M_0[, theta]) -> x on M(x) = M_0 along S^2 dM/dx (``iterations`` Newton steps;
    theta for a storage of (x, theta)). ``merge``: the graph inlined with its common
    subexpressions merged (``MERGED``)."""
    x, target = ca.MX.sym("x", nx), ca.MX.sym("M0")
    theta = _parameter_args(storage)
    total = ca.sum1(storage.call([x] + theta, merge, False)[0])
    value = ca.Function("charge_and_gradient", [x] + theta, [total, ca.gradient(total, x)])
    metric = ca.DM(np.asarray(state_scale, float) ** 2)
    y = x
    for _ in range(iterations):
        M, q = value.call([y] + theta, merge, False)
        y = y + metric * q * (target - M) / ca.dot(q, metric * q)
    return ca.Function(name, [x, target] + theta, [y], ["x", "M0"] + ["theta"] * len(theta),
                       ["x_next"], _options(merge))


def exponential_functions(residual: ca.Function, storage: ca.Function,
                          storage_rows: tuple[int, ...], nx: int, nz: int, nu: int, nd: int, *,
                          sample_time: float, substeps: int, newton_iterations: int,
                          robust_substeps: int, robust_iterations: int, state_scale: np.ndarray,
                          system: ca.Function | None = None,
                          projection_iterations: int = STEP_PROJECTION_ITERATIONS,
                          merge: bool = False, guard: ca.Function | None = None,
                          outputs: ca.Function | None = None) -> list[ca.Function]:
    """[rate_jacobian, exponential_step, charge_projection, charge, robust_step] for
    ``residual(x, v, z, u, d) = E(x) v - F(x, z, u, d)``, affine in v and z. The arguments are
    those of ``sdirk_functions``, whose ``robust_step`` is the fallback (``storage_rows``,
    ``newton_iterations``, ``robust_*`` serve it only); optional ``system(x, z, u, d) -> (E, F)``
    (E the coefficient of xdot, nx + nz rows) makes the rates about twice as cheap;
    ``projection_iterations``: Newton steps of the projection after each exponential step;
    ``merge``: the rates, their Jacobian and the step's projection inlined with their common
    subexpressions merged (``MERGED``: the same values to round-off, cheaper);
    ``guard(x, u, d) -> g``, ``outputs(x, u, d) -> y``: extra outputs of the step, g and y at
    its end state (in that order, after rate).

    - ``rate_jacobian(x, u, d) -> hL`` (nx x nx, column-major): h dg/dx, h = sample_time /
      substeps the step compiled in;
    - ``exponential_step(x, u, d, hL, Phi1, Phi2, M0) -> (x_next, w, rate[, guard][, y])``: one
      sample in ``substeps`` ETD2RK steps with Phi_k = phi_k(h L) (``phi_products``), projected
      onto the charge M0; w = [g; z] at the sample's start;
    - ``charge_projection(x, M0) -> x_next``; ``charge(x) -> M``: the total of ``storage``
      (with a last argument theta for a storage of (x, theta), module docstring).
    """
    h = sample_time / substeps
    rate, jacobian = _rates(residual, system, nx, nz, nu, nd, h, merge)
    project = _projection("charge_projection", storage, nx, state_scale, PROJECTION_ITERATIONS)
    step_projection = _projection("step_projection", storage, nx, state_scale,
                                  projection_iterations, merge)
    x, u, d = ca.MX.sym("x", nx), ca.MX.sym("u", nu), ca.MX.sym("d", nd)
    hL, Phi1, Phi2 = (ca.MX.sym(n, nx, nx) for n in ("hL", "Phi1", "Phi2"))
    target = ca.MX.sym("M0")
    scale = ca.DM(np.asarray(state_scale, float))
    y, worst, w_start = x, ca.MX(0.0), None
    for _ in range(substeps):
        w = rate(y, u, d)
        w_start = w if w_start is None else w_start
        g = w[:nx]
        a = y + h * ca.mtimes(Phi1, g)
        change = rate(a, u, d)[:nx] - g - ca.mtimes(hL, a - y) / h  # N(a) - N(y)
        worst = ca.fmax(worst, h * ca.mmax(ca.fabs(change) / scale)
                        / ca.fmax(ca.mmax(ca.fabs(a - y) / scale), MOTION_FLOOR))
        y = a + h * ca.mtimes(Phi2, change)
    theta = _parameter_args(storage)
    x_next = step_projection(y, target, *([d[nd - theta[0].shape[0]:]] if theta else []))
    results, names = [x_next, w_start, worst], ["x_next", "w", "rate"]
    for extra, name in ((guard, "guard"), (outputs, "y")):
        if extra is not None:
            results, names = results + [extra(x_next, u, d)], names + [name]
    step = ca.Function("exponential_step", [x, u, d, hL, Phi1, Phi2, target], results,
                       ["x", "u", "d", "hL", "Phi1", "Phi2", "M0"], names)
    charge = ca.Function("charge", [x] + theta, [ca.sum1(storage(x, *theta))],
                         ["x"] + ["theta"] * len(theta), ["M"])
    sdirk = sdirk_functions(residual, storage, storage_rows, nx, nz, nu, nd,
                            sample_time=sample_time, substeps=substeps,
                            newton_iterations=newton_iterations,
                            robust_substeps=robust_substeps,
                            robust_iterations=robust_iterations, state_scale=state_scale)
    return [jacobian, step, project, charge, sdirk[2]]


def phi_products(hL: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(phi_1(hL), phi_2(hL)) from one exponential of a 3n x 3n block matrix
    (the top row of exp([[hL, I, 0], [0, 0, I], [0, 0, 0]]) is [e^hL, phi_1, phi_2])."""
    n = len(hL)
    block = np.zeros((3 * n, 3 * n))
    block[:n, :n] = hL
    block[:n, n:2 * n] = np.eye(n)
    block[n:2 * n, 2 * n:] = np.eye(n)
    top = scipy.linalg.expm(block)[:n]
    return top[:, n:2 * n], top[:, 2 * n:]


def _phi_scalars(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """phi_1(z), phi_2(z) elementwise for complex z (Taylor series where |z| < 0.1)."""
    small = np.abs(z) < 0.1
    zs = np.where(small, 1.0, z)
    e = np.exp(zs)
    phi1 = np.where(small, 0.0, (e - 1) / zs)
    phi2 = np.where(small, 0.0, (e - 1 - zs) / zs**2)
    t1, t2, term = np.zeros_like(z), np.zeros_like(z), np.ones_like(z)
    for k in range(1, 10):  # z^(k-1)/k! and z^(k-1)/(k+1)!
        term = term / k if k > 1 else term
        t1 = t1 + term
        t2 = t2 + term / (k + 1)
        term = term * z
    return np.where(small, t1, phi1), np.where(small, t2, phi2)


class ScaledPhi:
    """(phi_1(s hL), phi_2(s hL)) for many scale factors s from one eigendecomposition of hL
    (event location: steps of several lengths from one state). ``None`` from ``__call__`` where
    the eigenvectors are too ill-conditioned for that (then use ``phi_products``)."""

    MAX_CONDITION = 1e8

    def __init__(self, hL: np.ndarray):
        self._lambda, self._V = np.linalg.eig(hL)
        self._ok = np.linalg.cond(self._V) < self.MAX_CONDITION
        self._V_inv = np.linalg.inv(self._V) if self._ok else None

    def __call__(self, s: float) -> tuple[np.ndarray, np.ndarray] | None:
        if not self._ok:
            return None
        phi1, phi2 = _phi_scalars(s * self._lambda)
        V, V_inv = self._V, self._V_inv
        return ((V * phi1) @ V_inv).real, ((V * phi2) @ V_inv).real
