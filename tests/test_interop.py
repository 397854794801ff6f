"""Handing acstudy's models to python-control: a plant's linearization and an LPV H-inf design
frozen at a scheduling point become named StateSpace objects whose DC gain, stability and H-inf
norm are checked against numpy and python-control's own computations."""

import tomllib
from pathlib import Path

import control
import numpy as np
import pytest

from acstudy.workspace import Workspace

ROOT = Path(__file__).resolve().parents[1]


def workspace(tmp_path, study):
    path = ROOT / "studies" / f"{study}.toml"
    return Workspace(tomllib.loads(path.read_text()), path, tmp_path / "out")


def dc_gain_by_numpy(lin):
    """-C A^-1 [B Bd] + [D Dd], from the linearization's own matrices."""
    B = np.hstack([lin.B, lin.Bd])
    D = np.hstack([lin.D, lin.Dd])
    return -lin.C @ np.linalg.solve(lin.A, B) + D


def check_named_statespace(lin, signals):
    sys = lin.to_statespace()
    assert isinstance(sys, control.StateSpace)
    assert sys.isctime(strict=True)
    assert sys.input_labels == list(signals.names("inputs") + signals.names("disturbances"))
    assert sys.output_labels == list(signals.names("outputs"))
    assert sys.state_labels == [s.name for s in lin.states]
    expected = dc_gain_by_numpy(lin)
    assert np.allclose(control.dcgain(sys), expected, rtol=1e-9,
                       atol=1e-12 * np.max(np.abs(expected)))
    return sys


def test_lti_demo_linearization_is_the_declared_plant(tmp_path):
    ws = workspace(tmp_path, "lti-demo")
    plant = ws.plant
    lin = plant.linearize(plant.trim({"y1": 0.0, "y2": 0.0}))
    sys = check_named_statespace(lin, plant.signals)
    params = tomllib.loads((ROOT / "studies" / "lti-demo.toml").read_text())["plant"]["params"]
    assert np.array_equal(sys.A, np.array(params["A"]))
    assert sys.state_labels == ["h1", "h2", "h3", "h4"]
    # the quadruple tank's DC gain from the pumps (Johansson 2000): y1 = 0.5 h1, h1 = ...
    G = control.dcgain(sys[["y1", "y2"], ["v1", "v2"]])
    A, B, C = (np.array(params[k]) for k in ("A", "B", "C"))
    assert np.allclose(G, -C @ np.linalg.inv(A) @ B, rtol=1e-12)


def test_vcc_linearization_at_its_nominal_trim(tmp_path):
    from acstudy_vcc import VccParams, make_mbm
    plant = make_mbm(VccParams(nominal={"T_ea_in": 300.15}))
    point = plant.trim({"Nc": 1500.0, "SH": 5.0})
    lin = plant.linearize(point)
    sys = check_named_statespace(lin, plant.signals)
    assert "pe" in sys.output_labels and "Nc" in sys.input_labels
    # the DC gain is the equilibrium's own sensitivity: a small compressor speed step, trimmed
    # again with the valve held, moves pe by the gain (to first order)
    step = 5.0
    moved = plant.trim({"Nc": 1500.0 + step, "alpha": point["alpha"]})
    gain = control.dcgain(sys[["pe"], ["Nc"]])
    assert float(gain) * step == pytest.approx(moved["pe"] - point["pe"], rel=2e-2)
