"""The restart of estimator "ekf" outside its model (``validity``), on the quadruple tank of
studies/lti-demo.toml with a jacobian-grid model over y1, y2 in [-1, 1]: inside the box the
filter is the one without ``validity``, sample for sample; outside, it is off and its estimates
are the measured outputs as read and the plant's own trim at the point clipped to the grid
(the tank is linear, so the grid's multilinear trim is its trim); back inside, it restarts as
a filter reset at the plant's trim at the measured point."""

import numpy as np
import pytest
import tomllib
from acstudy_control.ekf import EkfEstimator
from acstudy_control.estimators import EkfParams
from acstudy_lpv.jacobian_grid import JacobianGridParams, make_jacobian_grid
from acstudy_lti.plant import LtiParams, LtiPlant
from test_clutch import ROOT

from acstudy import BuildContext, EstimatorContext

TS = 0.5
NOISE = {"measurement_noise": {"y1": 0.01, "y2": 0.01},
         "disturbance_noise": {"y1": 0.002, "y2": 0.003}}


@pytest.fixture(scope="module")
def tank():
    data = tomllib.loads((ROOT / "studies" / "lti-demo.toml").read_text())
    plant = LtiPlant(LtiParams.model_validate(data["plant"]["params"]))
    params = JacobianGridParams(scheduling=["y1", "y2"],
                                trim={"y1": (-1.0, 1.0, 3), "y2": (-1.0, 1.0, 3)},
                                dense={"y1": 3, "y2": 3})
    return plant, make_jacobian_grid(params).build(BuildContext(plant, {}))


def ekf(tank, point, **params):
    plant, grid = tank
    context = EstimatorContext(plant=plant, signals=plant.signals, measured=("y1", "y2"),
                               noise_std={}, models={"grid": grid}, point=point,
                               sample_time=TS)
    return EkfEstimator(EkfParams(model="grid", **NOISE, **params), context)


def measurement(plant, sim, u, d, rng):
    return np.asarray(sim.outputs(u, d)) + 0.01 * rng.standard_normal(2)


def test_ekf_outside_its_validity_is_off_and_restarts_from_the_trim(tank):
    plant, _ = tank
    point = plant.trim({"y1": 0.5, "y2": 0.3})
    bounded = ekf(tank, point, validity={"y1": (-1.0, 1.0)})
    free = ekf(tank, point)
    names = [s.name for s in bounded.estimates]
    sim = plant.simulator(TS)
    sim.reset(point)
    rng = np.random.default_rng(2)
    u, d = point.inputs.copy(), np.zeros(2)
    for k in range(40):  # inside: the same filter
        y = measurement(plant, sim, u, d, rng)
        np.testing.assert_array_equal(bounded.update(k * TS, y, u), free.update(k * TS, y, u))
        sim.advance(u, d)
    y = np.array([3.0, 0.4])  # y1 beyond the box
    off = dict(zip(names, bounded.update(40 * TS, y, u)))
    clipped = plant.trim({"y1": 1.0, "y2": 0.4})
    for name, value in off.items():
        if name in ("y1", "y2"):
            assert value == y[("y1", "y2").index(name)]
        elif name.startswith("d_"):
            assert value == 0.0
        else:
            assert value == pytest.approx(clipped[name], rel=1e-9, abs=1e-12)
    y = np.array([0.2, -0.1])  # back inside: a filter reset at the trim there
    fresh = ekf(tank, point)
    fresh.reset(plant.trim({"y1": 0.2, "y2": -0.1}))
    np.testing.assert_allclose(bounded.update(41 * TS, y, u), fresh.update(41 * TS, y, u),
                               rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(bounded.covariance, fresh.covariance, rtol=1e-9, atol=1e-15)


def test_ekf_reset_outside_its_validity_starts_off(tank):
    plant, _ = tank
    inside = plant.trim({"y1": 0.5, "y2": 0.3})
    bounded = ekf(tank, inside, validity={"y2": (-1.0, 1.0)})
    bounded.reset(plant.trim({"y1": 0.5, "y2": 1.5}))
    y = np.array([0.5, 1.5])
    estimates = dict(zip([s.name for s in bounded.estimates],
                         bounded.update(0.0, y, inside.inputs)))
    assert (estimates["y1"], estimates["y2"]) == (0.5, 1.5)
    assert all(v == 0.0 for n, v in estimates.items() if n.startswith("d_"))


def test_ekf_validity_names_measured_scheduling_outputs(tank):
    plant, _ = tank
    point = plant.trim({"y1": 0.5, "y2": 0.3})
    with pytest.raises(ValueError, match="validity: \\['y3'\\] are not scheduling outputs"):
        ekf(tank, point, validity={"y3": (0.0, 1.0)})
