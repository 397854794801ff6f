"""H-infinity norm of LTI systems, continuous and discrete time, without SLICOT.

Stability first: a continuous system with a pole of real part >= 0, or a discrete one with a pole
of modulus >= 1, has norm ``inf`` (exact test on the computed eigenvalues; no tolerance band, so a
stable pole at -1e-12 is stable). Then the two-step algorithm of Bruinsma & Steinbuch (1990), a
quadratically convergent variant of the Hamiltonian bisection of Boyd, Balakrishnan & Kabamba
(1989): from a lower bound ``lb`` (the largest singular value at zero, the Nyquist frequency and
the pole frequencies), the level ``g = lb (1 + rtol)`` is a singular value of G at exactly the
frequencies where the pencil below has eigenvalues on the imaginary axis (unit circle). The gain
exceeds g only between two such frequencies, so the largest singular value at their midpoints is
the next lower bound; without such frequencies (or without progress) ``lb <= ||G||_inf <= g``.

Pencil ``lambda E - M`` on (x, p, u, v), the extended Hamiltonian (symplectic) form that needs no
inverse of ``D^T D - g^2 I``::

    continuous: M = [A 0 B 0; 0 -A^T 0 -C^T; 0 B^T -gI D^T; C 0 D -gI], E = diag(I, I, 0, 0)
    discrete:   M = [A 0 B 0; 0 I 0 0; 0 B^T -gI D^T; C 0 D -gI],
                E = [I 0 0 0; 0 A^T 0 C^T; 0 0 0 0; 0 0 0 0]

(G u = g v and G^H v = g u at s = lambda). Eigenvalues are taken as on the axis (circle) within
a loose tolerance: a spurious one only costs a singular-value evaluation, a missed one would
stop the iteration low.
"""

from __future__ import annotations

import control
import numpy as np
from scipy.linalg import eig

from acstudy.synthesis.scaling import balance_states

DEFAULT_RTOL = 1e-9  # the norm lies in [value, value * (1 + rtol)]
_AXIS_TOL = 1e-4  # |Re s| (| |z| - 1 |) below this x max(1, |s|) counts as on the axis (circle)
_MAX_ITER = 60


def hinf_norm(sys: control.StateSpace, rtol: float = DEFAULT_RTOL) -> float:
    """H-inf norm of a continuous- or discrete-time StateSpace; ``inf`` when it is unstable.

    The result is a gain the system attains (at :func:`peak_gain`'s frequency) and the norm is at
    most ``result * (1 + rtol)``.
    """
    return peak_gain(sys, rtol)[0]


def peak_gain(sys: control.StateSpace, rtol: float = DEFAULT_RTOL) -> tuple[float, float]:
    """(H-inf norm, a frequency where it is attained): rad/s for continuous systems, rad/sample
    in [0, pi] for discrete ones (``(inf, nan)`` when unstable; ``inf`` frequency when the peak
    is the feedthrough D of a continuous system)."""
    if not rtol > 0:
        raise ValueError(f"rtol must be > 0, got {rtol}")
    A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (sys.A, sys.B, sys.C, sys.D))
    discrete = bool(sys.isdtime(strict=True))
    n = A.shape[0] if sys.nstates else 0
    D = D.reshape(sys.noutputs, sys.ninputs)
    if n == 0 or not B.size or not C.size:
        return _sigma_max(D), (0.0 if discrete else float("inf"))
    poles = np.linalg.eigvals(A)
    if (np.max(np.abs(poles)) >= 1) if discrete else (np.max(poles.real) >= 0):
        return float("inf"), float("nan")
    t = balance_states([A], [B], [C])  # diagonal similarity; balancing A alone can make the
    A, B, C = A * t[None, :] / t[:, None], B / t[:, None], C * t[None, :]  # pencil worse

    def gain(freq: float) -> float:
        s = np.exp(1j * freq) if discrete else 1j * freq
        return _sigma_max(D + C @ np.linalg.solve(s * np.eye(n) - A, B))

    candidates = _initial_frequencies(poles, discrete)
    values = [gain(f) for f in candidates]
    if discrete:
        best, peak = max(zip(values, candidates))
    else:
        best, peak = max(zip(values + [_sigma_max(D)], candidates + [float("inf")]))
    if best == 0.0:  # zero at 2n + 2 points: a rational function of degree <= 2n is zero
        grid = _probe_frequencies(poles, discrete, 2 * n + 2)
        best, peak = max(zip([gain(f) for f in grid], grid))
        if best == 0.0:
            return 0.0, 0.0
    for _ in range(_MAX_ITER):
        level = best * (1 + rtol)
        freqs = _crossings(A, B, C, D, level, discrete)
        if freqs.size == 0:
            break
        mids = np.concatenate([freqs, (freqs[1:] + freqs[:-1]) / 2])
        values = [gain(f) for f in mids]
        k = int(np.argmax(values))
        if not values[k] > level:
            break
        best, peak = values[k], float(mids[k])
    return float(best), float(peak)


def _sigma_max(M: np.ndarray) -> float:
    return float(np.linalg.svd(M, compute_uv=False)[0]) if M.size else 0.0


def _initial_frequencies(poles: np.ndarray, discrete: bool) -> list[float]:
    """0 (and pi), plus the modulus and imaginary part (angle) of every pole."""
    if discrete:
        freqs = [0.0, np.pi, *np.abs(np.angle(poles))]
    else:
        freqs = [0.0, *np.abs(poles), *np.abs(poles.imag)]
    return sorted({float(f) for f in freqs if np.isfinite(f)})


def _probe_frequencies(poles: np.ndarray, discrete: bool, count: int) -> list[float]:
    if discrete:
        return list(np.linspace(0.0, np.pi, count))
    mags = np.abs(poles)
    lo, hi = max(float(mags.min()), 1e-12), max(float(mags.max()), 1e-12)
    return list(np.logspace(np.log10(lo) - 2, np.log10(hi) + 2, count))


def _crossings(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, level: float,
               discrete: bool) -> np.ndarray:
    """Sorted frequencies in [0, inf) (resp. [0, pi]) where ``level`` is a singular value."""
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    Z = np.zeros
    In = np.eye(n)
    if discrete:
        M = np.block([[A, Z((n, n)), B, Z((n, p))], [Z((n, n)), In, Z((n, m)), Z((n, p))],
                      [Z((m, n)), B.T, -level * np.eye(m), D.T],
                      [C, Z((p, n)), D, -level * np.eye(p)]])
        E = np.block([[In, Z((n, n)), Z((n, m + p))], [Z((n, n)), A.T, Z((n, m)), C.T],
                      [Z((m + p, 2 * n + m + p))]])
    else:
        M = np.block([[A, Z((n, n)), B, Z((n, p))], [Z((n, n)), -A.T, Z((n, m)), -C.T],
                      [Z((m, n)), B.T, -level * np.eye(m), D.T],
                      [C, Z((p, n)), D, -level * np.eye(p)]])
        E = np.block([[np.eye(2 * n), Z((2 * n, m + p))], [Z((m + p, 2 * n + m + p))]])
    alpha, beta = eig(M, E, right=False, homogeneous_eigvals=True)
    finite = np.abs(beta) > 1e-12 * np.abs(alpha)
    lam = alpha[finite] / beta[finite]
    if discrete:
        on = np.abs(np.abs(lam) - 1.0) <= _AXIS_TOL
        freqs = np.abs(np.angle(lam[on]))
    else:
        on = np.abs(lam.real) <= _AXIS_TOL * np.maximum(1.0, np.abs(lam))
        freqs = np.abs(lam[on].imag)
    return np.unique(freqs)
