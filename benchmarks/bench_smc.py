"""Closed-loop real-time factor of controller "smc" with its estimator on the A/C plant
(printed, not asserted).

Study: studies/paper-global-tracking.toml (vcc-mbm, scenario "global-tracking", 900 s at
0.1 s), controller "smc" (boundary layer, estimator "ekf" on the box grid) as the study
declares it, the same controller with a "ukf" of the same tuning in place of the ekf (added
here), the PID baseline and "hold" (the inputs held: the plant simulation and the loop alone,
the ceiling of any controller's RTF). The workspace writes its caches to a temporary
directory.

Per run: simulated s / wall s and / cpu s (the RTF), and per step the controller's time as
``simulate`` measures it (the estimator update included); then the law alone (``step`` and
``applied`` replayed on the run's estimates) and one estimator update, in cpu us. The smc law
and the ekf update are compiled (acstudy.codegen) when the controller and estimator are built,
outside the timed part, as the plant's simulator is; the last line is smc + ekf's RTF.

The load average is printed first: other processes share the cores, and wall times above the
cpu times mean this process waited for one.

Run: python benchmarks/bench_smc.py
"""

from __future__ import annotations

import copy
import os
import tempfile
import tomllib
from pathlib import Path

import numpy as np

from acstudy.runner import Workspace
from acstudy.simulate import initial_point, simulate
from timing import print_load, timed

STUDY = Path(__file__).resolve().parents[1] / "studies" / "paper-global-tracking.toml"
SCENARIO = "global-tracking"


def with_variants(data: dict) -> dict:
    """The study plus "smc-ukf" (smc with a ukf of the ekf's tuning) and "hold"."""
    data = copy.deepcopy(data)
    smc = data["controllers"]["smc"]
    ekf = data["estimators"][smc["params"]["estimator"]]
    data["estimators"]["ukf-bench"] = {"plugin": "ukf", "params": dict(ekf["params"])}
    data["controllers"]["smc-ukf"] = {
        "plugin": "smc", "params": {**smc["params"], "estimator": "ukf-bench"}}
    data["controllers"]["hold"] = {"plugin": "hold"}
    return data


def closed_loop(ws: Workspace, name: str) -> tuple[float, float]:
    """Runs controller ``name`` in closed loop and prints its figures; (RTF wall, RTF cpu)."""
    spec = next(r for r in ws.study.runs if r.controller == name and r.scenario == SCENARIO)
    setup = ws.setup(spec)
    point = initial_point(ws.plant, setup)
    estimators = ws.estimators(name, SCENARIO, point)
    controller = ws.controller(name, SCENARIO, point, estimators)
    ws.plant.simulator(setup.sample_time)  # the one-off compiled-simulator build, not timed
    outcome, wall, cpu = timed(lambda: simulate(ws.plant, controller, setup, point,
                                                 estimators))
    trace = outcome.trace
    print(f"{name:<11s} {outcome.status:<4s} {setup.duration:4.0f} s in {wall:6.2f} s (cpu "
          f"{cpu:6.2f} s): RTF {setup.duration / wall:5.0f}x (on cpu time "
          f"{setup.duration / cpu:5.0f}x); controller + estimator per step "
          f"{1e6 * trace.controller_seconds / trace.controller_steps:7.1f} us wall")
    rtf = (setup.duration / wall, setup.duration / cpu)
    if not estimators:
        return rtf
    (estimator_name, estimator), = estimators.items()
    measured = np.column_stack([trace.column("measurement", n) for n in ws.measured(SCENARIO)])
    inputs = np.column_stack([trace.column("input", n)
                              for n in ws.plant.signals.names("inputs")])
    references = np.column_stack([trace.column("reference", n) for n in trace.tracked])
    estimator.reset(point)
    estimates, previous = [], point.inputs
    _, _, cpu_estimator = timed(lambda: [estimates.append(estimator.update(
        0.1 * k, measured[k], inputs[k - 1] if k else previous)) for k in range(len(measured))])
    controller.reset(point)

    def law():
        for k in range(len(measured) - 1):
            controller.step(0.1 * k, measured[k], references[k], estimates={
                estimator_name: estimates[k]}, preview=references[k + 1][None])
            controller.applied(inputs[k])
    _, _, cpu_law = timed(law)
    print(f"{'':<11s} law alone {1e6 * cpu_law / len(measured):6.1f} us cpu per step, "
          f"{estimator_name} update {1e6 * cpu_estimator / len(measured):7.1f} us cpu")
    return rtf


def main() -> None:
    print_load()
    data = with_variants(tomllib.loads(STUDY.read_text()))
    with tempfile.TemporaryDirectory() as out_dir:
        ws = Workspace(data, STUDY, Path(out_dir))
        print(f"closed loop, scenario {SCENARIO!r}")
        rtf = {name: closed_loop(ws, name) for name in ("smc", "smc-ukf", "pid", "hold")}
    print(f"load average at the end {os.getloadavg()[0]:.2f}")
    wall, cpu = rtf["smc"]
    print(f"smc + ekf (the studies' declaration): real-time factor {wall:.0f}x wall, {cpu:.0f}x "
          f"cpu (target 500x; the plant + loop alone: {rtf['hold'][0]:.0f}x wall)")


if __name__ == "__main__":
    main()
