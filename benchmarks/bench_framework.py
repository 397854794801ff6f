"""Framework overheads (printed, not asserted).

1. Wall time of `acstudy run studies/lti-demo.toml` (8 runs, in-process and -j 2).
2. Per-step cost of the closed-loop simulation loop: a 1-state LTI plant with the "hold"
   controller, minus the time ``simulate`` measures in the controller and the plant.
3. The everyday commands, each a fresh process: `acstudy plugins`, `acstudy validate` of the
   paper study, and a rerun of studies/paper-global-tracking.toml with every run complete
   (wall and CPU time; the cold run that completes the runs is timed too, 1-2 min); then what a
   fresh process (the main one, each worker) pays before its first design or run, by phase:
   the workers' warm-up (every plugin imported), the study's Workspace (the rest of the
   imports, the code fingerprints), the vcc plant (its anchor equilibrium) and its simulator
   (the compiled library, found by its source's hash), best of 3.
4. Closed-loop real-time factor on the A/C plant (vcc-mbm, 0.1 s samples; target >= 2000x, i.e.
   at most 50 us of wall time per sample for plant, loop, controller and estimator), wall and
   cpu, --repeats times per controller (default 3; best and median, the target judged on the
   median), with per sample the controller's, the plant's and the loop's time (as ``simulate``
   measures them, in the same run) and the load average: "hold" (the inputs held: plant and
   loop alone), "pid", "hinf-lpv" and "smc" (with its ekf) on the scenario "global-tracking"
   of studies/paper-global-tracking.toml, "switched-lpv-2" on "full-envelope" of
   studies/paper-full-envelope.toml; then per controller the cpu time of each part of a sample
   called alone at the initial point (best of 5 x 2000 calls: the figures the machine's load
   moves least): the plant's advance and outputs, each estimator's update, the controller's
   step, applied and internals. The designs are cached under --cache (default
   /tmp/acstudy-bench-cache): the first run designs switched-lpv-2 (about 5-9 min), later runs
   of the same code reuse it.

    python benchmarks/bench_framework.py [--paper-results DIR] [--no-paper]
                                         [--closed-loop-only | --commands-only] [--cache DIR]
                                         [--repeats N]

--paper-results reuses (or fills) DIR as the results root of the paper study; --commands-only
times item 3 alone.
"""

import argparse
import copy
import resource
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from acstudy_control.hold import Hold  # noqa: E402
from acstudy_lti.plant import LtiParams, LtiPlant  # noqa: E402
from conftest import FIRST_ORDER  # noqa: E402

from acstudy import ControllerContext  # noqa: E402
from acstudy.runner import run_study  # noqa: E402
from acstudy.workspace import Workspace  # noqa: E402
from acstudy.simulate import RunSetup, initial_point, simulate  # noqa: E402
from timing import closed_loop, print_load  # noqa: E402

import numpy as np  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

#: the closed loop's real-time factor aimed at (simulated s per wall s, median of the repeats)
CLOSED_LOOP_RTF = 2000.0
#: (study, scenario, controllers) of the closed-loop real-time factors
CLOSED_LOOPS = (("paper-global-tracking", "global-tracking", ("hold", "pid", "hinf-lpv", "smc")),
                ("paper-full-envelope", "full-envelope", ("switched-lpv-2",)))


def bench_demo() -> None:
    for jobs in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            run_study(ROOT / "studies" / "lti-demo.toml", Path(tmp), jobs=jobs)
            print(f"lti-demo, -j {jobs}: {time.perf_counter() - start:.2f} s "
                  "(8 runs x 1201 steps, recording + report included)")


def bench_loop(steps: int = 100_000) -> None:
    plant = LtiPlant(LtiParams(**copy.deepcopy(FIRST_ORDER["params"])))
    context = ControllerContext(plant=plant, signals=plant.signals, tracked=(), models={},
                                sample_time=0.1)
    setup = RunSetup(duration=steps * 0.1, sample_time=0.1, references={}, initial={"u": 0.5})
    point = initial_point(plant, setup)
    start = time.perf_counter()
    trace = simulate(plant, Hold(None, context), setup, point).trace
    total = (time.perf_counter() - start) / steps
    controller, simulator = trace.controller_seconds / steps, trace.plant_seconds / steps
    print(f"closed-loop step: {total * 1e6:.1f} us total = controller {controller * 1e6:.1f} "
          f"+ plant {simulator * 1e6:.1f} + loop overhead "
          f"{(total - controller - simulator) * 1e6:.1f} us per step ({steps} steps)")


def _timed(*args: str) -> tuple[float, float]:
    """Wall and CPU time (s) of ``acstudy ARGS`` in a fresh process; raises if it fails."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "acstudy.cli", *args], check=True, cwd=ROOT,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _best(label: str, *args: str, repeat: int = 3) -> None:
    wall, cpu = min(_timed(*args) for _ in range(repeat))
    print(f"{label}: {wall:.2f} s wall, {cpu:.2f} s CPU (best of {repeat})")


STARTUP = """
import sys, time, tomllib
from pathlib import Path
begun = time.perf_counter()
from acstudy.plugins import default_registry
default_registry().load_all()
from acstudy.workspace import Workspace
phases = {"warm-up": time.perf_counter() - begun}
path = Path(sys.argv[1])
start = time.perf_counter()
ws = Workspace(tomllib.loads(path.read_text()), path, Path(sys.argv[2]))
phases["workspace"], start = time.perf_counter() - start, time.perf_counter()
plant = ws.plant
phases["plant"], start = time.perf_counter() - start, time.perf_counter()
plant.simulator(0.1)
phases["simulator"] = time.perf_counter() - start
print(" ".join(f"{k}={v:.3f}" for k, v in phases.items()))
"""


def bench_startup(study: str) -> None:
    """A fresh process's set-up before its first task, by phase (module docstring, item 3)."""
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(3):
            out = subprocess.run([sys.executable, "-c", STARTUP, str(ROOT / study), tmp],
                                 check=True, capture_output=True, text=True).stdout.split()
            runs.append({k: float(v) for k, v in (item.split("=") for item in out)})
    best = {k: min(r[k] for r in runs) for k in runs[0]}
    print("a fresh process before its first task (best of 3): " + ", ".join(
        f"{k} {v:.2f} s" for k, v in best.items()) + f"; {sum(best.values()):.2f} s in all")


def bench_commands(paper_results: Path | None, paper: bool) -> None:
    study = "studies/paper-global-tracking.toml"
    _best("acstudy plugins", "plugins")
    _best("acstudy validate paper-global-tracking", "validate", study)
    bench_startup(study)
    if not paper:
        return
    with tempfile.TemporaryDirectory() as tmp:
        out = paper_results or Path(tmp)
        wall, cpu = _timed("run", study, "-o", str(out))
        print(f"paper-global-tracking first run (runs done as needed): {wall:.1f} s wall, "
              f"{cpu:.1f} s CPU")
        _best("paper-global-tracking rerun, every run complete", "run", study, "-o", str(out))


def _cpu_per_call(call, calls: int = 2000, repeats: int = 5) -> float:
    """Best cpu time (s) per ``call()`` over ``repeats`` rounds of ``calls``."""
    best = float("inf")
    for _ in range(repeats):
        start = time.process_time()
        for _ in range(calls):
            call()
        best = min(best, (time.process_time() - start) / calls)
    return best


@threadpool_limits.wrap(limits=1, user_api="blas")  # as in simulate
def sample_parts(ws: Workspace, name: str, scenario: str) -> None:
    """Print the cpu time of each part of a sample of controller ``name`` at the initial point
    (module docstring, item 4)."""
    spec = next(r for r in ws.study.runs if r.controller == name and r.scenario == scenario)
    setup, point = ws.setup(spec), ws.initial_point(scenario)
    estimators = ws.estimators(name, scenario, point)
    controller = ws.controller(name, scenario, point, estimators)
    simulator = ws.plant.simulator(setup.sample_time)
    simulator.reset(point)
    controller.reset(point)
    for estimator in estimators.values():
        estimator.reset(point)
    u, d = np.array(point.inputs, dtype=float), np.array(point.disturbances, dtype=float)
    measured = ws.measurements(scenario)(point.outputs, np.zeros(len(ws.measurements(
        scenario).sensed)))
    references = np.array([point.outputs[ws.plant.signals.index("outputs", r)]
                           for r in setup.references])
    extra = {"estimates": {e: est.update(0.0, measured.copy(), u.copy())
                           for e, est in estimators.items()}} if estimators else {}
    if getattr(controller, "preview", 0):
        extra["preview"] = references[None, :]
    parts = {"plant advance + outputs": lambda: (simulator.advance(u, d),
                                                 simulator.outputs(u, d)),
             **{f"estimator {e} update": (lambda est=est: est.update(0.0, measured.copy(),
                                                                     u.copy()))
                for e, est in estimators.items()},
             "controller step + applied + internals": lambda: (
                 controller.step(0.0, measured, references, **extra),
                 controller.applied(u.copy()), controller.internals())}
    print(f"{name}: cpu per sample, each part alone: " + ", ".join(
        f"{part} {_cpu_per_call(call) * 1e6:.1f} us" for part, call in parts.items()))


def bench_closed_loops(cache: Path, repeats: int) -> None:
    print(f"closed loop on vcc-mbm (target RTF >= {CLOSED_LOOP_RTF:.0f}x; designs cached under "
          f"{cache})")
    for study, scenario, names in CLOSED_LOOPS:
        path = ROOT / "studies" / f"{study}.toml"
        data = tomllib.loads(path.read_text())
        data["controllers"]["hold"] = {"plugin": "hold"}
        ws = Workspace(data, path, cache / study)
        print(f"{study}, scenario {scenario!r}")
        for name in names:
            closed_loop(ws, name, scenario, repeats, target=CLOSED_LOOP_RTF)
        for name in names:
            sample_parts(ws, name, scenario)


if __name__ == "__main__":
    options = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    options.add_argument("--paper-results", type=Path)
    options.add_argument("--no-paper", action="store_true")
    options.add_argument("--closed-loop-only", action="store_true")
    options.add_argument("--commands-only", action="store_true")
    options.add_argument("--cache", type=Path, default=Path("/tmp/acstudy-bench-cache"))
    options.add_argument("--repeats", type=int, default=3)
    args = options.parse_args()
    print_load()
    if not args.closed_loop_only:
        bench_commands(args.paper_results, not args.no_paper)
    if not (args.closed_loop_only or args.commands_only):
        bench_loop()
        bench_demo()
    if not args.commands_only:
        bench_closed_loops(args.cache, args.repeats)
    print_load()
