"""vcc-mbm: operating points against the nominal point of docs/parameters.md and an independent
CoolProp calculation of the cycle, trim modes and errors, AD linearization against finite
differences, the charge invariant."""

import math

import CoolProp.CoolProp as CP
import numpy as np
import pytest
from pydantic import ValidationError

from acstudy import PlantError
from acstudy_vcc import VccParams, make_mbm
from acstudy_vcc.flow_devices import volumetric_efficiency
from spectra import assert_same_set

SANITY = {"alpha": 42.0, "pe": 204e3, "pc": 1430e3, "m_comp": 0.028, "Q_e": 3600.0,
          "W_c": 1800.0, "COP": 2.0, "T_dis": 273.15 + 85.0, "zeta_e1": 0.94}


@pytest.fixture(scope="module")
def plant():
    # docs/parameters.md: the nominal point is at 27 C evaporator air
    return make_mbm(VccParams(nominal={"T_ea_in": 300.15}))


@pytest.fixture(scope="module")
def nominal(plant):
    return plant.trim({"Nc": 1500.0, "SH": 5.0})


def test_reference_sanity_point(nominal):
    for name, expected in SANITY.items():
        got = nominal[name]
        print(f"{name}: {got:.5g} (docs/parameters.md: {expected:g})")
        assert abs(got / expected - 1) < 0.05, name
    assert nominal["charge"] == pytest.approx(0.133, rel=1e-9)


def test_steady_state_against_coolprop(plant, nominal):
    """Recompute the cycle from the state points with CoolProp PropsSI and the component laws."""
    par, fluid = plant.params, "R134a"
    pe, pc, h1, h3 = nominal["pe"], nominal["pc"], nominal["h_eo"], nominal["h_co"]
    Nc, alpha = nominal["Nc"], nominal["alpha"]
    rho1 = CP.PropsSI("D", "P", pe, "H", h1, fluid)
    s1 = CP.PropsSI("S", "P", pe, "H", h1, fluid)
    h2 = h1 + (CP.PropsSI("H", "P", pc, "S", s1, fluid) - h1) / par.compressor.eta_s
    eta_v = volumetric_efficiency(par.compressor, pc / pe, Nc)
    m_comp = eta_v * par.compressor.displacement * Nc / 60 * rho1
    rho3 = CP.PropsSI("D", "P", pc, "H", h3, fluid)
    m_valve = par.valve.discharge_coefficient * alpha / 100 * par.valve.max_area * math.sqrt(
        2 * rho3 * (pc - pe))
    assert m_valve == pytest.approx(m_comp, rel=1e-4)
    assert nominal["m_comp"] == pytest.approx(m_comp, rel=1e-4)
    assert nominal["m_valve"] == pytest.approx(m_valve, rel=1e-4)
    assert nominal["Q_e"] == pytest.approx(m_comp * (h1 - h3), rel=1e-4)
    assert nominal["W_c"] == pytest.approx(m_comp * (h2 - h1), rel=1e-4)
    assert nominal["Q_c"] == pytest.approx(m_comp * (h2 - h3), rel=1e-4)
    assert nominal["T_dis"] == pytest.approx(CP.PropsSI("T", "P", pc, "H", h2, fluid), abs=0.01)
    SH = CP.PropsSI("T", "P", pe, "H", h1, fluid) - CP.PropsSI("T", "P", pe, "Q", 1, fluid)
    SC = CP.PropsSI("T", "P", pc, "Q", 0, fluid) - CP.PropsSI("T", "P", pc, "H", h3, fluid)
    assert nominal["SH"] == pytest.approx(SH, abs=1e-3)
    assert nominal["SC"] == pytest.approx(SC, abs=1e-3)
    # energy balance of the whole cycle (air side)
    assert nominal["Q_c"] == pytest.approx(nominal["Q_e"] + nominal["W_c"], rel=1e-3)


def test_trim_modes_are_consistent(plant, nominal):
    by_valve = plant.trim({"Nc": 1500.0, "alpha": nominal["alpha"]})
    assert by_valve["SH"] == pytest.approx(5.0, abs=1e-6)
    by_outputs = plant.trim({"pe": nominal["pe"], "SH": 5.0})
    assert by_outputs["Nc"] == pytest.approx(1500.0, rel=1e-6)
    assert by_outputs["alpha"] == pytest.approx(nominal["alpha"], rel=1e-6)
    off = plant.trim({"Nc": 2500.0, "SH": 8.0}, {"m_ea": 0.15})
    assert off["SH"] == pytest.approx(8.0, abs=1e-6) and off["Nc"] == pytest.approx(2500.0)
    assert off["charge"] == pytest.approx(0.133, rel=1e-9)
    assert off["Q_c"] == pytest.approx(off["Q_e"] + off["W_c"], rel=1e-3)


def test_unreachable_target_names_target_and_range(plant):
    with pytest.raises(PlantError) as err:
        plant.trim({"Nc": 1500.0, "SH": 120.0})
    text = str(err.value)
    print(text)
    assert "SH = 120" in text and "reachable range" in text and "alpha" in text
    with pytest.raises(PlantError, match="outside its limits"):
        plant.trim({"Nc": 5000.0, "SH": 5.0})
    with pytest.raises(PlantError, match="neither inputs"):
        plant.trim({"Nc": 1500.0, "bogus": 1.0})


@pytest.mark.slow
def test_unreachable_output_pair_reports_both_ranges(plant):
    with pytest.raises(PlantError) as err:
        plant.trim({"pe": 60e3, "SH": 5.0})
    print(err.value)
    assert "pe = 60000" in str(err.value) and "Nc 800-4000 rpm" in str(err.value)


def test_params_are_strict_and_overridable():
    p = VccParams(system="automotive-r134a", evaporator={"volume": 0.7e-3})
    assert p.evaporator.volume == 0.7e-3 and p.evaporator.inner_area == 1.0
    with pytest.raises(ValidationError):
        VccParams(evaporator={"volum": 1.0})
    with pytest.raises(ValidationError):
        VccParams(system="no-such-system")
    assert VccParams(system="automotive-r1234yf").refrigerant == "R1234yf"


def _central_differences(fn, x0, scales, rel=1e-6):
    cols = []
    for j in range(len(x0)):
        step = rel * scales[j]
        xp, xm = x0.copy(), x0.copy()
        xp[j] += step
        xm[j] -= step
        cols.append((fn(xp) - fn(xm)) / (2 * step))
    return np.array(cols).T


def test_jacobians_match_finite_differences(plant, nominal):
    A, B, Bd, C, D, Dd, q = plant.full_jacobians(nominal)
    x0, u0, d0 = nominal.state, nominal.inputs, nominal.disturbances
    xdot = lambda x, u, d: np.asarray(plant.cycle.xdot(x, u, d)).ravel()  # noqa: E731
    y = lambda x, u, d: np.asarray(plant.cycle.outputs(x, u, d)).ravel()  # noqa: E731
    sx = np.array([1, 1e5, 1e4, 10, 10, 1, 1, 1e5, 1e4, 10, 10, 10]) * 1e-2
    su, sd = np.array([1000.0, 10.0]), np.array([0.1, 10.0, 0.1, 10.0])
    checks = [
        (A, _central_differences(lambda x: xdot(x, u0, d0), x0, sx)),
        (B, _central_differences(lambda u: xdot(x0, u, d0), u0, su)),
        (Bd, _central_differences(lambda d: xdot(x0, u0, d), d0, sd)),
        (C, _central_differences(lambda x: y(x, u0, d0), x0, sx)),
        (D, _central_differences(lambda u: y(x0, u, d0), u0, su)),
        (Dd, _central_differences(lambda d: y(x0, u0, d), d0, sd)),
    ]
    for name, (ad, fd) in zip("A B Bd C D Dd".split(), checks):
        err = np.linalg.norm(ad - fd) / np.linalg.norm(fd)
        print(f"{name}: relative error {err:.2e}")
        assert err < 1e-5, name


def test_charge_invariant_and_reduced_coordinate(plant, nominal):
    A, B, Bd, C, D, Dd, q = plant.full_jacobians(nominal)
    q = q.ravel()
    # left null vector: d(charge)/dt = q . xdot = 0 for every perturbation and input
    assert np.max(np.abs(q @ A)) < 1e-9 * np.max(np.abs(q[:, None] * A))
    assert np.max(np.abs(q @ B)) < 1e-12 and np.max(np.abs(q @ Bd)) < 1e-12
    full = np.linalg.eigvals(A)
    assert np.sum(np.abs(full) < 1e-6) == 1
    lin = plant.linearize(nominal)
    assert [s.name for s in lin.states] == ["zeta_e1", "pe", "h_eo", "Tw_e1", "Tw_e2",
                                            "zeta_c1", "pc", "h_co", "Tw_c1", "Tw_c2", "Tw_c3"]
    reduced = np.linalg.eigvals(lin.A)
    assert_same_set(reduced, full[np.abs(full) > 1e-6], rtol=1e-8)
    print("eigenvalues", np.round(reduced.real, 4))
    assert reduced.real.max() < -0.05 and reduced.real.min() > -400
    # DC gains [Nc, alpha] -> [pe, SH] keep the sign pattern of docs/parameters.md [[-, +], [+, -]]
    G = lin.D - lin.C @ np.linalg.solve(lin.A, lin.B)
    rows = [plant.signals.index("outputs", n) for n in ("pe", "SH")]
    assert np.array_equal(np.sign(G[rows]), [[-1, 1], [1, -1]])
