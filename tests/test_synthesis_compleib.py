"""hinf_lti on singular and degenerate COMPleib plants (Leibfritz 2004/2006) and on an exact
disturbance-decoupling plant, against certified full-order levels (tests/data/compleib.json).

Each returned controller is checked a posteriori by two independent norm computations of the
closed loop (acstudy.synthesis.hinf_norm and python-control's SLICOT norm).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import control
import numpy as np
import pytest

from acstudy.synthesis import InfeasibleError, hinf_lti, hinf_norm
from acstudy.synthesis.plant import Partition, closed_loop

DATA = json.loads((Path(__file__).parent / "data" / "compleib.json").read_text())["plants"]
BACKOFF = 1.03  # hinf_lti's default: gamma = 1.03 gamma_opt


def compleib(name: str) -> tuple[control.StateSpace, int, int]:
    M = {k: np.array(v, dtype=float) for k, v in DATA[name].items() if k != "certified"}
    ny, nu = M["C2"].shape[0], M["B2"].shape[1]
    P = control.ss(M["A"], np.hstack([M["B1"], M["B2"]]), np.vstack([M["C1"], M["C2"]]),
                   np.block([[M["D11"], M["D12"]], [M["D21"], np.zeros((ny, nu))]]))
    return P, ny, nu


def closed_loop_norms(P, K, ny, nu) -> tuple[float, float]:
    """(acstudy.synthesis.hinf_norm, python-control norm) of the closed loop."""
    cl = closed_loop(Partition.from_statespace(P, ny, nu), K)
    assert np.max(np.linalg.eigvals(cl.A).real) < 0, "closed loop unstable"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reference = float(control.norm(cl, "inf", tol=1e-10))
    return hinf_norm(cl), reference


def assert_achieves_reported_gamma(result, P, ny, nu):
    ours, reference = closed_loop_norms(P, result.controller, ny, nu)
    # these closed loops are stiff (poles near -1e6): SLICOT's value is off by up to 1e-3 here
    assert ours == pytest.approx(reference, rel=2e-3, abs=1e-6 * result.gamma)
    assert max(ours, reference) <= result.gamma * (1 + 1e-3)
    assert result.achieved == pytest.approx(ours, rel=1e-9)


@pytest.mark.parametrize("name", [
    "HE1",
    pytest.param("AC7", marks=pytest.mark.slow),  # ~10 s
])
def test_singular_plants_reach_the_certified_level(name):
    """HE1 (D21 = 0) and AC7 (D21 rank-deficient): gamma_opt within 0.3 % of the level a
    certified controller achieves, and the returned controller achieves the reported gamma."""
    P, ny, nu = compleib(name)
    level = DATA[name]["certified"]["level"]
    result = hinf_lti(P, ny, nu)
    assert result.gamma_opt == pytest.approx(level, rel=3e-3)
    assert result.gamma <= BACKOFF * level * (1 + 3e-3)
    assert_achieves_reported_gamma(result, P, ny, nu)


def test_ac1_optimum_about_zero():
    """AC1: optimum about 0 (D21 = 0, D12 of rank 2 < 3 controls)."""
    P, ny, nu = compleib("AC1")
    result = hinf_lti(P, ny, nu)
    assert result.gamma_opt < 1e-5
    assert result.gamma < 1e-3
    assert_achieves_reported_gamma(result, P, ny, nu)


def test_exact_disturbance_decoupling():
    """dx/dt = -x + w + u, z = x + u, y = x + w: the observer-based controller u = -xhat,
    dxhat/dt = -xhat + u + (y - xhat) makes z identically 0, so the optimum is 0."""
    P = control.ss([[-1.0]], [[1.0, 1.0]], [[1.0], [1.0]], [[0.0, 1.0], [1.0, 0.0]])
    exact = control.ss([[-3.0]], [[1.0]], [[-1.0]], [[0.0]])  # the decoupling controller
    assert hinf_norm(closed_loop(Partition.from_statespace(P, 1, 1), exact)) < 1e-12
    result = hinf_lti(P, 1, 1)
    assert result.gamma_opt < 1e-5
    assert result.gamma < 1e-3
    assert_achieves_reported_gamma(result, P, 1, 1)


def test_rea4_is_not_stabilizable_in_continuous_time():
    """REA4 is a discrete model in COMPleib; read as continuous, its mode 0.6065 (x8) is
    unstable and not reached by u: a clear InfeasibleError, not a solver failure."""
    P, ny, nu = compleib("REA4")
    with pytest.raises(InfeasibleError, match=r"not stabilizable from u.*0\.6065"):
        hinf_lti(P, ny, nu)


def test_undetectable_mode_is_named():
    """An unstable mode y cannot see: reported before any LMI is solved."""
    P = control.ss(np.diag([1.0, -1.0]), [[1.0, 1.0], [0.0, 1.0]], [[1.0, 1.0], [0.0, 1.0]],
                   [[0.0, 1.0], [0.0, 0.0]])
    with pytest.raises(InfeasibleError, match="not detectable from y"):
        hinf_lti(P, 1, 1)
