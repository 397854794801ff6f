"""Compiled fixed-step simulator against CVODES (over runs and over one sample), the charge as
an invariant of the integrator (against CoolProp zone masses too), energy balance, the
descriptor form against the ODE form (IDAS vs CVODES); the 40 s run against CVODES (about
100 s: CVODES at a tight tolerance) and the 900 s run are slow."""

import math
import time

import casadi as ca
import numpy as np
import pytest
import scipy.linalg
from CoolProp.CoolProp import PropsSI

from acstudy import PlantError
from acstudy_vcc import make_descriptor, make_mbm
from acstudy_vcc.cycle import ALGEBRAIC, STATE_SCALES
from spectra import assert_same_set


@pytest.fixture(scope="module")
def plant():
    return make_mbm()


@pytest.fixture(scope="module")
def start(plant):
    return plant.trim({"Nc": 1700.0, "SH": 6.0})


def _cvodes_sample(plant, dt, tol=1e-10):
    x, p = ca.MX.sym("x", 12), ca.MX.sym("p", 6)
    return ca.integrator("cvodes", "cvodes", {"x": x, "p": p,
                                              "ode": plant.cycle.xdot(x, p[:2], p[2:])},
                         0.0, dt, {"abstol": tol, "reltol": tol})


def _schedule(point, t):
    """Inputs and disturbances with steps in every channel (moderate, inside the two-zone range)."""
    u, d = point.inputs.copy(), point.disturbances.copy()
    if t >= 3.0:
        u[1] -= 1.0
    if t >= 8.0:
        u[0] += 150.0
    if t >= 13.0:
        d[0] += 0.01
    if t >= 18.0:
        d[1] += 1.0
    if t >= 23.0:
        d[2] -= 0.05
    if t >= 28.0:
        d[3] += 1.0
    return u, d


@pytest.mark.slow
def test_fixed_step_matches_cvodes(plant, start):
    dt, n = 0.1, 400
    sim = plant.simulator(dt)
    sim.reset(start)
    step = _cvodes_sample(plant, dt)
    x_ref = start.state.copy()
    worst = np.zeros(12)
    out_err = {"pe": 0.0, "pc": 0.0, "SH": 0.0}
    idx = {k: plant.signals.index("outputs", k) for k in out_err}
    for k in range(n):
        u, d = _schedule(start, k * dt)
        sim.advance(u, d)
        x_ref = np.asarray(step(x0=x_ref, p=np.r_[u, d])["xf"]).ravel()
        worst = np.maximum(worst, np.abs(sim.state - x_ref) / np.array(STATE_SCALES))
        y, y_ref = sim.outputs(u, d), np.asarray(plant.cycle.outputs(x_ref, u, d)).ravel()
        for key in out_err:
            out_err[key] = max(out_err[key], abs(y[idx[key]] - y_ref[idx[key]]))
    print("max |x - x_cvodes| / scale:", np.array2string(worst, precision=2))
    print("max output errors: pe %.1f Pa, pc %.1f Pa, SH %.4f K" % tuple(out_err.values()))
    assert out_err["pe"] < 10.0 and out_err["pc"] < 50.0 and out_err["SH"] < 0.01
    drift = plant.charge(sim.state) / plant.charge(start.state) - 1
    print(f"charge drift {drift:.2e}")
    assert abs(drift) < 1e-13


def test_one_sample_response_is_the_exact_one(plant, start):
    """Central differences of one 0.1 s sample in Nc and alpha from the equilibrium, against
    the same differences of a 1e-12 CVODES solution: the fast modes (h lambda down to -8) make
    a rational one-step method (SDIRK3 was 3-9 % off) miss this; the exponential step does not."""
    step = _cvodes_sample(plant, 0.1, tol=1e-12)
    idx = [plant.signals.index("outputs", k) for k in ("pe", "pc", "SH")]
    for j in range(2):
        delta = 1e-4 * start.inputs[j]
        sim_y, ref_y = [], []
        for sign in (1.0, -1.0):
            u = start.inputs.copy()
            u[j] += sign * delta
            sim = plant.simulator(0.1)
            sim.reset(start)
            sim.advance(u, start.disturbances)
            sim_y.append(sim.outputs(u, start.disturbances)[idx])
            x = np.asarray(step(x0=start.state, p=np.r_[u, start.disturbances])["xf"]).ravel()
            ref_y.append(np.asarray(plant.cycle.outputs(x, u, start.disturbances)).ravel()[idx])
        got = (sim_y[0] - sim_y[1]) / (2 * delta)
        want = (ref_y[0] - ref_y[1]) / (2 * delta)
        print(f"d(pe, pc, SH)/d{plant.signals.inputs[j].name}: {got} vs CVODES {want}")
        np.testing.assert_allclose(got, want, rtol=2e-3)


def test_outputs_after_a_sample_are_those_of_its_end_state(plant, start):
    """outputs(u, d) after advance(u, d) (taken from the step) and with other disturbances
    (evaluated anew) equal the model's outputs at the end state (CasADi, uncompiled)."""
    sim = plant.simulator(0.1)
    sim.reset(start)
    u, d = start.inputs + np.array([100.0, 0.5]), start.disturbances.copy()
    other = d + np.array([0.0, 0.0, 0.0, 3.0])  # condenser air 3 K warmer
    for _ in range(3):
        sim.advance(u, d)
        for dist in (d, other, d):
            want = np.asarray(plant.cycle.outputs(sim.state, u, dist)).ravel()
            np.testing.assert_allclose(sim.outputs(u, dist), want, rtol=1e-12, atol=1e-12)
    Q_c = plant.signals.index("outputs", "Q_c")
    assert sim.outputs(u, other)[Q_c] < sim.outputs(u, d)[Q_c] - 500.0  # warmer air: less heat


def _phi_closed_form(lam):
    """phi_1, phi_2 of real scalars (series near 0)."""
    small = abs(lam) < 1e-3
    if small:
        return 1 + lam / 2 + lam**2 / 6 + lam**3 / 24, 0.5 + lam / 6 + lam**2 / 24 + lam**3 / 120
    return math.expm1(lam) / lam, (math.expm1(lam) - lam) / lam**2


def test_phi_products_of_a_badly_scaled_matrix_match_the_closed_form():
    """A = D V diag(lambda) V^-1 D^-1 with D the state scales (1 to 1e5, as h L) and lambda from
    -17 to 0 (singular, as the charge invariant makes h L): phi_k(A) = D V phi_k(lambda) V^-1
    D^-1 (measured: ~1e-12 of the largest entry, in scaled states)."""
    from acstudy_vcc.integrator import phi_products
    rng = np.random.default_rng(3)
    scale = np.array(STATE_SCALES)
    V = rng.normal(size=(12, 12)) + 4.0 * np.eye(12)
    V_inv = np.linalg.inv(V)
    lam = np.r_[-17.0, -11.1, -1.7, -0.96, -0.2, -0.05, -0.032, -0.02, -0.013, -0.005, -1e-4, 0.0]
    A = (scale[:, None] * (V * lam) @ V_inv) / scale[None, :]
    want = [(scale[:, None] * (V * np.array([_phi_closed_form(x)[k] for x in lam])) @ V_inv)
            / scale[None, :] for k in (0, 1)]

    def scaled_error(got, ref):
        return np.abs((got - ref) / scale[:, None] * scale[None, :]).max() / \
            np.abs(ref / scale[:, None] * scale[None, :]).max()
    errors = [scaled_error(g, w) for g, w in zip(phi_products(A), want)]
    print(f"phi_1, phi_2 scaled errors: {errors}")
    assert max(errors) < 1e-11


def coolprop_charge(plant, x):
    """Refrigerant mass (kg) in the five zones at state x from CoolProp densities: Zivi mean void
    fraction in the two-phase zones, the density at the zone's mean enthalpy elsewhere, the
    compressor discharge enthalpy from the isentropic efficiency (independent of the model's
    property splines)."""
    P, fluid = plant.params, plant.params.refrigerant
    ze1, pe, h_eo, _, _, zc1, zc2, pc, h_co = x[:9]

    def sat(p):
        return {k: PropsSI(q, "P", p, "Q", x_, fluid) for k, q, x_ in (
            ("rho_f", "D", 0), ("rho_g", "D", 1), ("h_f", "H", 0), ("h_g", "H", 1))}

    def mean_void(x_in, s):
        c = (s["rho_g"] / s["rho_f"]) ** (2 / 3)

        def F(q):
            return q / (1 - c) - c * math.log(c + (1 - c) * q) / (1 - c) ** 2
        return (F(1.0) - F(x_in)) / (1.0 - x_in)

    def two_phase(volume, s, x_in):
        g = mean_void(x_in, s)
        return volume * (s["rho_f"] * (1 - g) + s["rho_g"] * g)

    es, cs = sat(pe), sat(pc)
    Ve, Vc = P.evaporator.volume, P.condenser.volume
    s_suction = PropsSI("S", "P", pe, "H", h_eo, fluid)
    eta_s = P.compressor.eta_s + P.compressor.eta_s_slope * (
        pc / pe - P.compressor.pressure_ratio_ref)
    h_dis = h_eo + (PropsSI("H", "P", pc, "S", s_suction, fluid) - h_eo) / eta_s
    x_in = (h_co - es["h_f"]) / (es["h_g"] - es["h_f"])
    return (ze1 * two_phase(Ve, es, x_in)
            + (1 - ze1) * Ve * PropsSI("D", "P", pe, "H", (es["h_g"] + h_eo) / 2, fluid)
            + zc1 * Vc * PropsSI("D", "P", pc, "H", (h_dis + cs["h_g"]) / 2, fluid)
            + zc2 * two_phase(Vc, cs, 0.0)
            + (1 - zc1 - zc2) * Vc * PropsSI("D", "P", pc, "H", (cs["h_f"] + h_co) / 2, fluid))


def test_charge_is_an_invariant_of_the_integrator(plant, start):
    """Over 40 s of steps in every channel the total refrigerant mass stays at its initial value
    to round-off at every sample, and that mass is the physical one: the CoolProp zone masses
    add up to it at the start and at the end (to the property tables' accuracy, so CoolProp
    cannot resolve the 1e-9 level; the model's own charge does)."""
    sim = plant.simulator(0.1)
    sim.reset(start)
    M0 = plant.charge(start.state)
    worst = 0.0
    for k in range(400):
        u, d = _schedule(start, k * 0.1)
        sim.advance(u, d)
        worst = max(worst, abs(plant.charge(sim.state) / M0 - 1))
    print(f"largest charge error over 400 samples: {worst:.1e} (relative)")
    assert worst < 1e-13
    for x in (start.state, sim.state):
        reference = coolprop_charge(plant, x)
        print(f"model charge {plant.charge(x):.9f} kg, CoolProp zone masses {reference:.9f} kg")
        assert plant.charge(x) == pytest.approx(reference, rel=2e-4)
    assert M0 == pytest.approx(plant.params.charge, rel=1e-9)


def test_cvodes_conserves_charge_exactly(plant, start):
    """The model itself (not the integrator) keeps the charge: tight CVODES over steps."""
    step = _cvodes_sample(plant, 10.0, tol=1e-11)
    x = start.state.copy()
    for t in (0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0):  # 10 s intervals: every step inside
        u, d = _schedule(start, t)
        x = np.asarray(step(x0=x, p=np.r_[u, d])["xf"]).ravel()
    drift = plant.charge(x) / plant.charge(start.state) - 1
    print(f"CVODES charge drift over 70 s of steps: {drift:.2e}")
    assert abs(drift) < 1e-8


def test_simulator_reports_failure_with_time_and_state(plant, start):
    sim = plant.simulator(0.1)
    sim.reset(start)
    with pytest.raises(PlantError) as err:
        for _ in range(200):  # valve wide open at low speed floods the evaporator
            sim.advance(np.array([800.0, 100.0]), start.disturbances)
    assert err.value.time is not None and err.value.state is not None
    assert "t =" in str(err.value)


@pytest.fixture(scope="module")
def descriptor():
    return make_descriptor()


def test_descriptor_linearization_is_a_regular_pencil(plant, descriptor, start):
    point = descriptor.trim({"Nc": 1700.0, "SH": 6.0})
    assert np.allclose(point.state, start.state, rtol=1e-10)
    lin = descriptor.linearize(point)
    assert lin.E.shape == lin.A.shape == (16, 16)
    assert [s.name for s in lin.states][-5:] == [s.name for s in ALGEBRAIC]
    assert np.linalg.matrix_rank(lin.E) == 11  # singular E: 5 algebraic mass flows
    ev = scipy.linalg.eigvals(lin.A, lin.E)
    finite = ev[np.isfinite(ev)]
    assert len(finite) == 11
    assert_same_set(finite, np.linalg.eigvals(plant.linearize(start).A), rtol=1e-7)
    # same steady-state gains from [Nc, alpha] to the outputs
    G_desc = lin.D - lin.C @ np.linalg.solve(lin.A, lin.B)
    ode_lin = plant.linearize(start)
    G_ode = ode_lin.D - ode_lin.C @ np.linalg.solve(ode_lin.A, ode_lin.B)
    assert np.allclose(G_desc, G_ode, rtol=1e-6, atol=1e-9 * np.abs(G_ode).max())


def test_descriptor_dae_equals_ode(plant, descriptor, start):
    """E(x) xdot = F(x, z) solved for (xdot, z) at every right-hand-side call (the per-zone rows
    with the internal mass flows as unknowns) and integrated by CVODES, against CVODES on the
    ODE form (rows combined so that the internal flows cancel)."""
    x, w, p = ca.MX.sym("x", 12), ca.MX.sym("w", 17), ca.MX.sym("p", 6)
    E, F = descriptor.cycle.descriptor(x, w[12:], p[:2], p[2:])
    residual = ca.mtimes(E, w[:12]) - F  # linear in w = [xdot; z]
    J, r0 = ca.substitute([ca.jacobian(residual, w), residual], [w], [ca.DM.zeros(17)])
    w_sol = ca.solve(J, -r0)
    ode = {"x": x, "p": p, "ode": w_sol[:12]}
    desc = ca.integrator("desc", "cvodes", ode, 0.0, 1.0, {"abstol": 1e-11, "reltol": 1e-11})
    cvodes = _cvodes_sample(plant, 1.0, tol=1e-11)
    flows = ca.Function("flows", [x, p], [w_sol[12:]])
    xd, xc = start.state.copy(), start.state.copy()
    worst = 0.0
    for k in range(12):
        u, d = _schedule(start, 3.0 * k)
        xd = np.asarray(desc(x0=xd, p=np.r_[u, d])["xf"]).ravel()
        xc = np.asarray(cvodes(x0=xc, p=np.r_[u, d])["xf"]).ravel()
        worst = max(worst, np.max(np.abs(xd - xc) / np.abs(xc)))
    print(f"descriptor vs ODE (both CVODES 1e-11): max relative state difference {worst:.2e}")
    assert worst < 1e-6
    z = np.asarray(flows(xd, np.r_[u, d])).ravel()
    assert np.allclose(z, descriptor.algebraic_flows(descriptor.point(xd, u, d)), rtol=1e-8)


@pytest.mark.slow
def test_descriptor_simulator_equals_mbm(plant, descriptor, start):
    sim_ode, sim_dae = plant.simulator(0.1), descriptor.simulator(0.1)
    point = descriptor.trim({"Nc": 1700.0, "SH": 6.0})
    sim_ode.reset(start)
    sim_dae.reset(point)
    worst = 0.0
    for k in range(400):
        u, d = _schedule(start, k * 0.1)
        sim_ode.advance(u, d)
        sim_dae.advance(u, d)
        worst = max(worst, np.max(np.abs(sim_dae.state - sim_ode.state)
                                  / np.array(STATE_SCALES)))
    print(f"fixed-step descriptor vs ODE: max scaled state difference {worst:.2e}")
    assert worst < 1e-8  # the same rates g (one from the 17 x 17 zone system), the same scheme
    assert abs(descriptor.charge(sim_dae.state) / descriptor.charge(point.state) - 1) < 1e-13


@pytest.mark.slow
def test_900s_run_with_steps_in_every_channel(plant, start):
    sim = plant.simulator(0.1)
    sim.reset(start)
    u, d = start.inputs.copy(), start.disturbances.copy()
    events = {1000: ("u", 1, -1.0), 2000: ("u", 0, 200.0), 3000: ("d", 0, 0.02),
              4000: ("d", 1, 2.0), 5000: ("d", 2, -0.1), 6000: ("d", 3, 2.0),
              7000: ("u", 0, -300.0)}
    tic = time.perf_counter()
    for k in range(9000):
        if k in events:
            kind, i, delta = events[k]
            (u if kind == "u" else d)[i] += delta
        sim.advance(u, d)
    elapsed = time.perf_counter() - tic
    print(f"900 s at 0.1 s samples in {elapsed:.3f} s: {900 / elapsed:.0f}x real time "
          f"({sim.newton_refreshes} refreshes of L, {sim.robust_steps} robust steps)")
    drift = plant.charge(sim.state) / plant.charge(start.state) - 1
    print(f"charge drift {drift:.2e}")
    assert abs(drift) < 1e-12
    y = sim.outputs(u, d)
    out = dict(zip(plant.signals.names("outputs"), y))
    balance = out["Q_c"] / (out["Q_e"] + out["W_c"]) - 1
    print(f"final energy balance Q_c / (Q_e + W_c) - 1 = {balance:.2e}")
    assert abs(balance) < 1e-3
    final = plant.trim({"Nc": u[0], "alpha": u[1]}, dict(zip(plant.signals.names(
        "disturbances"), d)))
    assert out["pe"] == pytest.approx(final["pe"], rel=1e-4)
    assert out["SH"] == pytest.approx(final["SH"], abs=0.01)


@pytest.mark.slow
def test_no_failure_across_the_envelope(plant):
    """Trimmed points at the corners of the disturbance envelope and the speed range, SH 5 K,
    then steps in speed and air flows: the simulator must not fail."""
    sim = plant.simulator(0.1)
    count = 0
    for Nc in (800.0, 2400.0, 4000.0):
        for m_ea, m_ca, T in ((0.08, 0.2, 293.15), (0.25, 1.0, 318.15), (0.08, 1.0, 318.15),
                              (0.25, 0.2, 293.15)):
            dist = {"m_ea": m_ea, "T_ea_in": T, "m_ca": m_ca, "T_ca_in": T}
            try:
                point = plant.trim({"Nc": Nc, "SH": 8.0}, dist)
            except PlantError as err:
                print("no trim:", err)
                continue
            sim.reset(point)
            u, d = point.inputs.copy(), point.disturbances.copy()
            for k in range(300):
                if k == 100:
                    u[0] = min(4000.0, u[0] * 1.1)
                if k == 200:
                    d[0] *= 1.05
                    d[2] *= 0.9
                sim.advance(u, d)
            count += 1
    print(f"{count} corner runs without failure")
    assert count >= 10
