"""vcc-switched building blocks without a compiled plant: the smooth valve against the orifice
law, the near-uniform two-phase void fraction against quadrature of Zivi's local void fraction,
and the thermostat parameters."""

import casadi as ca
import numpy as np
import pytest
from pydantic import ValidationError
from scipy.integrate import quad

from acstudy_vcc.flow_devices import valve_mass_flow as orifice
from acstudy_vcc.parameters import ValveParams
from acstudy_vcc.switched_evaporator import NEAR_UNIFORM, two_phase_density
from acstudy_vcc.switched_parameters import SwitchedParams
from acstudy_vcc.switched_valve import DP_LINEAR, valve_mass_flow

RHO, ALPHA, PC = 1150.0, 40.0, 12e5


def _flow(law, **reverse):
    pe = ca.MX.sym("pe")
    m = law(ValveParams(), inlet_density=RHO, inlet_pressure=PC, outlet_pressure=pe,
            opening_percent=ALPHA, **reverse)
    return ca.Function("m", [pe], [m, ca.jacobian(m, pe)])


def test_valve_is_the_orifice_above_the_linear_band_and_smooth_through_zero():
    smooth, plain = _flow(valve_mass_flow, reverse_density=RHO), _flow(orifice)
    for dp in (DP_LINEAR, 2 * DP_LINEAR, 1e5, 11e5):
        assert float(smooth(PC - dp)[0]) == float(plain(PC - dp)[0])  # bit-identical
    gain = 0.8 * ALPHA / 100 * 1.6e-6 * np.sqrt(2 * RHO)  # C_d A sqrt(2 rho), kg/s/sqrt(Pa)
    for dp in (-3e4, -DP_LINEAR, DP_LINEAR, 5e4):  # the orifice law both ways outside the band
        m = float(smooth(PC - dp)[0])
        assert m == pytest.approx(np.sign(dp) * gain * np.sqrt(abs(dp)), rel=1e-12)
    band = np.linspace(-DP_LINEAR, DP_LINEAR, 201)[1:-1]  # inside: odd, increasing, below sqrt
    m = np.array([float(smooth(PC - dp)[0]) for dp in band])
    assert np.all(np.diff(m) > 0) and np.allclose(m, -m[::-1], rtol=0, atol=1e-18)
    assert np.all(np.abs(m) <= gain * np.sqrt(np.abs(band)))
    assert float(smooth(PC)[0]) == 0.0
    # value and slope continuous at the band edges; finite slope 5/4 gain / sqrt(DP) at dp = 0
    for edge in (DP_LINEAR, -DP_LINEAR):
        inside, outside = smooth(PC - edge * (1 - 1e-9)), smooth(PC - edge * (1 + 1e-9))
        assert float(inside[0]) == pytest.approx(float(outside[0]), rel=1e-8)
        assert float(inside[1]) == pytest.approx(float(outside[1]), rel=1e-6)
    assert -float(smooth(PC)[1]) == pytest.approx(1.25 * gain / np.sqrt(DP_LINEAR), rel=1e-12)


def test_a_reverse_valve_flow_takes_the_evaporator_sides_density():
    """pe > pc: the orifice law with the evaporator side's (upstream) density, the condenser
    outlet's unused; forward flow does not depend on the evaporator side's."""
    rho_evaporator = 300.0
    smooth = _flow(valve_mass_flow, reverse_density=rho_evaporator)
    area = 0.8 * ALPHA / 100 * 1.6e-6
    for dp in (-3e4, -DP_LINEAR):
        assert float(smooth(PC - dp)[0]) == pytest.approx(
            -area * np.sqrt(2 * rho_evaporator * -dp), rel=1e-12)
    forward = _flow(valve_mass_flow, reverse_density=1.0)
    for dp in (5e3, 3e4):
        assert float(smooth(PC - dp)[0]) == float(forward(PC - dp)[0]) > 0
    # inside the band the cubic takes the upstream density on each side (continuous at 0)
    assert float(smooth(PC + 5e3)[0]) == pytest.approx(
        -area * np.sqrt(2 * rho_evaporator * DP_LINEAR) * (5 * 0.5 - 0.5 ** 3) / 4, rel=1e-12)


def test_valve_at_stop_parameter():
    assert SwitchedParams().stopped_opening(40.0) == 40.0  # hold
    assert SwitchedParams(valve_at_stop="close").stopped_opening(40.0) == 0.0
    assert SwitchedParams(valve_at_stop=12.5).stopped_opening(40.0) == 12.5
    for bad in ("shut", 120.0):
        with pytest.raises(ValidationError, match="valve_at_stop"):
            SwitchedParams(valve_at_stop=bad)


@pytest.mark.parametrize("x_in, dx", [(0.3, 0.0), (0.3, 1e-7), (0.95, -1e-5), (0.02, 4e-4),
                                      (0.6, 2e-3), (0.1, 0.7), (1.0, -1.0)])
def test_two_phase_density_is_the_mean_of_zivis_local_void_fraction(x_in, dx):
    rho_f, rho_g = 1190.0, 32.0
    sat = {"rho_f": ca.DM(rho_f), "rho_g": ca.DM(rho_g)}
    rho, gamma = (float(v) for v in two_phase_density(sat, ca.DM(x_in), ca.DM(x_in + dx)))
    c = (rho_g / rho_f) ** (2 / 3)

    def local(x):  # Zivi: slip (rho_f / rho_g)^(1/3)
        return x / (c + (1 - c) * x)
    if dx == 0.0:
        reference = local(x_in)
    else:
        reference = quad(local, x_in, x_in + dx, epsabs=0, epsrel=1e-13)[0] / dx
    tolerance = 1e-9 if abs(dx) < NEAR_UNIFORM else 1e-12
    assert gamma == pytest.approx(reference, rel=tolerance, abs=1e-14)
    assert rho == pytest.approx(rho_f * (1 - reference) + rho_g * reference, rel=1e-9)


def test_thermostat_parameters():
    params = SwitchedParams.model_validate(
        {"system": "automotive-r134a", "thermostat": {"off_below": 274.0, "on_above": 277.0}})
    assert params.thermostat.on_above == 277.0
    assert params.base().model_dump() == SwitchedParams().base().model_dump()
    with pytest.raises(ValidationError, match="on_above .* must be above off_below"):
        SwitchedParams.model_validate({"thermostat": {"off_below": 277.0, "on_above": 276.0}})


def test_scaled_phi_products_match_the_block_exponential():
    """phi_1(s A), phi_2(s A) from one eigendecomposition (event location's partial steps)
    equal the top row of the block exponential, for a singular A (the charge invariant makes
    h L singular) and scale factors from 1e-9 to 3."""
    from acstudy_vcc.integrator import ScaledPhi, phi_products
    rng = np.random.default_rng(1)
    A = rng.normal(size=(12, 12)) - 4.0 * np.eye(12)
    A[:, 3] = 0.0
    phi = ScaledPhi(A)
    for s in (1e-9, 1e-3, 0.05, 0.5, 1.0, 3.0):
        got, want = phi(s), phi_products(s * A)
        for g, w in zip(got, want):
            np.testing.assert_allclose(g, w, rtol=0, atol=1e-12 * max(1.0, np.abs(w).max()))


def test_first_law_metric_reads_the_residual_and_the_throughput():
    from acstudy import RunTrace
    from acstudy_vcc.switched_audit import FirstLawParams, first_law
    t = np.arange(4) * 0.1
    columns = {"internal/plant.first_law_residual": np.array([0.0, -2.0, 1.0, 0.5]),
               "internal/plant.energy_throughput": np.array([0.0, 1e3, 2e3, 4e3])}
    trace = RunTrace(t, columns, {}, (), (), (), 0.1)
    residual, relative = first_law(FirstLawParams())(trace)
    assert (residual.metric, residual.value) == ("first_law_residual", 0.5)
    assert (relative.metric, relative.value) == ("first_law_relative", 2.0 / 4e3)
    assert first_law(FirstLawParams())(RunTrace(t, {}, {}, (), (), (), 0.1)) == []


def test_compressor_leakage_option_lowers_the_volumetric_efficiency_at_low_speed():
    """compressor_leakage_speed N_l: eta_v = m / (V_d rho Nc / 60) is the map's times
    (1 - N_l / Nc) / (1 - N_l / N_ref) (closed form), equal to it at N_ref, increasing with the
    speed below ~1300 rpm (the map's alone decreases), zero flow at rest; without the option
    the same expression graph as vcc-mbm's."""
    from acstudy_vcc.flow_devices import compressor
    from acstudy_vcc.parameters import CompressorParams
    from acstudy_vcc.properties import refrigerant

    props, par = refrigerant("R134a"), CompressorParams()
    pe, pc, N = 3.0e5, 12e5, ca.MX.sym("N")
    sat_e, sat_c = props.saturation(pe), props.saturation(pc)
    h1 = sat_e["h_g"] + 10e3  # 10 kJ/kg superheat
    suction = props.vapour(pe, h1, sat_e)

    def eta_v(leakage):
        flow = compressor(props, par, suction_pressure=pe, suction_enthalpy=h1,
                          suction_state=suction, discharge_pressure=pc, discharge_sat=sat_c,
                          speed_rpm=N, leakage_speed=leakage)
        f = ca.Function("f", [N], [flow.mass_flow, suction["rho"]])
        return lambda n: float(f(n)[0]) / (par.displacement * float(f(n)[1]) * n / 60), \
            lambda n: float(f(n)[0])

    plain, f_plain = eta_v(None)
    leaky, f_leaky = eta_v(150.0)
    ref = par.eta_v_speed_ref
    assert leaky(ref) == pytest.approx(plain(ref), rel=1e-14)
    for n in (800.0, 1200.0, 2000.0, 4000.0):
        assert leaky(n) == pytest.approx(plain(n) * (1 - 150.0 / n) / (1 - 150.0 / ref),
                                         rel=1e-13)
    speeds = np.array([300.0, 500.0, 800.0, 1000.0, 1200.0])
    assert np.all(np.diff([leaky(n) for n in speeds]) > 0)   # falls as the speed falls
    assert np.all(np.diff([plain(n) for n in speeds]) < 0)   # vcc-mbm's rises
    assert f_leaky(0.0) == 0.0 and f_leaky(100.0) == 0.0 and f_plain(0.0) == 0.0
    with pytest.raises(ValidationError, match="compressor_leakage_speed"):
        SwitchedParams(compressor_leakage_speed=900.0)
    assert SwitchedParams(compressor_leakage_speed=150.0).base().model_dump() == \
        SwitchedParams().base().model_dump()
