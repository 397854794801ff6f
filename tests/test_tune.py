"""acstudy tune: the [tune] section, the optimizer over closed-loop runs, params files.

The plant is tests/conftest.py's first-order lag (gain 1, tau 2 s) under a PI with its zero on
the plant's pole (ti = tau): the loop is first order with time constant tau / kp, so a unit
step gives IAE = tau / kp and an input moving from 0 to kp then down to 1, a total variation
IAVU = 2 kp - 1 (kp >= 1, inside the input limits). IAE falls with kp; IAVU <= c caps kp at
(c + 1) / 2: the constrained optimum in closed form.
"""

import copy

import pandas as pd
import pytest

import acstudy
from acstudy.cli import main
from conftest import small_study, write_study

TAU = 2.0
IAVU_MAX = 2.0
KP_STAR = (IAVU_MAX + 1) / 2


def tuned_study(**tune):
    """The small study with a noise-free training step beside the scored one; only IAE in J;
    the baseline a PI with kp 1 (IAE tau), "fast" the PI to tune."""
    study = small_study(index={"IAE": 1.0})
    step = study["scenarios"]["step"]
    del step["noise"]
    study["scenarios"]["train"] = copy.deepcopy(step)
    study["controllers"] = {
        "pi": {"plugin": "pid", "baseline": True,
               "params": {"loops": [{"output": "y", "input": "u", "kp": 1.0, "ti": TAU}]}},
        "fast": {"plugin": "pid",
                 "params": {"loops": [{"output": "y", "input": "u", "kp": 0.6, "ti": TAU}]}}}
    study["run"] = {"scenarios": ["step"], "seeds": [0]}
    study["tune"] = {"parameters": {"fast": {"loops.0.kp": [0.5, 1.9]}},
                     "scenarios": ["train"], "budget": 30,
                     "constraints": [{"metric": "IAVU", "signal": "u", "max": IAVU_MAX}]
                     } | tune
    return study


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tune")
    path = write_study(folder / "tuned.toml", tuned_study())
    return path, acstudy.tune(path, out=folder / "out")


def test_constrained_optimum_in_closed_form(tuned):
    _, tuning = tuned
    best = tuning.tuned["fast"]
    assert best.feasible and best.evaluations <= 30
    kp = best.params["loops.0.kp"]
    assert kp == pytest.approx(KP_STAR, rel=0.03)
    assert kp <= KP_STAR * 1.01  # from the feasible side
    assert best.J == pytest.approx((TAU / kp) / TAU, rel=0.03)  # IAE / the baseline's IAE


def test_history_constraint_values_and_feasibility(tuned):
    _, tuning = tuned
    history = tuning.history
    # at most the budget: a vector the solver proposes again is not run again
    assert 20 <= len(history) <= 30
    assert list(history["evaluation"]) == list(range(1, len(history) + 1))
    kp = history["param.loops.0.kp"]
    iavu = history["constraint.IAVU.u.max"]
    upper = kp >= 1.0
    assert iavu[upper].to_numpy() == pytest.approx((2 * kp[upper] - 1).to_numpy(), rel=0.03)
    clear = (iavu - IAVU_MAX).abs() > 0.05  # away from the bound, where the check is exact
    assert (history["feasible"][clear] == (iavu[clear] <= IAVU_MAX)).all()
    assert (~history["feasible"]).sum() >= 3  # candidates above the cap were excluded
    violating = history[iavu > IAVU_MAX]
    assert (violating["violation.IAVU.u.max"] == violating["constraint.IAVU.u.max"]
            - IAVU_MAX).all()
    assert history.loc[0, "param.loops.0.kp"] == 0.6  # the declared value is the first
    stored = pd.read_parquet(tuning.directory / "history.parquet")
    pd.testing.assert_frame_equal(stored, history)


def test_params_file_reproduces_the_tuned_controller(tuned):
    path, tuning = tuned
    study = tuned_study()
    (path.parent / "tuned").mkdir()
    (path.parent / "tuned" / "fast.toml").write_bytes(tuning.tuned["fast"].file.read_bytes())
    study["controllers"]["fast"]["params_file"] = "tuned/fast.toml"
    included = write_study(path.parent / "included.toml", study)
    results = acstudy.run(included, out=path.parent / "out")  # beside the tuning
    J = results.metrics.query("metric == 'J' and controller == 'fast'")["value"]
    # the scored step is the training step under another name, both noise-free
    assert J.to_numpy() == pytest.approx([tuning.tuned["fast"].J], rel=1e-12)
    report = results.report()
    assert "training scenarios `train` (seeds 0), held out from the scenarios ranked here " \
           "(`step`)" in report
    assert "IAVU of u <= 2" in report
    row = next(line for line in report.splitlines() if line.startswith("| `fast` |"))
    assert f"{tuning.tuned['fast'].J:.3f}" in row and "`tuned/fast.toml`" in row


def test_a_tuning_starts_from_the_declared_params_not_their_file(tuned, tmp_path):
    """The params file of a tuned controller is the tuning's output: tuning the study again
    starts from the declared kp 0.6 and gives the same history."""
    path, tuning = tuned
    (tmp_path / "tuned").mkdir()
    (tmp_path / "tuned" / "fast.toml").write_text('[params]\n"loops.0.kp" = 1.2\n')
    study = tuned_study()
    study["controllers"]["fast"]["params_file"] = "tuned/fast.toml"
    again = acstudy.tune(write_study(tmp_path / "s.toml", study), out=tmp_path / "out")
    assert again.history.loc[0, "param.loops.0.kp"] == 0.6  # the declared value, not 1.2
    pd.testing.assert_frame_equal(again.history, tuning.history)


def test_seeded_tuning_repeats_exactly_on_dask_workers(tmp_path):
    """Runs come back from the workers in any order; the history does not depend on it.
    local:2 starts one cluster for the whole tuning and gives its address to every batch."""
    study = tuned_study(budget=5, parameters={"fast": {"loops.0.kp": {
        "low": 0.5, "high": 1.9, "log": True}}})
    path = write_study(tmp_path / "s.toml", study)
    first = acstudy.tune(path, out=tmp_path / "one")
    messages = []
    second = acstudy.tune(path, out=tmp_path / "two", scheduler="local:2",
                          progress=messages.append)
    assert sum(m.startswith("local Dask cluster of 2 workers") for m in messages) == 1
    pd.testing.assert_frame_equal(first.history, second.history)
    assert first.tuned["fast"].file.read_text() == second.tuned["fast"].file.read_text()
    kp = first.history["param.loops.0.kp"]
    assert ((kp >= 0.5) & (kp <= 1.9)).all() and kp.nunique() == 5


def test_others_are_measured_against_the_tuned_baseline(tuned, tmp_path):
    _, declared = tuned  # "fast" against the declared baseline
    study = tuned_study(budget=5, parameters={"pi": {"loops.0.kp": [0.5, 1.9]},
                                              "fast": {"loops.0.kp": [0.5, 1.9]}})
    tuning = acstudy.tune(write_study(tmp_path / "s.toml", study), out=tmp_path / "out")
    history = tuning.history.set_index(["controller", "evaluation"])
    assert history.loc[("pi", 1), "J"] == 1.0  # the declared baseline against itself
    assert tuning.tuned["pi"].J <= 1.0
    first = history.loc[("fast", 1)]  # kp 0.6, as the declared "fast"
    # J holds only IAE: IAE_fast / IAE_pi,tuned = (IAE_fast / IAE_pi) / (IAE_pi,tuned / IAE_pi)
    assert first["J"] == pytest.approx(declared.history.loc[0, "J"] / tuning.tuned["pi"].J,
                                       rel=1e-12)


def test_a_failing_baseline_stops_the_tuning(tmp_path, capsys):
    study = tuned_study()
    study["scenarios"]["train"]["duration"] = 2.0
    study["scenarios"]["train"]["wall_time_limit"] = 1e-6
    path = write_study(tmp_path / "s.toml", study)
    assert main(["tune", str(path), "-o", str(tmp_path / "out")]) == 1
    assert "the baseline 'pi' fails on training run" in capsys.readouterr().err


@pytest.mark.parametrize("tune, key, message", [
    ({"parameters": {"fats": {"loops.0.kp": [0.5, 2.0]}}}, "tune.parameters.fats",
     "did you mean 'fast'"),
    ({"parameters": {"fast": {"loops.1.kp": [0.5, 2.0]}}}, 'tune.parameters.fast."loops.1.kp"',
     "no item 1"),
    ({"parameters": {"fast": {"loops.0.gain": [0.5, 2.0]}}},
     'tune.parameters.fast."loops.0.gain"', "unknown key"),
    ({"parameters": {"fast": {"loops.0.ti": [-1.0, 2.0]}}},
     'tune.parameters.fast."loops.0.ti"', "refuses -1"),
    ({"parameters": {"fast": {"loops.0.kp": [2.0, 2.0]}}}, "tune.parameters.fast.loops.0.kp",
     "empty range"),
    ({"parameters": {"fast": {"loops.0.kp": {"low": 0.0, "high": 2.0, "log": True}}}},
     "tune.parameters.fast.loops.0.kp", "log = true needs low > 0"),
    ({"scenarios": ["step"]}, "tune.scenarios.0", "held out"),
    ({"seeds": [0, 0]}, "tune.seeds", "listed twice"),
    ({"budget": 4}, "tune.budget", "fewer than one generation"),
    ({"constraints": [{"metric": "IAVU"}]}, "tune.constraints.0", "exactly one of"),
    ({"constraints": [{"metric": "IAVU", "max": 2.0, "scenarios": ["trian"]}]},
     "tune.constraints.0.scenarios.0", "did you mean 'train'"),
])
def test_bad_tune_section_names_the_key(tmp_path, tune, key, message):
    path = write_study(tmp_path / "bad.toml", tuned_study(**tune))
    with pytest.raises(acstudy.StudyError) as error:
        acstudy.validate(path)
    line = next(line for line in str(error.value).splitlines() if f": {key}: " in line)
    assert message in line


def test_a_constraint_bounds_only_the_scenarios_it_names(tmp_path):
    """A second training step 1.25 times as large (inside the input limits for kp <= 1.6):
    IAVU there is 1.25 (2 kp - 1). Bounding IAVU <= 2 on "train" only leaves the optimum at
    kp* = 1.5 (the large step's IAVU 2.5 then); on both it would be kp 1.3. J is IAE / the
    baseline's on each, 1 / kp for either step size."""
    study = tuned_study(scenarios=["train", "large"], constraints=[
        {"metric": "IAVU", "signal": "u", "max": IAVU_MAX, "scenarios": ["train"]}])
    study["scenarios"]["large"] = copy.deepcopy(study["scenarios"]["train"])
    study["scenarios"]["large"]["references"]["y"]["steps"] = [[1.0, 1.25]]
    tuning = acstudy.tune(write_study(tmp_path / "s.toml", study), out=tmp_path / "out")
    best = tuning.tuned["fast"]
    assert best.feasible
    assert best.params["loops.0.kp"] == pytest.approx(KP_STAR, rel=0.03)
    assert best.J == pytest.approx(1 / best.params["loops.0.kp"], rel=0.03)


def test_constraint_on_a_metric_the_runs_lack(tmp_path):
    study = tuned_study(constraints=[{"metric": "min_SH", "min": 2.0}])
    with pytest.raises(acstudy.StudyError, match=r"tune\.constraints\.0\.metric: no metric "
                                                 r"'min_SH'.*IAVU"):
        acstudy.tune(write_study(tmp_path / "s.toml", study), out=tmp_path / "out")


def test_bad_params_file_names_the_key(tmp_path):
    study = tuned_study()
    (tmp_path / "fast.toml").write_text('[params]\n"loops.2.kp" = 1.0\n')
    study["controllers"]["fast"]["params_file"] = "fast.toml"
    with pytest.raises(acstudy.StudyError, match=r"controllers\.fast\.params_file: .*"
                                                 r"'loops\.2\.kp'"):
        acstudy.validate(write_study(tmp_path / "s.toml", study))
    study["controllers"]["fast"]["params_file"] = "../fast.toml"
    with pytest.raises(acstudy.StudyError, match=r"params_file: .*outside the study's folder"):
        acstudy.validate(write_study(tmp_path / "s.toml", study))


def test_cli_without_a_tune_section(tmp_path, capsys):
    study = tuned_study()
    del study["tune"]
    assert main(["tune", str(write_study(tmp_path / "s.toml", study)), "-o",
                 str(tmp_path / "out")]) == 2
    assert "tune: no [tune] section" in capsys.readouterr().err


def test_the_results_hold_the_included_params_files_and_their_history(tmp_path):
    """A run (no tuning in its results) copies each included params file and the history.csv
    beside it into results/included/, and the report's tuning section names that copy."""
    from conftest import small_study, write_study
    from acstudy.runner import run_study
    tuned = tmp_path / "tuned"
    tuned.mkdir()
    record = ('[params]\n"loops.0.kp" = 2.5\n\n[tuning]\ncontroller = "slow"\nJ = 0.9\n'
              'evaluations = 4\n')
    (tuned / "slow.toml").write_text(record)
    (tuned / "history.csv").write_text("controller,evaluation,J\nslow,1,0.9\n")
    data = small_study(run={"seeds": [0], "scenarios": ["step"]})
    data["controllers"]["slow"]["params_file"] = "tuned/slow.toml"
    data["scenarios"]["train"] = dict(data["scenarios"]["step"])
    data["tune"] = {"scenarios": ["train"], "budget": 10,
                    "parameters": {"slow": {"loops.0.kp": {"low": 0.5, "high": 4.0}}}}
    path = write_study(tmp_path / "s.toml", data)
    run_study(path, tmp_path / "out")
    results = tmp_path / "out" / "small"
    assert (results / "included" / "tuned" / "slow.toml").read_text() == record
    assert (results / "included" / "tuned" / "history.csv").read_text().startswith("controller")
    report = (results / "report.md").read_text()
    assert "`included/tuned/history.csv` in these results" in report
