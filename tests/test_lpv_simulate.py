"""acstudy.lpv.simulate: LPV time responses against python-control (LTI), closed forms
(scalar time-varying) and scipy's matrix exponential."""

import control
import numpy as np
import pytest
import scipy.linalg
from scipy.special import erfi

from acstudy.lpv import GridLPV, LPVResponse, simulate, tp_transform
from acstudy.lpv.simulate import expm


def constant_model(A, B, C, D, Bd=None, Dd=None, E=None):
    """A GridLPV whose two grid points hold the same system (LTI over p in [0, 1])."""
    def both(M):
        return None if M is None else np.stack([M, M])
    return GridLPV({"p": [0.0, 1.0]}, both(A), both(B), both(C), both(D), Bd=both(Bd),
                   Dd=both(Dd), E=both(E))


def stiff_system(seed=0):
    """4 states with eigenvalues -400, -60, -1 and -0.12 1/s in mixed coordinates, 2 inputs,
    1 disturbance, 3 outputs."""
    rng = np.random.default_rng(seed)
    T = rng.normal(size=(4, 4)) + 3 * np.eye(4)
    A = T @ np.diag([-400.0, -60.0, -1.0, -0.12]) @ np.linalg.inv(T)
    return (A, rng.normal(size=(4, 2)), rng.normal(size=(3, 4)), rng.normal(size=(3, 2)),
            rng.normal(size=(4, 1)), rng.normal(size=(3, 1)))


def relative_error(actual, expected):
    return np.abs(actual - expected).max() / np.abs(expected).max()


def test_lti_matches_python_control_forced_response():
    A, B, C, D, Bd, Dd = stiff_system()
    model = constant_model(A, B, C, D, Bd, Dd)
    time = np.linspace(0.0, 30.0, 301)
    u = np.c_[np.sin(0.7 * time), np.where(time >= 5.0, 1.0, 0.0)]
    d = 0.3 * np.cos(0.2 * time)[:, None]
    x0 = np.array([0.5, -1.0, 0.2, 2.0])
    p = np.full((time.size, 1), 0.4)
    response = simulate(model, time, p, u, d, x0=x0)
    reference = control.forced_response(control.ss(A, np.c_[B, Bd], C, np.c_[D, Dd]), time,
                                        np.c_[u, d].T, X0=x0)
    assert isinstance(response, LPVResponse)
    assert response.outputs.shape == (time.size, 3) and response.states.shape == (time.size, 4)
    assert relative_error(response.outputs, reference.outputs.T) < 1e-10
    assert relative_error(response.states, reference.states.T) < 1e-10
    # without disturbances the channels are left out
    plain = simulate(model, time, p, u, x0=x0)
    reference = control.forced_response(control.ss(A, B, C, D), time, u.T, X0=x0)
    assert relative_error(plain.outputs, reference.outputs.T) < 1e-10


def test_stiff_model_with_a_long_sample_time_is_exact_and_does_not_ring():
    """dt = 0.5 s is 200 times the fastest time constant: the step response is still exact
    (the matrix exponential), where an explicit scheme would blow up."""
    A, B, C, D, _, _ = stiff_system(seed=1)
    time = np.arange(0.0, 80.0 + 1e-9, 0.5)
    u = np.ones((time.size, 2))
    u[0] = 0.0  # linear interpolation: the input ramps from 0 to 1 over the first sample
    response = simulate(constant_model(A, B, C, D), time, np.zeros((time.size, 1)), u)
    reference = control.forced_response(control.ss(A, B, C, D), time, u.T)
    assert relative_error(response.outputs, reference.outputs.T) < 1e-10
    steady = (D - C @ np.linalg.solve(A, B)) @ np.ones(2)
    assert np.allclose(response.outputs[-1], steady, rtol=1e-3)


SCALAR = GridLPV({"p": [1.0, 3.0]}, [[[-1.0]], [[-3.0]]], [[[1.0]], [[1.0]]],
                 [[[1.0]], [[1.0]]], [[[0.0]], [[0.0]]])
"""dx/dt = -p x + u, y = x over p in [1, 3]."""


def scalar_exact(time):
    """SCALAR's response to u = 1 from x(0) = 0 along p(t) = 1 + t:
    x(t) = exp(-(t+1)^2/2) int_0^t exp((s+1)^2/2) ds, with int exp(v^2) dv = sqrt(pi)/2 erfi(v)."""
    return (np.sqrt(np.pi / 2) * np.exp(-(time + 1) ** 2 / 2)
            * (erfi((time + 1) / np.sqrt(2)) - erfi(1 / np.sqrt(2))))


def test_scalar_time_varying_system_against_its_closed_form():
    """Second-order convergence in the sample time (the matrices frozen per sample)."""
    errors = []
    for samples in (21, 41, 81):
        time = np.linspace(0.0, 2.0, samples)
        response = simulate(SCALAR, time, 1.0 + time, np.ones(samples))
        errors.append(np.abs(response.outputs[:, 0] - scalar_exact(time)).max())
    assert errors[0] < 1e-3
    assert errors[0] / errors[1] == pytest.approx(4.0, rel=0.15)
    assert errors[1] / errors[2] == pytest.approx(4.0, rel=0.15)


def test_uneven_sample_times():
    time = np.sort(np.r_[0.0, np.random.default_rng(2).uniform(0.0, 2.0, 400), 2.0])
    response = simulate(SCALAR, time, 1.0 + time, np.ones(time.size))
    assert np.abs(response.outputs[:, 0] - scalar_exact(time)).max() < 1e-4


def test_descriptor_model_matches_its_explicit_form():
    A, B, C, D, _, _ = stiff_system(seed=3)
    E = np.diag([2.0, 1.0, 0.5, 4.0])
    time = np.linspace(0.0, 10.0, 101)
    u = np.c_[np.sin(time), np.cos(time)]
    p = np.zeros((time.size, 1))
    explicit = simulate(constant_model(A, B, C, D), time, p, u)
    descriptor = simulate(constant_model(E @ A, E @ B, C, D, E=E), time, p, u)
    assert relative_error(descriptor.outputs, explicit.outputs) < 1e-10


def test_full_rank_tp_model_reproduces_the_linear_grid_along_a_trajectory():
    """A TP model keeping every singular value equals the grid model interpolated linearly."""
    rng = np.random.default_rng(4)
    axes = {"a": np.linspace(0.0, 1.0, 4), "b": np.linspace(-1.0, 1.0, 3)}
    base = np.diag([-5.0, -1.0, -0.3])
    A = base + 0.3 * rng.normal(size=(4, 3, 3, 3))
    grid = GridLPV(axes, A, rng.normal(size=(4, 3, 3, 1)), rng.normal(size=(4, 3, 2, 3)),
                   np.zeros((4, 3, 2, 1)))
    tp = tp_transform(grid, ranks=[4, 3], hull="hosvd")
    time = np.linspace(0.0, 20.0, 201)
    p = np.c_[time / 20.0, np.sin(time / 3.0)]
    u = np.where((time > 2.0) & (time < 12.0), 1.0, 0.0)
    grid_response = simulate(grid, time, p, u)
    assert relative_error(simulate(tp, time, p, u).outputs, grid_response.outputs) < 1e-9


def test_expm_matches_scipy():
    rng = np.random.default_rng(5)
    for scale in (1e-3, 0.5, 5.0, 80.0):
        M = scale * rng.normal(size=(9, 9)) / 3
        assert relative_error(expm(M), scipy.linalg.expm(M)) < 1e-12
    A, B, _, _, _, _ = stiff_system()
    block = np.zeros((8, 8))
    block[:4, :4], block[:4, 4:6], block[4:6, 6:] = 0.2 * A, 0.2 * B, np.eye(2)
    assert relative_error(expm(block), scipy.linalg.expm(block)) < 1e-10


def test_invalid_arguments():
    A, B, C, D, Bd, Dd = stiff_system()
    model = constant_model(A, B, C, D)
    time = np.linspace(0.0, 1.0, 11)
    p = np.zeros((11, 1))
    with pytest.raises(ValueError, match="strictly increasing"):
        simulate(model, time[::-1], p, np.zeros((11, 2)))
    with pytest.raises(ValueError, match=r"u must have shape \(11, 2\)"):
        simulate(model, time, p, np.zeros((11, 3)))
    with pytest.raises(ValueError, match="without disturbance channels"):
        simulate(model, time, p, np.zeros((11, 2)), np.zeros((11, 1)))
    with pytest.raises(ValueError, match=r"d must have shape \(11, 1\)"):
        simulate(constant_model(A, B, C, D, Bd, Dd), time, p, np.zeros((11, 2)),
                 np.zeros((11, 2)))
    with pytest.raises(ValueError, match="outside the grid range"):
        simulate(model, time, p + 2.0, np.zeros((11, 2)))
    with pytest.raises(ValueError, match="non-finite"):
        simulate(model, time, p, np.full((11, 2), np.nan))
