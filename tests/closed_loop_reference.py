"""The closed-loop reference traces of tests/test_closed_loop_reference.py: hinf-lpv,
switched-lpv and smc (on its ekf) of studies/paper-global-tracking.toml on "vcc-mbm" through a
30 s scenario (pe ramps 200 -> 210 kPa, SH steps 8 -> 10 K: the plant refreshes its linear
part, switched-lpv switches subsets, smc reads a moving preview), with the scenario's sensor
noise. The controllers' designs are stored next to the traces, so that the test runs the loop
without a synthesis.

    python tests/closed_loop_reference.py      # rewrites tests/data/closed_loop_reference.npz

Rewrite the file only when a change is meant to move the traces (the plant's equations, a
controller's law), and say so in the commit.
"""

from __future__ import annotations

import dataclasses
import sys
import tempfile
import tomllib
from pathlib import Path

import numpy as np

from acstudy.simulate import RunTrace, simulate
from acstudy.study import RunSpec
from acstudy.workspace import Workspace

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "studies" / "paper-global-tracking.toml"
FIXTURE = ROOT / "tests" / "data" / "closed_loop_reference.npz"
CONTROLLERS = ("hinf-lpv", "switched-lpv", "smc")
DESIGNED_ON = "global-tracking"  # the controllers' designs are the paper study's
SCENARIO = "reference-loop"
#: logged groups compared (references and disturbances are the scenario's, not the loop's)
GROUPS = ("output", "measurement", "input", "command", "internal", "state")


def study_data() -> dict:
    """paper-global-tracking with the reference scenario (the same sample time, noise and
    initial point as global-tracking, so the same designs)."""
    data = tomllib.loads(STUDY.read_text())
    data["scenarios"][SCENARIO] = {
        "description": "30 s of pe ramps and SH steps for the closed-loop reference traces.",
        "duration": 30.0, "sample_time": 0.1,
        "references": {
            "pe": {"kind": "ramps", "points": [[0, 200e3], [2, 200e3], [12, 210e3],
                                               [30, 210e3]]},
            "SH": {"kind": "ramps", "points": [[0, 8.0], [12, 8.0], [12.5, 10.0],
                                               [30, 10.0]]}},
        "noise": data["scenarios"][DESIGNED_ON]["noise"]}
    return data


def run(ws: Workspace, name: str, design_cache=None) -> tuple[RunTrace, dict]:
    """Controller ``name`` (its design through ``design_cache`` when given, else the
    workspace's) on the reference scenario: the trace and the design arrays it used."""
    point = ws.initial_point(DESIGNED_ON)
    estimators = ws.estimators(name, DESIGNED_ON, point)
    context = ws.controller_context(name, DESIGNED_ON, point, estimators)
    stored = design_cache or context.design_cache
    used = {}

    def cache(build):
        used.update(stored(build))
        return used
    context = dataclasses.replace(context, design_cache=cache)
    component = ws.registry.get("controller", ws.study.decl.controllers[name].plugin)
    controller = component.factory(ws.study.params[f"controllers.{name}"], context)
    spec = RunSpec(f"{name}--{SCENARIO}--seed0", name, SCENARIO, 0)
    outcome = simulate(ws.plant, controller, ws.setup(spec), ws.initial_point(SCENARIO),
                       estimators)
    if outcome.status != "ok":
        raise RuntimeError(f"{name}: {outcome.reason}")
    return outcome.trace, used


def compared(trace: RunTrace) -> dict[str, np.ndarray]:
    """The trace's columns of ``GROUPS``."""
    return {k: v for k, v in trace.columns.items() if k.split("/", 1)[0] in GROUPS}


def write(path: Path = FIXTURE) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        ws = Workspace(study_data(), STUDY, Path(tmp))  # designs from the shared cache
        arrays = {}
        for name in CONTROLLERS:
            trace, design = run(ws, name)
            arrays.update({f"{name}|design|{k}": v for k, v in design.items()})
            arrays.update({f"{name}|trace|{k}": v for k, v in compared(trace).items()})
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)


if __name__ == "__main__":
    write(Path(sys.argv[1]) if len(sys.argv) > 1 else FIXTURE)
