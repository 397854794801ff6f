"""The Python API (acstudy.run, load, validate, Results) on lti-demo and small LTI studies,
checked against the files the runner wrote read independently (json, pyarrow), the plant's
declared signals, closed forms and python-control; and the results lock without fcntl."""

import copy
import gc
import io
import json
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import tomli_w
from conftest import small_study, write_study

import acstudy
from acstudy import Linearization
from acstudy.cli import main
from acstudy.plugins import default_registry
from acstudy.study import load_study

ROOT = Path(__file__).resolve().parents[1]
LTI_DEMO = ROOT / "studies" / "lti-demo.toml"


@pytest.fixture(scope="module")
def lti_demo(tmp_path_factory):
    return acstudy.run(str(LTI_DEMO), out=tmp_path_factory.mktemp("api") / "results")


def _lti_plant():
    """The lti-demo plant, built from its validated params through the registry."""
    study = load_study(LTI_DEMO, default_registry())
    component = default_registry().get("plant", study.decl.plant.plugin)
    return component, study.params["plant"]


def test_metrics_pivot_to_j_per_controller_as_the_run_records_give_it(lti_demo):
    metrics = lti_demo.metrics
    J = metrics[metrics["metric"] == "J"].pivot_table(index="controller", columns="scenario",
                                                     values="value", aggfunc="mean")
    assert J.loc["pid-simc"].to_numpy() == pytest.approx([1.0, 1.0])  # the baseline
    # J recomputed from the raw values of the run records: relative IAE, ITAE, IAVU (each the
    # mean over its signals of value / baseline value, same scenario and seed), weighted
    records = [json.loads(p.read_text()) for p in (lti_demo.directory / "runs").glob("*.json")]
    weights = tomllib.loads((lti_demo.directory / "study.toml").read_text())["index"]
    value = {(r["controller"], r["scenario"], r["seed"], m["metric"], m["signal"]): m["value"]
             for r in records for m in r["metrics"]}
    for (controller, scenario), expected in J.stack().items():
        per_seed = []
        for seed in (0, 1):
            relative = {name: np.mean([v / value[("pid-simc", scenario, seed, name, s)]
                                       for (c, sc, se, m, s), v in value.items()
                                       if (c, sc, se, m) == (controller, scenario, seed, name)])
                        for name in weights}
            per_seed.append(sum(weights[n] * relative[n] for n in weights) / sum(
                weights.values()))
        assert expected == pytest.approx(np.mean(per_seed), rel=1e-12), (controller, scenario)
    stored = pq.read_table(lti_demo.directory / "metrics.parquet").to_pandas()
    pd.testing.assert_frame_equal(stored, metrics)
    relative = lti_demo.relative
    assert set(relative["metric"]) >= {"IAE", "ITAE", "IAVU", "J"}
    assert "value" not in relative and relative["relative"].notna().all()


def test_runs_list_every_run_of_the_study(lti_demo):
    expected = acstudy.validate(LTI_DEMO)
    assert tuple(lti_demo.runs["run_id"]) == expected and len(expected) == 2 * 2 * 2
    assert (lti_demo.runs["status"] == "ok").all() and lti_demo.failed == {}
    assert lti_demo.runs["reason"].isna().all()
    assert acstudy.load(lti_demo.directory).runs.equals(lti_demo.runs)


def test_a_trace_has_the_plants_declared_units(lti_demo):
    trace = lti_demo.trace("pid-simc--steps--seed0")
    component, params = _lti_plant()
    signals = component.plant_signals(params)
    units = trace.attrs["units"]
    assert units["time"] == "s" and trace.index.name == "time"
    for kind, groups in (("outputs", ("output", "measurement", "reference")),
                         ("inputs", ("input", "command")), ("disturbances", ("disturbance",))):
        for signal in getattr(signals, kind):
            for group in groups:
                assert units[f"{group}/{signal.name}"] == signal.unit, (group, signal.name)
    assert set(units) == {"time", *trace.columns}
    # 600 s at 0.5 s: 1201 samples; the values are the parquet file's
    assert trace.index.to_numpy() == pytest.approx(np.arange(1201) * 0.5)
    stored = pq.read_table(lti_demo.directory / "traces" / "pid-simc--steps--seed0.parquet")
    assert trace["output/y1"].to_numpy().tolist() == stored.column("output/y1").to_pylist()
    assert trace["reference/y1"].iloc[-1] == 1.0  # the step of the study file


@pytest.mark.skipif(not hasattr(Linearization, "to_statespace"),
                    reason="needs Linearization.to_statespace()")
def test_the_lti_linearization_as_statespace_has_the_plants_dc_gain():
    import control
    component, params = _lti_plant()
    plant = component.factory(params)
    point = plant.trim({"y1": 0.4, "y2": -0.2})
    system = plant.linearize(point).to_statespace()
    assert isinstance(system, control.StateSpace)
    assert system.output_labels == ["y1", "y2"]
    gain = control.dcgain(system)
    by_name = dict(zip(system.input_labels, gain.T))
    G = np.column_stack([by_name["v1"], by_name["v2"]])  # from the pump voltages
    Gd = np.column_stack([by_name["q1"], by_name["q2"]])  # from the inflows
    declared = tomllib.loads(LTI_DEMO.read_text())["plant"]["params"]
    A, B, C, D, Bd, Dd = (np.array(declared[k]) for k in ("A", "B", "C", "D", "Bd", "Dd"))
    assert G == pytest.approx(-C @ np.linalg.solve(A, B) + D, rel=1e-12)
    assert Gd == pytest.approx(-C @ np.linalg.solve(A, Bd) + Dd, rel=1e-12)
    # the plant's own steady state: its trim inputs give the trim outputs through that gain
    assert G @ point.inputs == pytest.approx([0.4, -0.2], rel=1e-9)


def test_trace_plot_draws_the_stored_traces_without_a_display(lti_demo):
    figure = lti_demo.plot(controller="pid-aggressive", scenario="steps")
    axes = figure.axes
    assert [ax.get_ylabel() for ax in axes] == ["output/y1 [V]", "output/y2 [V]"]
    trace = lti_demo.trace("pid-aggressive--steps--seed1")
    drawn = {(line.get_label(), line.get_linestyle()): line.get_ydata() for line in axes[1].lines}
    assert len(axes[1].lines) == 4  # two seeds, each output and its reference (dashed)
    assert drawn[("pid-aggressive--steps--seed1", "-")].tolist() == \
        trace["output/y2"].tolist()
    figure.savefig(buffer := io.BytesIO(), format="png")
    assert buffer.getvalue()[:4] == b"\x89PNG"
    inputs = lti_demo.plot(["pid-simc--steps--seed0"], signals=["v1", "disturbance/q1"])
    assert [ax.get_ylabel() for ax in inputs.axes] == ["input/v1 [V]", "disturbance/q1 [cm^3/s]"]
    with pytest.raises(ValueError, match="no column 'v3'"):
        lti_demo.plot("pid-simc--steps--seed0", signals=["v3"])
    with pytest.raises(KeyError, match="did you mean 'pid-simc'"):
        lti_demo.plot(controller="pid-simk")


def test_report_and_design_read_what_the_run_wrote(lti_demo):
    assert lti_demo.report() == (lti_demo.directory / "report.md").read_text()
    records = [json.loads(p.read_text()) for p in (lti_demo.directory / "runs").glob("*.json")]
    hand = [r["design"] for r in records if r["controller"] == "pid-aggressive"]
    assert hand and all(d == hand[0] for d in hand)
    assert lti_demo.design("pid-aggressive") == hand[0]
    for loop in ("y1 -> v1", "y2 -> v2"):  # the declared kp 3 V/V and ti 30 s, as run
        assert hand[0][f"{loop}: kc [V/V]"] == 3.0 and hand[0][f"{loop}: ti [s]"] == 30.0
    with pytest.raises(KeyError, match="no controller 'pi'"):
        lti_demo.design("pi")


def test_design_is_the_recorded_summary_and_asks_for_the_scenario_when_they_differ(lti_demo,
                                                                                    tmp_path):
    manifest = json.loads((lti_demo.directory / "manifest.json").read_text())
    for run in manifest["runs"]:
        if run["controller"] == "pid-aggressive":
            run["design"] = {"gamma": 1.5 if run["scenario"] == "steps" else 2.5, "order": 4.0}
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    results = acstudy.load(tmp_path)
    assert results.design("pid-aggressive", "inflow-pulse") == {"gamma": 2.5, "order": 4.0}
    with pytest.raises(ValueError, match="different designs on scenarios steps, inflow-pulse"):
        results.design("pid-aggressive")


def _small(**overrides):
    data = small_study(**overrides)
    data["run"] = {"seeds": [0]}
    return data


def test_toml_text_and_dict_run_as_the_study_file_does(tmp_path):
    data = _small()
    text = "# declared in Python\n" + tomli_w.dumps(data)
    from_file = acstudy.run(write_study(tmp_path / "small.toml", data), out=tmp_path / "file")
    from_text = acstudy.run(text, out=tmp_path / "text")
    from_dict = acstudy.run(data, out=tmp_path / "dict")
    assert (from_text.directory / "source.toml").read_text() == text  # comments kept
    assert tomllib.loads((from_dict.directory / "source.toml").read_text()) == data
    manifest = json.loads((from_dict.directory / "manifest.json").read_text())
    assert manifest["study_file"] == str(from_dict.directory / "source.toml")
    def quality(results):  # every metric but the wall-clock time ratio
        return results.metrics.query("metric != 'time_ratio'")["value"]
    for results in (from_text, from_dict):
        pd.testing.assert_series_equal(quality(results), quality(from_file))
    # PI on a first-order plant: no steady-state error at the end of the step (noise is on
    # the measurement only)
    y = from_dict.trace("pi--step--seed0")["output/y"]
    assert y.iloc[-1] == pytest.approx(1.0, abs=0.01)


def test_failed_runs_are_results_with_their_reasons(tmp_path):
    data = _small()
    untrimmable = copy.deepcopy(data["scenarios"]["step"]) | {"initial": {"y": 0.0, "u": 0.0}}
    timed_out = copy.deepcopy(data["scenarios"]["step"]) | {"wall_time_limit": 1e-9}
    data["scenarios"] |= {"untrimmable": untrimmable, "timed-out": timed_out}
    results = acstudy.run(data, out=tmp_path)
    assert results.runs.set_index("run_id")["status"].to_dict() == {
        "pi--step--seed0": "ok", "slow--step--seed0": "ok",
        "pi--untrimmable--seed0": "failed", "slow--untrimmable--seed0": "failed",
        "pi--timed-out--seed0": "failed", "slow--timed-out--seed0": "failed"}
    assert "trim needs 1 targets" in results.failed["pi--untrimmable--seed0"]
    assert results.failed["slow--timed-out--seed0"] == "wall-time limit of 1e-09 s exceeded"
    with pytest.raises(ValueError, match="failed before simulating"):
        results.trace("pi--untrimmable--seed0")
    assert results.trace("pi--timed-out--seed0").index.max() < 1.0  # stopped at once



def test_a_study_in_use_is_neither_overwritten_nor_run(tmp_path):
    from acstudy.results import lock_results
    with lock_results(tmp_path / "small"):  # as another acstudy process would hold it
        with pytest.raises(acstudy.ResultsBusy, match="in use by another acstudy process"):
            acstudy.run(_small(), out=tmp_path)
    assert sorted(p.name for p in (tmp_path / "small").iterdir()) == [".lock"]

def test_validate_raises_the_clis_message(tmp_path, capsys):
    data = _small()
    data["controllers"]["pi"]["params"]["loops"][0]["kp"] = "fast"
    data["scenarios"]["step"]["duration"] = -1.0
    path = write_study(tmp_path / "bad.toml", data)
    assert main(["validate", str(path)]) == 2
    printed = capsys.readouterr().err.rstrip("\n")
    with pytest.raises(acstudy.StudyError) as from_path:
        acstudy.validate(path)
    assert str(from_path.value) == printed
    assert printed.startswith(f"{path}: ") and len(printed.splitlines()) >= 1
    with pytest.raises(acstudy.StudyError) as from_dict:
        acstudy.validate(data)
    assert str(from_dict.value) == printed.replace(str(path), "<dict>")
    with pytest.raises(acstudy.StudyError, match=r"^<string>: \(top level\): TOML syntax"):
        acstudy.validate("name = 'x'\nplant = {")
    with pytest.raises(acstudy.StudyError):  # nothing is written for an invalid study
        acstudy.run(data, out=tmp_path / "out")
    assert not (tmp_path / "out").exists()
    assert acstudy.validate(_small()) == ("pi--step--seed0", "slow--step--seed0")


def test_version_and_bare_command(capsys):
    from importlib.metadata import version
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"acstudy {version('acstudy')}"
    assert main([]) == 0
    help_text = capsys.readouterr().out
    assert help_text.startswith("usage: acstudy")
    for command in ("run", "tune", "validate", "schema", "params", "plugins", "view", "report"):
        assert f"    {command} " in help_text


def test_the_command_is_console_which_returns_mains_code_with_the_heap_frozen(monkeypatch,
                                                                               capsys):
    from importlib.metadata import entry_points

    from acstudy import cli
    (script,) = [e for e in entry_points(group="console_scripts") if e.name == "acstudy"]
    assert script.value == "acstudy.cli:console"
    monkeypatch.setattr(sys, "argv", ["acstudy", "validate", "no-such-study.toml"])
    assert gc.get_freeze_count() == 0
    try:
        assert cli.console() == cli.main(["validate", "no-such-study.toml"]) == 2
        assert gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()
    assert "no-such-study.toml" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["run", "tune", "validate", "schema", "params", "plugins",
                                     "view", "report"])
def test_every_command_help_is_plain_text_with_examples(command, capsys):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = capsys.readouterr().out
    assert "`" not in text and "example" in text
    assert f"\n  acstudy {command}" in text  # an example of the command itself
    if command in ("run", "tune", "validate"):
        assert text.splitlines()[0].endswith(" STUDY") and "STUDY  " in text
        assert "the study file (TOML" in text


LOCK_WITHOUT_FCNTL = """
import sys, time, types
import fcntl as posix
sys.modules["fcntl"] = None  # as where fcntl does not exist
import acstudy.api, acstudy.results
from acstudy.results import ResultsBusy, lock_results
if sys.argv[2] == "msvcrt":  # Windows' msvcrt, standing in (after the imports: subprocess
    # takes a platform with msvcrt for Windows): a lock on the file's first byte
    msvcrt = types.ModuleType("msvcrt")
    msvcrt.LK_NBLCK = 2
    def locking(fd, mode, nbytes):
        assert mode == msvcrt.LK_NBLCK and nbytes == 1
        posix.lockf(fd, posix.LOCK_EX | posix.LOCK_NB, nbytes)
    msvcrt.locking = locking
    sys.modules["msvcrt"] = msvcrt
try:
    with lock_results(sys.argv[1]):
        print("locked", flush=True)
        time.sleep(float(sys.argv[3]))
except ResultsBusy as exc:
    print("busy:", exc)
except OSError as exc:
    print("error:", exc)
"""


def test_the_package_imports_and_locks_without_fcntl(tmp_path):
    script = tmp_path / "lock.py"
    script.write_text(textwrap.dedent(LOCK_WITHOUT_FCNTL))

    def start(mode: str, hold: float):
        return subprocess.Popen([sys.executable, str(script), str(tmp_path / "out"), mode,
                                 str(hold)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
    neither = start("none", 0)
    out, err = neither.communicate(timeout=60)
    assert out.startswith("error: ") and "cannot lock the results directory: this " \
        "platform has neither fcntl (POSIX) nor msvcrt (Windows)" in out, err
    holder = start("msvcrt", 30)
    assert holder.stdout.readline().strip() == "locked"
    try:
        second = start("msvcrt", 0)
        out, err = second.communicate(timeout=60)
        assert out.startswith(f"busy: {tmp_path / 'out'}: in use by another acstudy process")
    finally:
        holder.kill()
        holder.communicate()
