"""The augmented (generalized) plant of the H-inf LPV design (docs/controllers.md).

Signals are scaled first (value / scale: e.g. Pa / 1e3 -> kPa, rpm / 1e3, % / 10). With the
scaled plant ``x' = A x + B u + Bd d``, ``y = C x + D u + Dd d`` (tracked outputs only):

    exogenous w = [d (disturbances), r (references), n (normalized noise)]
    controls  u
    measured  e_m = r - y - Wn n              (the controller sees the measured error)
    z_e = W_e(s) e_m, W_e,i = K_e,i / (s + eps_e,i)    (integral-type for small eps_e)
    z_u = W_u u
    z_y = W_y(s) y, W_y,i = K_y s / (eps_y s + w_y)   (optional, the paper's output weight)

Weighting the measured error (not r - y) removes the floor that flat noise puts under gamma.

With ``integral_action`` the plant input is the output of an integrator, u = integral of v, and
the synthesis designs v = K(s) e_m: the implemented controller then contains a pure integrator
per input (zero steady-state error whenever the loop is stable), W_u weights the input rate v,
and B2 = [0; I] is the same at every vertex.

Sampled-data design (:func:`sampled_generalized_plant`): the controller runs at the sample time
h with the plant inputs held (ZOH), so the design plant is the ZOH discretization of the
generalized plant (integrators, if any, as discrete accumulators u_{k+1} = u_k + h v_k, since
the runner holds u over the sample), mapped to the w-plane by the inverse bilinear transform
s = (2/h)(z - 1)/(z + 1). The bilinear map preserves the H-inf norm and stability, so a
continuous-time design on the w-plane plant is an exact discrete-time design: implemented by the
Tustin rule (:func:`tustin`) it gives the same closed loop. Fast plant modes (|lambda| h >> 1)
land near -2/h in the w-plane, which also conditions the LMIs.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class DesignWeights:
    """Weights in scaled units, one entry per tracked output (error, output, noise) or input
    (control). output_gain None: no W_y."""

    error_gain: np.ndarray
    error_pole: np.ndarray
    control_weight: np.ndarray
    noise: np.ndarray
    output_gain: float | None = None
    output_eps: float = 0.1
    output_omega: float = 1.0
    integral_action: bool = False


def generalized_plant(A, B, Bd, C, D, Dd, w: DesignWeights):
    """Generalized plant P with inputs [d, r, n, u (or v)] and outputs [z_e, z_u, (z_y), e_m];
    with ``w.integral_action`` its first states after x are the input integrators."""
    import control  # python-control: imported at design time only
    if w.integral_action:
        n, m = B.shape
        A = np.block([[A, B], [np.zeros((m, n + m))]])
        B = np.vstack([np.zeros((n, m)), np.eye(m)])
        Bd = np.vstack([Bd, np.zeros((m, Bd.shape[1]))])
        C = np.hstack([C, D])
        D = np.zeros_like(D)
    n, m = B.shape
    q = C.shape[0]
    md = Bd.shape[1]
    Wn = np.diag(w.noise)
    Ke, eps = np.diag(w.error_gain), np.diag(w.error_pole)
    # states [x, s_e (error weight), (s_y output weight)]
    blocks_A = [[A, np.zeros((n, q))], [-C, -eps]]
    B_w = [[Bd, np.zeros((n, q)), np.zeros((n, q))], [-Dd, np.eye(q), -Wn]]
    B_u = [[B], [-D]]
    C_z = [[np.zeros((q, n)), Ke], [np.zeros((m, n)), np.zeros((m, q))]]
    D_zw = [[np.zeros((q, md + 2 * q))], [np.zeros((m, md + 2 * q))]]
    D_zu = [[np.zeros((q, m))], [np.diag(w.control_weight)]]
    if w.output_gain is not None:
        a = w.output_omega / w.output_eps
        g = w.output_gain / w.output_eps
        blocks_A = [row + [np.zeros((row[0].shape[0], q))] for row in blocks_A]
        blocks_A.append([C, np.zeros((q, q)), -a * np.eye(q)])
        B_w.append([Dd, np.zeros((q, q)), np.zeros((q, q))])
        B_u.append([D])
        C_z = [row + [np.zeros((row[0].shape[0], q))] for row in C_z]
        C_z.append([g * C, np.zeros((q, q)), -g * a * np.eye(q)])
        D_zw.append([np.hstack([g * Dd, np.zeros((q, 2 * q))])])
        D_zu.append([g * D])
    A_P = np.block(blocks_A)
    nP = A_P.shape[0]
    C_e = np.hstack([-C, np.zeros((q, nP - n))])
    B_P = np.hstack([np.block(B_w), np.block(B_u)])
    C_P = np.vstack([np.block(C_z), C_e])
    D_P = np.block([[np.block(D_zw), np.block(D_zu)],
                    [np.hstack([-Dd, np.eye(q), -Wn]), -D]])
    return control.StateSpace(A_P, B_P, C_P, D_P)


def sampled_generalized_plant(A, B, Bd, C, D, Dd, w: DesignWeights, sample_time: float):
    """The w-plane generalized plant of the sampled-data design at ``sample_time`` (s): same
    inputs, outputs and state order as :func:`generalized_plant`."""
    import control
    h = float(sample_time)
    P = generalized_plant(A, B, Bd, C, D, Dd, replace(w, integral_action=False))
    Pd = P.sample(h, method="zoh")
    Ad, Bd_, Cd, Dd_ = (np.asarray(M, dtype=float) for M in (Pd.A, Pd.B, Pd.C, Pd.D))
    if w.integral_action:  # states [x, s, u]: u_{k+1} = u_k + h v_k, u held over the sample
        m, q = B.shape[1], C.shape[0]
        n, nw = Ad.shape[0], Bd_.shape[1] - m
        Bu, Du = Bd_[:, nw:], Dd_[:, nw:].copy()
        Du[q:q + m] = 0.0  # z_u weights v, not u
        Ad = np.block([[Ad, Bu], [np.zeros((m, n)), np.eye(m)]])
        Bd_ = np.block([[Bd_[:, :nw], np.zeros((n, m))], [np.zeros((m, nw)), h * np.eye(m)]])
        Cd = np.hstack([Cd, Du])
        Dd_ = np.hstack([Dd_[:, :nw], np.zeros((Dd_.shape[0], m))])
        Dd_[q:q + m, nw:] = np.diag(w.control_weight)
    return control.StateSpace(*w_plane(Ad, Bd_, Cd, Dd_, h))


def w_plane(Ad, Bd, Cd, Dd, h: float):
    """Continuous (A, B, C, D) whose Tustin discretization at h (scipy ``cont2discrete``,
    "bilinear") is the discrete (Ad, Bd, Cd, Dd); needs I + Ad invertible."""
    M = np.linalg.inv(np.eye(Ad.shape[0]) + Ad)
    return (2.0 / h) * (Ad - np.eye(Ad.shape[0])) @ M, (2.0 / h) * M @ Bd, 2.0 * Cd @ M, \
        Dd - Cd @ M @ Bd


def tustin(A, B, C, D, h: float):
    """Tustin discretization at h of ``x' = A x + B e, v = C x + D e`` in the realization that
    keeps the state x (scipy ``cont2discrete`` "bilinear"): (Ad, Bd, Cd, Dd)."""
    from scipy.signal import cont2discrete
    return cont2discrete(tuple(np.asarray(M, dtype=float) for M in (A, B, C, D)), h,
                         method="bilinear")[:4]
