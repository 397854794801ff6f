"""Report and recording of a study with variants (run = controller x scenario x variant x seed),
on the fabricated result of test_traces with sampled variants added: the nominal runs keep the
layout of a study without variants, the others are grouped by variant."""

from __future__ import annotations

import json
import statistics
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from test_report import section, tables
from test_traces import (CONTROLLERS, SCENARIOS, blueprint_tree, data_chunks,
                         make_result_dir, names, scalar_series)

from acstudy.blueprint import entity_path
from acstudy.report import build_report
from acstudy.traces import write_recording

UA_FACTORS = {"mc000": 0.9, "mc001": 1.15}  # the sampled plant parameter of each variant


def add_variants(result_dir: Path, variants: dict[str, float]) -> None:
    """Copies of every ok run for each sampled variant: pe's deviation from its reference and
    the metric values scaled by the variant's factor (squared for hinf); manifest, metrics and
    variants.parquet as a study with variants writes them."""
    manifest = json.loads((result_dir / "manifest.json").read_text())
    metrics = pd.read_parquet(result_dir / "metrics.parquet")
    metrics.insert(metrics.columns.get_loc("scenario") + 1, "variant", "nominal")
    runs, rows = [], [metrics]
    for run in manifest["runs"]:
        run["variant"] = "nominal"
        if run["status"] != "ok":
            continue
        for variant, ua in variants.items():
            factor = ua ** (2 if run["controller"] == "hinf" else 1)
            rid = f"{run['run_id']}__{variant}"
            table = pq.read_table(result_dir / run["trace"])
            deviation = table.column("output/pe").to_numpy() - table.column(
                "reference/pe").to_numpy()
            index = table.schema.get_field_index("output/pe")
            table = table.set_column(index, "output/pe", pa.array(
                table.column("reference/pe").to_numpy() + factor * deviation))
            meta = json.loads(table.schema.metadata[b"acstudy"])
            meta.update(run_id=rid, variant=variant)
            pq.write_table(table.replace_schema_metadata({b"acstudy": json.dumps(meta)}),
                           result_dir / f"traces/{rid}.parquet")
            runs.append({**run, "run_id": rid, "variant": variant,
                         "trace": f"traces/{rid}.parquet"})
            own = metrics[metrics["run_id"] == run["run_id"]].copy()
            own["run_id"], own["variant"] = rid, variant
            own["value"] *= factor
            own["relative"] = np.where(own["metric"] == "J", own["relative"] * factor,
                                       own["relative"])
            rows.append(own)
    manifest["runs"] += runs
    manifest["variants"] = {"nominal": {"kind": "nominal", "plant": {}, "disturbances": {},
                                        "bias": {}}}
    manifest["variants"].update({v: {"kind": "sampled", "plant": {"UA_e": ua},
                                     "disturbances": {}, "bias": {}}
                                 for v, ua in variants.items()})
    (result_dir / "manifest.json").write_text(json.dumps(manifest, indent=2))
    table = pd.concat(rows, ignore_index=True)
    table.to_parquet(result_dir / "metrics.parquet", index=False)
    table.to_csv(result_dir / "metrics.csv", index=False)
    pd.DataFrame({"variant": ["nominal", *variants], "kind": ["nominal"] + ["sampled"] * len(
        variants), "plant.UA_e": [1.0, *variants.values()]}).to_parquet(
        result_dir / "variants.parquet", index=False)


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> tuple[Path, Path]:
    """(without variants, with variants), reports and recordings built."""
    plain = make_result_dir(tmp_path_factory.mktemp("plain"))
    varied = make_result_dir(tmp_path_factory.mktemp("varied"))
    add_variants(varied, UA_FACTORS)
    for result_dir in (plain, varied):
        build_report(result_dir)
        write_recording(result_dir)
    return plain, varied


def j_values(result_dir: Path, scenario: str, controller: str, variant: str) -> list[float]:
    """J of every seed of one controller, scenario and variant, from the stored metrics."""
    metrics = pd.read_parquet(result_dir / "metrics.parquet")
    mask = ((metrics["scenario"] == scenario) & (metrics["controller"] == controller)
            & (metrics["variant"] == variant) & (metrics["metric"] == "J"))
    return list(metrics[mask]["relative"])


def test_main_tables_are_the_nominal_runs_and_no_variant_section_without_variants(results):
    plain, varied = results
    plain_report = (plain / "report.md").read_text()
    varied_report = (varied / "report.md").read_text()
    assert "Variants" not in plain_report
    for scenario in SCENARIOS:
        ours, theirs = section(varied_report, scenario), section(plain_report, scenario)
        assert tables(ours)[:2] == tables(theirs)  # absolute and relative tables
        assert "Metrics of variant `nominal`; every variant under Variants; the figures draw " \
            "every variant, a line style each." in ours
    assert "- Variants (1 nominal, 2 sampled): `nominal`, `mc000`, `mc001`\n" in varied_report


def test_j_per_variant(results):
    _, varied = results
    for scenario in SCENARIOS:
        per_variant = tables(section((varied / "report.md").read_text(), scenario))[2]
        assert per_variant["header"] == CONTROLLERS
        labels = {"nominal": "`nominal`", "mc000": "`mc000` (plant.UA_e 0.9)",
                  "mc001": "`mc001` (plant.UA_e 1.15)"}
        assert list(per_variant)[1:] == list(labels.values())
        for variant, label in labels.items():
            for controller, cell in zip(CONTROLLERS, per_variant[label]):
                values = j_values(varied, scenario, controller, variant)
                want = f"{np.mean(values):.3f}" if values else "—"
                assert cell == want, (scenario, variant, controller)


def test_spread_over_variants_and_seeds(results):
    _, varied = results
    metrics = pd.read_parquet(varied / "metrics.parquet")
    spread = tables(section((varied / "report.md").read_text(), "step"))[3]
    assert spread["header"] == CONTROLLERS
    assert list(spread)[1:] == ["J", "IAE pe [Pa*s]", "IAE SH [K*s]"]  # the index's metrics
    for controller, cell in zip(CONTROLLERS, spread["J"]):
        values = [j for v in ["nominal", *UA_FACTORS]
                  for j in j_values(varied, "step", controller, v)]
        assert len(values) == 3 * 2  # 3 variants x 2 seeds
        assert cell == f"{statistics.median(values):.3f} / {max(values):.3f}"
    for controller, cell in zip(CONTROLLERS, spread["IAE pe [Pa*s]"]):
        rows = metrics[(metrics["scenario"] == "step") & (metrics["controller"] == controller)
                       & (metrics["metric"] == "IAE") & (metrics["signal"] == "pe")]
        values = sorted(rows["value"])
        assert cell == f"{statistics.median(values):.4g} / {values[-1]:.4g}"


def test_variant_runs_under_the_variant_level(results):
    plain, varied = results
    chunks, plain_chunks = data_chunks(varied / "recording.rrd"), data_chunks(
        plain / "recording.rrd")
    assert set(plain_chunks) <= set(chunks)  # the nominal runs where a plain study has them
    for variant, ua in UA_FACTORS.items():
        path = entity_path("step", "variants", "output", "pe", "hinf", variant, "seed1")
        _, values = scalar_series(chunks[path])
        table = pq.read_table(varied / f"traces/hinf__step__1__{variant}.parquet")
        np.testing.assert_allclose(values, table.column("output/pe").to_numpy() / 1000.0,
                                   rtol=1e-12)
        assert names(chunks, "step", "variants", "output", "pe", "hinf", variant,
                     "seed1") == [f"hinf {variant}"]
        assert entity_path("step", "variants", "disturbance", "m_ea", variant,
                           "seed0") in chunks
    # references are logged once per seed, with the nominal runs'
    assert not [e for e in chunks if "/variants/reference/" in e]
    extra = set(chunks) - set(plain_chunks)
    assert all(e.split("/")[2] == "variants" for e in extra)


def variant_tabs(path: Path) -> dict[str, dict]:
    kind, _, scenarios = blueprint_tree(path)
    return {name: {tab[1]: tab for tab in tabs} for _, name, tabs in scenarios}


def test_blueprint_one_variants_tab_per_controller(results):
    plain, varied = results
    ours, theirs = variant_tabs(varied / "recording.rrd"), variant_tabs(plain / "recording.rrd")
    for scenario in SCENARIOS:
        assert list(ours[scenario]) == [*theirs[scenario], "variants"]
        assert {k: v for k, v in ours[scenario].items() if k != "variants"} == theirs[scenario]
    kind, _, per_controller = ours["step"]["variants"]
    assert kind == "Tabs" and [tab[1] for tab in per_controller] == CONTROLLERS
    hinf = per_controller[0]
    assert hinf[0] == "Vertical"
    assert [view[1] for view in hinf[2]] == ["pe [kPa]", "SH [K]", "N_comp [rpm]", "valve [%]"]
    assert hinf[2][0][2] == ["/step/output/pe/hinf/**", "/step/variants/output/pe/hinf/**",
                             "/step/reference/pe/**"]
    assert hinf[2][1][2] == ["/step/output/SH/hinf/**", "/step/variants/output/SH/hinf/**",
                             "/step/reference/SH/**", "/step/threshold/SH/**"]


def test_many_variants_keep_one_view_per_signal_and_controller(tmp_path):
    result_dir = make_result_dir(tmp_path)
    many = {f"mc{i:03d}": 0.8 + 0.02 * i for i in range(22)}
    add_variants(result_dir, many)
    path = write_recording(result_dir)
    _, _, per_controller = variant_tabs(path)["step"]["variants"]
    assert [len(tab[2]) for tab in per_controller] == [4, 4]
    chunks = data_chunks(path)
    shades = {static_color(chunks, "step", "variants", "output", "pe", "pid", v, "seed0")
              for v in many}
    assert len(shades) == 22  # every variant its own shade of the controller's colour


def static_color(chunks, *parts) -> tuple[int, int, int]:
    from test_traces import static_value
    packed = static_value(chunks[entity_path(*parts)], "SeriesLines:colors")[0]
    return packed >> 24, (packed >> 16) & 255, (packed >> 8) & 255


def test_variant_figure_draws_every_run_and_the_median(results):
    from acstudy.figures import variant_figure
    _, varied = results
    metrics = pd.read_parquet(varied / "metrics.parquet")
    manifest = json.loads((varied / "manifest.json").read_text())
    fig = variant_figure(manifest, "step", metrics[metrics["scenario"] == "step"])
    ax = fig.axes[0]
    dots = [line for line in ax.lines if line.get_marker() == "o"]
    bars = [line for line in ax.lines if line.get_marker() in ("None", "", None)
            and len(line.get_xdata()) == 2 and line.get_xdata()[0] == line.get_xdata()[1]
            and line.get_linestyle() == "-"]
    for row, controller in enumerate(CONTROLLERS):
        values = [j for v in ["nominal", *UA_FACTORS]
                  for j in j_values(varied, "step", controller, v)]
        assert sorted(dots[row].get_xdata()) == pytest.approx(sorted(values))
        assert set(dots[row].get_ydata()) == {row}
        assert bars[row].get_xdata()[0] == pytest.approx(statistics.median(values))
    assert "![step: J over the variants and seeds](figures/step-variants.png)" in (
        varied / "report.md").read_text()
    assert (varied / "figures" / "step-variants.png").stat().st_size > 0
