"""The symbolic model capability (acstudy.symbolic) on "vcc-mbm": its prediction against the
plant's simulator (an independent integrator: CVODES BDF against the plant's exponential
scheme), the charge conservation law, the variants' theta."""

import numpy as np
import pytest

from acstudy.symbolic import SymbolicModel, SymbolicPlant, check_prediction


@pytest.fixture(scope="module")
def plant():
    from acstudy_vcc import make_mbm
    return make_mbm()


@pytest.fixture(scope="module")
def point(plant):
    return plant.trim({"pe": 2.0e5, "SH": 8.0})


def test_the_model_is_at_rest_at_the_plants_equilibrium(plant, point):
    model = plant.symbolic_model()
    assert isinstance(plant, SymbolicPlant)
    assert [s.name for s in model.states] == list(plant.signals.names("states"))
    assert [s.name for s in model.outputs] == list(plant.signals.names("outputs"))
    xdot = np.asarray(model.xdot(point.state, point.inputs, point.disturbances, model.theta))
    assert np.max(np.abs(xdot.ravel()) / model.state_scales) < 1e-8
    np.testing.assert_allclose(model.outputs_at(point.state, point.inputs, point.disturbances),
                               point.outputs, rtol=1e-9, atol=1e-9)


def test_charge_is_conserved_off_equilibrium(plant, point):
    """d(charge)/dt = dcharge/dx . xdot = 0 (the valve and compressor flows move refrigerant
    between the heat exchangers only), at a state and inputs away from the trim."""
    import casadi as ca
    model = plant.symbolic_model()
    x = ca.MX.sym("x", len(model.states))
    k = [s.name for s in model.outputs].index("charge")
    charge = model.output_function(x, point.inputs, point.disturbances, model.theta)[k]
    gradient = ca.Function("g", [x], [ca.gradient(charge, x)])
    state = point.state * (1 + 0.01 * np.sin(np.arange(len(point.state))))
    inputs = point.inputs * np.array([1.2, 0.8])
    xdot = np.asarray(model.xdot(state, inputs, point.disturbances, model.theta)).ravel()
    flow = float(np.asarray(model.output_function(state, inputs, point.disturbances,
                                                  model.theta)).ravel()[
        [s.name for s in model.outputs].index("m_comp")])
    rate = float(np.asarray(gradient(state)).ravel() @ xdot)
    assert abs(rate) < 1e-9 * flow


def test_one_step_prediction_matches_the_plant(plant, point):
    """After an input step (Nc +10 %, alpha -5 %), the model integrated by CVODES from the
    plant's state each sample agrees with the plant's next outputs."""
    worst = check_prediction(plant, point, point.inputs * np.array([1.1, 0.95]),
                             sample_time=0.1, steps=1)
    assert worst < 2e-3


def test_a_variant_shares_the_functions_at_its_theta(plant):
    model = plant.symbolic_model()
    name = plant.signals.parameters[0].name
    nominal = plant.signals.parameters[0].nominal
    variant = plant.with_parameters({name: nominal * 1.1}).symbolic_model()
    assert variant.residual.serialize() == model.residual.serialize()
    i = variant.parameters.index(name)
    assert variant.theta[i] == pytest.approx(model.theta[i] * 1.1)


def test_sizes_are_checked(plant):
    model = plant.symbolic_model()
    with pytest.raises(ValueError, match="residual: inputs of sizes"):
        SymbolicModel(model.states[:-1], model.inputs, model.disturbances, model.outputs,
                      model.residual, model.xdot, model.output_function,
                      model.state_scales[:-1], model.parameters, model.theta)


def test_the_switched_plant_offers_its_running_mode():
    """vcc-switched's symbolic model is its running mode's: it predicts the switched plant's
    simulator in that mode as vcc-mbm's predicts vcc-mbm."""
    from acstudy_vcc.switched_plant import make_switched
    from acstudy_vcc.switched_parameters import SwitchedParams
    switched = make_switched(SwitchedParams())
    assert isinstance(switched, SymbolicPlant)
    point = switched.trim({"pe": 2.0e5, "SH": 8.0})
    worst = check_prediction(switched, point, point.inputs * np.array([1.1, 0.95]),
                             sample_time=0.1, steps=1)
    assert worst < 2e-3
