"""studies/comparison.toml, the flagship comparison: it declares every controller family, the
five scored scenarios and a training scenario held out from them (fast); its runs keep the
plant's declared actuator slews and every run succeeds or fails with a stated reason that the
report lists (slow: the whole study, or the results named by $ACSTUDY_COMPARISON_RESULTS).
"""

import json
import os
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import acstudy
from acstudy.clutch import ENGAGED

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "studies" / "comparison.toml"
SCORED = {"global-tracking", "air-flow-pulse", "full-envelope", "sc03", "clutch-cycling"}


@pytest.fixture(scope="module")
def declared():
    return tomllib.loads(STUDY.read_text(encoding="utf-8"))


def family(decl: dict) -> str:
    """The controller family a declaration belongs to, from its plugin and params."""
    params = decl.get("params", {})
    if decl["plugin"] == "pid":
        options = params.get("decoupler") == "static" and "schedule" in params and all(
            loop.get("measurement_filter") and loop.get("setpoint_weight")
            for loop in params["loops"])
        return "pid-all" if options else "pid"
    if decl["plugin"] == "hinf-lpv":
        if params.get("synthesis") == "polytopic":
            return "hinf-tp"
        return "hinf-lpv-rate" if params.get("lyapunov") == "affine" else "hinf-lpv"
    return decl["plugin"]


def test_study_validates_with_every_family_and_a_held_out_training_split(declared):
    run_ids = acstudy.validate(STUDY)
    controllers = declared["controllers"]
    families = {family(decl) for decl in controllers.values()}
    assert families == {"pid", "pid-all", "hinf-lpv", "hinf-lpv-rate", "hinf-tp",
                        "switched-lpv", "smc", "nmpc", "hinf-descriptor"}
    assert [n for n, c in controllers.items() if c.get("baseline")] == ["pid"]
    assert declared["plant"]["plugin"] == "vcc-switched"  # clutch cycling needs its clutch
    scored, training = set(declared["run"]["scenarios"]), set(declared["tune"]["scenarios"])
    assert scored == SCORED and training and not scored & training
    assert training <= set(declared["scenarios"])
    seeds = declared["run"]["seeds"]
    assert len(seeds) == 5
    ranked = [n for n, c in controllers.items() if "run_on" not in c]
    swept = {n: c for n, c in controllers.items() if "sweep" in c}
    assert set(ranked) | set(swept) == set(controllers)
    points = sum(len(next(iter(c["sweep"].values()))) for c in swept.values())
    assert len(run_ids) == len(ranked) * len(scored) * len(seeds) + points
    # the sweeps run on one scenario and seed, each through its ranked controller's params
    for name, decl in swept.items():
        assert decl["run_on"] == {"scenarios": ["global-tracking"], "seeds": [0]}, name
        assert family(decl) in {family(controllers[r]) for r in ranked}, name
    assert not any(f"--{s}--" in r for s in training for r in run_ids)
    # one protocol for every family: each ranked controller is tuned but the untuned nmpc
    assert set(declared["tune"]["parameters"]) == set(ranked) - {"nmpc"}
    # every tuned controller includes a params file whose paths are the ones [tune] frees, or
    # none when no candidate of its tuning met the constraints (the tuning's history)
    history = pd.read_csv(STUDY.parent / "tuned" / "comparison" / "history.csv")
    for name, free in declared["tune"]["parameters"].items():
        feasible = history.loc[history["controller"] == name, "feasible"]
        assert len(feasible), name
        if "params_file" not in controllers[name]:
            assert not feasible.any(), name
            continue
        assert feasible.any(), name
        values = tomllib.loads((STUDY.parent / controllers[name]["params_file"]).read_text())
        assert set(values["params"]) == set(free), name
        record = values.get("tuning")
        if record is not None:  # written by acstudy tune: trained on the split declared here
            assert set(record["training_scenarios"]) == training
            assert set(record["scored_scenarios"]) == scored


def slew_violations(trace: pd.DataFrame, slews: dict[str, float], clutch_input: str,
                    sample_time: float) -> dict[str, float]:
    """Per slewed input, the largest |du/dt| over the run in excess of its slew (rpm/s, %/s),
    leaving out the samples where a released clutch sets its input to 0 (a stop, applied at
    once by the loop)."""
    stopped = trace[f"internal/{ENGAGED.name}"].to_numpy() == 0.0 \
        if f"internal/{ENGAGED.name}" in trace else np.zeros(len(trace), bool)
    excess = {}
    for name, slew in slews.items():
        u = trace[f"input/{name}"].to_numpy()
        rate = np.abs(np.diff(u)) / sample_time
        if name == clutch_input:
            rate = rate[~(stopped[1:] & (u[1:] == 0.0))]
        excess[name] = float(rate.max(initial=0.0) - slew)
    return excess


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """The study's results: $ACSTUDY_COMPARISON_RESULTS (a results directory of this study), or
    a run of the whole study with two workers (hours on a shared 2-core machine)."""
    given = os.environ.get("ACSTUDY_COMPARISON_RESULTS")
    if given:
        return Path(given)
    out = tmp_path_factory.mktemp("comparison")
    acstudy.run(STUDY, out=out, jobs=2)
    return out / "comparison"


@pytest.mark.slow
def test_every_run_keeps_the_slews_or_fails_with_a_stated_reason(results, declared):
    from acstudy_vcc.switched_parameters import SwitchedParams
    from acstudy_vcc.switched_plant import switched_signals

    signals = switched_signals(SwitchedParams.model_validate(declared["plant"]["params"]))
    slews = signals.slew_limits()
    assert slews == {"Nc": 500.0, "alpha": 10.0}
    manifest = json.loads((results / "manifest.json").read_text())
    report = (results / "report.md").read_text(encoding="utf-8")
    # every controller on every scored scenario (results of fewer seeds are read as they are)
    assert {r["run_id"] for r in manifest["runs"]} <= set(acstudy.validate(STUDY))
    ranked = [n for n, c in declared["controllers"].items() if "run_on" not in c]
    assert {(r["controller"], r["scenario"]) for r in manifest["runs"]
            if r["controller"] in ranked} == {(c, s) for c in ranked for s in SCORED}
    for run in manifest["runs"]:
        if run["status"] != "ok":
            assert run.get("reason"), run["run_id"]
            assert run["run_id"] in report  # the report's table of failed runs
            continue
        sample_time = declared["scenarios"][run["scenario"]]["sample_time"]
        trace = pd.read_parquet(results / run["trace"])
        excess = slew_violations(trace, slews, signals.roles.clutch.input, sample_time)
        assert all(e <= 1e-6 * slews[n] for n, e in excess.items()), (run["run_id"], excess)
    # nmpc predicts with the switched plant's running mode and runs every scenario
    nmpc = [r for r in manifest["runs"] if r["controller"] == "nmpc"]
    assert nmpc and all(r["status"] == "ok" for r in nmpc)


@pytest.mark.slow
def test_start_ups_and_sc03_keep_superheat(results):
    """Clutch cycling: after every start-up SH comes within 1 K of its reference and holds there
    10 s (startup_reach finite), and after the first 30 s no engaged stretch has SH below 1 K
    for more than 5 s; SC03 closed loop: SH stays above 1 K. Every ok run of every controller."""
    metrics = pd.read_parquet(results / "metrics.parquet")
    clutch = metrics[metrics["scenario"] == "clutch-cycling"].set_index(["run_id", "metric"])
    runs = clutch.index.get_level_values("run_id").unique()
    assert len(runs) >= 9  # every ranked controller
    for run_id in runs:
        assert clutch.loc[(run_id, "startups"), "value"] >= 6, run_id
        assert np.isfinite(clutch.loc[(run_id, "startup_reach"), "value"]), run_id
        assert clutch.loc[(run_id, "longest_low"), "value"] <= 5.0, run_id
    sc03 = metrics[(metrics["scenario"] == "sc03") & (metrics["metric"] == "min_SH")]
    assert len(sc03) >= 9 and (sc03["value"] > 1.0).all(), sc03.nsmallest(3, "value")


def test_report_reads_the_included_params_files_where_the_results_hold_no_tuning(tmp_path):
    """A results directory that `acstudy tune` did not write (a fresh install's run): the tuning
    section takes J, evaluations and values from the params files' [tuning] records."""
    from acstudy.report_tuning import tuning_section
    study_dir = tmp_path / "studies"
    (study_dir / "tuned").mkdir(parents=True)
    (study_dir / "tuned" / "pid.toml").write_text(
        '[params]\n"loops.0.tau_c" = 3.25\n\n[tuning]\ncontroller = "pid"\nJ = 0.875\n'
        'evaluations = 10\n')
    (study_dir / "tuned" / "history.csv").write_text("controller,evaluation,J\npid,1,1.0\n")
    (study_dir / "tuned" / "smc.toml").write_text('[params]\n"surfaces.SH.pole" = 0.1\n')
    manifest = {"study_file": str(study_dir / "s.toml"), "scenarios": {"steps": {}}}
    declaration = {
        "tune": {"parameters": {"pid": {}, "smc": {}}, "scenarios": ["train"], "seeds": [0],
                 "budget": 10, "optimizer": "differential-evolution", "constraints": [
                     {"metric": "min_SH", "signal": "SH", "min": 2.0, "scenarios": ["train"]}]},
        "controllers": {"pid": {"params_file": "tuned/pid.toml"},
                        "smc": {"params_file": "tuned/smc.toml"}}}
    text = "\n".join(tuning_section(tmp_path / "results", manifest, declaration))
    assert "| `pid` | 0.875 | 10 | loops.0.tau_c = 3.25 | `tuned/pid.toml` |" in text
    assert "| `smc` | — | — | none recorded (e.g. no candidate met the constraints): its declared " \
        "params |" in text  # its file has no [tuning] record
    assert "`tuned/history.csv` beside the study file" in text
    assert "held out from the scenarios ranked here (`steps`)" in text
    assert "min_SH of SH >= 2 on `train`; at most 10 evaluations" in text
