"""The closed loop reproduces its stored reference traces (written by
tests/closed_loop_reference.py; a change meant to be exact, such as a faster loop, must leave
them): hinf-lpv, switched-lpv (switching subsets at 17.1 s) and smc on its ekf on "vcc-mbm",
every logged output, measurement, input, command, internal signal and estimated state within
1e-9 of each column's largest magnitude. switched-lpv's case is slow (its design model has 42
trim points)."""

import numpy as np
import pytest
from closed_loop_reference import CONTROLLERS, FIXTURE, compared, run, study_data, STUDY

from acstudy.workspace import Workspace

TOLERANCE = 1e-9  # relative to each column's largest magnitude


@pytest.fixture(scope="module")
def reference():
    with np.load(FIXTURE) as stored:
        return {k: stored[k] for k in stored.files}


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    return Workspace(study_data(), STUDY, tmp_path_factory.mktemp("out"))


@pytest.mark.parametrize("name", [pytest.param(name, marks=pytest.mark.slow)
                                  if name == "switched-lpv" else name for name in CONTROLLERS])
def test_the_loop_reproduces_the_reference_traces(workspace, reference, name):
    design = {k.split("|")[2]: v for k, v in reference.items()
              if k.startswith(f"{name}|design|")}
    trace, _ = run(workspace, name, design_cache=lambda build: design)
    expected = {k.split("|")[2]: v for k, v in reference.items()
                if k.startswith(f"{name}|trace|")}
    columns = compared(trace)
    assert sorted(columns) == sorted(expected)
    for column, values in expected.items():
        scale = max(float(np.nanmax(np.abs(values))), 1e-300)
        error = float(np.nanmax(np.abs(columns[column] - values)))
        assert columns[column].shape == values.shape and error <= TOLERANCE * scale, \
            f"{name}: {column} off by {error:.3g} (scale {scale:.3g})"
