"""Closed-loop real-time factor of controller "smc" with its estimator on the A/C plant
(printed, not asserted).

Study: studies/paper-global-tracking.toml (vcc-mbm, scenario "global-tracking", 900 s at
0.1 s), controller "smc" (boundary layer, estimator "ekf" on the box grid) as the study
declares it, the same controller with a "ukf" of the same tuning in place of the ekf (added
here), the PID baseline and "hold" (the inputs held: the plant simulation and the loop alone,
the ceiling of any controller's RTF). The workspace writes its caches to a temporary
directory.

smc, pid and hold run 3 times each, smc-ukf once (``timing.closed_loop``): per run simulated
s / wall s and / cpu s (the RTF) and per sample the controller's time as ``simulate`` measures
it (the estimator update included), the plant's (measured in the same run) and the loop's, with
the load average; then the best and median RTF. For smc and smc-ukf the law alone (``step`` and
``applied`` replayed on the run's estimates) and one estimator update follow, in cpu us. The smc
law and the ekf update are compiled (acstudy.codegen) when the controller and estimator are
built, outside the timed part, as the plant's simulator is; the last line is smc + ekf's median
RTF against the 500x target, met or not.

The load average is printed first: other processes share the cores, and wall times above the
cpu times mean this process waited for one.

Run: python benchmarks/bench_smc.py
"""

from __future__ import annotations

import copy
import os
import statistics
import tempfile
import tomllib
from pathlib import Path

import numpy as np

import timing
from acstudy.workspace import Workspace
from timing import TARGET_RTF, print_load, timed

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


def closed_loop(ws: Workspace, name: str, repeats: int) -> float:
    """Runs controller ``name`` in closed loop ``repeats`` times and prints its figures
    (:func:`timing.closed_loop`), then its law alone and its estimator update replayed on the
    last run; returns the median RTF (wall)."""
    outcome, rtfs = timing.closed_loop(ws, name, SCENARIO, repeats, width=11)
    trace = outcome.trace
    point = ws.initial_point(SCENARIO)
    rtf = statistics.median(rtfs)
    estimators = ws.estimators(name, SCENARIO, point)
    if not estimators:
        return rtf
    controller = ws.controller(name, SCENARIO, point, estimators)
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
        rtf = {name: closed_loop(ws, name, repeats)
               for name, repeats in (("smc", 3), ("smc-ukf", 1), ("pid", 3), ("hold", 3))}
    print(f"load average at the end {os.getloadavg()[0]:.2f}")
    print(f"smc + ekf (the studies' declaration): real-time factor {rtf['smc']:.0f}x wall "
          f"(median of 3): target >= {TARGET_RTF:.0f}x "
          f"{'met' if rtf['smc'] >= TARGET_RTF else 'NOT met'} (the plant + loop alone: "
          f"{rtf['hold']:.0f}x)")


if __name__ == "__main__":
    main()
