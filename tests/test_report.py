"""report.md + figures of a fabricated study result: tables, failures, figures, fragments."""

from __future__ import annotations

import json
import math
import re
import struct
from pathlib import Path

import numpy as np
import scipy.stats
import pandas as pd
import pytest
from test_traces import BASELINE, CONTROLLERS, FAILED, SCENARIOS, make_result_dir, metric_value

from acstudy.report import build_report, include_fragment
from acstudy.results import ResultError

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
FRAGMENT = """# TP model

Singular values of the HOSVD, see ![singular values](../figures/tp-singular-values.png)
and the [vertex table](tp-vertices.csv) or the [paper](https://example.org/paper.pdf#sec2).

```python
# not a heading
x = "[a](b.png)"
```

## Vertices
"""


@pytest.fixture(scope="module")
def result_dir(tmp_path_factory) -> Path:
    result_dir = make_result_dir(tmp_path_factory.mktemp("study"))
    (result_dir / "models").mkdir()
    (result_dir / "models" / "tp.md").write_text(FRAGMENT)
    build_report(result_dir)
    return result_dir


@pytest.fixture(scope="module")
def report(result_dir) -> str:
    return (result_dir / "report.md").read_text()


def section(report: str, scenario: str) -> str:
    parts = re.split(r"^## ", report, flags=re.M)
    (part,) = [p for p in parts if p.startswith(f"Scenario `{scenario}`")]
    return part


def tables(text: str) -> list[dict[str, list[str]]]:
    """Markdown tables of a text as {first cell: other cells}, header row under key "header"."""
    found, current = [], None
    for line in text.splitlines():
        if not line.startswith("|"):
            current = None
            continue
        cells = [cell.strip() for cell in line.strip().strip("|").split(" | ")]
        if current is None:
            current = {"header": cells[1:]}
            found.append(current)
        elif not set(cells[0]) <= set("-:"):
            current[cells[0]] = cells[1:]
    return found


def kpis(scenario: str) -> list[tuple[str, str]]:
    """The fabricated (metric, signal) pairs of a scenario, in table order (J apart)."""
    tracked = SCENARIOS[scenario]["tracked"]
    return [("IAE", s) for s in ("pe", "SH") if s in tracked] + [("compressor_work", "")]


def ratio(controller: str, scenario: str, seed: int, metric: str, signal: str) -> float:
    return (metric_value(controller, scenario, seed, metric, signal)
            / metric_value(BASELINE, scenario, seed, metric, signal))


def expected(controller: str, scenario: str, metric: str, signal: str, relative: bool) -> float:
    """Mean over the seeds of a fabricated metric, or of its ratio to the baseline's; J is the
    mean of a run's ratios."""
    per_seed = []
    for seed in SCENARIOS[scenario]["seeds"]:
        if metric == "J":
            ratios = [ratio(controller, scenario, seed, *key) for key in kpis(scenario)]
            per_seed.append(np.mean(ratios))
        elif relative:
            per_seed.append(ratio(controller, scenario, seed, metric, signal))
        else:
            per_seed.append(metric_value(controller, scenario, seed, metric, signal))
    return float(np.mean(per_seed))


def test_summary_names_controllers_scenarios_and_failure(report):
    assert report.startswith("# Study `demo-study`\n")
    assert "6 runs, 5 ok, 1 failed." in report
    assert "- Controllers: `hinf`, `pid` (baseline)" in report
    assert "- Seeds: 0, 1" in report
    (failed_table,) = [t for t in tables(report.split("## Scenario")[0]) if FAILED["run_id"] in t]
    assert failed_table[FAILED["run_id"]] == ["hinf", "ramp", "0", "5", FAILED["reason"]]
    assert f"`hinf` seed 0 failed at 5 s: {FAILED['reason']}" in section(report, "ramp")


def test_absolute_and_relative_tables_match_metrics(report):
    units = {"pe": "Pa*s", "SH": "K*s", "": "J"}
    for scenario in SCENARIOS:
        absolute, relative = tables(section(report, scenario))
        keys = kpis(scenario)
        assert absolute["header"] == [f"{m} {s} [{units[s]}]" if s else f"{m} [J]" for m, s in keys]
        assert relative["header"] == [f"{m} {s}" if s else m for m, s in keys] + ["J"]
        for controller in CONTROLLERS:
            if scenario == "ramp" and controller == "hinf":  # the failed run
                assert set(absolute[controller]) == {"—"} and set(relative[controller]) == {"—"}
                continue
            seeds = SCENARIOS[scenario]["seeds"]
            for cell, key in zip(absolute[controller], keys, strict=True):
                mean, _, half = cell.partition(" ± ")
                want = expected(controller, scenario, *key, relative=False)
                assert float(mean) == pytest.approx(want, rel=1e-3)
                per_seed = [metric_value(controller, scenario, seed, *key) for seed in seeds]
                if len(seeds) > 1:  # the Student-t interval of the mean over the seeds
                    width = scipy.stats.t.ppf(0.975, len(seeds) - 1) * np.std(
                        per_seed, ddof=1) / np.sqrt(len(seeds))
                    assert float(half) == pytest.approx(width, rel=1e-3)
                else:
                    assert half == ""
            for cell, key in zip(relative[controller], [*keys, ("J", "")], strict=True):
                want = expected(controller, scenario, *key, relative=True)
                assert float(cell.partition(" ± ")[0]) == pytest.approx(want, abs=1e-3)
        assert [c.partition(" ± ")[0] for c in relative[BASELINE]] == ["1.000"] * (len(keys) + 1)
    hinf_j = expected("hinf", "step", "J", "", relative=True)
    assert hinf_j < 1.0
    assert f"Ranking by J: hinf ({hinf_j:.3f}), pid (1.000)." in section(report, "step")
    assert "Ranking by J: pid (1.000)." in section(report, "ramp")


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE and data[12:16] == b"IHDR", path
    return struct.unpack(">II", data[16:24])


def test_figures_exist_are_png_and_linked(result_dir, report):
    scenarios = report.split("## Design models")[0]
    linked = re.findall(r"!\[[^\]]*\]\((figures/[^)]+)\)", scenarios)
    # summary first (step: hinf against pid; ramp: hinf failed, nothing to compare), then
    # tracked outputs, inputs, and one figure for the rest
    assert linked == [
        "figures/step-summary.png", "figures/step-output-pe.png", "figures/step-output-SH.png",
        "figures/step-input-N_comp.png", "figures/step-input-valve.png",
        "figures/step-others.png",
        "figures/ramp-output-SH.png", "figures/ramp-input-N_comp.png",
        "figures/ramp-input-valve.png", "figures/ramp-others.png",
    ]
    for relative in linked:
        width, height = png_size(result_dir / relative)
        assert width >= 770 and height > 200  # at least 7 in at 110 dpi
    assert not list(result_dir.rglob("*.tmp"))


def test_figures_in_display_units(result_dir):
    """The pe figure's y data are in kPa, T_eo in degC; the traces stay SI."""
    import pyarrow.parquet as pq
    from matplotlib.figure import Figure

    from acstudy import figures
    from acstudy.display import DisplayUnit
    from acstudy.stored import load_manifest, read_declaration, read_traces
    from acstudy.traces import layout, study_units

    manifest = load_manifest(result_dir)
    traces = [t for t in read_traces(result_dir, manifest) if t.run["scenario"] == "step"]
    units = study_units(traces)
    assert units["output/pe"] == DisplayUnit("kPa", 1e-3)
    assert units["output/T_eo"] == DisplayUnit("degC", 1.0, -273.15)
    assert units["output/SH"] == DisplayUnit("K")  # a difference stays in kelvin
    drawn: dict[str, Figure] = {}
    figures.scenario_figures(manifest, "step", traces,
                             layout(manifest, read_declaration(result_dir), "step", traces),
                             units, pd.DataFrame(columns=["controller", "metric", "signal",
                                                          "relative"]),
                             lambda fig, name, caption: drawn.update({name: fig}))
    assert list(drawn) == ["output-pe", "output-SH", "input-N_comp", "input-valve", "others"]
    stored = pq.read_table(result_dir / "traces/pid__step__0.parquet")
    pe_line = [line for line in drawn["output-pe"].axes[0].lines if line.get_label() == "pid"]
    np.testing.assert_allclose(pe_line[0].get_ydata(),
                               stored.column("output/pe").to_numpy() / 1000.0, rtol=1e-12)
    assert stored.column("output/pe").to_numpy().min() > 1e5  # still Pa on disk
    panels = {ax.get_title(): ax for ax in drawn["others"].axes if ax.get_visible()}
    assert list(panels) == ["Q_e [kW]", "T_eo [degC]", "disturbance m_ea [kg/s]"]
    t_eo = [line for line in panels["T_eo [degC]"].lines][0].get_ydata()
    hinf = pq.read_table(result_dir / "traces/hinf__step__0.parquet")
    np.testing.assert_allclose(t_eo, hinf.column("output/T_eo").to_numpy() - 273.15)
    threshold = [line for line in drawn["output-SH"].axes[0].lines
                 if line.get_label() == "safety threshold"]
    assert threshold and set(threshold[0].get_ydata()) == {1.0}

def test_design_model_fragment_included_with_rebased_links(report):
    models = report.split("## Design models\n", 1)[1]
    assert models.startswith("\n### tp\n\n### TP model\n")
    assert "![singular values](figures/tp-singular-values.png)" in models
    assert "[vertex table](models/tp-vertices.csv)" in models
    assert "[paper](https://example.org/paper.pdf#sec2)" in models
    assert '# not a heading\nx = "[a](b.png)"' in models
    assert "#### Vertices" in models


def test_include_fragment_reference_links_and_heading_cap():
    text = include_fragment("###### deep\n[ref]: ./plots/a.png\n[abs]: /tmp/x.png\n")
    assert text == "###### deep\n[ref]: models/plots/a.png\n[abs]: /tmp/x.png"


def test_rebuild_is_identical(result_dir, report):
    figures = {p.name: p.read_bytes() for p in (result_dir / "figures").iterdir()}
    build_report(result_dir)
    assert (result_dir / "report.md").read_text() == report
    assert {p.name: p.read_bytes() for p in (result_dir / "figures").iterdir()} == figures


@pytest.fixture(scope="module")
def variant(tmp_path_factory) -> str:
    """The report of a study without baseline, where one seed's settling time is undefined."""
    result_dir = make_result_dir(tmp_path_factory.mktemp("variant"))
    manifest = json.loads((result_dir / "manifest.json").read_text())
    manifest["baseline"] = None
    (result_dir / "manifest.json").write_text(json.dumps(manifest))
    metrics = pd.read_parquet(result_dir / "metrics.parquet")
    settling = {("hinf", 0, "pe"): math.nan, ("hinf", 1, "pe"): 12.0, ("pid", 0, "pe"): 10.0,
                ("pid", 1, "pe"): 14.0, ("hinf", 0, "SH"): 5.0, ("hinf", 1, "SH"): 7.0,
                ("pid", 0, "SH"): math.inf, ("pid", 1, "SH"): 3.0}
    extra = pd.DataFrame([
        {"run_id": f"{c}__step__{seed}", "controller": c, "scenario": "step", "seed": seed,
         "metric": "settling_time", "signal": signal, "unit": "s", "value": value,
         "relative": math.nan}
        for (c, seed, signal), value in settling.items()
    ])
    pd.concat([metrics, extra]).to_parquet(result_dir / "metrics.parquet", index=False)
    return build_report(result_dir).read_text()


def test_without_baseline_no_relative_table(variant):
    assert "No baseline controller: no relative indices." in variant
    assert len(tables(section(variant, "step"))) == 1
    assert "(baseline)" not in variant and "## Design models" not in variant


def test_metric_undefined_for_one_seed_is_undefined_in_the_mean(variant):
    (absolute,) = tables(section(variant, "step"))
    column = absolute["header"].index("settling_time pe [s]")
    assert absolute["hinf"][column] == "—" and absolute["pid"][column].startswith("12 ± ")


def test_never_settled_is_flagged(variant):
    text = section(variant, "step")
    (absolute,) = tables(text)
    column = absolute["header"].index("settling_time SH [s]")
    assert absolute["pid"][column] == "∞" and absolute["hinf"][column].startswith("6 ± ")
    assert "∞: unbounded on some run (settling_time: the error was still outside" in text
    assert "∞" not in section(variant, "ramp")


def test_missing_files_are_named(tmp_path):
    with pytest.raises(ResultError, match="manifest.json"):
        build_report(tmp_path)
    result_dir = make_result_dir(tmp_path)
    (result_dir / "metrics.parquet").unlink()
    with pytest.raises(ResultError, match="metrics.parquet"):
        build_report(result_dir)
    assert not (result_dir / "report.md").exists()


def _report_with_designs(root: Path, designs: dict[str, dict[str, float]]) -> str:
    result_dir = make_result_dir(root)
    manifest = json.loads((result_dir / "manifest.json").read_text())
    for run in manifest["runs"]:
        if run["controller"] in designs:
            run["design"] = designs[run["controller"]]
    (result_dir / "manifest.json").write_text(json.dumps(manifest))
    return build_report(result_dir).read_text()


def test_design_table_puts_each_gamma_over_the_largest(tmp_path):
    report = _report_with_designs(tmp_path, {"hinf": {"gamma": 2.5, "gamma_opt": 2.2},
                                             "pid": {"gamma": 12.5, "gamma_opt": 11.0}})
    design = [t for t in tables(section(report, "step")) if t["header"][0] == "gamma"]
    assert design and design[0]["header"] == ["gamma", "gamma / gamma of `pid`", "gamma_opt"]
    assert design[0]["`hinf`"] == ["2.5", "0.200", "2.2"]
    assert design[0]["`pid`"] == ["12.5", "1.000", "11"]


def test_design_table_without_a_second_gamma_has_no_ratio(tmp_path):
    report = _report_with_designs(tmp_path, {"hinf": {"gamma": 2.5}, "pid": {"states": 2.0}})
    design = [t for t in tables(section(report, "step")) if t["header"][0] == "gamma"]
    assert design and design[0]["header"] == ["gamma", "states"]
    assert "gamma of" not in report
