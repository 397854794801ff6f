"""Timings of the seed paper's design route on the A/C plant (printed, not asserted).

Study: studies/paper-tp-route.toml. The 18-point Jacobian grid (trim + linearization) is built
first and timed apart; then, each from the cached step before it:

1. reduction ("reduced-grid": 18 balanced truncations and the reduction-error report data);
2. TP transformation ("tp-polytope": 3 x 3, CNO hull);
3. the hinf-lpv design of controller "hinf-tp" (9-vertex polytopic H-inf with the pole region,
   a posteriori checks on the vertices, interior points and the 28 full-order loops), and
   gamma and the worst full-order norm.

Target: the whole paper route (1 + 2 + 3) in at most 15 s. The load average is printed first:
wall times above the cpu times mean this process waited for a core.

Run: python benchmarks/bench_tp_route.py
"""

from __future__ import annotations

import tempfile
import tomllib
from pathlib import Path

from acstudy.workspace import Workspace
from timing import print_load, timed

STUDY = Path(__file__).resolve().parents[1] / "studies" / "paper-tp-route.toml"
CONTROLLER, SCENARIO = "hinf-tp", "global-tracking"


def main() -> None:
    print_load()
    data = tomllib.loads(STUDY.read_text())
    with tempfile.TemporaryDirectory() as tmp:
        ws = Workspace(data, STUDY, Path(tmp), shared_cache=False)  # models and design timed
        route = route_cpu = 0.0
        for label, run in (("Jacobian grid (18 trims + linearizations)", lambda: ws.model("grid")),
                           ("reduction to 2 states", lambda: ws.model("reduced")),
                           ("TP 3 x 3 (CNO)", lambda: ws.model("tp")),
                           ("hinf-lpv polytopic design + checks",
                            lambda: ws.controller(CONTROLLER, SCENARIO))):
            result, wall, cpu = timed(run)
            if label != "Jacobian grid (18 trims + linearizations)":
                route += wall
                route_cpu += cpu
            print(f"{label:45s} {wall:8.2f} s wall {cpu:8.2f} s cpu")
        summary = result.design_summary()
        print(f"gamma {summary['gamma']:.3f} (gamma_opt {summary['gamma_opt']:.3f}), worst "
              f"checked norm {summary['worst checked norm']:.3f}, worst full-order norm "
              f"{summary['worst full-order norm']:.3f}")
        print(f"paper route (reduction + TP + design) {route:.1f} s wall, {route_cpu:.1f} s cpu "
              f"(target <= 15 s)")


if __name__ == "__main__":
    main()
