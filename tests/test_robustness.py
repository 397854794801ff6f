"""Robustness statistics against closed forms: percentiles, the Student-t interval, paired
comparisons and their bootstrap intervals, ties in the ranking, rank correlation, failures."""

import numpy as np
import pandas as pd
import pytest

from acstudy.criteria import FailureCriterion
from acstudy.robustness import (failure_rates, failures, index_values, mean_interval,
                                most_influential, paired, ranking, spread)


def _table(values: dict[str, list[float]], seeds: int = 1, scenario: str = "s") -> pd.DataFrame:
    """Metric rows of J: controller -> one value per (plant, seed), plants mc000..."""
    rows = []
    for controller, column in values.items():
        for i, value in enumerate(column):
            plant, seed = divmod(i, seeds)
            rows.append({"run_id": f"{controller}--{scenario}--mc{plant:03d}--seed{seed}",
                         "controller": controller, "scenario": scenario,
                         "variant": f"mc{plant:03d}", "seed": seed, "metric": "J",
                         "signal": "", "value": value})
    return pd.DataFrame(rows)


def test_spread_percentiles_of_an_evenly_spaced_index():
    table = spread(index_values(_table({"a": list(np.arange(1.0, 102.0))}), "J"))
    row = table.iloc[0]
    assert (row["median"], row["p90"], row["p99"], row["worst"], row["runs"]) == \
        (51.0, 91.0, 100.0, 101.0, 101)


def test_mean_interval_is_the_student_t_interval():
    mean, half = mean_interval([1.0, 2.0, 3.0])
    # Student t with 2 degrees of freedom: F(t) = 1/2 + t / (2 sqrt(2 + t^2)) = 0.975
    t = np.sqrt(2 * 0.95**2 / (1 - 0.95**2))
    assert mean == 2.0 and half == pytest.approx(t * 1.0 / np.sqrt(3), rel=1e-12)
    assert np.isnan(mean_interval([4.0])[1])


def test_paired_comparison_and_ties_in_the_ranking():
    rng = np.random.default_rng(1)
    b = rng.uniform(1.0, 2.0, 40)
    c = b + np.where(np.arange(40) % 2 == 0, 0.1, -0.1)  # better on exactly half the plants
    values = index_values(_table({"a": list(b - 0.5), "b": list(b), "c": list(c)}), "J")
    comparison = paired(values).set_index(["a", "b"])
    assert comparison.loc[("a", "b"), "wins"] == 1.0
    assert comparison.loc[("a", "b"), ["low", "high"]].tolist() == [1.0, 1.0]
    assert comparison.loc[("b", "c"), "wins"] == 0.5
    low, high = comparison.loc[("b", "c"), ["low", "high"]]
    assert low < 0.5 < high
    ranks = ranking(values, paired(values)).set_index("controller")["rank"]
    assert ranks.to_dict() == {"a": 1, "b": 2, "c": 2}


def test_seeds_are_averaged_per_plant_before_pairing():
    # two seeds per plant: a wins one seed but loses on the plant's mean (2.3 against 2.25)
    values = index_values(_table({"a": [1.0, 3.6] * 5, "b": [2.0, 2.5] * 5}, seeds=2), "J")
    assert paired(values).set_index(["a", "b"]).loc[("a", "b"), "wins"] == 0.0
    values = index_values(_table({"a": [1.0, 2.9] * 5, "b": [2.0, 2.0] * 5}, seeds=2), "J")
    assert paired(values).set_index(["a", "b"]).loc[("a", "b"), "wins"] == 1.0


def test_most_influential_parameter_by_rank_correlation():
    rng = np.random.default_rng(2)
    ua, eta = rng.uniform(40, 60, 30), rng.uniform(0.5, 0.7, 30)
    values = index_values(_table({"a": list(np.exp(-ua / 10.0))}), "J")  # monotone in ua
    variants = pd.DataFrame({"variant": [f"mc{i:03d}" for i in range(30)], "kind": "sampled",
                             "plant.ua": ua, "plant.eta": eta})
    row = most_influential(values, variants).iloc[0]
    assert row["quantity"] == "plant.ua" and row["spearman"] == pytest.approx(-1.0)


def test_failures_by_status_and_declared_criteria():
    runs = pd.DataFrame({"run_id": ["r0", "r1", "r2", "r3"], "controller": ["a"] * 4,
                         "scenario": ["s"] * 4, "variant": ["v0", "v1", "v2", "v3"],
                         "seed": [0] * 4, "status": ["ok", "failed", "ok", "ok"]})
    metrics = pd.DataFrame({"run_id": ["r0", "r2", "r3", "r0", "r2"],
                            "metric": ["min_SH", "min_SH", "min_SH", "excursion", "excursion"],
                            "signal": ["SH", "SH", "SH", "pe", "pe"],
                            "value": [3.0, 0.5, 2.0, 10.0, 45.0]})
    criteria = [FailureCriterion(metric="min_SH", signal="SH", below=1.0),
                FailureCriterion(metric="excursion", signal="pe", above=30.0)]
    table = failures(runs, metrics, criteria).set_index("run_id")
    assert table["why"].to_dict() == {"r0": "", "r1": "run failed",
                                      "r2": "min_SH of SH below 1", "r3": "excursion of pe above 30"}
    rates = failure_rates(failures(runs, metrics, criteria)).iloc[0]
    assert (rates["runs"], rates["failed"], rates["rate"]) == (4, 3, 0.75)
