"""Variants that build their own plant (``plant_params``): validated against the plant's params
model under their own key, simulated on the plant they declare (a first-order step response
against its closed form), recorded and compared in the report."""

import json

import numpy as np
import pandas as pd
import pytest
from conftest import small_study, write_study

from acstudy.plugins import default_registry
from acstudy.runner import run_study
from acstudy.study import StudyError, load_study
from acstudy.variants import merged_params

FAST = {"A": [[-2.0]], "B": [[2.0]]}  # tau 0.5 s, gain 1 (nominal: tau 2 s)


def _open_loop(**variants):
    """The hold controller on the first-order plant, its input stepped to 1 W at 1 s."""
    data = small_study(run={"seeds": [0]})
    data["controllers"] = {"hold": {"plugin": "hold", "baseline": True}}
    data["scenarios"] = {"step": {
        "duration": 6.0, "sample_time": 0.1,
        "inputs": {"u": {"kind": "steps", "initial": 0.0, "steps": [[1.0, 1.0]]}}}}
    data["variants"] = variants
    return data


def test_merged_params_merges_tables_and_replaces_the_rest():
    base = {"system": "a", "nominal": {"m_ea": 0.12, "T_ea_in": 303.15}, "A": [[1.0]]}
    assert merged_params(base, {"nominal": {"T_ea_in": 313.15}, "A": [[2.0]]}) == {
        "system": "a", "nominal": {"m_ea": 0.12, "T_ea_in": 313.15}, "A": [[2.0]]}
    assert base["nominal"]["T_ea_in"] == 303.15  # the study's params are not changed


def test_a_variant_runs_on_the_plant_its_params_build(tmp_path):
    """y(t) = 1 - exp(-(t - 1) / tau) after the input step at 1 s: tau 2 s on the nominal plant,
    0.5 s on the variant's (exact at the samples: the lti plant is discretized exactly)."""
    path = write_study(tmp_path / "v.toml", _open_loop(fast={"plant_params": FAST}))
    assert run_study(path, tmp_path / "out") == 0
    d = tmp_path / "out" / "small"
    for run_id, tau in (("hold--step--seed0", 2.0), ("hold--step--fast--seed0", 0.5)):
        trace = pd.read_parquet(d / "traces" / f"{run_id}.parquet")
        t = trace["time"].to_numpy()
        expected = np.where(t > 1.0, 1.0 - np.exp(-(t - 1.0) / tau), 0.0)
        assert np.allclose(trace["output/y"], expected, atol=1e-9), run_id
    manifest = json.loads((d / "manifest.json").read_text())
    assert manifest["variants"]["fast"]["plant_params"] == FAST
    table = pd.read_parquet(d / "variants.parquet").set_index("variant")
    assert json.loads(table.loc["fast", "plant_params.A"]) == FAST["A"]
    assert pd.isna(table.loc["nominal", "plant_params.A"])
    report = (d / "report.md").read_text()
    assert "Every metric of `hold` per variant" in report
    assert "plant_params.A [[-2.0]]" in report


def test_a_variant_that_changes_the_signals_fails_with_its_reason(tmp_path):
    two_states = {"A": [[-0.5, 0.0], [0.0, -1.0]], "B": [[0.5], [0.0]], "C": [[1.0, 0.0]],
                  "Bd": [[1.0], [0.0]],
                  "states": [{"name": "x", "unit": "K"}, {"name": "z", "unit": "K"}]}
    path = write_study(tmp_path / "v.toml", _open_loop(wide={"plant_params": two_states}))
    run_study(path, tmp_path / "out")
    manifest = json.loads((tmp_path / "out" / "small" / "manifest.json").read_text())
    status = {r["run_id"]: (r["status"], r["reason"]) for r in manifest["runs"]}
    assert status["hold--step--seed0"][0] == "ok"
    state, reason = status["hold--step--wide--seed0"]
    assert state == "failed" and "change the plant's states (x, z instead of x)" in reason


@pytest.mark.parametrize("plant_params, key, words", [
    ({"A": [[-1.0, 0.0]]}, "variants.v.plant_params", "A"),
    ({"nope": 1.0}, "variants.v.plant_params.nope", "unknown key (expected one of: file, A"),
    ({"A": "fast"}, "variants.v.plant_params.A", "valid list"),
])
def test_bad_plant_params_are_refused_under_the_variants_key(tmp_path, plant_params, key, words):
    path = write_study(tmp_path / "bad.toml", _open_loop(v={"plant_params": plant_params}))
    with pytest.raises(StudyError) as info:
        load_study(path, default_registry())
    lines = str(info.value).splitlines()
    assert any(f": {key}" in line and words in line for line in lines), lines
    assert not any(": plant.params" in line for line in lines), lines


def test_the_switched_plants_valve_at_stop_is_a_variant(tmp_path):
    """A vcc-switched variant with valve_at_stop = "close" validates; a wrong value is refused
    with the choices."""
    base = {"plugin": "vcc-switched", "params": {"system": "automotive-r134a"}}
    data = _open_loop()
    data["plant"] = base
    data["scenarios"]["step"]["inputs"] = {}
    data["variants"] = {"closed": {"plant_params": {"valve_at_stop": "close"}}}
    study = load_study(write_study(tmp_path / "ok.toml", data), default_registry(),
                       check_plant=False)
    assert study.variant_params["closed"].valve_at_stop == "close"
    assert study.params["plant"].valve_at_stop == "hold"
    data["variants"] = {"closed": {"plant_params": {"valve_at_stop": "shut"}}}
    with pytest.raises(StudyError) as info:
        load_study(write_study(tmp_path / "bad.toml", data), default_registry(),
                   check_plant=False)
    assert "variants.closed.plant_params.valve_at_stop" in str(info.value)
