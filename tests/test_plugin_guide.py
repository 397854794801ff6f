"""docs/plugin-guide.md is a working package: its code blocks, installed on their own, register
a plant, a controller, a signal kind and a metric that pass acstudy.testing and run a study."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

GUIDE = Path(__file__).resolve().parents[1] / "docs" / "plugin-guide.md"
BLOCK = re.compile(r"```(?:python|toml)\n# (\S+)[^\n]*\n(.*?)```", re.S)


def write_package(root: Path) -> None:
    files: dict[str, str] = {}
    for name, body in BLOCK.findall(GUIDE.read_text()):
        files[name] = files.get(name, "") + body
    assert {"pyproject.toml", "my_acplugin/__init__.py", "my_acplugin/plant.py",
            "my_acplugin/controller.py", "my_acplugin/signals.py", "my_acplugin/metrics.py",
            "tests/test_contracts.py", "tank-demo.toml"} <= set(files)
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


@pytest.mark.slow
def test_the_guides_package_passes_its_checks_and_runs_its_study(tmp_path):
    package = tmp_path / "my-acplugin"
    write_package(package)
    site = tmp_path / "site"
    install = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
         "--target", str(site), str(package)], capture_output=True, text=True)
    assert install.returncode == 0, install.stderr
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(site), *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]))
    checks = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                             str(package / "tests")], capture_output=True, text=True, env=env,
                            cwd=tmp_path)
    assert checks.returncode == 0, checks.stdout + checks.stderr
    run = subprocess.run([sys.executable, "-m", "acstudy.cli", "run",
                          str(package / "tank-demo.toml"), "-o", str(tmp_path / "out")],
                         capture_output=True, text=True, env=env)
    assert run.returncode == 0, run.stderr
    out = tmp_path / "out" / "tank-demo"
    manifest = json.loads((out / "manifest.json").read_text())
    assert {(r["controller"], r["scenario"]): r["status"] for r in manifest["runs"]} == {
        (c, s): "ok" for c in ("pole", "pid") for s in ("sweep", "step")}
    metrics = pd.read_csv(out / "metrics.csv").set_index(["controller", "scenario", "metric"])
    # the pole-placement PI on the tank linearized at h = 0.5 m (guide's defaults): closed loop
    # (c s + w^2) / (s + w)^2 with c = b kp = 2 w + a11, step response
    # 1 - exp(-w t) (1 + (w - c) t); sampling (1 s) and the 4 % level step (small enough
    # that the pump stays below its 10 V limit) add little
    w, a11 = 0.05, -2e-5 * 9.81 / (0.01 * np.sqrt(2 * 9.81 * 0.5))
    t = np.linspace(0.0, 600.0, 60001)
    response = 1 - np.exp(-w * t) * (1 + (w - (2 * w + a11)) * t)
    expected = 100 * (response.max() - 1)  # 10.3 %
    assert metrics.loc[("pole", "step", "overshoot"), "value"] == pytest.approx(expected, abs=1.0)
    assert np.isnan(metrics.loc[("pole", "sweep", "overshoot"), "value"])  # no reference step
    run = next(r for r in manifest["runs"] if (r["controller"], r["scenario"]) == ("pole", "step"))
    trace = pd.read_parquet(out / "traces" / f"{run['run_id']}.parquet")
    before_pulse = trace[trace["time"] <= 300.0]
    assert abs(before_pulse["reference/h"].iloc[-1] - before_pulse["output/h"].iloc[-1]) < 5e-4
