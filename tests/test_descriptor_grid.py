"""The "descriptor-grid" model builder on the A/C plant and the hinf-descriptor design on it
(slow: builds two vcc plants, then a 4-point descriptor synthesis)."""

import control
import numpy as np
import pytest
from scipy.linalg import eigvals

from acstudy import BuildContext
from acstudy.plugins import default_registry
from acstudy.synthesis import hinf_lti
from acstudy.synthesis.descriptor import (admissibility, closed_loop, hinf_descriptor,
                                          slow_subsystem)
from acstudy.testing.controllers import _context, trim

pytestmark = pytest.mark.slow

GRID = {"scheduling": ["pe", "SH"], "trim": {"pe": [180e3, 220e3, 2], "SH": [4.0, 12.0, 2]},
        "dense": {"pe": 2, "SH": 2}}


def _make(kind, name, values):
    component = default_registry().get(kind, name, code=True)
    return component.factory(component.params.model_validate(values))


def test_descriptor_grid_of_vcc_descriptor_in_a_vcc_mbm_study(tmp_path):
    """E(p) of rank 11 (five algebraic mass flows), index 1, stable pencils; the explicit form
    of the grid equals vcc-mbm's own linearization (same physics) to the builder's tolerance;
    the poles of the pencil are those of vcc-mbm's explicit model."""
    mbm = _make("plant", "vcc-mbm", {})
    builder = _make("model_builder", "descriptor-grid", {**GRID, "plant": "vcc-descriptor"})
    model = builder.build(BuildContext(mbm, {}))
    assert model.E is not None and model.equivalence < 1e-3
    for point in model.grid_points():
        frozen = model.evaluate(point)
        adm = admissibility(frozen.E, frozen.A)
        assert (adm.rank_E, adm.index, adm.stable) == (11, 1, True)
        lin = mbm.linearize(mbm.trim(dict(zip(model.names, map(float, point)))))
        explicit = np.linalg.eigvals(lin.A)
        pencil = eigvals(frozen.A, frozen.E)
        pencil = pencil[np.isfinite(pencil)]
        for part in (np.real, lambda z: np.abs(np.imag(z))):  # conjugates may swap order
            assert np.allclose(np.sort(part(pencil)), np.sort(part(explicit)), rtol=1e-3,
                               atol=1e-6)
    loaded = builder.load(_saved(model, tmp_path))
    assert loaded.equivalence == model.equivalence
    assert "index" in loaded.report(tmp_path)


def test_descriptor_grid_refuses_an_explicit_plant():
    mbm = _make("plant", "vcc-mbm", {})
    builder = _make("model_builder", "descriptor-grid", GRID)
    with pytest.raises(ValueError, match="not in descriptor form"):
        builder.build(BuildContext(mbm, {}))


def _saved(model, directory):
    model.save(directory / "model")
    return directory / "model"


def _frequency_peak(loop) -> float:
    """Peak singular value of a descriptor loop's response on a dense frequency grid
    (python-control on the slow subsystem): a lower bound of its H-inf norm."""
    G = control.frequency_response(slow_subsystem(*loop), np.logspace(-4, 3, 8001)).frdata
    return float(np.max(np.linalg.svd(np.moveaxis(G, -1, 0), compute_uv=False)))


def test_hinf_descriptor_synthesis_on_the_ac_grid():
    """2 x 2 points of pe 180-220 kPa x SH 4-12 K, hinf-lpv's weights of paper-global-tracking:
    gamma_opt of the common-P design is no better than the worst point's own explicit optimum
    (hinf_lti on the slow subsystem, a frozen lower bound); every frozen loop of the
    reconstructed controllers is index 1 (impulse-free: the algebraic block nonsingular in the
    SVD coordinates of E), stable by the generalized eigenvalues of its pencil (as many finite
    ones as differential states), and its frequency-response peak within the certified
    gamma."""
    from acstudy_control.hinf_descriptor import HinfDescriptorDesign
    mbm = _make("plant", "vcc-mbm", {})
    model = _make("model_builder", "descriptor-grid", {**GRID, "plant": "vcc-descriptor"}
                  ).build(BuildContext(mbm, {}))
    component = default_registry().get("controller", "hinf-descriptor", code=True)
    params = component.params.model_validate({
        "model": "desc", "control_weight": [10.0], "noise": [5000.0, 0.5],
        "design_points": {"pe": 2, "SH": 2}})
    context = _context(mbm, trim(mbm, {"pe": 2e5, "SH": 8.0}), ("pe", "SH"), {"desc": model},
                       0.1)
    design = HinfDescriptorDesign(params, context)
    plants = [design.descriptor_plant(model.evaluate(point)) for point in design.schedule.points]
    result = hinf_descriptor(plants)
    pointwise = [hinf_lti(slow_subsystem(p.E, p.A, np.hstack([p.B1, p.B2]),
                                         np.vstack([p.C1, p.C2]),
                                         np.block([[p.D11, p.D12], [p.D21, np.zeros((2, 2))]])),
                          2, 2).gamma_opt for p in plants]
    assert result.gamma_opt >= max(pointwise) * (1 - 1e-4)
    for p, K in zip(plants, result.controllers):
        loop = closed_loop(p, K)
        E, A = loop[0], loop[1]
        r = np.count_nonzero(np.abs(E).sum(axis=0))  # the algebraic variables: zero columns
        U, s, Vt = np.linalg.svd(E)
        assert np.linalg.matrix_rank((U.T @ A @ Vt.T)[r:, r:]) == len(s) - r  # index 1
        poles = eigvals(A, E)
        assert np.sum(np.isfinite(poles)) == r and np.all(poles[np.isfinite(poles)].real < 0)
        assert _frequency_peak(loop) <= result.gamma * (1 + 1e-6)
