"""AD linearization in a charge-preserving reduced coordinate.

The refrigerant charge M(x) = sum_k m_k(x) is an exact invariant, so the 12-state Jacobian A has
one zero eigenvalue with left null vector q = dM/dx. Perturbations that keep the charge satisfy
q . dx = 0; the condenser two-phase length zeta_c2 is dropped and recovered from it:

    dx = T dx_r,  T = [I_11 with the row -q_kept / q_zeta_c2 inserted at zeta_c2]

so the reduced model dx_r' = P A T dx_r + P B du + P Bd dd, dy = C T dx_r + D du + Dd dd
(P deletes the zeta_c2 row) has exactly the nonzero eigenvalues of A, and the same 11 physical
coordinates at every operating point (what a grid LPV model needs).

Descriptor form: E [dx; dz]' = A [dx; dz] + B du + Bd dd with the five mass flows z algebraic
(zero columns of E). In the reduced coordinate the sum of the zone mass rows vanishes
identically (it is q . dx' = 0 = sum of the boundary flows), so the condenser two-phase mass row
is dropped too: a square 16 x 16 pencil with singular E.

A parametric cycle's theta is an argument of the Jacobian functions of its own (after d), so
Bd and Dd are the Jacobians with respect to the four disturbances alone.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from acstudy_vcc.cycle import ALGEBRAIC, DISTURBANCE_NAMES, INPUTS, STATES, Cycle

DROPPED_STATE = 6            # zeta_c2
DROPPED_DESCRIPTOR_ROW = 8   # condenser two-phase zone mass row
KEPT_STATES = tuple(s for i, s in enumerate(STATES) if i != DROPPED_STATE)


def _symbols(cycle: Cycle) -> tuple[ca.MX, ...]:
    """x, u, d, theta and the cycle's argument [d; theta]."""
    x, u = ca.MX.sym("x", len(STATES)), ca.MX.sym("u", len(INPUTS))
    d, theta = ca.MX.sym("d", len(DISTURBANCE_NAMES)), ca.MX.sym("theta", len(cycle.parameters))
    return x, u, d, theta, ca.vertcat(d, theta)


def ode_jacobians(cycle: Cycle) -> ca.Function:
    """(x, u, d, theta) -> A, B, Bd, C, D, Dd, dM/dx of the full 12-state model, by AD."""
    x, u, d, theta, d_theta = _symbols(cycle)
    xdot = cycle.xdot(x, u, d_theta)
    y = cycle.outputs(x, u, d_theta)
    jac = [ca.jacobian(e, v) for e in (xdot, y) for v in (x, u, d)]
    charge = cycle.charge(x, theta) if cycle.parameters else cycle.charge(x)
    return ca.Function("ode_jacobians", [x, u, d, theta], jac + [ca.jacobian(charge, x)])


def descriptor_jacobians(cycle: Cycle) -> ca.Function:
    """(x, z, u, d, theta) -> E, A, B, Bd, C, D, Dd of the 17-variable descriptor form, by
    AD."""
    x, u, d, theta, d_theta = _symbols(cycle)
    z = ca.MX.sym("z", len(ALGEBRAIC))
    Ex, F = cycle.descriptor(x, z, u, d_theta)
    w = ca.vertcat(x, z)
    E = ca.horzcat(Ex, ca.MX(Ex.shape[0], len(ALGEBRAIC)))
    y = cycle.outputs(x, u, d_theta)
    return ca.Function("descriptor_jacobians", [x, z, u, d, theta],
                       [E, ca.jacobian(F, w), ca.jacobian(F, u), ca.jacobian(F, d),
                        ca.jacobian(y, w), ca.jacobian(y, u), ca.jacobian(y, d)])


def evaluate(fn: ca.Function, *args) -> list[np.ndarray]:
    return [np.asarray(v, dtype=float) for v in fn(*args)]


def reduction(charge_gradient: np.ndarray) -> np.ndarray:
    """T (12 x 11): dx = T dx_r keeps q . dx = 0."""
    q = np.ravel(charge_gradient)
    keep = [i for i in range(len(q)) if i != DROPPED_STATE]
    T = np.zeros((len(q), len(keep)))
    T[keep, np.arange(len(keep))] = 1.0
    T[DROPPED_STATE] = -q[keep] / q[DROPPED_STATE]
    return T


def reduce_ode(A, B, Bd, C, D, Dd, charge_gradient) -> tuple[np.ndarray, ...]:
    """Reduced (A, B, Bd, C, D, Dd) in the KEPT_STATES coordinate."""
    T = reduction(charge_gradient)
    keep = [i for i in range(T.shape[0]) if i != DROPPED_STATE]
    return A[keep] @ T, B[keep], Bd[keep], C @ T, D, Dd


def reduce_descriptor(E, A, B, Bd, C, D, Dd, charge_gradient) -> tuple[np.ndarray, ...]:
    """Reduced descriptor matrices: states KEPT_STATES + ALGEBRAIC, one mass row dropped."""
    n, m = len(STATES), len(ALGEBRAIC)
    T = np.zeros((n + m, n - 1 + m))
    T[:n, :n - 1] = reduction(charge_gradient)
    T[n:, n - 1:] = np.eye(m)
    rows = [i for i in range(E.shape[0]) if i != DROPPED_DESCRIPTOR_ROW]
    return E[rows] @ T, A[rows] @ T, B[rows], Bd[rows], C @ T, D, Dd
