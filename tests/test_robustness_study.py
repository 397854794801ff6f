"""studies/robustness.toml on 10 plants end to end (slow: every controller of
paper-global-tracking is designed, about 10 minutes, then 132 runs): the report answers which
controller is most robust, and -j 2, a local Dask cluster and -j 1 give the same metrics bit for
bit."""

import tomllib
from pathlib import Path

import pandas as pd
import pytest
import tomli_w

from acstudy.runner import run_study

ROOT = Path(__file__).resolve().parents[1]


def _metrics(directory: Path) -> pd.DataFrame:
    table = pd.read_parquet(directory / "metrics.parquet")
    table = table[table.metric != "time_ratio"]  # wall-clock based
    return table.sort_values(["run_id", "metric", "signal"]).reset_index(drop=True)


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore")
def test_ten_plants_every_executor_the_same_metrics(tmp_path):
    data = tomllib.loads((ROOT / "studies" / "robustness.toml").read_text())
    data["uncertainty"]["samples"] = 10
    data["run"]["seeds"] = [0]
    path = tmp_path / "robustness.toml"
    path.write_text(tomli_w.dumps(data))
    out = tmp_path / "out"
    assert run_study(path, out, jobs=2) in (0, 1)  # a failed run is counted, not fatal
    d = out / "robustness"
    first = _metrics(d)
    assert set(first["variant"]) == {"nominal", *[f"mc{i:03d}" for i in range(10)]}
    report = (d / "report.md").read_text()
    section = report.split("## Robustness")[1].split("\n## Scenario")[0]
    for scenario in ("global-tracking", "air-flow-pulse"):
        assert f"### Scenario `{scenario}`" in section
        assert (d / "figures" / f"{scenario}-robustness-worst.png").is_file()
    assert "| 1 | `" in section and "bootstrap interval" in section
    assert run_study(path, out, scheduler="local:2", force=True) in (0, 1)
    pd.testing.assert_frame_equal(first, _metrics(d), check_exact=True)
    data["run"]["controllers"] = ["pid", "hinf-lpv"]
    path.write_text(tomli_w.dumps(data))
    assert run_study(path, out, jobs=1, force=True) in (0, 1)
    subset = first[first.controller.isin(["pid", "hinf-lpv"])].reset_index(drop=True)
    pd.testing.assert_frame_equal(subset, _metrics(d), check_exact=True)


@pytest.mark.slow
def test_robustness_demo_runs_on_its_22_variants(tmp_path):
    """studies/robustness-demo.toml as shipped: 23 plants (nominal, 2 declared, 20 sampled) x
    2 controllers x 2 seeds; the variants' values are stored, the report tabulates J per
    variant with its spread, the recording groups the runs by variant."""
    assert run_study(ROOT / "studies" / "robustness-demo.toml", tmp_path) == 0
    d = tmp_path / "robustness-demo"
    metrics = pd.read_parquet(d / "metrics.parquet")
    assert metrics["variant"].nunique() == 23 and metrics["run_id"].nunique() == 92
    variants = pd.read_parquet(d / "variants.parquet").set_index("variant")
    assert variants.loc["fouled-evaporator", "plant.evaporator_ua_air"] == 175.0
    sampled = variants[variants["kind"] == "sampled"]
    assert len(sampled) == 20 and sampled["plant.charge"].between(0.85 * 0.133,
                                                                  1.15 * 0.133).all()
    report = (d / "report.md").read_text()
    assert "### Variants" in report and "J per variant" in report
    assert "Spread over the 23 variants and the seeds, median / worst" in report
    assert "## Robustness" in report
    recording = (d / "recording.rrd").read_bytes()
    assert b"/variants/" in recording and b"mc019" in recording
