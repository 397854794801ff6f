"""The third-party plugin template, installed as its own distribution: its plant and controller
run in a study, and its own tests pass where it is installed."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from conftest import write_study

TEMPLATE = Path(__file__).resolve().parents[1] / "examples" / "plugin-template"

STUDY = {
    "schema": 2, "name": "tanks", "seed": 0,
    "plant": {"plugin": "quadruple-tank"},
    "controllers": {
        "pi": {"plugin": "pid", "baseline": True,
               "params": {"loops": [{"output": "h1", "input": "v1", "tau_c": 20.0},
                                    {"output": "h2", "input": "v2", "tau_c": 20.0}]}},
        "davison": {"plugin": "tuning-regulator", "params": {"epsilon": 0.01}},
    },
    "scenarios": {
        "step": {"duration": 1200.0, "sample_time": 1.0,
                 "references": {"h1": {"kind": "steps", "initial": 0.124,
                                       "steps": [[20.0, 0.134]]},
                                "h2": {"kind": "constant", "value": 0.127}}},
    },
    "run": {"seeds": [0]},
}


def test_installed_template_plugin_runs_a_study(tmp_path):
    site = tmp_path / "site"
    install = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
         "--target", str(site), str(TEMPLATE)], capture_output=True, text=True)
    assert install.returncode == 0, install.stderr
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(site), *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]),
        COLUMNS="200")
    listing = subprocess.run([sys.executable, "-m", "acstudy.cli", "plugins"],
                             capture_output=True, text=True, env=env)
    assert "tuning-regulator" in listing.stdout and "quadruple-tank" in listing.stdout
    assert "acstudy-template" in listing.stdout
    study = write_study(tmp_path / "study.toml", STUDY)
    result = subprocess.run([sys.executable, "-m", "acstudy.cli", "run", str(study), "-o",
                             str(tmp_path / "out")], capture_output=True, text=True, env=env)
    assert result.returncode == 0, result.stderr
    out = tmp_path / "out" / "tanks"
    manifest = json.loads((out / "manifest.json").read_text())
    assert {r["controller"]: r["status"] for r in manifest["runs"]} == {"pi": "ok",
                                                                       "davison": "ok"}
    assert "acstudy-template" in manifest["versions"]
    # both integral controllers bring h1 to its new level without steady-state error
    for run in manifest["runs"]:
        trace = pd.read_parquet(out / "traces" / f"{run['run_id']}.parquet")
        error = trace["reference/h1"] - trace["output/h1"]
        assert abs(error.iloc[-1]) < 0.02 * 0.01, (run["controller"], error.iloc[-1])
        assert np.all(np.abs(trace["output/h2"] - 0.127) < 0.01)
    # the template's own tests pass where it is installed
    own = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                          str(TEMPLATE / "tests")], capture_output=True, text=True, env=env,
                         cwd=tmp_path)
    assert own.returncode == 0, own.stdout + own.stderr
