"""Benchmarks of the vcc plants (printed, not asserted). Run: python benchmarks/bench_vcc.py

1. one evaluation of the model (Z and f; the integrator's residual Z v - f), CasADi VM and
   compiled;
2. real-time factor of a 900 s open-loop run at 0.1 s samples with steps in both inputs and all
   four disturbances (compiled simulator, one advance() call per sample), against CasADi's
   CVODES on the same equations (``cycle.xdot``, one call per constant-input segment, output
   every 0.1 s) and the previous fast path (SDIRK3 with a reused Newton matrix), in this
   process: the speed ratio, and the final states against a tight CVODES reference;
3. trim and linearization time (the paper's 18-point grid and 150 points);
4. the same equations written the naive way (numpy + CoolProp PropsSI, Z by finite differences of
   the zone storages, scipy solve_ivp BDF), on the first 15 s of the run (steady, then a valve
   step at 10 s): far too slow for 900 s, so the 900 s time is extrapolated from it and the speed
   ratio is taken on the same 15 s (the compiled run's first 15 s are the same).

BLAS runs on one thread, as in ``acstudy.simulate`` (OpenBLAS's threads cost more than they save
on these small matrices).
"""

from __future__ import annotations

import math
import time

import casadi as ca
import CoolProp.CoolProp as CP
import numpy as np
from scipy.integrate import solve_ivp
from threadpoolctl import threadpool_limits

from acstudy_vcc import VccParams, make_descriptor, make_mbm
from acstudy.codegen import bind, compile_library
from acstudy_vcc.cycle import MASS_ROWS, STATE_SCALES
from acstudy_vcc.flow_devices import volumetric_efficiency
from acstudy_vcc.integrator import sdirk_functions
from acstudy_vcc.plant import ROBUST_ITERATIONS, ROBUST_SUBSTEPS
from acstudy_vcc.simulator import FixedStepSimulator
from timing import print_load
from timing import timed as timed_call

EVENTS = {100: ("u", 1, -1.0), 300: ("u", 0, 200.0), 2000: ("d", 0, 0.02),
          3000: ("d", 1, 2.0), 4000: ("d", 2, -0.1), 5000: ("d", 3, 2.0), 7000: ("u", 0, -300.0)}


def timed(fn, repeat):
    tic = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - tic) / repeat


def bench_model_evaluation(plant, point):
    x, u, d = point.state, point.inputs, point.disturbances
    vm = timed(lambda: plant.cycle.ode(x, u, d), 200)
    xs, vs, us, ds = (ca.MX.sym(n, k) for n, k in (("x", 12), ("v", 12), ("u", 2), ("d", 4)))
    Z, f = plant.cycle.ode(xs, us, ds)
    fns = [ca.Function("model_Zf", [xs, us, ds], [ca.densify(ca.vec(Z)), f]),
           ca.Function("model_residual", [xs, vs, us, ds],
                       [plant.cycle.residual(xs, vs, ca.MX(0, 1), us, ds)])]
    compiled = bind(fns, compile_library(fns, "vcc_bench"))
    zf, res = compiled["model_Zf"], compiled["model_residual"]
    for fn, args in ((zf, (x, u, d)), (res, (x, np.zeros(12), u, d))):
        for buf, a in zip(fn.inputs, args):
            buf[:] = a
    t_zf, t_res = timed(zf, 20000), timed(res, 20000)
    print(f"model evaluation: (Z, f) CasADi VM from Python {vm * 1e6:.0f} us; compiled (Z, f) "
          f"{t_zf * 1e6:.1f} us; compiled residual Z v - f (directional derivative) "
          f"{t_res * 1e6:.1f} us (each incl. ~1 us ctypes call)")


def run_compiled(plant, point, samples, sim=None):
    sim = sim or plant.simulator(0.1)
    sim.reset(point)
    u, d = point.inputs.copy(), point.disturbances.copy()
    tic = time.perf_counter()
    for k in range(samples):
        if k in EVENTS:
            kind, i, delta = EVENTS[k]
            (u if kind == "u" else d)[i] += delta
        sim.advance(u, d)
    return time.perf_counter() - tic, sim


def sdirk_simulator(plant):
    """The previous fast path: SDIRK3, one step per sample, simplified Newton (reused matrix)."""
    sim = plant.params.simulation
    fns = sdirk_functions(plant.cycle.residual, plant.cycle.mass_storage, MASS_ROWS, 12, 0, 2, 4,
                          sample_time=0.1, substeps=sim.substeps,
                          newton_iterations=sim.newton_iterations,
                          robust_substeps=ROBUST_SUBSTEPS * sim.substeps,
                          robust_iterations=ROBUST_ITERATIONS, state_scale=np.array(STATE_SCALES))
    x, u, d = ca.MX.sym("x", 12), ca.MX.sym("u", 2), ca.MX.sym("d", 4)
    fns = fns + [ca.Function("outputs", [x, u, d], [plant.cycle.outputs(x, u, d)])]
    return FixedStepSimulator(bind(fns, compile_library(fns, "vcc_bench_sdirk")), 0.1, sim,
                              lambda point: np.zeros(0))


def cvodes_run(plant, point, samples, tolerance):
    """One CVODES call per constant-input segment of EVENTS, output every 0.1 s: (final state,
    wall s, cpu s), the integrators built before the clock starts."""
    return timed_call(cvodes_runner(plant, point, samples, tolerance))


def cvodes_runner(plant, point, samples, tolerance):
    """``cvodes_run``'s run (-> final state) with its integrators built."""
    x, p = ca.MX.sym("x", 12), ca.MX.sym("p", 6)
    ode = {"x": x, "p": p, "ode": plant.cycle.xdot(x, p[:2], p[2:])}
    bounds = [0] + sorted(k for k in EVENTS if k < samples) + [samples]
    integrators = {}
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b - a not in integrators:
            integrators[b - a] = ca.integrator("cvodes", "cvodes", ode, 0.0,
                                               list(0.1 * np.arange(1, b - a + 1)),
                                               {"abstol": tolerance, "reltol": tolerance})

    def run():
        u, d, xk = point.inputs.copy(), point.disturbances.copy(), point.state.copy()
        for a, b in zip(bounds[:-1], bounds[1:]):
            if a in EVENTS:
                kind, i, delta = EVENTS[a]
                (u if kind == "u" else d)[i] += delta
            grid = integrators[b - a](x0=xk, p=np.r_[u, d])["xf"]
            xk = np.asarray(grid[:, -1]).ravel()
        return xk
    return run


def best(runs):
    """The fastest of several (result, wall, cpu) runs, by cpu time."""
    return min(runs, key=lambda r: r[2])


def bench_against_cvodes(plant, point, label, sdirk=True):
    samples, repeat = 9000, 3
    reference = cvodes_run(plant, point, samples, 1e-10)[0]
    ours = best([timed_call(lambda: run_compiled(plant, point, samples)[1])
                 for _ in range(repeat)])
    sim = ours[0]
    cv = best([cvodes_run(plant, point, samples, 1e-6) for _ in range(repeat)])

    def agreement(x):
        return np.max(np.abs(x - reference) / np.abs(reference))
    print(f"{label}, 900 s open loop (steps in Nc, alpha, m_ea, T_ea_in, m_ca, T_ca_in): "
          f"{ours[1]:.3f} s wall, {ours[2]:.3f} s cpu = {900 / ours[1]:.0f}x real time "
          f"({sim.newton_refreshes} refreshes of L, {sim.robust_steps} robust samples); charge "
          f"drift {plant.charge(sim.state) / plant.charge(point.state) - 1:.1e}; final state "
          f"vs CVODES 1e-10: {agreement(sim.state):.1e} (relative)")
    print(f"  CVODES (rtol = atol = 1e-6, one call per segment, output every 0.1 s): "
          f"{cv[1]:.3f} s wall, {cv[2]:.3f} s cpu; final state vs CVODES 1e-10 "
          f"{agreement(cv[0]):.1e}; speed ratio CVODES / {label}: {cv[1] / ours[1]:.2f}x wall, "
          f"{cv[2] / ours[2]:.2f}x cpu")
    if sdirk:
        old = best([timed_call(lambda: run_compiled(plant, point, samples,
                                                    sdirk_simulator(plant))[1])
                    for _ in range(repeat)])
        print(f"  previous SDIRK3 fast path: {old[1]:.3f} s wall, {old[2]:.3f} s cpu "
              f"(CVODES / SDIRK3 {cv[2] / old[2]:.2f}x cpu); charge drift "
              f"{plant.charge(old[0].state) / plant.charge(point.state) - 1:.1e}; final state "
              f"vs CVODES 1e-10 {agreement(old[0].state):.1e}; max |exponential - SDIRK3| "
              f"final {np.max(np.abs(sim.state - old[0].state) / np.abs(old[0].state)):.1e}")


class NaiveCycle:
    """The same equations with CoolProp PropsSI calls (what a first implementation looks like)."""

    def __init__(self, params: VccParams):
        self.p = params
        self.fluid = params.refrigerant
        self.calls = 0

    def props(self, out, a, va, b, vb):
        self.calls += 1
        return CP.PropsSI(out, a, va, b, vb, self.fluid)

    def sat(self, p):
        return {"T": self.props("T", "P", p, "Q", 0), "rho_f": self.props("D", "P", p, "Q", 0),
                "rho_g": self.props("D", "P", p, "Q", 1), "h_f": self.props("H", "P", p, "Q", 0),
                "h_g": self.props("H", "P", p, "Q", 1)}

    @staticmethod
    def gamma(x_in, rho_g, rho_f):
        c = (rho_g / rho_f) ** (2 / 3)

        def F(x):
            return x / (1 - c) - c * math.log(c + (1 - c) * x) / (1 - c) ** 2
        return (F(1.0) - F(x_in)) / (1.0 - x_in)

    def storages(self, x):
        """Zone masses, enthalpies, volumes and boundary quantities (numpy)."""
        ze1, pe, h_eo, _, _, zc1, zc2, pc, h_co, _, _, _ = x
        e, c = self.p.evaporator, self.p.condenser
        es, cs = self.sat(pe), self.sat(pc)
        g_e = self.gamma((h_co - es["h_f"]) / (es["h_g"] - es["h_f"]), es["rho_g"], es["rho_f"])
        g_c = self.gamma(0.0, cs["rho_g"], cs["rho_f"])
        h2 = (es["h_g"] + h_eo) / 2
        rho2 = self.props("D", "P", pe, "H", h2)
        s1 = self.props("S", "P", pe, "H", h_eo)
        h_dis = h_eo + (self.props("H", "P", pc, "S", s1) - h_eo) / self.p.compressor.eta_s
        hc1 = (h_dis + cs["h_g"]) / 2
        hc3 = (cs["h_f"] + h_co) / 2
        rc1, rc3 = self.props("D", "P", pc, "H", hc1), self.props("D", "P", pc, "H", hc3)
        zc3 = 1 - zc1 - zc2

        def tp(z, V, s, g):
            return V * z * (s["rho_f"] * (1 - g) + s["rho_g"] * g), \
                V * z * (s["rho_f"] * (1 - g) * s["h_f"] + s["rho_g"] * g * s["h_g"])
        m1, H1 = tp(ze1, e.volume, es, g_e)
        mc2, Hc2 = tp(zc2, c.volume, cs, g_c)
        m = np.array([m1, e.volume * (1 - ze1) * rho2, c.volume * zc1 * rc1, mc2,
                      c.volume * zc3 * rc3])
        H = np.array([H1, m[1] * h2, m[2] * hc1, Hc2, m[4] * hc3])
        return m, H, es, cs, h_dis, (h2, hc1, hc3)

    def rhs(self, x, u, d):
        """Z(x) and f(x, u, d); Z rows by central differences of the storages."""
        ze1, pe, h_eo, Twe1, Twe2, zc1, zc2, pc, h_co, Twc1, Twc2, Twc3 = x
        Nc, alpha = u
        m_ea, T_ea, m_ca, T_ca = d
        P, e, c = self.p, self.p.evaporator, self.p.condenser
        m, H, es, cs, h_dis, (h2, hc1, hc3) = self.storages(x)
        scale = np.array([1, 1e5, 1e4, 10, 10, 1, 1, 1e5, 1e4, 10, 10, 10]) * 1e-6
        dm, dH = np.zeros((5, 12)), np.zeros((5, 12))
        for j in range(12):
            xp, xm = x.copy(), x.copy()
            xp[j] += scale[j]
            xm[j] -= scale[j]
            mp, Hp = self.storages(xp)[:2]
            mm, Hm = self.storages(xm)[:2]
            dm[:, j], dH[:, j] = (mp - mm) / (2 * scale[j]), (Hp - Hm) / (2 * scale[j])
        vol = [e.volume * ze1, e.volume * (1 - ze1), c.volume * zc1, c.volume * zc2,
               c.volume * (1 - zc1 - zc2)]
        ep, cp_ = np.eye(12)[1], np.eye(12)[7]
        en = [dH[k] - vol[k] * (ep if k < 2 else cp_) for k in range(5)]
        Z = np.zeros((12, 12))
        Z[0] = en[0] - es["h_g"] * dm[0]
        Z[1] = dm[0] + dm[1]
        Z[2] = en[1] - es["h_g"] * dm[1]
        Z[5] = en[2] - cs["h_g"] * dm[2]
        Z[6] = en[3] + cs["h_g"] * dm[2] + cs["h_f"] * dm[4]
        Z[7] = dm[2] + dm[3] + dm[4]
        Z[8] = en[4] - cs["h_f"] * dm[4]
        # walls, with the length-weighted boundary temperatures
        ze2, zc3 = 1 - ze1, 1 - zc1 - zc2
        Tb = (ze1 * Twe2 + ze2 * Twe1) / (ze1 + ze2)
        Z[3, 0], Z[3, 3] = e.wall_heat_capacity * (Twe1 - Tb), e.wall_heat_capacity * ze1
        Z[4, 0], Z[4, 4] = -e.wall_heat_capacity * (Twe2 - Tb), e.wall_heat_capacity * ze2
        Tb12 = (zc1 * Twc2 + zc2 * Twc1) / (zc1 + zc2)
        Tb23 = (zc2 * Twc3 + zc3 * Twc2) / (zc2 + zc3)
        C = c.wall_heat_capacity
        Z[9, 5], Z[9, 9] = C * (Twc1 - Tb12), C * zc1
        Z[10, 5], Z[10, 6], Z[10, 10] = C * (Tb12 - Tb23), C * (Twc2 - Tb23), C * zc2
        Z[11, 5], Z[11, 6], Z[11, 11] = -C * (Twc3 - Tb23), -C * (Twc3 - Tb23), C * zc3
        # flows and heat
        rho1 = self.props("D", "P", pe, "H", h_eo)
        m_c = volumetric_efficiency(P.compressor, pc / pe, Nc) * P.compressor.displacement \
            * Nc / 60 * rho1
        rho3 = self.props("D", "P", pc, "H", h_co)
        m_v = P.valve.discharge_coefficient * alpha / 100 * P.valve.max_area * math.sqrt(
            2 * rho3 * (pc - pe))
        eps_e = 1 - math.exp(-e.ua_air / (m_ea * P.air_cp))
        eps_c = 1 - math.exp(-c.ua_air / (m_ca * P.air_cp))
        T2 = self.props("T", "P", pe, "H", h2)
        Tc1, Tc3 = self.props("T", "P", pc, "H", hc1), self.props("T", "P", pc, "H", hc3)
        Q = [e.alpha_two_phase * e.inner_area * ze1 * (Twe1 - es["T"]),
             e.alpha_superheated * e.inner_area * ze2 * (Twe2 - T2),
             c.alpha_superheated * c.inner_area * zc1 * (Twc1 - Tc1),
             c.alpha_two_phase * c.inner_area * zc2 * (Twc2 - cs["T"]),
             c.alpha_subcooled * c.inner_area * zc3 * (Twc3 - Tc3)]
        Qa = [ze1 * eps_e * m_ea * P.air_cp * (T_ea - Twe1), ze2 * eps_e * m_ea * P.air_cp * (T_ea - Twe2),
              zc1 * eps_c * m_ca * P.air_cp * (T_ca - Twc1), zc2 * eps_c * m_ca * P.air_cp * (T_ca - Twc2),
              zc3 * eps_c * m_ca * P.air_cp * (T_ca - Twc3)]
        f = np.array([m_v * (h_co - es["h_g"]) + Q[0], m_v - m_c, m_c * (es["h_g"] - h_eo) + Q[1],
                      Qa[0] - Q[0], Qa[1] - Q[1],
                      m_c * (h_dis - cs["h_g"]) + Q[2], m_c * cs["h_g"] - m_v * cs["h_f"] + Q[3],
                      m_c - m_v, m_v * (cs["h_f"] - h_co) + Q[4],
                      Qa[2] - Q[2], Qa[3] - Q[3], Qa[4] - Q[4]])
        return Z, f

    def xdot(self, x, u, d):
        Z, f = self.rhs(x, u, d)
        return np.linalg.solve(Z, f)


def bench_naive(plant, point, span):
    naive = NaiveCycle(plant.params)
    # the naive equations agree with the CasADi model (a cross-check of both)
    x_test = point.state * (1 + 1e-3 * np.sin(np.arange(12)))
    ref = np.asarray(plant.cycle.xdot(x_test, point.inputs, point.disturbances)).ravel()
    got = naive.xdot(x_test, point.inputs, point.disturbances)
    print(f"naive vs CasADi xdot at a perturbed state: max relative difference "
          f"{np.max(np.abs(got - ref) / (np.abs(ref) + 1e-9 * np.abs(point.state))):.1e}")
    naive.calls = 0
    u, d = point.inputs.copy(), point.disturbances.copy()
    x = point.state.copy()
    tic = time.perf_counter()
    evaluations = 0
    bounds = [0] + sorted(k for k in EVENTS if k < span * 10) + [int(span * 10)]
    for a, b in zip(bounds[:-1], bounds[1:]):
        if a in EVENTS:
            kind, i, delta = EVENTS[a]
            (u if kind == "u" else d)[i] += delta
        sol = solve_ivp(lambda t, y: naive.xdot(y, u, d), (a / 10, b / 10), x, method="BDF",
                        rtol=1e-6, atol=1e-9 * np.abs(x) + 1e-12)
        x = sol.y[:, -1]
        evaluations += sol.nfev
    elapsed = time.perf_counter() - tic
    per_call = elapsed / naive.calls
    print(f"naive (solve_ivp BDF + PropsSI) over {span:.0f} s: {elapsed:.1f} s, {evaluations} "
          f"right-hand sides, {naive.calls} PropsSI calls ({per_call * 1e6:.0f} us each incl. "
          f"the numpy around them)")
    return elapsed, x


def main():
    plant = make_mbm()
    point = plant.trim({"Nc": 1700.0, "SH": 6.0})
    bench_model_evaluation(plant, point)

    print_load()
    run_compiled(plant, point, 10)  # compile / load once
    bench_against_cvodes(plant, point, "vcc-mbm")
    descriptor = make_descriptor()
    run_compiled(descriptor, point, 10)
    bench_against_cvodes(descriptor, point, "vcc-descriptor", sdirk=False)

    grid = [(pe, sh) for pe in np.linspace(180e3, 220e3, 6) for sh in (2.0, 8.5, 15.0)]
    tic = time.perf_counter()
    points = [plant.trim({"pe": pe, "SH": sh}) for pe, sh in grid]
    t_trim = time.perf_counter() - tic
    tic = time.perf_counter()
    for p in points:
        plant.linearize(p)
    t_lin = time.perf_counter() - tic
    print(f"trim: {t_trim / len(grid) * 1e3:.1f} ms per point (18-point paper grid, warm "
          f"starts); linearization {t_lin / len(grid) * 1e3:.2f} ms per point")
    dense = [(pe, sh) for pe in np.linspace(180e3, 220e3, 30) for sh in np.linspace(2, 15, 5)]
    tic = time.perf_counter()
    for pe, sh in dense:
        plant.linearize(plant.trim({"pe": pe, "SH": sh}))
    print(f"150 trims + linearizations (30 x 5 grid): {time.perf_counter() - tic:.2f} s")

    span = 15.0
    naive_time, x_naive = bench_naive(plant, point, span)
    fast_time, sim = run_compiled(plant, point, int(span * 10))
    print(f"compiled over the same {span:.0f} s: {fast_time * 1e3:.1f} ms -> speed ratio "
          f"{naive_time / fast_time:.0f}x; naive 900 s extrapolated: "
          f"{naive_time * 900 / span:.0f} s; final-state agreement "
          f"{np.max(np.abs(sim.state - x_naive) / np.abs(x_naive)):.1e} (relative)")


if __name__ == "__main__":
    with threadpool_limits(limits=1, user_api="blas"):  # as acstudy.simulate runs a loop
        main()
