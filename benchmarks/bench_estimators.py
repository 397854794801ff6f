"""Cost and accuracy of the estimators "kalman" and "ukf" on the real A/C plant, and the
closed-loop real-time factor of hinf-lpv scheduled through "kalman" (printed, not asserted).

Study: studies/paper-kalman.toml (vcc-mbm; the design model's 9 trim points; scenario
"global-tracking", 900 s at 0.1 s). The workspace writes its caches to a temporary directory.

1. Closed loop (simulated s / wall s) of "hinf-lpv-kalman" (estimator kf updated each sample)
   and "hinf-lpv-lowpass" (the 1 s low-pass schedule), as ``execute_run`` sets them up; per
   step the controller's time as ``simulate`` measures it (estimator update included).
2. The kalman run's measurements and applied inputs replayed through fresh estimators: the
   study's "kalman" and a "ukf" with the same tuning on the same design model (its local-model
   network on the 9 trim points; 2 n + 1 sigma points): wall and cpu time per ``update``, the
   cpu time against the plant simulator's per sample (what one sigma point would cost if the UKF
   propagated the plant itself); the estimates' RMS error on pe and SH against the true outputs after 20 s,
   beside the raw measurement and the 1 s low-pass filter of it.

The load average is printed first: other processes share the cores, and wall times above the
cpu times mean this process waited for one.

Run: python benchmarks/bench_estimators.py
"""

from __future__ import annotations

import os
import tempfile
import tomllib
from pathlib import Path

import numpy as np

from acstudy import EstimatorContext
from acstudy.workspace import Workspace
from acstudy.simulate import initial_point, simulate
from acstudy_control.estimators import UkfParams
from acstudy_control.ukf import make_ukf
from timing import print_load, timed

STUDY = Path(__file__).resolve().parents[1] / "studies" / "paper-kalman.toml"
SCENARIO, ESTIMATOR = "global-tracking", "kf"
CONTROLLERS = ("hinf-lpv-kalman", "hinf-lpv-lowpass")
SCHEDULING = ("pe", "SH")


def closed_loop(ws: Workspace, name: str):
    spec = next(r for r in ws.study.runs if r.controller == name and r.scenario == SCENARIO)
    setup = ws.setup(spec)
    point = initial_point(ws.plant, setup)
    estimators = ws.estimators(name, SCENARIO, point)
    controller = ws.controller(name, SCENARIO, point, estimators)
    ws.plant.simulator(setup.sample_time)  # the one-off compiled-simulator build, not timed
    outcome, wall, cpu = timed(lambda: simulate(ws.plant, controller, setup, point,
                                                 estimators))
    trace = outcome.trace
    print(f"{name:<17s} {outcome.status:<4s} {setup.duration:4.0f} s in {wall:6.2f} s (cpu "
          f"{cpu:6.2f} s): RTF {setup.duration / wall:5.0f}x (on cpu time "
          f"{setup.duration / cpu:5.0f}x); controller + estimators per step "
          f"{1e6 * trace.controller_seconds / trace.controller_steps:7.1f} us")
    return trace, point, setup


def replay(estimator, measured: np.ndarray, inputs: np.ndarray, u0: np.ndarray):
    """Estimates of SCHEDULING over the run and the wall / cpu time per update."""
    names = [s.name for s in estimator.estimates]
    index = [names.index(name) for name in SCHEDULING]
    out = np.zeros((len(measured), len(index)))
    previous = u0

    def run():
        nonlocal previous
        for k in range(len(measured)):
            out[k] = estimator.update(0.1 * k, measured[k], previous)[index]
            previous = inputs[k]
    _, wall, cpu = timed(run)
    return out, wall / len(measured), cpu / len(measured)


def plant_step_seconds(ws: Workspace, trace, point) -> tuple[float, float]:
    """Wall and cpu s per sample of the plant simulator replaying the run's inputs."""
    signals = ws.plant.signals
    u = np.column_stack([trace.column("input", n) for n in signals.names("inputs")])
    d = np.column_stack([trace.column("disturbance", n) for n in signals.names("disturbances")])
    simulator = ws.plant.simulator(trace.sample_time)
    simulator.reset(point)

    def run():
        for k in range(len(trace.time) - 1):
            simulator.advance(u[k], d[k])
            simulator.outputs(u[k], d[k])
    _, wall, cpu = timed(run)
    return wall / (len(trace.time) - 1), cpu / (len(trace.time) - 1)


def rms_errors(estimate: np.ndarray, true: np.ndarray, settled: np.ndarray) -> str:
    error = estimate[settled] - true[settled]
    rms = np.sqrt(np.mean(error ** 2, axis=0))
    return ", ".join(f"{name} {value:8.3g}" for name, value in zip(SCHEDULING, rms))


def main() -> None:
    print_load()
    data = tomllib.loads(STUDY.read_text())
    with tempfile.TemporaryDirectory() as out_dir:
        ws = Workspace(data, STUDY, Path(out_dir))
        print(f"\nclosed loop, scenario {SCENARIO!r}")
        traces = {name: closed_loop(ws, name) for name in CONTROLLERS}
        trace, point, setup = traces[CONTROLLERS[0]]
        measured_names = ws.measured(SCENARIO)
        measured = np.column_stack([trace.column("measurement", n) for n in measured_names])
        inputs = np.column_stack([trace.column("input", n)
                                  for n in ws.plant.signals.names("inputs")])
        true = np.column_stack([trace.column("output", n) for n in SCHEDULING])
        settled = trace.time > 20.0
        kalman = ws.estimator(ESTIMATOR, SCENARIO, point)
        context = kalman_context(ws, point, setup)
        ukf_params = UkfParams(**ws.study.params[f"estimators.{ESTIMATOR}"].model_dump())
        ukf = make_ukf(ukf_params, context)
        plant_wall, plant_cpu = plant_step_seconds(ws, trace, point)
        print(f"\nestimators on the {CONTROLLERS[0]} run (plant simulator per sample "
              f"{1e6 * plant_wall:.1f} us wall, {1e6 * plant_cpu:.1f} us cpu); RMS error "
              f"after 20 s")
        raw = np.column_stack([trace.column("measurement", n) for n in SCHEDULING])
        alpha = np.exp(-setup.sample_time / 1.0)
        lowpass = np.zeros_like(raw)
        state = true[0]
        for k, value in enumerate(raw):
            state = alpha * state + (1 - alpha) * value
            lowpass[k] = state
        print(f"{'measurement':<28s} {rms_errors(raw, true, settled)}")
        print(f"{'low-pass 1 s':<28s} {rms_errors(lowpass, true, settled)}")
        for name, estimator in (("kalman", kalman), ("ukf", ukf)):
            dim = estimator.model.F.shape[0]
            estimate, wall, cpu = replay(estimator, measured, inputs, point.inputs)
            sigma = f", {2 * dim + 1} sigma points" if name == "ukf" else ""
            print(f"{name + f' ({dim} states{sigma})':<28s} {rms_errors(estimate, true, settled)}"
                  f"   per update {1e6 * wall:7.1f} us wall, {1e6 * cpu:7.1f} us cpu "
                  f"(cpu: {cpu / plant_cpu:5.2f} plant samples)")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


def kalman_context(ws: Workspace, point, setup):
    """The EstimatorContext the runner gives estimator ESTIMATOR (for a ukf beside it)."""
    refs = ws.study.model_refs.get(f"estimators.{ESTIMATOR}", [])
    measured = ws.measured(SCENARIO)
    return EstimatorContext(plant=ws.plant, signals=ws.plant.signals, measured=measured,
                            noise_std={n: setup.noise_std.get(n, 0.0) for n in measured},
                            models={r: ws.model(r) for r in refs}, point=point,
                            sample_time=setup.sample_time)


if __name__ == "__main__":
    main()
