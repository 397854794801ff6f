"""Eigenvalues, poles and other unordered sets of numbers compared as sets: each value of one
set is assigned to one of the other by least total distance (scipy's linear_sum_assignment),
so the order a LAPACK build returns them in, or the order of a conjugate pair whose real parts
agree to round-off, cannot change the outcome."""

import numpy as np
from scipy.optimize import linear_sum_assignment


def assert_same_set(actual, expected, *, rtol: float = 1e-7, atol: float = 0.0) -> None:
    """Every value of ``actual`` within ``atol + rtol |e|`` of its assigned value ``e`` of
    ``expected`` (complex allowed; both of one length)."""
    a = np.asarray(actual, dtype=complex).ravel()
    e = np.asarray(expected, dtype=complex).ravel()
    assert a.shape == e.shape, f"{a.size} values against {e.size}"
    rows, cols = linear_sum_assignment(np.abs(a[:, None] - e[None, :]))
    gap = np.abs(a[rows] - e[cols])
    allowed = atol + rtol * np.abs(e[cols])
    worst = int(np.argmax(gap - allowed))
    assert np.all(gap <= allowed), (
        f"{np.sum(gap > allowed)} of {a.size} values apart: {a[rows][worst]} against "
        f"{e[cols][worst]} (distance {gap[worst]:.3g}, allowed {allowed[worst]:.3g})")
