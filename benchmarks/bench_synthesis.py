"""Where the LPV H-inf syntheses of studies/paper-global-tracking.toml spend their time (printed,
not asserted).

Per design (hinf-lpv, hinf-lpv-rate, hinf-tp, switched-lpv, hinf-descriptor, or those named on
the command line):
the uncached design function (generalized plants, LMI problems, solves, reconstruction, a
posteriori checks) run once, its wall and cpu time split into

- canonicalization: cvxpy's compilation of every LMI problem (``Problem.compilation_time``), or
  the direct build of its data (:mod:`acstudy.synthesis.conic`);
- solver: Clarabel's (or SCS's) own time and its interior-point iterations, summed over solves;
- reconstruction: the controllers from X(p_g), Y (``acstudy.synthesis.reconstruction``);
- checks: closed-loop H-inf norms (``acstudy.synthesis.hinf_norm``) of the a posteriori checks;
- build and rest: the remainder (the LMI expressions, generalized plants, scaling, Python);

and its certified gamma, gamma_opt and worst checked norm. The design models are built first
(trim and linearization, not timed). The load average is printed before and after: wall times
above the cpu times mean the process waited for a core.

Measured (2 cores, load average 10-14, so cpu times; gammas certified):

==============  ================================  ==================================
design          Clarabel on qdldl                 Clarabel on faer, bounded re-solve
                                                  skipped where redundant
==============  ================================  ==================================
hinf-lpv        27.7 s cpu, 23 solves, 10.474357  6.2 s cpu, 22 solves, 10.474365
hinf-lpv-rate   > 400 s cpu (6.2 min wall at       41.7 s cpu, 21 solves, 3.180583
                load 2-5), 3.180599
hinf-tp         3.8 s cpu, 5 solves, 1.940130     3.5 s cpu, 5 solves, 1.940130
switched-lpv    9.8 min wall at load 2-5,          131.5 s cpu, 39 solves, 3.736962
                3.736823
==============  ================================  ==================================

At load 4-7: hinf-lpv 13.4 s wall (26.9 s before, at load 1), switched-lpv 265 s wall (cpu
125 s), of it 191 s in the solver (503 iterations) and 68 s in cvxpy's canonicalization: what
is left is the factorization of KKT systems dense per cone, and the canonicalization.

Then the projected problems of several points built directly (:mod:`acstudy.synthesis.conic`,
no cvxpy compilation), the coupling and bounds at the hull vertices only (8 of 18 points), the
margin stage to a gap of 1e-2 (load 18-22, cpu times; the wall times are 5-8x these):

==============  ========================================
design          direct problems, hull vertices
==============  ========================================
hinf-lpv        7.5 s cpu, 22 solves, 10.474365
hinf-lpv-rate   38.8 s cpu, 21 solves, 3.180697
hinf-tp         4.4 s cpu, 5 solves, 1.940132 (cvxpy)
switched-lpv    88.3 s cpu, 39 solves, 3.737524 (126.7 s cpu
                before, measured at load 8)
==============  ========================================

switched-lpv's problem data took 1.8 s cpu to build (cvxpy: about 30 s); what remains is the
solver: stage 1 (41 iterations, approaching an optimum attained only with X unbounded) and the
margin stage (27 iterations), each about 1 s cpu per iteration.

Run: python benchmarks/bench_synthesis.py [DESIGN ...] [--json FILE] [--save DIR]
(``--json``: the table as JSON; ``--save``: each design's matrices as DIR/DESIGN.npz, the
design cache's format)
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import cvxpy as cp
import numpy as np

from acstudy.workspace import Workspace
from timing import print_load, timed

STUDY = Path(__file__).resolve().parents[1] / "studies" / "paper-global-tracking.toml"
SCENARIO = "global-tracking"
DESIGNS = ("hinf-lpv", "hinf-lpv-rate", "hinf-tp", "switched-lpv", "hinf-descriptor")


class Phases:
    """Time spent in wrapped callables (s), by phase, and the solver statistics."""

    def __init__(self) -> None:
        self.seconds = {"canonicalization": 0.0, "solver": 0.0, "reconstruction": 0.0,
                        "checks": 0.0}
        self.solves = self.iterations = 0
        self._depth = {"reconstruction": 0, "checks": 0}

    def wrap(self, owner, name: str, phase: str) -> None:
        """Count the time of ``owner.name`` calls (not nested in another of the same phase)."""
        inner = getattr(owner, name)

        def timed_call(*args, **kwargs):
            self._depth[phase] += 1
            t = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                self._depth[phase] -= 1
                if self._depth[phase] == 0:
                    self.seconds[phase] += time.perf_counter() - t
        setattr(owner, name, timed_call)

    def wrap_solve(self) -> None:
        inner = cp.Problem.solve
        phases = self

        def solve(problem, *args, **kwargs):
            try:
                return inner(problem, *args, **kwargs)
            finally:
                phases.solves += 1
                phases.seconds["canonicalization"] += problem.compilation_time or 0.0
                stats = problem.solver_stats
                if stats is not None:
                    phases.seconds["solver"] += stats.solve_time or 0.0
                    phases.iterations += stats.num_iters or 0
        cp.Problem.solve = solve

        from acstudy.synthesis import conic
        direct_data, direct_solve = conic.Problem._data, conic.Problem.solve

        def data(problem):
            t = time.perf_counter()
            try:
                return direct_data(problem)
            finally:
                phases.seconds["canonicalization"] += time.perf_counter() - t

        def solve_direct(problem, *args, **kwargs):
            try:
                return direct_solve(problem, *args, **kwargs)
            finally:
                phases.solves += 1
                phases.seconds["solver"] += problem.solve_seconds
                phases.iterations += problem.iterations
        conic.Problem._data, conic.Problem.solve = data, solve_direct


def instrument() -> Phases:
    import acstudy.synthesis as synthesis
    from acstudy.synthesis import design, norm, reconstruction, verification
    phases = Phases()
    phases.wrap_solve()
    for module in (synthesis, norm, verification):
        phases.wrap(module, "hinf_norm", "checks")
    for owner, name in ((design, "controller_variables"), (design, "reconstruct"),
                        (reconstruction, "controller_variables")):
        if hasattr(owner, name):
            phases.wrap(owner, name, "reconstruction")
    return phases


def design_function(ws: Workspace, name: str):
    from acstudy_control.hinf_descriptor import HinfDescriptorDesign
    from acstudy_control.hinf_lpv import HinfLpvDesign
    from acstudy_control.switched_lpv import SwitchedLpvDesign
    cls = {"switched-lpv": SwitchedLpvDesign, "hinf-descriptor": HinfDescriptorDesign}.get(
        ws.study.decl.controllers[name].plugin, HinfLpvDesign)
    return cls(ws.study.params[f"controllers.{name}"], ws.controller_context(name, SCENARIO))


def main() -> None:
    args = sys.argv[1:]
    options = {}
    for flag in ("--json", "--save"):
        if flag in args:
            i = args.index(flag)
            options[flag], args = Path(args[i + 1]), args[:i] + args[i + 2:]
    names = args or list(DESIGNS)
    print_load()
    phases = instrument()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        ws = Workspace(tomllib.loads(STUDY.read_text()), STUDY, Path(tmp))
        for name in names:
            ws.model(ws.study.decl.controllers[name].params.get("model"))
            if ws.study.decl.controllers[name].params.get("full_order_model"):
                ws.model(ws.study.decl.controllers[name].params["full_order_model"])
        for name in names:
            design = design_function(ws, name)
            before = dict(phases.seconds), phases.solves, phases.iterations
            matrices, wall, cpu = timed(design.design)
            spent = {k: v - before[0][k] for k, v in phases.seconds.items()}
            solves, iterations = phases.solves - before[1], phases.iterations - before[2]
            rest = wall - sum(spent.values())
            gammas = {k: float(matrices[k]) for k in ("gamma", "gamma_opt", "worst_norm")}
            results[name] = {"wall": wall, "cpu": cpu, **spent, "build and rest": rest,
                             "solves": solves, "iterations": iterations, **gammas}
            print(f"\n{name}: {wall:7.2f} s wall (cpu {cpu:7.2f} s); gamma {gammas['gamma']:.6g}"
                  f", gamma_opt {gammas['gamma_opt']:.6g}, worst checked norm "
                  f"{gammas['worst_norm']:.6g}")
            print(f"  {solves} solves, {iterations} solver iterations")
            for phase in ("canonicalization", "solver", "reconstruction", "checks"):
                print(f"  {phase:<18s}{spent[phase]:8.2f} s")
            print(f"  {'build and rest':<18s}{rest:8.2f} s")
            sys.stdout.flush()
            if "--save" in options:
                options["--save"].mkdir(parents=True, exist_ok=True)
                np.savez(options["--save"] / f"{name}.npz", **matrices)
    print_load()
    if "--json" in options:
        options["--json"].write_text(json.dumps(results, indent=1, default=float))


if __name__ == "__main__":
    np.set_printoptions(precision=4)
    main()
