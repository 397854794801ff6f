"""vcc-switched: the evaporator floods and recovers with the charge kept, switches located
inside the sample, hysteresis, and "vcc-mbm" wherever nothing switches. Slow: the two modes'
compiled libraries alone take about two minutes to build on a fresh machine."""

import casadi as ca
import numpy as np
import pytest
from CoolProp.CoolProp import PropsSI

from acstudy_vcc.switched_evaporator import ZETA_OFF, ZETA_ON
from acstudy_vcc.switched_modes import SIGMA
from acstudy_vcc.switched_plant import make_switched

pytestmark = pytest.mark.slow

CHARGE, ZETA_E1, SH, T_EO, PE = 9, 12, 3, 2, 0
SWITCHES, X_EO, ZETA_EQ = 3, 5, 6  # internals
SH_SC, FL_SC = "superheated/subcooled", "flooded/subcooled"


@pytest.fixture(scope="module")
def plant():
    return make_switched()


@pytest.fixture(scope="module")
def start(plant):
    return plant.trim({"pe": 2.0e5, "SH": 5.0})


def run(plant, start, schedule, duration, sample_time=0.1):
    """Open-loop run; ``schedule(t) -> (inputs, disturbances)``. Returns per-sample states,
    outputs, internals, modes (after each sample) and the simulator."""
    sim = plant.simulator(sample_time)
    sim.reset(start)
    states, outputs, internals, modes = [], [], [], []
    for k in range(int(round(duration / sample_time))):
        u, d = schedule(k * sample_time)
        sim.advance(u, d)
        states.append(sim.state)
        outputs.append(sim.outputs(u, d))
        internals.append(sim.internals())
        modes.append(sim.mode)
    return np.array(states), np.array(outputs), np.array(internals), modes, sim


def flood_then_recover(start):
    """Evaporator air 0.12 -> 0.08 kg/s at t = 0 (floods), back at 60 s with the valve 8 %
    further closed (recovers)."""
    def schedule(t):
        u, d = start.inputs.copy(), start.disturbances.copy()
        if t < 60.0:
            d[0] = 0.08
        else:
            u[1] -= 8.0
        return u, d
    return schedule


@pytest.fixture(scope="module")
def flooding(plant, start):
    return run(plant, start, flood_then_recover(start), 70.0)


def test_floods_and_recovers_both_ways(flooding):
    states, y, internals, modes, sim = flooding
    assert [(a, b) for _, a, b in sim.events] == [(SH_SC, FL_SC), (FL_SC, SH_SC)]
    t_flood, t_recover = (t for t, _, _ in sim.events)
    assert 0.0 < t_flood < 60.0 < t_recover < 70.0
    flooded = np.array([m == FL_SC for m in modes])
    # the flooded evaporator: one two-phase zone, no superheat while the outlet is wet (above
    # quality 1 the flooded mode lumps a thin superheated fringe), wet at the flooded steady
    # state, suction at the saturation temperature (CoolProp)
    wet = internals[:, X_EO] < 1.0
    assert wet.sum() > 100 and np.all(flooded[wet])
    assert np.all(y[wet, SH] == 0.0) and np.all(y[flooded, ZETA_E1] == 1.0)
    k = int(59.0 / 0.1)
    assert modes[k] == FL_SC and internals[k, X_EO] < 0.97
    assert y[k, T_EO] == pytest.approx(PropsSI("T", "P", y[k, PE], "Q", 1, "R134a"), abs=0.02)
    assert np.all(internals[flooded, 0] == 2) and np.all(internals[~flooded, 0] == 1)
    assert internals[:, SWITCHES].sum() == 2
    # after recovery: a superheated zone of at least the recovery threshold, positive SH
    assert y[-1, SH] > 1.0 and 1 - states[-1, 0] > ZETA_ON


def wall(x, mode):
    """sum zeta_k Tw_k of the evaporator (K): the flooded zone's wall alone (its zeta_e1 slot
    holds the inlet quality)."""
    return x[3] if mode == FL_SC else x[0] * x[3] + (1 - x[0]) * x[4]


def test_reset_maps_keep_charge_energy_and_wall_energy(plant, flooding):
    states, _, _, modes, sim = flooding
    k_sh = modes.index(FL_SC) - 1          # last superheated sample before flooding
    k_fl = len(modes) - 1 - modes[::-1].index(FL_SC)  # last flooded sample
    for source, target, x in ((SH_SC, FL_SC, states[k_sh]), (FL_SC, SH_SC, states[k_fl])):
        y = plant.switch_map(source, target, x)
        m_before, m_after = plant.charge(x, source), plant.charge(y, target)
        assert abs(m_after - m_before) / m_before < 1e-12
        u_before, u_after = plant.maps.storages(source, x)[1], plant.maps.storages(target, y)[1]
        assert abs(u_after - u_before) < 1e-12 * abs(u_before)  # the refrigerant's energy
        assert np.array_equal(y[5:], x[5:])  # the condenser; pe moves by a few Pa at most
        assert abs(y[1] - x[1]) < 100.0
        assert wall(y, target) == pytest.approx(wall(x, source), rel=1e-12)


def test_hysteresis_leaves_the_new_mode_inside_its_region(plant, flooding):
    """Flooding at zeta_e2 = ZETA_OFF lands at least half the hysteresis band away from the
    recovery threshold; after recovery the superheated zone stays above ZETA_OFF."""
    states, _, _, modes, sim = flooding
    x = states[modes.index(FL_SC) - 1].copy()
    x[0] = 1 - ZETA_OFF  # on the flooding surface
    y = plant.switch_map(SH_SC, FL_SC, x)
    ds = np.r_[plant.signals.nominal_disturbances(), 1.0, 1.0]
    zeta_eq = float(plant.models[FL_SC].internals(y, np.zeros(2), ds)[1])
    assert zeta_eq - ZETA_ON < -0.5 * (ZETA_ON - ZETA_OFF)
    recovered = len(modes) - modes[::-1].index(FL_SC)
    assert np.all(1 - states[recovered:, 0] > ZETA_OFF)


def test_the_guards_do_not_depend_on_the_time_scale(plant):
    """The compiled step returns the guards at its end state evaluated with its own sigma (a
    sample's or a partial step's time scale): structurally independent of it in every mode."""
    for mode, model in plant.models.items():
        x, u, d = model.guard.mx_in()
        dg_dd = ca.jacobian(model.guard.call([x, u, d], True, False)[0], d)
        assert dg_dd[:, SIGMA].nnz() == 0, mode


def test_charge_is_kept_over_the_run(flooding, start):
    _, y, _, _, _ = flooding
    drift = np.abs(y[:, CHARGE] / start["charge"] - 1)
    # the maps keep it to round-off, every sample ends on the run's charge
    assert drift.max() < 1e-9


def test_without_a_switch_it_is_vcc_mbm(plant, start):
    def schedule(t):
        u = start.inputs.copy()
        u[1] += 1.0 if t >= 1.0 else 0.0
        return u, start.disturbances
    _, y, _, modes, sim = run(plant, start, schedule, 20.0)
    assert set(modes) == {SH_SC} and not sim.events
    mbm = plant.base.simulator(0.1)
    mbm.reset(start)
    for k in range(len(y)):
        u, d = schedule(k * 0.1)
        mbm.advance(u, d)
        # the same equations and step; the switched plant refreshes L more often (above a
        # rate of 0.01, not 0.2), so the two differ by vcc-mbm's stale-L error (2.6e-5)
        np.testing.assert_allclose(y[k], mbm.outputs(u, d), rtol=1e-4, atol=1e-12)


def test_event_time_is_independent_of_the_sample_time(plant, start):
    def schedule(t):
        d = start.disturbances.copy()
        d[0] = 0.08
        return start.inputs, d
    times = []
    for h in (0.2, 0.1, 0.05, 0.025):
        *_, sim = run(plant, start, schedule, 5.0, sample_time=h)
        times.append(sim.events[0][0])
    # the switch time does not depend on the sample time beyond the integrator's error: within
    # 1e-4 s from h = 0.2 s to 0.025 s (measured: 7.5e-6, 5.9e-7, 1.7e-6 s between successive h),
    # where a switch deferred to the sample boundary would move by up to h
    gaps = np.abs(np.diff(times))
    assert gaps.max() < 1e-4, times
    # the switch is inside a sample, not on the grid
    assert min(abs(times[-1] / h - round(times[-1] / h)) for h in (0.1,)) > 1e-6


def test_chattering_guard_near_the_flooding_boundary(plant, start):
    """The valve dithers (0.3 %, 2 s period) about the opening whose equilibrium has zeta_e2 =
    ZETA_OFF (trimmed: SH about 0.85 K): the superheated length crosses ZETA_OFF again and
    again, yet the hysteresis keeps the evaporator flooded after its one switch."""
    edge = plant.trim({"Nc": float(start.inputs[0]), "SH": 0.85})
    assert abs((1 - edge.state[0]) - ZETA_OFF) < 1e-3

    def schedule(t):
        u = start.inputs.copy()
        u[1] = np.interp(t, [0, 20], [start.inputs[1], edge.inputs[1]]) + \
            (0.3 * np.sin(2 * np.pi * t / 2.0) if t > 20 else 0.0)
        return u, start.disturbances
    *_, internals, modes, sim = run(plant, start, schedule, 120.0)
    crossings = np.count_nonzero(np.diff(np.sign(internals[:, ZETA_EQ] - ZETA_OFF)))
    times = [t for t, _, _ in sim.events]
    assert crossings >= 4, crossings
    assert len(times) <= 1, times
