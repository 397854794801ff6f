"""A controller's part of the run matrix (``run_on``): the runs it declares, the errors naming
the key, a swept controller's points inheriting it, and the verdict leaving it unranked while
the Pareto section still draws it (a real run on the first-order plant of tests/conftest.py)."""

import copy
import json
from pathlib import Path

import pytest

import acstudy
from acstudy.errors import StudyError
from acstudy.plugins import default_registry
from acstudy.report_tables import partial_controllers, verdict
from acstudy.study import validate_study
from conftest import small_study


def two_scenario_study(**run_on):
    study = small_study(index={"IAE": 1.0})
    ramp = copy.deepcopy(study["scenarios"]["step"])
    ramp["references"]["y"] = {"kind": "steps", "initial": 0.0, "steps": [[1.0, 0.5]]}
    study["scenarios"]["half-step"] = ramp
    study["controllers"]["slow"]["run_on"] = run_on
    return study


def validated(study):
    return validate_study(study, Path("run_on.toml"), default_registry())


def test_run_on_selects_scenarios_and_seeds():
    runs = validated(two_scenario_study(scenarios=["step"], seeds=[1])).runs
    slow = sorted((r.scenario, r.seed) for r in runs if r.controller == "slow")
    pi = sorted((r.scenario, r.seed) for r in runs if r.controller == "pi")
    assert slow == [("step", 1)]
    assert pi == [("half-step", 0), ("half-step", 1), ("step", 0), ("step", 1)]
    only_seeds = validated(two_scenario_study(seeds=[0])).runs
    assert sorted((r.scenario, r.seed) for r in only_seeds if r.controller == "slow") == \
        [("half-step", 0), ("step", 0)]


@pytest.mark.parametrize("run_on, key, expected", [
    ({"scenarios": ["ramp"]}, "controllers.slow.run_on.scenarios.0", "'ramp' is not a scenario"),
    ({"seeds": [0, 7]}, "controllers.slow.run_on.seeds.1", "7 is not in run.seeds (0, 1)"),
    ({"scenario": ["step"]}, "controllers.slow.run_on.scenario",
     "unknown key (did you mean 'scenarios'?)"),
])
def test_run_on_errors_name_the_key(run_on, key, expected):
    with pytest.raises(StudyError) as info:
        validated(two_scenario_study(**run_on))
    line = next(line for line in str(info.value).splitlines() if key in line)
    assert expected in line


def test_run_on_outside_run_scenarios_is_refused():
    study = two_scenario_study(scenarios=["half-step"])
    study["run"]["scenarios"] = ["step"]
    with pytest.raises(StudyError, match=r"controllers\.slow\.run_on\.scenarios\.0"):
        validated(study)


def test_sweep_points_inherit_run_on():
    study = two_scenario_study(scenarios=["step"], seeds=[0])
    study["controllers"]["slow"]["sweep"] = {"loops.0.kp": [0.5, 1.0, 1.5]}
    runs = validated(study).runs
    points = {r.controller: (r.scenario, r.seed) for r in runs if r.controller != "pi"}
    assert points == {f"slow-s{k}": ("step", 0) for k in (1, 2, 3)}
    assert len([r for r in runs if r.controller == "pi"]) == 4


def test_partial_controller_is_run_and_not_ranked(tmp_path):
    study = two_scenario_study(scenarios=["step"], seeds=[0])
    study["controllers"]["slow"]["sweep"] = {"loops.0.kp": [0.5, 1.0]}
    result = acstudy.run(study, out=tmp_path)
    manifest = json.loads(Path(result.directory, "manifest.json").read_text())
    assert partial_controllers(manifest) == ["slow-s1", "slow-s2"]
    table = verdict(manifest, result.metrics)
    assert table["controller"].tolist() == ["pi"]
    report = Path(result.directory, "report.md").read_text()
    verdict_text = report.split("## Verdict across scenarios")[1].split("\n## ")[0]
    assert "Not ranked" in verdict_text and "`slow`'s 2 points" in verdict_text
    assert "| `slow-s1`" not in verdict_text
    pareto = report.split("## Pareto fronts")[1].split("\n## ")[0]
    assert "### `step`" in pareto and "### `half-step`" not in pareto
    assert "| `slow`" in pareto
    # a later sweep point's params table keeps only the rows that differ from the first's
    second = report.split("### `slow-s2`")[1].split("\n### ")[0].split("\n## ")[0]
    assert "As `slow-s1` but for these rows" in second
    assert "loops[y -> u].kp | 1 |" in second and "loops[y -> u].ti" not in second
    # the step scenario's figures draw the ranked controller alone
    step = report.split("## Scenario `step`")[1].split("\n## ")[0]
    assert "The figures leave out" in step and "`slow`'s 2 points" in step
    assert "The figures leave out" not in report.split("## Scenario `half-step`")[1]
