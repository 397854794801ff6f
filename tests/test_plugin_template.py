"""The third-party plugin template, installed as its own distribution, runs in a study."""

import json
import os
import subprocess
import sys
from pathlib import Path

from conftest import small_study, write_study

TEMPLATE = Path(__file__).resolve().parents[1] / "examples" / "plugin-template"


def test_installed_template_plugin_runs_a_study(tmp_path):
    site = tmp_path / "site"
    install = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
         "--target", str(site), str(TEMPLATE)], capture_output=True, text=True)
    assert install.returncode == 0, install.stderr
    env = dict(os.environ, PYTHONPATH=str(site), COLUMNS="200")
    listing = subprocess.run([sys.executable, "-m", "acstudy.cli", "plugins"],
                             capture_output=True, text=True, env=env)
    assert "tuning-regulator" in listing.stdout and "acstudy-template" in listing.stdout
    data = small_study()
    data["controllers"]["davison"] = {"plugin": "tuning-regulator", "params": {"epsilon": 0.3}}
    data["run"] = {"seeds": [0], "controllers": ["pi", "davison"]}
    study = write_study(tmp_path / "study.toml", data)
    result = subprocess.run([sys.executable, "-m", "acstudy.cli", "run", str(study), "-o",
                             str(tmp_path / "out")], capture_output=True, text=True, env=env)
    assert result.returncode == 0, result.stderr
    manifest = json.loads((tmp_path / "out" / "small" / "manifest.json").read_text())
    assert {r["controller"]: r["status"] for r in manifest["runs"]} == {"pi": "ok",
                                                                       "davison": "ok"}
    assert "acstudy-template" in manifest["versions"]
    # the template's own contract test passes where it is installed
    own = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                          str(TEMPLATE / "tests")], capture_output=True, text=True, env=env,
                         cwd=tmp_path)
    assert own.returncode == 0, own.stdout + own.stderr
