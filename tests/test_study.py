"""Study file validation: a corpus of malformed files, each exit 2 with the key path named."""

import copy
import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import small_study, write_study

from acstudy.cli import main
from acstudy.plugins import default_registry
from acstudy.errors import StudyError
from acstudy.study import load_study
from acstudy.studyfile import parse_toml

ROOT = Path(__file__).resolve().parents[1]

STUDIES = sorted((Path(__file__).resolve().parents[1] / "studies").glob("*.toml"))


def _mutate(change):
    data = small_study()
    change(data)
    return data


def _set(path, value):
    def change(data):
        target = data
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value
    return change


MALFORMED = {
    "unknown-key": (_set(["scenarios", "step", "durration"], 5.0), "scenarios.step.durration",
                    "unknown key (did you mean 'duration'?)"),
    "unknown-top-level-key": (_set(["senarios"], {}), "senarios",
                              "unknown key (did you mean 'scenarios'?)"),
    "wrong-type": (_set(["scenarios", "step", "duration"], "long"), "scenarios.step.duration",
                   "valid number"),
    "number-as-string": (_set(["scenarios", "step", "duration"], "600"),
                         "scenarios.step.duration", "Input should be a valid number (got '600')"),
    "bool-as-number": (_set(["scenarios", "step", "sample_time"], True),
                       "scenarios.step.sample_time", "Input should be a valid number (got True)"),
    "bool-as-seed": (_set(["run", "seeds"], [True, 0]), "run.seeds.0",
                     "Input should be a valid integer (got True)"),
    "string-as-initial": (_set(["scenarios", "step", "initial"], {"y": "0"}),
                          "scenarios.step.initial.y", "Input should be a valid number (got '0')"),
    "plugin-number-as-string": (_set(["controllers", "pi", "params", "loops", 0, "tau_c"], "20"),
                                "controllers.pi.params.loops.0.tau_c",
                                "Input should be a valid number (got '20')"),
    "plugin-bool-as-number": (_set(["controllers", "slow", "params", "loops", 0, "kp"], False),
                              "controllers.slow.params.loops.0.kp",
                              "Input should be a valid number (got False)"),
    "pid-unknown-output": (_set(["controllers", "pi", "params", "loops", 0, "output"], "Y"),
                           "controllers.pi.params.loops.0.output",
                           "the plant has no output 'Y' (it has: y) (did you mean 'y'?)"),
    "pid-input-twice": (_set(["controllers", "pi", "params", "loops"],
                             [{"output": "y", "input": "u", "kp": 1.0, "ti": 1.0}] * 2),
                        "controllers.pi.params.loops.1.input",
                        "input 'u' is already driven by controllers.pi.params.loops.0.input"),
    "negative-duration": (_set(["scenarios", "step", "duration"], -5.0),
                          "scenarios.step.duration", "greater than 0"),
    "unknown-plugin": (_set(["controllers", "pi", "plugin"], "pdi"), "controllers.pi.plugin",
                       "no controller plugin named 'pdi'"),
    "unknown-plugin-did-you-mean": (_set(["controllers", "pi", "plugin"], "pdi"),
                                    "controllers.pi.plugin", "(did you mean 'pid'?)"),
    "unknown-plugin-param": (_set(["controllers", "pi", "params", "loops", 0, "tii"], 2.0),
                             "controllers.pi.params.loops.0.tii",
                             "unknown key (did you mean 'ti'?)"),
    "missing-plant": (lambda d: d.pop("plant"), "plant", "required key is missing"),
    "undeclared-scenario": (_set(["run", "scenarios"], ["step", "ramp"]), "run.scenarios.1",
                            "'ramp' is not declared"),
    "undeclared-controller": (_set(["run", "controllers"], ["pid"]), "run.controllers.0",
                              "'pid' is not declared"),
    "bad-signal-params": (_set(["scenarios", "step", "references", "y"],
                               {"kind": "pulse", "base": 0.0, "amplitude": 1.0, "period": 10.0,
                                "width": 20.0}),
                          "scenarios.step.references.y", "must not exceed period"),
    "signal-param-key-path": (_set(["scenarios", "step", "references", "y"],
                                   {"kind": "sine", "amplitude": 1.0, "period": 10.0,
                                    "phse": 1.0}),
                              "scenarios.step.references.y.phse",
                              "unknown key (did you mean 'phase'?)"),
    "bad-signal-kind": (_set(["scenarios", "step", "references", "y"], {"kind": "sin"}),
                        "scenarios.step.references.y.kind",
                        "no signal plugin named 'sin' (installed: constant, pulse, ramps, "),
    "bad-signal-kind-did-you-mean": (_set(["scenarios", "step", "references", "y"],
                                          {"kind": "sin"}),
                                     "scenarios.step.references.y.kind", "(did you mean 'sine'?)"),
    "signal-without-kind": (_set(["scenarios", "step", "references", "y"], {"value": 1.0}),
                            "scenarios.step.references.y.kind", "required key is missing"),
    "unknown-output": (_set(["scenarios", "step", "references", "T"],
                            {"kind": "constant", "value": 1.0}),
                       "scenarios.step.references.T", "the plant has no output 'T'"),
    "bad-plugin-params": (_set(["controllers", "pi", "params"], {"loops": [{"output": "y"}]}),
                          "controllers.pi.params.loops.0.input", "required key is missing"),
    "bad-plant-params": (_set(["plant", "params", "A"], [[1.0, 2.0]]), "plant.params",
                         "A has shape (1, 2), expected (1, 1)"),
    "two-baselines": (_set(["controllers", "slow", "baseline"], True), "controllers",
                      "only one baseline"),
    "schema-version": (_set(["schema"], 3), "schema", "Input should be 1 or 2"),
    "unknown-metric": (_set(["metrics"], {"iea": {}}), "metrics.iea",
                       "no metric plugin named 'iea'"),
    "metric-param-key-path": (_set(["metrics"], {"settling_time": {"band_fracton": 0.02}}),
                              "metrics.settling_time.band_fracton",
                              "unknown key (did you mean 'band_fraction'?)"),
    "undeclared-scenario-did-you-mean": (_set(["run", "scenarios"], ["stpe"]),
                                         "run.scenarios.0", "(did you mean 'step'?)"),
    "unknown-output-did-you-mean": (_set(["scenarios", "step", "noise", "yy"], {"std": 0.1}),
                                    "scenarios.step.noise.yy", "(did you mean 'y'?)"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_study_exit_2_with_key_path(case, tmp_path, capsys):
    change, key_path, expected = MALFORMED[case]
    path = write_study(tmp_path / f"{case}.toml", _mutate(change))
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err
    assert f": {key_path}: " in err, err
    assert expected in err, err
    assert "Traceback" not in err


@pytest.mark.parametrize("path", STUDIES, ids=lambda p: p.name)
def test_every_shipped_study_validates(path):
    study = load_study(path, default_registry())
    assert study.runs and study.decl.name == path.stem


def test_integers_are_accepted_for_floats(tmp_path):
    data = small_study()
    data["scenarios"]["step"].update(duration=20, sample_time=1, initial={"y": 0})
    data["controllers"]["pi"]["params"]["loops"][0].update(kp=2, ti=2, tau_c=20)
    study = load_study(write_study(tmp_path / "ints.toml", data), default_registry())
    loop = study.params["controllers.pi"].loops[0]
    assert (study.decl.scenarios["step"].duration, loop.kp) == (20.0, 2.0)
    assert type(study.decl.scenarios["step"].duration) is float and type(loop.tau_c) is float


def test_toml_syntax_error(tmp_path, capsys):
    path = tmp_path / "broken.toml"
    path.write_text('schema = 1\nname = "x"\n[plant\nplugin = "lti"\n')
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "TOML syntax error" in err and "line 3" in err and str(path) in err


def test_model_ref_to_undeclared_model(tmp_path, capsys):
    # a controller param typed ModelRef must name a declared [models.X]
    from pydantic import BaseModel

    from acstudy import ModelRef, hookimpl
    from acstudy.plugins import load_registry
    from acstudy.study import StudyError, validate_study

    class Params(BaseModel):
        model: ModelRef

    class Plugin:
        @staticmethod
        @hookimpl
        def acstudy_register_controllers(register):
            register("needs-model", lambda p, c: None, params=Params)

    registry = load_registry(extra=(("needs-model", Plugin),))
    data = small_study()
    data["controllers"]["pi"] = {"plugin": "needs-model", "params": {"model": "tp"}}
    with pytest.raises(StudyError) as info:
        validate_study(data, tmp_path / "s.toml", registry)
    assert ("controllers.pi.params.model",
            "names model 'tp', which is not declared (declared models: none)") in \
        info.value.errors


def test_run_matrix_expansion(study_file):
    study = load_study(study_file, default_registry())
    assert [r.run_id for r in study.runs] == [
        "pi--step--seed0", "pi--step--seed1", "slow--step--seed0", "slow--step--seed1"]
    assert study.baseline == "pi"


def test_resolved_study_fills_defaults(study_file):
    study = load_study(study_file, default_registry())
    resolved = study.resolved()
    loop = resolved["controllers"]["pi"]["params"]["loops"][0]
    assert loop["derivative_filter"] == 10.0 and loop["td"] == 0.0
    assert set(resolved["metrics"]) >= {"iae", "itae", "iavu", "settling_time"}


def test_cli_invalid_study_is_not_run(tmp_path):
    data = small_study()
    data["scenarios"]["step"]["duration"] = -1.0
    path = write_study(tmp_path / "bad.toml", data)
    result = subprocess.run([sys.executable, "-m", "acstudy.cli", "run", str(path), "-o",
                             str(tmp_path / "out")], capture_output=True, text=True)
    assert result.returncode == 2
    assert "scenarios.step.duration" in result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "out").exists()


def test_schema_command(capsys):
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema["additionalProperties"] is False
    assert {"schema", "name", "plant", "controllers", "scenarios"} <= set(schema["required"])


def test_every_shipped_study_is_at_the_current_schema():
    from acstudy.studyfile import SCHEMA
    for path in sorted((ROOT / "studies").glob("*.toml")):
        assert parse_toml(path)["schema"] == SCHEMA, path.name


def test_a_schema_1_file_is_read_with_a_warning_naming_the_change(tmp_path):
    data = copy.deepcopy(small_study())
    data["schema"] = 1
    path = write_study(tmp_path / "old.toml", data)
    with pytest.warns(FutureWarning, match="schema 1 is read for one more release; schema 2 "
                                           "declares measurement noise"):
        load_study(path, default_registry())


def test_a_failing_schema_1_file_is_told_what_changed_since(tmp_path):
    data = copy.deepcopy(small_study())
    data["schema"] = 1
    data["name"] = "not a name"
    path = write_study(tmp_path / "old.toml", data)
    with pytest.raises(StudyError) as error:
        load_study(path, default_registry())
    assert "name:" in str(error.value)
    assert f"{path}: schema: schema 2 declares measurement noise" in str(error.value)
