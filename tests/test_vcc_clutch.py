"""vcc-switched with the compressor clutch: shut-down to equalized pressures, start-up from
them, every condenser switch with the charge kept, and the thermostat. Slow: the mode libraries
take minutes to build on a fresh machine (cached afterwards), and the runs are minutes long."""

import numpy as np
import pytest
from CoolProp.CoolProp import PropsSI

from acstudy import OperatingPoint, PlantError
from acstudy_vcc.switched_condenser import CONDENSER_MODES, HAS_SUPERHEATED, lengths
from acstudy_vcc.switched_modes import RUNNING, split
from acstudy_vcc.switched_parameters import SwitchedParams
from acstudy_vcc.switched_plant import EQUALIZED, make_switched
from acstudy_vcc.switched_simulator import DWELL

pytestmark = pytest.mark.slow

PE, PC, SH, SC, CHARGE = 0, 1, 3, 4, 9
T_AMBIENT = 303.15
AIR = {"T_ea_in": T_AMBIENT, "T_ca_in": T_AMBIENT}
CLUTCH, SWITCHES, T_EA_OUT = 2, 3, 9  # internals


@pytest.fixture(scope="module")
def plant():
    return make_switched()


def run(plant, start, schedule, duration, sample_time=0.1, simulator=None):
    """Open-loop run from ``start``; ``schedule(t) -> (u, d)``. Per-sample outputs,
    internals and modes, and the simulator (its ``history``: the per-sample states)."""
    sim = simulator or plant.simulator(sample_time)
    sim.reset(start)
    outputs, internals, modes = [], [], []
    sim.history = []
    for k in range(int(round(duration / sample_time))):
        u, d = schedule(k * sample_time)
        sim.advance(u, d)
        sim.history.append(sim.state)
        outputs.append(sim.outputs(u, d))
        internals.append(sim.internals())
        modes.append(sim.mode)
    return np.array(outputs), np.array(internals), modes, sim


def clutch_schedule(start, speeds):
    """Valve held; Nc from ``speeds`` = [(from time s, rpm), ...]."""
    def schedule(t):
        u = start.inputs.copy()
        u[0] = [n for t0, n in speeds if t >= t0][-1]
        return u, start.disturbances
    return schedule


def condenser_switches(sim):
    return [(split(a)[1], split(b)[1]) for _, a, b in sim.events
            if "/" in a and split(a)[1] != split(b)[1]]


@pytest.fixture(scope="module")
def shutdown(plant):
    """Running at 1500 rpm with the air at one temperature, then Nc = 0 for 300 s."""
    start = plant.trim({"Nc": 1500.0, "SH": 5.0}, AIR)
    return start, run(plant, start, clutch_schedule(start, [(0.0, 0.0)]), 300.0)


@pytest.fixture(scope="module")
def startup(plant):
    """From the equalized stopped system, Nc = 1500 rpm at t = 0 for 300 s."""
    start = plant.trim({"Nc": 0.0, "alpha": 45.0}, AIR)
    return start, run(plant, start, clutch_schedule(start, [(0.0, 1500.0)]), 300.0)


def test_equalized_point_is_the_stopped_equilibrium_at_psat(plant):
    start = plant.trim({"Nc": 0.0, "alpha": 45.0}, AIR)
    psat = PropsSI("P", "T", T_AMBIENT, "Q", 0, "R134a")
    assert start.mode == EQUALIZED
    assert start["pe"] == start["pc"] == pytest.approx(psat, rel=1e-4)
    assert plant.charge(start.state, EQUALIZED) == pytest.approx(plant.params.charge, rel=1e-12)
    y, internals, modes, sim = run(plant, start, clutch_schedule(start, [(0.0, 0.0)]), 20.0)
    assert set(modes) == {EQUALIZED} and not sim.events
    np.testing.assert_allclose(sim.state, start.state, rtol=1e-9, atol=1e-12)
    with pytest.raises(PlantError, match="air at one temperature"):
        plant.trim({"Nc": 0.0}, {"T_ea_in": 300.0, "T_ca_in": 310.0})


def test_long_shutdown_reaches_psat_of_the_ambient_with_the_charge_kept(shutdown):
    start, (y, internals, modes, sim) = shutdown
    psat = PropsSI("P", "T", T_AMBIENT, "Q", 0, "R134a")
    assert y[-1, PE] == pytest.approx(psat, rel=1e-4)
    assert y[-1, PC] == pytest.approx(psat, rel=1e-4)
    # two phases left: the evaporator holds the liquid (flooded), the condenser was drained
    assert modes[-1].startswith("flooded/") and 0.0 < internals[-1, 5] < 1.0
    assert np.abs(y[:, CHARGE] / start["charge"] - 1).max() < 1e-9
    assert np.all(y[:, 10] == 0.0)  # no compressor flow after the stop


def test_shutdown_switches_the_condenser_down_to_vapour(shutdown):
    _, (_, _, _, sim) = shutdown
    assert condenser_switches(sim) == [("subcooled", "saturated-inlet"),
                                       ("saturated-inlet", "two-phase"),
                                       ("two-phase", "vapour")]
    assert [(a, b) for _, a, b in sim.events if split(a)[0] != split(b)[0]] == \
        [("superheated/saturated-inlet", "flooded/saturated-inlet")]


def test_startup_from_equalized_pressures_reaches_the_vcc_mbm_equilibrium(plant, startup):
    start, (y, internals, modes, sim) = startup
    assert modes[-1] == RUNNING
    assert condenser_switches(sim) == [("two-phase", "two-phase-outlet"),
                                       ("two-phase-outlet", "subcooled")]
    assert np.abs(y[:, CHARGE] / start["charge"] - 1).max() < 1e-9
    # the end of the start-up is vcc-mbm's equilibrium at the same inputs and charge (trim)
    eq = plant.trim({"Nc": 1500.0, "alpha": 45.0}, AIR)
    for k in (PE, PC, SH, SC):
        assert y[-1, k] == pytest.approx(eq.outputs[k], rel=1e-3, abs=0.05)


def test_restart_from_a_drained_condenser(plant, shutdown):
    """Nc back on after the 300 s stop: the condenser refills from vapour only."""
    _, (_, _, _, stopped) = shutdown
    start = stopped.state
    point = plant.trim({"Nc": 1500.0, "SH": 5.0}, AIR)
    drained = OperatingPoint(plant.signals, start, point.inputs, point.disturbances,
                             point.outputs, stopped.mode)
    y, internals, modes, sim = run(plant, drained, clutch_schedule(point, [(0.0, 1500.0)]), 120.0)
    switches = condenser_switches(sim)
    assert switches[0] == ("vapour", "two-phase") and modes[-1] == RUNNING
    assert abs(y[-1, CHARGE] / plant.charge(start, stopped.mode) - 1) < 1e-9


CONDENSER_TARGETS = {"subcooled": ("saturated-inlet", "two-phase-outlet"),
                     "two-phase-outlet": ("two-phase", "subcooled"),
                     "saturated-inlet": ("subcooled", "two-phase"),
                     "two-phase": ("two-phase-outlet", "vapour"),
                     "vapour": ("two-phase",)}


@pytest.mark.parametrize("condenser", CONDENSER_MODES)
def test_every_condenser_map_keeps_charge_and_wall_energy(plant, shutdown, startup, condenser):
    """Every condenser switch out of ``condenser`` from the last state of a run in that mode
    (the shut-down run, which leaves the subcooled mode at once; the start-up run for the
    two-phase outlet and the subcooled mode), i.e. near the switching
    surfaces: the charge and the refrigerant's energy kept to 1e-12, the evaporator unchanged,
    the condenser wall energy sum zeta_k Tw_k kept."""
    _, (_, _, modes, sim) = startup if condenser in ("two-phase-outlet", "subcooled") \
        else shutdown
    source, x = [(m, x) for m, x in zip(modes, sim.history) if split(m)[1] == condenser][-1]
    evaporator = split(source)[0]
    for target_condenser in CONDENSER_TARGETS[condenser]:
        target = f"{evaporator}/{target_condenser}"
        y = plant.switch_map(source, target, x)
        assert plant.charge(y, target) == pytest.approx(plant.charge(x, source), rel=1e-12)
        energy = [plant.maps.storages(m, s)[1] for m, s in ((source, x), (target, y))]
        assert energy[1] == pytest.approx(energy[0], rel=1e-12)  # the refrigerant's energy
        # the evaporator unchanged; pc moves to keep the energy: applied far from its guard
        # surface (the run did not take this switch here) a map moves it by up to 2 %
        assert np.array_equal(y[:5], x[:5]) and abs(y[7] / x[7] - 1) < 0.03
        assert _wall(y, target_condenser) == pytest.approx(_wall(x, condenser), rel=1e-12)


def _wall(x, condenser):
    return sum(z * t for z, t in zip(lengths(condenser, x[5], x[6]), x[9:12]))


def test_thermostat_cycles_the_clutch_with_hysteresis(plant):
    """Thermostat band T0 + 0.5 K .. T0 + 3.5 K on the evaporator air outlet (T0 that of the
    running start): the clutch releases at once, engages when the air outlet warms through the
    upper threshold, releases when it cools through the lower one, and so on; each switch inside
    the sample where the temperature crosses its threshold, none in between (hysteresis)."""
    start = plant.trim({"Nc": 1500.0, "SH": 5.0})
    T0 = start.disturbances[1] - start["Q_e"] / (start.disturbances[0] * plant.params.air_cp)
    off_below, on_above = T0 + 0.5, T0 + 3.5
    cycling = make_switched(SwitchedParams(thermostat={"off_below": off_below,
                                                       "on_above": on_above}))
    y, internals, modes, sim = run(cycling, start, clutch_schedule(start, [(0.0, 1500.0)]),
                                   120.0)
    clutch = [(t, b) for t, a, b in sim.events if a.startswith("clutch")]
    assert clutch[0] == (0.0, "clutch released") and len(clutch) >= 5
    assert [b for _, b in clutch] == \
        (["clutch released", "clutch engaged"] * len(clutch))[:len(clutch)]
    T = internals[:, T_EA_OUT]
    for t, state in clutch[1:]:
        k = int(t / 0.1)  # the sample containing the switch
        if state == "clutch engaged":
            assert T[k - 1] < on_above
        else:
            assert T[k - 1] > off_below
    engaged = internals[:, CLUTCH]
    assert np.count_nonzero(np.diff(engaged)) == len(clutch) - 1
    assert np.all(y[engaged == 0.0, 10] == 0.0)  # released: no compressor flow
    assert np.abs(y[:, CHARGE] / start["charge"] - 1).max() < 1e-9


def test_a_short_clutch_release_loses_and_regains_the_superheated_zone(plant):
    """A 0.2 s clutch release: the condenser loses its superheated zone at the release instant
    (its inflow stops) and the evaporator floods; at the restart (1.2 s, DWELL after the loss)
    the flooded evaporator's suction (outlet quality about 0.94, its inlet quality its own
    state) compresses to a superheated discharge at once, so the zone returns at the restart
    instant, whatever the sample time, and the evaporator is still flooded then."""
    start = plant.trim({"pe": 2.0e5, "SH": 5.0})
    for h in (0.05, 0.025):
        *_, sim = run(plant, start, clutch_schedule(start, [(0.0, start.inputs[0]),
                                                            (1.0 - 1e-9, 0.0),
                                                            (1.2 - 1e-9, start.inputs[0])]),
                      1.6, sample_time=h)
        switches = [(t, split(a), split(b)) for t, a, b in sim.events]
        lost = [t for t, a, b in switches if HAS_SUPERHEATED[a[1]] and not HAS_SUPERHEATED[b[1]]]
        back = [(t, b[0]) for t, a, b in switches
                if HAS_SUPERHEATED[b[1]] and not HAS_SUPERHEATED[a[1]]]
        assert lost and back, switches
        assert lost[0] == pytest.approx(1.0, abs=1e-6), switches
        assert back[0][0] >= lost[0] + DWELL - 1e-9, switches
        assert back[0] == (pytest.approx(1.2, abs=1e-9), "flooded"), switches
