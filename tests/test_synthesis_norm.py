"""acstudy.synthesis.hinf_norm against closed forms, dense frequency sweeps and python-control."""

from __future__ import annotations

import warnings

import control
import numpy as np
import pytest

from acstudy.synthesis import hinf_norm, peak_gain


def random_stable(seed: int, discrete: bool = False) -> control.StateSpace:
    """A random stable system (own generator: reproducible, unlike control.rss)."""
    rng = np.random.default_rng(seed)
    n, m, p = (int(k) for k in rng.integers(1, 7, size=3))
    A = rng.standard_normal((n, n))
    if discrete:
        A *= rng.uniform(0.3, 0.98) / max(np.abs(np.linalg.eigvals(A)))
    else:
        A -= (max(np.linalg.eigvals(A).real) + rng.uniform(0.01, 1.0)) * np.eye(n)
    D = rng.standard_normal((p, m)) if rng.random() < 0.5 else np.zeros((p, m))
    return control.ss(A, rng.standard_normal((n, m)), rng.standard_normal((p, n)), D,
                      rng.uniform(0.01, 1.0) if discrete else 0)


def sweep(sys: control.StateSpace, freqs: np.ndarray) -> float:
    """Largest singular value over the given frequencies (rad/s, or rad/sample when discrete)."""
    points = np.exp(1j * freqs) if sys.isdtime(strict=True) else 1j * freqs
    A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
    resolvent = points[:, None, None] * np.eye(A.shape[0]) - A
    G = D + C @ np.linalg.solve(resolvent, np.broadcast_to(B, (len(points), *B.shape)))
    return float(np.linalg.svd(G, compute_uv=False)[:, 0].max())


@pytest.mark.parametrize("discrete", [False, True])
@pytest.mark.parametrize("seed", range(25))
def test_random_stable_systems_against_python_control(seed, discrete):
    sys = random_stable(seed, discrete)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reference = float(control.norm(sys, "inf", tol=1e-10))
    assert hinf_norm(sys) == pytest.approx(reference, rel=1e-6)


@pytest.mark.parametrize("seed", range(5))
def test_norm_is_attained_at_its_frequency_and_bounds_a_dense_sweep(seed):
    sys = random_stable(100 + seed)
    value, freq = peak_gain(sys)
    assert sweep(sys, np.logspace(-3, 3, 4000)) <= value * (1 + 1e-9)
    if np.isfinite(freq):
        assert sweep(sys, np.array([freq])) == pytest.approx(value, rel=1e-12)


@pytest.mark.parametrize("zeta", [0.01, 0.1, 0.5])
def test_second_order_resonance_peak(zeta):
    """w0^2 / (s^2 + 2 zeta w0 s + w0^2): peak 1 / (2 zeta sqrt(1 - zeta^2)) at
    w0 sqrt(1 - 2 zeta^2) (zeta < 1/sqrt 2)."""
    w0 = 3.0
    sys = control.ss(control.tf([w0**2], [1, 2 * zeta * w0, w0**2]))
    value, freq = peak_gain(sys)
    assert value == pytest.approx(1 / (2 * zeta * np.sqrt(1 - zeta**2)), rel=1e-9)
    assert freq == pytest.approx(w0 * np.sqrt(1 - 2 * zeta**2), rel=1e-3)


def test_first_order_systems():
    assert hinf_norm(control.ss([[-3.0]], [[2.0]], [[1.5]], [[0.0]])) == pytest.approx(1.0)
    # (s + 10) / (s + 1): peak |G(0)| = 10
    assert hinf_norm(control.ss(control.tf([1, 10], [1, 1]))) == pytest.approx(10.0, rel=1e-12)
    # (s + 1) / (s + 10): peak 1 at infinite frequency
    assert peak_gain(control.ss(control.tf([1, 1], [1, 10]))) == (pytest.approx(1.0), np.inf)
    # discrete 1 / (z - a): peak 1 / (1 - |a|), at z = 1 for a > 0 and z = -1 for a < 0
    for a, where in ((0.5, 0.0), (-0.8, np.pi)):
        value, freq = peak_gain(control.ss([[a]], [[1.0]], [[1.0]], [[0.0]], 0.1))
        assert value == pytest.approx(1 / (1 - abs(a)), rel=1e-12)
        assert freq == pytest.approx(where)


def test_discrete_resonance_matches_the_w_plane_image():
    """The bilinear map z = (1 + s) / (1 - s) keeps the H-inf norm."""
    sys = control.ss(control.tf([1.0], [1, 0.05, 1.0]))
    assert hinf_norm(control.c2d(sys, 0.7, method="bilinear")) == \
        pytest.approx(hinf_norm(sys), rel=1e-8)


def test_unstable_and_marginal_systems_are_inf():
    assert hinf_norm(control.ss([[0.5]], [[1]], [[1]], [[0]])) == np.inf
    assert hinf_norm(control.ss([[0.0]], [[1]], [[1]], [[0]])) == np.inf
    assert hinf_norm(control.ss([[1.0]], [[1]], [[1]], [[0]], 0.1)) == np.inf
    assert hinf_norm(control.ss([[-1.0]], [[1]], [[1]], [[0]], 0.1)) == np.inf


def test_static_and_zero_systems():
    assert hinf_norm(control.ss([], [], [], [[3.0, 4.0]])) == pytest.approx(5.0)
    assert hinf_norm(control.ss([[-1.0]], [[0.0]], [[1.0]], [[0.0]])) == 0.0


def test_stable_system_python_control_calls_inf():
    """A stable mode at -1e-9, decoupled from the input: python-control's pole test
    (np.isclose(Re p, 0)) returns inf; the norm is that of 1 / (s + 1)."""
    sys = control.ss(np.diag([-1e-9, -1.0]), [[0.0], [1.0]], [[1.0, 1.0]], [[0.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert control.norm(sys, "inf") == np.inf
    assert hinf_norm(sys) == pytest.approx(1.0, rel=1e-9)


def test_slow_stable_pole_gives_large_finite_norm():
    assert hinf_norm(control.ss([[-1e-9]], [[1.0]], [[1.0]], [[0.0]])) == \
        pytest.approx(1e9, rel=1e-9)


def test_bad_tolerance():
    with pytest.raises(ValueError, match="rtol"):
        hinf_norm(control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]]), rtol=0)
