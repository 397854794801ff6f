"""vcc-switched, first law: every mode's rates conserve the stored energy (refrigerant and
walls) up to the heat from the air and the compressor work; the reset maps keep the refrigerant's
energy (a map that keeps only the charge fails the check); a shut-down's first-law residual.
Slow: the plant's symbolic modes and trim take about 40 s, the run's libraries minutes to build
on a fresh machine."""

import casadi as ca
import numpy as np
import pytest

from acstudy_vcc.switched_maps import PC, ResetMaps
from acstudy_vcc.switched_modes import MODES, split
from acstudy_vcc.switched_plant import INTERNALS, make_switched

RESIDUAL = [s.name for s in INTERNALS].index("first_law_residual")
THROUGHPUT = [s.name for s in INTERNALS].index("energy_throughput")
AIR = {"T_ea_in": 303.15, "T_ca_in": 303.15}

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def plant():
    return make_switched()


def stored(plant, mode, x, u, d):
    """E_refrigerant + E_wall (J) and the flows Q_e_air + Q_c_air + W_c (W)."""
    a = np.asarray(plant.models[mode].audit(x, u, np.r_[d, 1.0, 1.0]), float).ravel()
    return a[0] + a[1], a[2] + a[3] + a[4]


@pytest.mark.parametrize("mode", MODES)
def test_every_modes_rates_conserve_energy(plant, mode):
    """d(E_refrigerant + E_wall)/dt along the mode's own rates (the directional derivative of
    the stored energy along xdot = Z^-1 f, by AD) equals Q_e_air + Q_c_air + W_c, running
    (1500 rpm) and stopped, at a state near the vcc-mbm trim: to 1e-7 of the flows' magnitude,
    the round-off of solving with Z (condition numbers up to 1e13 in the state units; measured
    up to 3e-8), where a missing flow term would be hundreds of W."""
    point = plant.trim({"Nc": 1500.0, "SH": 5.0}, AIR)
    model = plant.models[mode]
    x, u, ds = ca.MX.sym("x", 12), ca.MX.sym("u", 2), ca.MX.sym("d", 6)
    a = model.audit(x, u, ds)
    E, F = model.system(x, ca.MX(0, 1), u, ds)
    balance = ca.Function("balance", [x, u, ds], [ca.jtimes(a[0] + a[1], x, ca.solve(E, F)),
                                                  a[2] + a[3] + a[4], ca.sum1(ca.fabs(a[2:]))])
    state = point.state.copy()
    if split(mode)[0] == "flooded":  # a wet outlet (slot 0: the zone's inlet quality)
        state[0], state[2] = 0.3, state[2] - 40e3
    for inputs in (point.inputs, np.array([0.0, point.inputs[1]])):
        rate, flows, scale = (float(v) for v in balance(state, inputs,
                                                        np.r_[point.disturbances, 1.0, 1.0]))
        assert rate == pytest.approx(flows, abs=1e-7 * scale), (mode, inputs)


class ChargeOnlyMaps(ResetMaps):
    """The reset maps as they were: the charge polished on one slot, the pressures kept."""

    def _polish(self, source, target, x, y, unknown):
        mass = self.charge(source, x)
        for _ in range(30):
            m, grad = (np.asarray(v, float) for v in self._charge[target](y, *self._theta_args))
            y[unknown] -= (m[0, 0] - mass) / grad.reshape(2, -1, order="F")[0, unknown]


def shutdown(plant, maps=None):
    """Nc 1500 -> 0 rpm from the trim with the air at 30 C for 20 s: the condenser loses its
    superheated and subcooled zones and drains to vapour, the evaporator floods. Every map
    applied as (source, target, x, mapped x), the final internals."""
    start = plant.trim({"Nc": 1500.0, "SH": 5.0}, AIR)
    sim = plant.simulator(0.1)
    base = maps or plant.maps
    applied = []

    def recorded(source, target, x, u, ds):
        y = base(source, target, x, u, ds)
        applied.append((source, target, np.array(x, float), y.copy()))
        return y
    sim._map = recorded
    sim.reset(start)
    u = np.array([0.0, start.inputs[1]])
    for _ in range(200):
        sim.advance(u, start.disturbances)
    return start, applied, sim.internals()


def map_energy_jump(plant, source, target, x, y, d) -> float:
    """|stored energy after - before| of one map, relative to the stored energy."""
    before, _ = stored(plant, source, x, np.zeros(2), d)
    after, _ = stored(plant, target, y, np.zeros(2), d)
    return abs(after - before) / abs(before)


def test_reset_maps_keep_the_energy_and_a_charge_only_map_fails(plant):
    start, applied, internals = shutdown(plant)
    assert {(split(a)[1], split(b)[1]) for a, b, _, _ in applied} >= {
        ("subcooled", "saturated-inlet"), ("saturated-inlet", "two-phase"),
        ("two-phase", "vapour")}
    jumps = [map_energy_jump(plant, a, b, x, y, start.disturbances) for a, b, x, y in applied]
    assert max(jumps) < 1e-9, jumps
    for a, b, x, y in applied:  # and the charge
        assert plant.charge(y, b) == pytest.approx(plant.charge(x, a), rel=1e-12)
    # the run's residual: the integrator's error alone, held by the error control within 1e-6
    # of the throughput (a map keeping only the charge leaves kJ)
    assert abs(internals[RESIDUAL]) < 1e-6 * internals[THROUGHPUT]

    broken = ChargeOnlyMaps(plant.maps._models, plant.params.base(), plant.maps._saturation,
                            plant.maps._theta, plant.maps._charge)
    _, applied, internals = shutdown(plant, broken)
    jumps = [map_energy_jump(plant, a, b, x, y, start.disturbances) for a, b, x, y in applied]
    assert max(jumps) > 1e-9, jumps  # the check catches a map that keeps only the charge
    assert all(y[PC] == x[PC] for _, _, x, y in applied)
    assert abs(internals[RESIDUAL]) > 1e-6 * internals[THROUGHPUT]
