"""Benchmark of "vcc-switched" (printed, not asserted). Run: python benchmarks/bench_vcc_switched.py

0. the issue's 900 s open-loop step scenario (``bench_vcc.EVENTS``: steps in Nc, alpha and the
   four disturbances from Nc 1700 rpm, SH 6 K) for both plants against CasADi's CVODES (rtol =
   atol = 1e-6) on the same equations, in this process, 5 repeats each of the plant's run then
   CVODES's (the two see the same load): "vcc-mbm" against ``cycle.xdot``; "vcc-switched"
   against its active mode's xdot = Z^-1 sigma f, one CVODES call per constant-input segment
   and mode, output every 0.1 s, the plant's reset maps applied at the switch times
   vcc-switched located (none on this scenario: it stays superheated/subcooled); the speed
   ratios per repeat (best and median), the final states' agreement, and whether the target
   (>= 2x, median cpu ratio, states within 1e-4) is met, restated at the end;
1. real-time factor of a flooding scenario (400 s at 0.1 s samples: the valve opens to 42 % until
   the evaporator floods, the condenser keeping its zones, then closes until it recovers; the
   study's valve opens wide), one advance() per sample, with
   the time spent in the samples that switch (event location) apart;
2. the same plant on a 400 s run without a switch against "vcc-mbm" (the same step): the cost
   of the guard check and the charge projection per sample;
3. 200 s in the flooded mode (valve steps, no switch) against CasADi's CVODES on the same
   flooded-mode equations (xdot = Z^-1 f, one integrator call per constant-input segment, dense
   output every 0.1 s), in this process: the speed ratio and the final states' difference;
4. real-time factor of the start-up/shut-down scenario of ``studies/startup-shutdown.toml``
   (1000 s: clutch on from equalized pressures at 30 C, off at 300 s, on at 700 s), with the
   switches, the time in their samples and the charge drift.
BLAS runs on one thread, as in ``acstudy.simulate`` (OpenBLAS's threads cost more than they save
on these small matrices).
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np
from threadpoolctl import threadpool_limits

from acstudy import OperatingPoint
from acstudy_vcc.cycle import STATE_SCALES
from acstudy_vcc.switched_modes import MODES, split
from acstudy_vcc.switched_plant import make_switched
from bench_vcc import EVENTS, cvodes_runner, run_compiled
from timing import print_load, timed

FLOODED = "flooded/subcooled"
REPEATS = 5  # of the step scenario, each the plant's run then CVODES's
TARGET = 2.0  # the speed target: CVODES / plant, median cpu ratio of the repeats
AGREEMENT = 1e-4  # the final states' relative agreement the target needs


def valve(t: float, start: float) -> float:
    return float(np.interp(t, [0, 20, 80, 200, 230, 400],
                           [start, start, 42.0, 42.0, start - 5.0, start - 5.0]))


def run(sim, point, schedule, samples: int, on_sample=None):
    """(wall s of all samples, wall s of the samples that switched, number of switches);
    ``on_sample()`` after each sample, outside the timing."""
    sim.reset(point)
    total = switching = 0.0
    for k in range(samples):
        u, d = schedule(k * 0.1)
        before = len(getattr(sim, "events", ()))
        tic = time.perf_counter()
        sim.advance(u, d)
        elapsed = time.perf_counter() - tic
        if on_sample is not None:
            on_sample()
        total += elapsed
        if len(getattr(sim, "events", ())) > before:
            switching += elapsed
    return total, switching, len(getattr(sim, "events", ()))


def main() -> None:
    print_load()
    plant = make_switched()
    tic = time.perf_counter()
    for mode in MODES:  # code generation (for the cache key) and loading, outside the timings
        plant.compiled(mode)
    print(f"{len(MODES)} mode libraries loaded in {time.perf_counter() - tic:.1f} s")
    met = bench_step_scenario(plant)
    low_load = plant.trim({"Nc": 1500.0, "SH": 8.0}, {"m_ea": 0.08})
    alpha0 = float(low_load.inputs[1])

    def flooding(t):
        return np.array([1500.0, valve(t, alpha0)]), low_load.disturbances

    sim = plant.simulator(0.1)
    (total, switching, switches), wall, cpu = timed(lambda: run(sim, low_load, flooding, 4000))
    print(f"flooding 400 s: {total:.3f} s in advance() (wall {wall:.3f} s, cpu {cpu:.3f} s), "
          f"real-time factor {400.0 / total:.0f}x; {switches} switches, "
          f"{switching * 1e3:.1f} ms in their samples ({sim.dense_hits} located on the dense "
          f"output, {sim.dense_misses} refined by steps)")

    nominal = plant.trim({"pe": 2.0e5, "SH": 5.0})

    def steps(t):
        u = nominal.inputs.copy()
        u[1] += 1.0 if t >= 10.0 else 0.0
        return u, nominal.disturbances

    switched_time, _, n = run(plant.simulator(0.1), nominal, steps, 4000)
    mbm_time, _, _ = run(plant.base.simulator(0.1), nominal, steps, 4000)
    print(f"no switch 400 s ({n} switches): vcc-switched {switched_time:.3f} s, vcc-mbm "
          f"{mbm_time:.3f} s (ratio {switched_time / mbm_time:.2f})")

    sim = plant.simulator(0.1)
    sim.reset(low_load)
    for k in range(1500):  # into the flooded steady state of the flooding scenario
        sim.advance(*flooding(k * 0.1))
    assert sim.mode == FLOODED
    bench_cvodes(plant, sim.state, np.array([1500.0, 42.0]), low_load.disturbances)
    bench_startup_shutdown(plant)
    print_load()
    print(f"speed target (both plants >= {TARGET:g}x CVODES on the step scenario, median cpu "
          f"ratio of {REPEATS} repeats, final states within {AGREEMENT:g}): "
          f"{'met' if met else 'NOT met'}")


def mode_ode(plant, mode: str):
    """(x, p, xdot) of ``mode`` with p = [u; d; clutch], from its (Z, sigma f) at sigma = 1."""
    x, p = ca.MX.sym("x", 12), ca.MX.sym("p", 7)
    E, F = plant.models[mode].system(x, ca.MX(0, 1), p[:2], ca.vertcat(p[2:], 1.0))
    return x, p, ca.solve(E, F)


def cvodes_switched(plant, point, samples: int, events, tolerance: float):
    """The step scenario by CVODES in the mode vcc-switched was in: one call per segment
    between input steps and switch ``events`` (time, from, to), the reset map applied at each
    switch, output every 0.1 s. Returns its run (-> final state), the integrators built."""
    switches = sorted((t, a, b) for t, a, b in events)
    bounds = sorted({0.0, samples * 0.1} | {k * 0.1 for k in EVENTS if k < samples}
                    | {t for t, _, _ in switches})
    odes, plan = {}, []
    mode, clutch = point.mode, 1.0
    for a, b in zip(bounds[:-1], bounds[1:]):
        for t, source, target in switches:
            if t == a:
                if source.startswith("clutch"):
                    clutch = 1.0 if target == "clutch engaged" else 0.0
                else:
                    mode = target
                plan.append(("switch", source, target, clutch))
        if mode not in odes:
            x, p, xdot = mode_ode(plant, mode)
            odes[mode] = {"x": x, "p": p, "ode": xdot}
        grid = [t - a for t in 0.1 * np.arange(1, samples + 1) if a + 1e-9 < t < b - 1e-9]
        integrator = ca.integrator("cvodes", "cvodes", odes[mode], 0.0, grid + [b - a],
                                   {"abstol": tolerance, "reltol": tolerance})
        plan.append(("segment", a, integrator, clutch))

    def run():
        u, d, xk = point.inputs.copy(), point.disturbances.copy(), point.state.copy()
        for step in plan:
            if step[0] == "switch":
                _, source, target, engaged = step
                if not source.startswith("clutch"):
                    xk = plant.maps(source, target, xk, u, np.r_[d, engaged, 1.0])
                continue
            _, a, integrator, engaged = step
            k = int(round(a * 10))
            if abs(a - k * 0.1) < 1e-9 and k in EVENTS:
                kind, i, delta = EVENTS[k]
                (u if kind == "u" else d)[i] += delta
            xk = np.asarray(integrator(x0=xk, p=np.r_[u, d, engaged])["xf"][:, -1]).ravel()
        return xk
    return run


def bench_step_scenario(plant) -> bool:
    """Both plants against CVODES on the issue's step scenario, ``REPEATS`` times, each repeat
    the plant's run then CVODES's (so both see the same load): the per-repeat speed ratios
    (best and median, cpu and wall) and the final states' agreement. True where both plants
    meet ``TARGET`` (median cpu ratio) with the states agreeing to ``AGREEMENT``."""
    samples = 9000
    point = plant.trim({"Nc": 1700.0, "SH": 6.0})
    met = True
    for label, target in (("vcc-mbm", plant.base), ("vcc-switched", plant)):
        sim = target.simulator(0.1)
        run_compiled(target, point, samples, sim)  # load; the switch events for CVODES's plan
        if target is plant.base:
            theirs = cvodes_runner(target, point, samples, 1e-6)
            extra = f"{sim.newton_refreshes} refreshes of L"
        else:
            theirs = cvodes_switched(plant, point, samples, sim.events, 1e-6)
            extra = (f"{len(sim.events)} switches "
                     f"{[(round(t, 3), b) for t, _, b in sim.events][:6]}, mode at the end "
                     f"{sim.mode}")
        ours, cvodes = [], []
        for _ in range(REPEATS):
            ours.append(timed(lambda: run_compiled(target, point, samples, sim)[1].state))
            cvodes.append(timed(theirs))
        agreement = max(np.max(np.abs(a[0] - b[0]) / np.abs(b[0])) for a, b in zip(ours, cvodes))
        cpu = np.array([b[2] / a[2] for a, b in zip(ours, cvodes)])
        wall = np.array([b[1] / a[1] for a, b in zip(ours, cvodes)])
        ok = float(np.median(cpu)) >= TARGET and agreement <= AGREEMENT
        met = met and ok
        print(f"{label}, 900 s step scenario ({extra}), {REPEATS} repeats: {label} cpu "
              f"{min(a[2] for a in ours):.3f} s best, {np.median([a[2] for a in ours]):.3f} s "
              f"median (wall {np.median([a[1] for a in ours]):.3f} s); CVODES 1e-6 on the same "
              f"equations cpu {min(b[2] for b in cvodes):.3f} s best, "
              f"{np.median([b[2] for b in cvodes]):.3f} s median (wall "
              f"{np.median([b[1] for b in cvodes]):.3f} s)")
        print(f"  speed ratio CVODES / {label} per repeat: cpu best {cpu.max():.2f}x, median "
              f"{np.median(cpu):.2f}x; wall best {wall.max():.2f}x, median {np.median(wall):.2f}x;"
              f" final states agree to {agreement:.1e} (relative, need <= {AGREEMENT:g}); "
              f"target >= {TARGET:g}x: {'met' if ok else 'NOT met'}")
    return met


def bench_startup_shutdown(plant) -> None:
    air = {"T_ea_in": 303.15, "T_ca_in": 303.15}
    stopped = plant.trim({"Nc": 0.0, "alpha": 45.0}, air)

    def clutch(t):
        return np.array([0.0 if 300.0 <= t < 700.0 else 1500.0, 45.0]), stopped.disturbances

    sim = plant.simulator(0.1)
    charges = []

    def log_charge():
        charges.append(sim.outputs(*clutch(sim.time))[9])
    (total, switching, switches), wall, cpu = timed(
        lambda: run(sim, stopped, clutch, 10000, on_sample=log_charge))
    drift = np.abs(np.array(charges) / plant.charge(stopped.state, stopped.mode) - 1).max()
    print(f"start-up/shut-down 1000 s: {total:.3f} s in advance() (wall {wall:.3f} s, cpu "
          f"{cpu:.3f} s), real-time factor {1000.0 / total:.0f}x; {switches} switches, "
          f"{switching * 1e3:.1f} ms in their samples ({sim.dense_hits} located on the dense "
          f"output, {sim.dense_misses} refined by steps); charge drift {drift:.1e}")


def bench_cvodes(plant, flooded_state, u0, d) -> None:
    def valve_at(t):
        return u0[1] + (1.0 if 10.0 <= t < 100.0 else 0.0) - (1.0 if t >= 100.0 else 0.0)

    point = OperatingPoint(plant.signals, flooded_state, u0, d,
                           np.zeros(len(plant.signals.outputs)), FLOODED)
    sim = plant.simulator(0.1)
    sim.reset(point)

    def ours():
        for k in range(2000):
            sim.advance(np.array([u0[0], valve_at(k * 0.1)]), d)
        return sim.state
    x_ours, wall_ours, cpu_ours = timed(ours)
    x, p, xdot = mode_ode(plant, FLOODED)
    segments = [(0.0, 10.0), (10.0, 100.0), (100.0, 200.0)]
    integrators = [ca.integrator(f"cv{i}", "cvodes", {"x": x, "p": p, "ode": xdot}, 0.0,
                                 np.arange(1, int(round((b - a) / 0.1)) + 1) * 0.1,
                                 {"abstol": 1e-8, "reltol": 1e-8})
                   for i, (a, b) in enumerate(segments)]

    def theirs():
        state = flooded_state.copy()
        for (a, _), integrator in zip(segments, integrators):
            out = integrator(x0=state, p=np.r_[u0[0], valve_at(a), d, 1.0])["xf"]
            state = np.asarray(out)[:, -1].ravel()
        return state
    x_cv, wall_cv, cpu_cv = timed(theirs)
    difference = np.max(np.abs(x_ours - x_cv) / np.array(STATE_SCALES))
    print(f"flooded 200 s: vcc-switched {wall_ours:.3f} s wall / {cpu_ours:.3f} s cpu "
          f"({len(sim.events)} switches), CVODES (tolerances 1e-8) {wall_cv:.3f} s wall / "
          f"{cpu_cv:.3f} s cpu: speed ratio {wall_cv / wall_ours:.2f}x wall, "
          f"{cpu_cv / cpu_ours:.2f}x cpu; final states differ by {difference:.2g} (largest, "
          "relative to the state scales)")


if __name__ == "__main__":
    with threadpool_limits(limits=1, user_api="blas"):  # as acstudy.simulate runs a loop
        main()
