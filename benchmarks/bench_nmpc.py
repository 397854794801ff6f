"""Real-time cost of controller "nmpc" on the A/C plant (printed, not asserted).

Study: studies/paper-global-tracking.toml (vcc-mbm, scenario "global-tracking" at 0.1 s),
controller "nmpc" as the study declares it (real-time iteration) and the same with
``solver = "ipopt"`` (added here, on a shorter run: IPOPT is far slower). The scenario is cut
to its first ``DURATION`` s (the first pe ramp; ``python benchmarks/bench_nmpc.py 900`` runs
it whole). The model library is compiled on first use (about 5 minutes on 2 cores, once per
machine), outside the timed part.

Printed: the load average; per run the closed-loop real-time factor on wall and cpu time
(``timing.closed_loop``: per sample the controller's, plant's and loop's time); then per
controller the solve time per sample from its internal signals: median, 99th percentile and
largest, wall and cpu, against the targets (median < 20 ms, 99th percentile < 100 ms for the
0.1 s sample), the solver iterations and the failed solves.

Run: python benchmarks/bench_nmpc.py [DURATION]
"""

from __future__ import annotations

import copy
import os
import sys
import tempfile
import tomllib
from pathlib import Path

import numpy as np

import timing
from acstudy.workspace import Workspace
from timing import print_load

STUDY = Path(__file__).resolve().parents[1] / "studies" / "paper-global-tracking.toml"
SCENARIO = "global-tracking"
DURATION = 400.0
MEDIAN_TARGET, P99_TARGET = 0.020, 0.100


def study(duration: float) -> dict:
    """The study with its scenario cut to ``duration`` s, nmpc-ipopt added, the other
    controllers but the PID removed (their designs are not needed here)."""
    data = tomllib.loads(STUDY.read_text())
    data = copy.deepcopy(data)
    data["scenarios"][SCENARIO]["duration"] = duration
    nmpc = data["controllers"]["nmpc"]
    data["controllers"] = {"pid": data["controllers"]["pid"], "nmpc": nmpc,
                           "nmpc-ipopt": {"plugin": "nmpc",
                                          "params": {**nmpc.get("params", {}),
                                                     "solver": "ipopt"}}}
    data.pop("estimators", None)
    data["models"] = {}
    return data


def solve_times(name: str, trace) -> None:
    """Median, 99th percentile and largest solve time per sample (wall and cpu)."""
    for kind in ("time", "cpu"):
        t = trace.column("internal", f"solve_{kind}")
        median, p99 = np.median(t), np.percentile(t, 99)
        met = median < MEDIAN_TARGET and p99 < P99_TARGET
        print(f"{name:<11s} solve {kind:<4s} per sample: median {1e3 * median:6.2f} ms, 99th "
              f"percentile {1e3 * p99:6.2f} ms, largest {1e3 * t.max():7.2f} ms: targets "
              f"< {1e3 * MEDIAN_TARGET:.0f} / < {1e3 * P99_TARGET:.0f} ms "
              f"{'met' if met else 'NOT met'}")
    iterations = trace.column("internal", "iterations")
    print(f"{name:<11s} iterations median {np.median(iterations):.0f}, largest "
          f"{iterations.max():.0f}; failed solves {trace.column('internal', 'failures')[-1]:.0f}"
          f" of {len(iterations)}")


def main() -> None:
    duration = float(sys.argv[1]) if len(sys.argv) > 1 else DURATION
    print_load()
    with tempfile.TemporaryDirectory() as out_dir:
        ws = Workspace(study(duration), STUDY, Path(out_dir))
        print(f"closed loop, scenario {SCENARIO!r}, first {duration:.0f} s")
        for name, repeats in (("nmpc", 2), ("pid", 1)):
            outcome, _ = timing.closed_loop(ws, name, SCENARIO, repeats, width=11)
            if name == "nmpc":
                solve_times(name, outcome.trace)
        ws_short = Workspace(study(min(duration, 20.0)), STUDY, Path(out_dir) / "ipopt")
        outcome, _ = timing.closed_loop(ws_short, "nmpc-ipopt", SCENARIO, 1, width=11)
        solve_times("nmpc-ipopt", outcome.trace)
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
