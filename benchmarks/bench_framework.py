"""Framework overheads (printed, not asserted).

1. Wall time of `acstudy run studies/lti-demo.toml` (8 runs, in-process and -j 2).
2. Per-step cost of the closed-loop simulation loop: a 1-state LTI plant with the "hold"
   controller, minus the cost of the plant and controller calls measured on their own.

    python benchmarks/bench_framework.py
"""

import copy
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from acstudy_control.hold import Hold  # noqa: E402
from acstudy_lti.plant import LtiParams, LtiPlant  # noqa: E402
from conftest import FIRST_ORDER  # noqa: E402

from acstudy import ControllerContext  # noqa: E402
from acstudy.runner import run_study  # noqa: E402
from acstudy.simulate import RunSetup, initial_point, simulate  # noqa: E402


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
    simulate(plant, Hold(None, context), setup, point)
    total = (time.perf_counter() - start) / steps

    sim, controller = plant.simulator(0.1), Hold(None, context)
    sim.reset(point)
    controller.reset(point)
    u, d, y = point.inputs, point.disturbances, point.outputs
    start = time.perf_counter()
    for k in range(steps):
        controller.step(0.0, y, np.zeros(0))
        controller.applied(u)
        controller.internals()
        sim.advance(u, d)
        y = sim.outputs(u, d)
    components = (time.perf_counter() - start) / steps
    print(f"closed-loop step: {total * 1e6:.1f} us total, plant + controller calls "
          f"{components * 1e6:.1f} us, loop overhead {(total - components) * 1e6:.1f} us "
          f"per step ({steps} steps)")


if __name__ == "__main__":
    bench_loop()
    bench_demo()
