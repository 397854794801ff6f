"""Timings of the switched LPV synthesis and of the switched-lpv closed loop (printed, not
asserted).

1. Synthesis time per subset count: :func:`acstudy.synthesis.hinf_switched` on a 2-state
   oscillator whose frequency varies over p in [-1, 1] (the family of
   tests/test_synthesis_switched.py), S = 1..4 equal-width subsets overlapping by 0.2, 2 grid
   points each, X_i affine in p, rate bound 0.5; then, with ``--study``, the study's switched-lpv
   designs (A/C plant), timed without the design cache.
2. Real-time factor (simulated s / wall s, target >= 500x) of every switched-lpv controller and
   the PID of studies/paper-full-envelope.toml on its scenario, the designs taken from (or
   written to) the design cache under DIR (default: a temporary directory, so they are designed
   first: minutes on the A/C plant).

Run: python benchmarks/bench_switched.py [--study] [DIR]
"""

from __future__ import annotations

import sys
import tempfile
import tomllib
from pathlib import Path

import control
import numpy as np

from acstudy.workspace import Workspace
from acstudy.synthesis import SwitchingSurface, affine_basis, hinf_switched
from timing import closed_loop, print_load, timed

STUDY = Path(__file__).resolve().parents[1] / "studies" / "paper-full-envelope.toml"
SCENARIO = "full-envelope"


def oscillator(p: float) -> control.StateSpace:
    w = 1 + 0.9 * p
    D = np.zeros((4, 5))
    D[1:3, 3:5] = np.eye(2)
    D[3, 2] = 1.0
    return control.ss([[0.0, w], [-w, -0.3]], np.hstack([np.eye(2), np.zeros((2, 1)), np.eye(2)]),
                      [[1.0, 0.0], [0.0, 0.0], [0.0, 0.0], [1.0, 0.0]], D)


def bench_subset_counts() -> None:
    for S in (1, 2, 3, 4):
        edges = np.linspace(-1, 1, S + 1)
        bounds = [(max(-1.0, a - 0.1), min(1.0, b + 0.1)) for a, b in zip(edges, edges[1:])]
        subsets = [[((p,), oscillator(p)) for p in (lo, hi)] for lo, hi in bounds]
        surfaces = []
        for i in range(S - 1):
            up, down = bounds[i][1], bounds[i + 1][0]
            surfaces += [SwitchingSurface(i, i + 1, np.array([up]), np.array([up])),
                         SwitchingSurface(i + 1, i, np.array([down]), np.array([down]))]
        result, wall, cpu = timed(lambda: hinf_switched(subsets, 1, 2, affine_basis(1), [0.5],
                                                        surfaces))
        print(f"oscillator, {S} subset(s), {2 * S:2d} grid points: {wall:6.2f} s (cpu "
              f"{cpu:6.2f} s), gamma {result.gamma:.5g}")


def switched_names(ws: Workspace) -> list[str]:
    return [name for name, decl in ws.study.decl.controllers.items()
            if decl.plugin == "switched-lpv"]


def bench_study_designs(ws: Workspace) -> None:
    from acstudy_control.switched_lpv import SwitchedLpvDesign
    for name in switched_names(ws):
        params = ws.study.params[f"controllers.{name}"]
        design = SwitchedLpvDesign(params, ws.controller_context(name, SCENARIO))
        out, wall, cpu = timed(design.design)
        print(f"{name}: {len(out['sizes'])} subsets, {int(np.sum(out['sizes']))} design points:"
              f" {wall:7.1f} s (cpu {cpu:7.1f} s), gamma {float(out['gamma']):.5g}")


def main() -> None:
    print_load()
    bench_subset_counts()
    args = [a for a in sys.argv[1:] if a != "--study"]
    data = tomllib.loads(STUDY.read_text())
    with tempfile.TemporaryDirectory() as tmp:
        ws = Workspace(data, STUDY, Path(args[0]) if args else Path(tmp))
        if "--study" in sys.argv:
            bench_study_designs(ws)
        print(f"\nscenario {SCENARIO!r} (target RTF >= 500x)")
        for name in switched_names(ws) + ["pid"]:
            closed_loop(ws, name, SCENARIO)
    print_load()


if __name__ == "__main__":
    main()
