"""Benchmark of "vcc-switched" (printed, not asserted). Run: python benchmarks/bench_vcc_switched.py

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
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from acstudy import OperatingPoint
from acstudy_vcc.cycle import STATE_SCALES
from acstudy_vcc.switched_modes import MODES
from acstudy_vcc.switched_plant import make_switched
from timing import print_load, timed

FLOODED = "flooded/subcooled"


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
    low_load = plant.trim({"Nc": 1500.0, "SH": 8.0}, {"m_ea": 0.08})
    alpha0 = float(low_load.inputs[1])

    def flooding(t):
        return np.array([1500.0, valve(t, alpha0)]), low_load.disturbances

    sim = plant.simulator(0.1)
    (total, switching, switches), wall, cpu = timed(lambda: run(sim, low_load, flooding, 4000))
    print(f"flooding 400 s: {total:.3f} s in advance() (wall {wall:.3f} s, cpu {cpu:.3f} s), "
          f"real-time factor {400.0 / total:.0f}x; {switches} switches, "
          f"{switching * 1e3:.1f} ms in their samples")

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
          f"{switching * 1e3:.1f} ms in their samples; charge drift {drift:.1e}")


def flooded_ode(plant):
    """xdot(x, [u; d]) of the flooded mode, from its residual r(x, v) = Z v - f."""
    model = plant.models[FLOODED]
    x, v, p = ca.MX.sym("x", 12), ca.MX.sym("v", 12), ca.MX.sym("p", 6)
    ds = ca.vertcat(p[2:], 1.0, 1.0)  # clutch engaged, sigma 1
    r = model.residual(x, v, ca.MX(0, 1), p[:2], ds)
    parts = ca.Function("parts", [x, v, p], [ca.jacobian(r, v), r])
    Z, r0 = parts(x, ca.DM.zeros(12), p)
    return x, p, ca.solve(Z, -r0)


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
    x, p, xdot = flooded_ode(plant)
    segments = [(0.0, 10.0), (10.0, 100.0), (100.0, 200.0)]
    integrators = [ca.integrator(f"cv{i}", "cvodes", {"x": x, "p": p, "ode": xdot}, 0.0,
                                 np.arange(1, int(round((b - a) / 0.1)) + 1) * 0.1,
                                 {"abstol": 1e-8, "reltol": 1e-8})
                   for i, (a, b) in enumerate(segments)]

    def theirs():
        state = flooded_state.copy()
        for (a, _), integrator in zip(segments, integrators):
            out = integrator(x0=state, p=np.r_[u0[0], valve_at(a), d])["xf"]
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
    main()
