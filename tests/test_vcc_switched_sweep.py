"""vcc-switched: clutch release and re-engagement over charge 0.10-0.16 kg x condenser air
25-50 C, from the running steady state reached by a start-up from the soak (at 0.10 kg there is
no subcooled running equilibrium to trim). Every case runs through the stop, the equalization
and the restart with the charge kept to 1e-9; the corner case 0.10 kg / 50 C (low charge, hot
condenser air: the condenser runs without a subcooled zone, where a release used to fail) is in
the default suite, the grid is slow (about 3 min)."""

import numpy as np
import pytest
from CoolProp.CoolProp import PropsSI

from acstudy_vcc.switched_condenser import HAS_SUPERHEATED
from acstudy_vcc.switched_modes import split
from acstudy_vcc.switched_parameters import SwitchedParams
from acstudy_vcc.switched_plant import make_switched

PE, PC, CHARGE, M_COMP = 0, 1, 9, 10  # outputs
T_CABIN = 303.15  # evaporator air, K
NC, ALPHA = 1500.0, 40.0


def cycle(charge: float, T_ca: float, run: float, stop: float, restart: float):
    """Soaked at T_ca, the clutch engages (1500 rpm, valve 40 %, evaporator air at 30 C) for
    ``run`` s, releases for ``stop`` s, engages again for ``restart`` s. Per-sample outputs, modes,
    and the simulator."""
    plant = make_switched(SwitchedParams(charge=charge))
    soak = plant.trim({"Nc": 0.0, "alpha": ALPHA}, {"T_ea_in": T_ca, "T_ca_in": T_ca})
    d = soak.disturbances.copy()
    d[1] = T_CABIN
    sim = plant.simulator(0.1)
    sim.reset(soak)
    outputs, modes = [], []
    for speed, duration in ((NC, run), (0.0, stop), (NC, restart)):
        u = np.array([speed, ALPHA])
        for _ in range(int(round(duration / 0.1))):
            sim.advance(u, d)
            outputs.append(sim.outputs(u, d))
            modes.append(sim.mode)
    return plant, np.array(outputs), modes, sim


def check(charge, T_ca, run, stop, restart):
    plant, y, modes, sim = cycle(charge, T_ca, run, stop, restart)
    k_run, k_stop = int(run / 0.1) - 1, int((run + stop) / 0.1) - 1
    # running: a superheated evaporator and a condenser with its superheated zone, compressor flow
    assert split(modes[k_run])[0] == "superheated" and HAS_SUPERHEATED[split(modes[k_run])[1]]
    assert y[k_run, M_COMP] > 0.01 and y[k_run, PC] > 1.5 * y[k_run, PE]
    # stopped: no compressor flow, the condenser without its superheated zone, the pressures
    # equalized (within 0.1 bar) between Psat of the two air temperatures (CoolProp; the cold
    # evaporator wall keeps them below for a while)
    assert y[k_stop, M_COMP] == 0.0 and not HAS_SUPERHEATED[split(modes[k_stop])[1]]
    p_cold, p_hot = (PropsSI("P", "T", T, "Q", 0, "R134a") for T in sorted((T_ca, T_CABIN)))
    for k in (PE, PC):
        assert 0.9 * p_cold < y[k_stop, k] < 1.01 * p_hot, (k, y[k_stop, k], p_cold, p_hot)
    assert abs(y[k_stop, PC] - y[k_stop, PE]) < 0.1e5
    # restarted: running again, and at the running point of the first start (same inputs)
    assert modes[-1] == modes[k_run]
    assert y[-1, PC] == pytest.approx(y[k_run, PC], rel=0.02)
    assert y[-1, PE] == pytest.approx(y[k_run, PE], rel=0.02)
    releases = [t for t, a, b in sim.events if "/" in a and HAS_SUPERHEATED[split(a)[1]]
                and not HAS_SUPERHEATED[split(b)[1]]]
    assert any(abs(t - run) < 1e-6 for t in releases), sim.events  # at the release
    assert np.abs(y[:, CHARGE] / y[0, CHARGE] - 1).max() < 1e-9


def test_clutch_release_at_low_charge_and_hot_condenser_air():
    check(0.10, 323.15, run=60.0, stop=40.0, restart=60.0)


@pytest.mark.slow
@pytest.mark.parametrize("T_ca", [298.15, 310.65, 323.15])
@pytest.mark.parametrize("charge", [0.10, 0.13, 0.16])
def test_clutch_release_and_restart_over_charge_and_condenser_air(charge, T_ca):
    check(charge, T_ca, run=150.0, stop=120.0, restart=150.0)
