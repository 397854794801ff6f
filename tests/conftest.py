"""Shared fixtures: small LTI studies written to tmp files; the shared design cache in a
temporary folder of the test session (never the user's), inherited by the CLI subprocesses.
Compiled libraries stay in the user cache, so a test run does not compile them again."""

import copy
import os
from pathlib import Path

import pytest
import tomli_w

from acstudy.paths import DESIGN_CACHE_ENV

FIRST_ORDER = {
    "plugin": "lti",
    "params": {
        "A": [[-0.5]], "B": [[0.5]], "C": [[1.0]], "D": [[0.0]], "Bd": [[1.0]], "Dd": [[0.0]],
        "states": [{"name": "x", "unit": "K"}],
        "inputs": [{"name": "u", "unit": "W", "lower": -2.0, "upper": 2.0}],
        "outputs": [{"name": "y", "unit": "K"}],
        "disturbances": [{"name": "d", "unit": "K/s"}],
    },
}


def small_study(**overrides):
    """A valid one-loop study on a first-order LTI plant (tau 2 s, gain 1)."""
    study = {
        "schema": 2, "name": "small", "seed": 3,
        "plant": copy.deepcopy(FIRST_ORDER),
        "controllers": {
            "pi": {"plugin": "pid", "baseline": True,
                   "params": {"loops": [{"output": "y", "input": "u", "kp": 2.0, "ti": 2.0}]}},
            "slow": {"plugin": "pid",
                     "params": {"loops": [{"output": "y", "input": "u", "kp": 0.5,
                                           "ti": 4.0}]}},
        },
        "scenarios": {
            "step": {"duration": 20.0, "sample_time": 0.1,
                     "references": {"y": {"kind": "steps", "initial": 0.0,
                                          "steps": [[1.0, 1.0]]}},
                     "noise": {"y": {"std": 0.01}}},
        },
        "run": {"seeds": [0, 1]},
    }
    study.update(overrides)
    return study


def write_study(path: Path, data: dict) -> Path:
    path.write_text(tomli_w.dumps(data))
    return path


@pytest.fixture
def study_file(tmp_path):
    return write_study(tmp_path / "small.toml", small_study())


#: test files started first (longest first: the switched plant's mode libraries compile in the
#: sweep, the fault and runner tests run whole studies); with pytest-xdist's file-by-file
#: distribution they no longer end the run on one worker while the other is idle
FIRST = ("test_vcc_switched_sweep.py", "test_faults.py", "test_runner.py", "test_tutorial.py",
         "test_hinf_lpv.py", "test_vcc_simulation.py")


def pytest_collection_modifyitems(items):
    rank = {name: index for index, name in enumerate(FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(FIRST)))  # stable: files keep
    # their tests' order, the other files pytest's


@pytest.fixture(autouse=True, scope="session")
def session_design_cache(tmp_path_factory):
    """The shared design cache of this test session: a temporary folder, one for all the
    session's worker processes (pytest-xdist: the parent of each worker's base folder)."""
    base = tmp_path_factory.getbasetemp()
    folder = base.parent / "designs" if "PYTEST_XDIST_WORKER" in os.environ \
        else tmp_path_factory.mktemp("designs")
    folder.mkdir(exist_ok=True)
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(DESIGN_CACHE_ENV, str(folder))
        yield Path(os.environ[DESIGN_CACHE_ENV])
