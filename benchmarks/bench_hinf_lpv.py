"""Timings of the hinf-lpv controller on the real A/C plant (printed, not asserted).

Study: studies/paper-global-tracking.toml (vcc-mbm plant; gridded LPV H-inf on 9 design points).
The workspace writes its caches to a temporary directory, so nothing is reused from earlier runs.

1. Design time of controller "hinf-lpv" (target <= 10 s): the design model (trim + linearization)
   is built first and not timed; one design through ``Workspace.controller`` (the study's own
   path, first-call overheads included) gives the controller for part 2; then the design function
   (``HinfLpvDesign.design``: generalized plants, LMI synthesis, a posteriori checks, no cache) is
   timed REPEATS times, with gamma, gamma_opt and the back-off used (gamma / gamma_opt).
2. Real-time factor (simulated s / wall s) of the scenario "global-tracking" (900 s at 0.1 s,
   with the study's references and measurement noise, set up as ``execute_run`` does) with
   "hinf-lpv" (target >= 500x) and with "pid". Not timed: the designs and the plant's one-off
   build of its compiled simulator (once per plant and sample time). Per step: the controller's
   mean time as ``simulate`` measures it (step, applied, internals) and the plant's (advance +
   outputs, measured in the same run); the remainder of the wall time is the loop itself
   (noise, saturation, checks, logging).
3. One design of "hinf-lpv-rate" (affine, rate-bounded Lyapunov matrix; no target) and its
   closed loop, as in 2.

The load average is printed first: other processes share the machine's cores, and wall times
above the cpu times mean this process waited for a core.

Run: python benchmarks/bench_hinf_lpv.py
"""

from __future__ import annotations

import os
import statistics
import tempfile
import tomllib
from pathlib import Path

from acstudy.workspace import Workspace
from timing import closed_loop, print_load, timed

STUDY = Path(__file__).resolve().parents[1] / "studies" / "paper-global-tracking.toml"
CONTROLLER, BASELINE, SCENARIO, MODEL = "hinf-lpv", "pid", "global-tracking", "design"
RATE_BOUNDED = "hinf-lpv-rate"  # the same design with an affine, rate-bounded Lyapunov matrix
REPEATS = 3


def design_of(ws: Workspace):
    """The uncached design step of the study's hinf-lpv controller."""
    from acstudy_control.hinf_lpv import HinfLpvDesign
    return HinfLpvDesign(ws.study.params[f"controllers.{CONTROLLER}"],
                         ws.controller_context(CONTROLLER, SCENARIO)).design


def bench_design(ws: Workspace) -> None:
    """Print the design timings (the first through the workspace, which caches it)."""
    _, wall, _ = timed(lambda: ws.model(MODEL))
    print(f"design model {MODEL!r} built in {wall:.2f} s (not timed below)")
    _, wall, cpu = timed(lambda: ws.controller(CONTROLLER, SCENARIO))
    print(f"first design via Workspace.controller    {wall:6.2f} s (cpu {cpu:6.2f} s)")
    walls = []
    for k in range(REPEATS):
        design, wall, cpu = timed(design_of(ws))
        walls.append(wall)
        gamma, gamma_opt = float(design["gamma"]), float(design["gamma_opt"])
        print(f"design {k + 1}/{REPEATS} (HinfLpvDesign.design)       {wall:6.2f} s "
              f"(cpu {cpu:6.2f} s)  gamma {gamma:.5g}, gamma_opt {gamma_opt:.5g}, "
              f"back-off {gamma / gamma_opt:.3g}")
    print(f"median design time {statistics.median(walls):.2f} s (target <= 10 s)")


def build_simulator(ws: Workspace) -> None:
    """Build (and let the plant cache) its simulator at the scenario's sample time."""
    sample_time = ws.study.decl.scenarios[SCENARIO].sample_time
    _, wall, _ = timed(lambda: ws.plant.simulator(sample_time))
    print(f"plant simulator built in {wall:.2f} s (once per plant and sample time; not timed)")


def main() -> None:
    print_load()
    data = tomllib.loads(STUDY.read_text())
    with tempfile.TemporaryDirectory() as out_dir:
        ws = Workspace(data, STUDY, Path(out_dir), shared_cache=False)  # designs timed
        bench_design(ws)
        print(f"\nscenario {SCENARIO!r} (target RTF >= 500x for {CONTROLLER})")
        build_simulator(ws)
        closed_loop(ws, CONTROLLER, SCENARIO)  # its design from the workspace's cache
        closed_loop(ws, BASELINE, SCENARIO)
        rate, wall, cpu = timed(lambda: ws.controller(RATE_BOUNDED, SCENARIO))
        print(f"\n{RATE_BOUNDED} design (once)   {wall:6.2f} s (cpu {cpu:6.2f} s)  gamma "
              f"{rate.gamma:.5g}")
        closed_loop(ws, RATE_BOUNDED, SCENARIO)
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
