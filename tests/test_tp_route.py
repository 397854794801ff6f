"""The a posteriori check of hinf-lpv on a full-order model (the paper's route designs on a
reduced model), on the linearized quadruple tank (lti-demo): 4-state Jacobian grid, 2-state
reduced-grid in (y1, y2) coordinates, TP polytope, polytopic hinf-lpv. The loops are recomputed
here with python-control's LFT of the full-order w-plane plant and the implemented (Tustin)
controller."""

import control
import numpy as np
import pytest
from acstudy_control.bank import ControllerBank
from acstudy_control.weights import w_plane
from test_hinf_lpv import SAMPLE_TIME, generalized, workspace

from acstudy.synthesis import hinf_norm

REDUCED = {"reduced": {"plugin": "reduced-grid", "params": {
    "source": "grid", "outputs": ["y1", "y2"], "method": "residualization"}}}
DESIGN = {"integral_action": True, "pole_limit": 40.0, "vertex_io": "common"}


def implemented_loop(ws, controller):
    """Full-order closed loop with K(p) at the box centre (the tank model is constant)."""
    bank = ControllerBank([(K.A, K.B, K.C, K.D) for K in controller.controllers], SAMPLE_TIME)
    K = control.StateSpace(*w_plane(*bank.blend(controller.schedule.weights([0.0, 0.0])),
                                    SAMPLE_TIME))
    return generalized(ws, integral_action=True).lft(K)


def test_full_order_norm_is_reported(tmp_path):
    ws = workspace(tmp_path, full_order_model="grid", **DESIGN)
    controller = ws.controller("hinf", "steps")
    loop = implemented_loop(ws, controller)
    assert controller.design_summary()["worst full-order norm"] == pytest.approx(
        hinf_norm(loop), rel=1e-4)


def test_a_reduced_design_that_destabilizes_the_full_order_plant_is_refused(tmp_path):
    """2-state residualization of the tank (6.6 % relative H-inf error) with an aggressive
    design: the loop on the 4-state plant is unstable, and the check says so."""
    ws = workspace(tmp_path / "a", models=REDUCED, tp_source="reduced", **DESIGN)
    controller = ws.controller("hinf", "steps")
    assert ws.model("reduced").dims.n_states == 2
    assert np.max(np.linalg.eigvals(implemented_loop(ws, controller).A).real) > 0
    checked = workspace(tmp_path / "b", models=REDUCED, tp_source="reduced",
                        full_order_model="grid", **DESIGN)
    with pytest.raises(ValueError, match="does not stabilize the full-order model 'grid'"):
        checked.controller("hinf", "steps")
