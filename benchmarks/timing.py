"""Shared by the benchmark scripts: timing of one call, the machine's load, and the closed-loop
real-time factor of one run."""

from __future__ import annotations

import os
import statistics
import time

#: the closed-loop real-time factor the controllers aim at (simulated s per wall s)
TARGET_RTF = 500.0


def timed(run):
    """(result, wall s, cpu s) of ``run()``."""
    wall, cpu = time.perf_counter(), time.process_time()
    result = run()
    return result, time.perf_counter() - wall, time.process_time() - cpu


def print_load() -> None:
    """The load average: wall times above the cpu times mean this process waited for a core."""
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs")


def closed_loop(ws, name: str, scenario: str, repeats: int = 3, width: int = 14,
                target: float = TARGET_RTF):
    """Simulate controller ``name`` on ``scenario`` ``repeats`` times as the runner does (its
    estimators, its design from the workspace's cache; the one-off builds not timed) and print
    per repeat the real-time factor on wall and cpu time (and the cpu time per sample, which
    the machine's load moves least) and per sample the run's wall time as
    ``simulate`` splits it: the controller's (estimators and the command's checks included),
    the plant simulator's and the remainder (the loop: measurements, checks, logging), with the
    load average; then the best and median RTF and whether the median meets ``target``.
    Returns the last outcome and the RTFs (wall)."""
    from acstudy.simulate import simulate
    spec = next(r for r in ws.study.runs if r.controller == name and r.scenario == scenario)
    setup = ws.setup(spec)
    point = ws.initial_point(scenario)
    estimators = ws.estimators(name, scenario, point)
    controller = ws.controller(name, scenario, point, estimators)
    ws.plant.simulator(setup.sample_time)
    rtfs = []
    for repeat in range(repeats):  # simulate resets the controller, estimators and plant
        outcome, wall, cpu = timed(lambda: simulate(ws.plant, controller, setup, point,
                                                     estimators))
        trace = outcome.trace
        simulated = trace.time[-1] - trace.time[0] if len(trace.time) > 1 else 0.0
        rtfs.append(simulated / wall)
        us = 1e6 / trace.controller_steps
        loop = wall - trace.controller_seconds - trace.plant_seconds
        print(f"{name:<{width}s} {outcome.status:<6s} {simulated:5.0f} s in {wall:6.2f} s (cpu "
              f"{cpu:6.2f} s, {us * cpu:5.1f} us per sample): RTF {simulated / wall:5.0f}x (cpu "
              f"{simulated / cpu:5.0f}x); per sample {us * wall:6.1f} us = controller "
              f"{us * trace.controller_seconds:6.1f} + "
              f"plant {us * trace.plant_seconds:6.1f} + loop {us * loop:5.1f} us; load "
              f"{os.getloadavg()[0]:.2f}")
    median = statistics.median(rtfs)
    print(f"{name:<{width}s} RTF best {max(rtfs):5.0f}x, median {median:5.0f}x of {repeats} "
          f"(wall): target >= {target:.0f}x {'met' if median >= target else 'NOT met'}")
    return outcome, rtfs
