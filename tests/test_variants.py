"""The variant axis: sampled variants (Latin hypercube, Sobol), validation of variant
declarations, and variants run end to end on a first-order plant against closed forms."""

import json

import numpy as np
import pandas as pd
import pytest
from conftest import small_study, write_study
from scipy import stats

from acstudy.plantsignals import Parameter, PlantSignals, Sensor, Signal
from acstudy.plugins import default_registry
from acstudy.runner import run_study
from acstudy.study import StudyError, load_study
from acstudy.variants import UncertaintyDecl, sample_variants

SIGNALS = PlantSignals(
    states=(Signal("x", "K"),), inputs=(Signal("u", "W"),),
    disturbances=(Signal("T_amb", "K", nominal=300.0),), outputs=(Signal("y", "K"),),
    sensors=(Sensor("y", 0.1),),
    parameters=(Parameter("ua", "W/K", 50.0, 10.0, 200.0), Parameter("eta", "-", 0.6, 0.1, 1.0)))


def _strata(values, cdf, n):
    """The stratum (0..n-1) of each value's probability."""
    return np.sort(np.floor(cdf(values) * n).astype(int))


@pytest.mark.parametrize("method", ["lhs", "sobol"])
def test_samples_fill_their_distributions(method):
    n = 64
    decl = UncertaintyDecl.model_validate({
        "samples": n, "method": method,
        "plant": {"ua": {"kind": "uniform", "low": 0.7, "high": 1.3, "relative": True},
                  "eta": {"kind": "normal", "std": 0.05, "low": 0.5, "high": 0.7}},
        "disturbances": {"T_amb": {"kind": "lognormal", "sigma": 0.02, "low": 290.0,
                                   "high": 310.0}},
        "bias": {"y": {"kind": "uniform", "low": -0.3, "high": 0.3}}})
    variants = sample_variants(decl, SIGNALS, study_seed=5)
    assert [v.name for v in variants][:3] == ["mc000", "mc001", "mc002"]
    ua = np.array([v.plant["ua"] for v in variants])
    eta = np.array([v.plant["eta"] for v in variants])
    amb = np.array([v.disturbances["T_amb"] for v in variants])
    bias = np.array([v.bias["y"] for v in variants])
    assert ua.min() >= 35.0 and ua.max() <= 65.0 and eta.min() >= 0.5 and eta.max() <= 0.7
    assert amb.min() >= 290.0 and amb.max() <= 310.0 and np.abs(bias).max() <= 0.3
    # each coordinate's probabilities: one sample per 1/n stratum (both designs are
    # stratified in one dimension: LHS by construction, a Sobol sequence of 2^k points too)
    truncated = stats.truncnorm(-2.0, 2.0, loc=0.6, scale=0.05)
    log_truncated = stats.truncnorm((np.log(290.0) - np.log(300.0)) / 0.02,
                                    (np.log(310.0) - np.log(300.0)) / 0.02,
                                    loc=np.log(300.0), scale=0.02)
    for values, cdf in ((ua, lambda v: (v - 35.0) / 30.0), (eta, truncated.cdf),
                        (amb, lambda v: log_truncated.cdf(np.log(v))),
                        (bias, lambda v: (v + 0.3) / 0.6)):
        assert np.array_equal(_strata(values, cdf, n), np.arange(n))
    again = sample_variants(decl, SIGNALS, study_seed=5)
    assert [v.plant for v in again] == [v.plant for v in variants]
    other = sample_variants(decl, SIGNALS, study_seed=6)
    assert [v.plant for v in other] != [v.plant for v in variants]


BIASED = {"bias": {"y": 0.1}}
WARM = {"disturbances": {"d": 0.2}}


def _variant_study(**extra):
    data = small_study(run={"seeds": [0]})
    data["scenarios"]["step"]["duration"] = 60.0
    data["scenarios"]["step"]["noise"] = {}
    data["variants"] = {"biased": BIASED, "warm": WARM}
    data.update(extra)
    return data


def test_variants_run_against_closed_forms(tmp_path):
    """A PI loop on dx/dt = -0.5 x + 0.5 u + d, y = x: with a sensor bias b the integral
    action holds the measurement at r, so the true output settles at r - b; with a constant
    disturbance d the output settles at r and the input at r - 2 d."""
    path = write_study(tmp_path / "v.toml", _variant_study())
    assert run_study(path, tmp_path / "out") == 0
    d = tmp_path / "out" / "small"
    metrics = pd.read_parquet(d / "metrics.parquet")
    assert list(metrics.columns[:5]) == ["run_id", "controller", "scenario", "variant", "seed"]
    assert set(metrics["variant"]) == {"nominal", "biased", "warm"}
    assert "pi--step--seed0" in set(metrics["run_id"])  # nominal keeps its id
    assert "pi--step--biased--seed0" in set(metrics["run_id"])
    # relative to the baseline on the same variant: the baseline's own J is 1 on each
    j = metrics[(metrics.metric == "J") & (metrics.controller == "pi")]
    assert np.allclose(j["value"], 1.0) and len(j) == 3
    table = pd.read_parquet(d / "variants.parquet")
    assert list(table["variant"]) == ["nominal", "biased", "warm"]
    assert table.set_index("variant").loc["biased", "bias.y"] == 0.1
    assert table.set_index("variant").loc["warm", "disturbances.d"] == 0.2
    manifest = json.loads((d / "manifest.json").read_text())
    assert manifest["variants"]["warm"] == {"kind": "declared", "plant": {},
                                            "disturbances": {"d": 0.2}, "bias": {}}
    biased = pd.read_parquet(d / "traces" / "pi--step--biased--seed0.parquet")
    warm = pd.read_parquet(d / "traces" / "pi--step--warm--seed0.parquet")
    r = biased["reference/y"].iloc[-1]
    assert biased["output/y"].iloc[-1] == pytest.approx(r - 0.1, abs=1e-4)
    assert biased["measurement/y"].iloc[-1] == pytest.approx(r, abs=1e-4)
    assert warm["output/y"].iloc[-1] == pytest.approx(r, abs=1e-4)
    assert warm["input/u"].iloc[-1] == pytest.approx(r - 2 * 0.2, abs=1e-4)
    assert np.all(warm["disturbance/d"] == 0.2)


def test_run_variants_selects_and_orders(tmp_path):
    path = write_study(tmp_path / "v.toml", _variant_study(run={"variants": ["warm"]}))
    study = load_study(path, default_registry())
    assert [s.run_id for s in study.runs] == ["pi--step--warm--seed0", "slow--step--warm--seed0"]


@pytest.mark.parametrize("change, key, words", [
    ({"variants": {"v": {"plant": {"ua": 1.0}}}}, "variants.v.plant.ua",
     "declares no parameter"),
    ({"variants": {"v": {"bias": {"nope": 1.0}}}}, "variants.v.bias.nope", "no sensed output"),
    ({"variants": {"v": {"disturbances": {"d": "0.2"}}}}, "variants.v.disturbances.d",
     "valid number"),
    ({"variants": {"nominal": {}}}, "variants.nominal", "reserved"),
    ({"run": {"variants": ["hot"]}}, "run.variants.0", "not a variant"),
    ({"uncertainty": {"samples": 0, "bias": {"y": {"kind": "uniform", "low": -1, "high": 1}}}},
     "uncertainty.samples", "greater than or equal to 1"),
    ({"uncertainty": {"samples": 4, "bias": {"y": {"kind": "uniform", "low": 1, "high": -1}}}},
     "uncertainty.bias.y", "inverted"),
    ({"uncertainty": {"samples": 4, "bias": {"y": {"kind": "uniform", "low": 0.1,
                                                   "high": 1}}}},
     "uncertainty.bias.y", "exclude the nominal value 0"),
    ({"uncertainty": {"samples": 4, "disturbances": {"d": {"kind": "normal", "low": -1,
                                                           "high": 1}}}},
     "uncertainty.disturbances.d", "needs std"),
])
def test_bad_variants_are_refused(tmp_path, change, key, words):
    data = small_study()
    data.update(change)
    path = write_study(tmp_path / "bad.toml", data)
    with pytest.raises(StudyError) as info:
        load_study(path, default_registry())
    lines = str(info.value).splitlines()
    assert any(f": {key}" in line and words in line for line in lines), lines


def test_a_sampled_study_reports_its_robustness(tmp_path):
    """Eight plants drawn over the sensor bias and the disturbance level: the report ranks the
    controllers by paired comparison, counts the runs that break the declared criterion and
    names the quantity each controller's J follows."""
    data = _variant_study()
    data.pop("variants")
    data["uncertainty"] = {"samples": 8, "bias": {"y": {"kind": "uniform", "low": -0.1,
                                                        "high": 0.1}},
                           "disturbances": {"d": {"kind": "uniform", "low": -0.1,
                                                  "high": 0.1}}}
    data["metrics"] = {"iae": {}, "itae": {}, "iavu": {}, "excursion": {"band": {"y": 0.15}}}
    data["robustness"] = {"failure": [{"metric": "excursion", "signal": "y", "above": 20.0}]}
    path = write_study(tmp_path / "u.toml", data)
    assert run_study(path, tmp_path / "out") == 0
    d = tmp_path / "out" / "small"
    metrics = pd.read_parquet(d / "metrics.parquet")
    assert sorted(set(metrics["variant"]))[:2] == ["mc000", "mc001"]
    report = (d / "report.md").read_text()
    section = report.split("## Robustness")[1].split("\n## ")[0]
    assert "9 plants, 1 noise seed each" in section
    ranking = [line for line in section.splitlines() if line.startswith("| 1 | `pi`")]
    assert ranking, section
    # the slow loop stays more than 0.15 off for longer than 20 s on some plants, the PI never
    excursion = metrics[metrics.metric == "excursion"].set_index("controller")["value"]
    failed = int((excursion["slow"] > 20.0).sum())
    assert 0 < failed < 9 and (excursion["pi"] < 20.0).all()
    assert f"| `slow` | 9 | {failed} | excursion of y above 20 ({failed}) |" in section
    assert "Spearman rho" in section and (d / "figures" / "step-robustness-worst.png").is_file()
    assert "figures/step-robustness-spread.png" in section
    from matplotlib.image import imread  # the box plot: a drawn image, not a blank canvas
    pixels = imread(d / "figures" / "step-robustness-spread.png")
    assert pixels.shape[0] > 200 and pixels[..., :3].std() > 0.05


def test_a_large_study_draws_the_worst_and_the_median_plant_of_each_controller():
    from acstudy.display import MAX_SHOWN_VARIANTS, shown_variants
    names = ["nominal", "hot"] + [f"mc{i:03d}" for i in range(40)]
    manifest = {"variants": {n: {"kind": "nominal" if n == "nominal" else
                                 "declared" if n == "hot" else "sampled"} for n in names},
                "runs": []}
    j = {"a": {f"mc{i:03d}": float(i) for i in range(40)},          # worst mc039, median mc019
         "b": {f"mc{i:03d}": float((i * 7) % 40) for i in range(40)}}  # 39 at i = 17, 19 at 37
    overall = pd.DataFrame([{"controller": c, "scenario": "s", "variant": v, "value": x}
                            for c, values in j.items() for v, x in values.items()])
    assert len(names) > MAX_SHOWN_VARIANTS
    assert shown_variants(manifest, overall) == ["nominal", "hot", "mc017", "mc019", "mc037",
                                                 "mc039"]
    small = {"variants": {n: {} for n in names[:5]}, "runs": []}
    assert shown_variants(small, overall) == names[:5]


def test_design_on_variant_designs_per_plant(tmp_path):
    """design_on = "variant": one design per (scenario, variant), each at its own plant's
    initial point; the default designs once on the nominal plant."""
    data = _variant_study()
    data["controllers"]["slow"]["design_on"] = "variant"
    path = write_study(tmp_path / "v.toml", data)
    messages = []
    assert run_study(path, tmp_path / "out",
                     progress=lambda m, done=None, total=None: messages.append(m)) == 0
    designing = [m for m in messages if m.endswith(": designing")]
    assert designing == ["controller pi for step: designing",
                         "controller slow for step: designing",
                         "controller slow for step on biased: designing",
                         "controller slow for step on warm: designing"]
    manifest = json.loads((tmp_path / "out" / "small" / "manifest.json").read_text())
    assert manifest["design_on"] == {"pi": "nominal", "slow": "variant"}
    points = list((tmp_path / "out" / "small" / "cache" / "points").glob("step-*.npz"))
    assert len(points) == 3  # one trim per plant, shared by both controllers
