"""report.md + figures of a fabricated study result: tables, failures, figures (PNG and SVG),
fragments; the verdict across scenarios from known J values, the summary figure's axes, the
controllers' parameters and the compute section."""

from __future__ import annotations

import json
import math
import re
import struct
import xml.etree.ElementTree as ET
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
        "figures/step-inputs.png", "figures/step-others.png",
        "figures/ramp-output-SH.png", "figures/ramp-inputs.png", "figures/ramp-others.png",
    ]
    for relative in linked:
        width, height = png_size(result_dir / relative)
        assert width >= 1050 and height > 300  # at least 7 in at 150 dpi
        svg = ET.parse(result_dir / Path(relative).with_suffix(".svg")).getroot()
        assert svg.tag == "{http://www.w3.org/2000/svg}svg"
        assert float(svg.get("width").removesuffix("pt")) == pytest.approx(width / 150 * 72,
                                                                           abs=1.0)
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
    assert list(drawn) == ["output-pe", "output-SH", "inputs", "others"]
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
    inputs = drawn["inputs"].axes
    assert [ax.get_ylabel() for ax in inputs] == ["N_comp [rpm]", "valve [%]"]
    (valve,) = [line for line in inputs[1].lines if line.get_label() == "hinf"][:1]
    np.testing.assert_allclose(valve.get_ydata(), hinf.column("input/valve").to_numpy())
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
    assert design and design[0]["header"] == ["gamma", "gamma / gamma of `pid`"]
    assert design[0]["`hinf`"] == ["2.5", "0.200"]
    assert design[0]["`pid`"] == ["12.5", "1.000"]


def test_design_figures_under_controllers_without_a_second_gamma_no_ratio(tmp_path):
    report = _report_with_designs(tmp_path, {"hinf": {"gamma": 2.5, "b: layer phi [Pa]": 3.0},
                                             "pid": {"states": 2.0}})
    design = [t for t in tables(section(report, "step")) if t["header"][0] == "gamma"]
    assert design and design[0]["header"] == ["gamma"] and "`pid`" not in design[0]
    assert "gamma of" not in report
    controllers = report.split("## Controllers", 1)[1].split("\n## ", 1)[0]
    (hinf,) = tables(controllers.split("### `hinf`")[1].split("### `pid`")[0])
    assert hinf["gamma"] == ["2.5", "—", "design figure"]
    assert hinf["b: layer phi"] == ["3", "Pa", "design figure"]  # every scenario the same
    (pid,) = tables(controllers.split("### `pid`")[1])
    assert pid["states"] == ["2", "—", "design figure"]


# -- the verdict across scenarios, from known J values -----------------------------------------

def _t_interval(values: list[float]) -> tuple[float, float]:
    values = np.asarray(values, dtype=float)
    half = scipy.stats.t.ppf(0.975, len(values) - 1) * values.std(ddof=1) / np.sqrt(len(values))
    return float(values.mean()), float(half)


# J per controller, scenario and seed: "fast" and "close" overlap (a tie), both lie wholly below
# the baseline's 1; "slow" lies above it
KNOWN_J = {
    "fast": {"a": [0.50, 0.52, 0.54], "b": [0.60, 0.61, 0.62]},
    "close": {"a": [0.45, 0.60, 0.66], "b": [0.58, 0.70, 0.62]},
    "base": {"a": [1.0, 1.0, 1.0], "b": [1.0, 1.0, 1.0]},
    "slow": {"a": [1.30, 1.35, 1.40], "b": [1.20, 1.22, 1.30]},
}


def _known_result(failed: tuple[str, str, int] | None = None) -> tuple[dict, pd.DataFrame]:
    runs, rows = [], []
    for c, by_scenario in KNOWN_J.items():
        for scenario, values in by_scenario.items():
            for seed, j in enumerate(values):
                rid = f"{c}--{scenario}--seed{seed}"
                ok = failed != (c, scenario, seed)
                runs.append({"run_id": rid, "controller": c, "scenario": scenario, "seed": seed,
                             "status": "ok" if ok else "failed"})
                if ok:
                    rows.append({"run_id": rid, "controller": c, "scenario": scenario,
                                 "seed": seed, "variant": "nominal", "metric": "J",
                                 "signal": "", "unit": "", "value": j, "relative": j})
    manifest = {"study": "known", "controllers": list(KNOWN_J), "baseline": "base",
                "runs": runs}
    return manifest, pd.DataFrame(rows)


def test_verdict_ranks_by_mean_j_and_ties_overlapping_intervals():
    from acstudy.report_tables import verdict

    ordered = verdict(*_known_result()).to_dict("records")
    table = {row["controller"]: row for row in ordered}
    expected = {}
    for c, by_scenario in KNOWN_J.items():
        for scenario, values in by_scenario.items():
            mean, half = _t_interval(values)
            assert table[c][(scenario, "mean")] == pytest.approx(mean, rel=1e-12)
            assert table[c][(scenario, "half")] == pytest.approx(half, rel=1e-12)
        per_seed = [np.mean([by_scenario[s][seed] for s in by_scenario]) for seed in range(3)]
        expected[c] = _t_interval(per_seed)
        assert table[c]["mean"] == pytest.approx(expected[c][0], rel=1e-12)
        assert table[c]["half"] == pytest.approx(expected[c][1], rel=1e-12)
    # the premise of the example, from the intervals themselves
    low = {c: m - h for c, (m, h) in expected.items()}
    high = {c: m + h for c, (m, h) in expected.items()}
    assert low["close"] < high["fast"] and high["fast"] < 1.0 and high["close"] < 1.0
    assert low["slow"] > 1.0
    assert [row["controller"] for row in ordered] == ["fast", "close", "base", "slow"]
    assert [row["rank"] for row in ordered] == [1, 1, 3, 4]
    assert table["fast"]["tied"] == ["close"] and table["close"]["tied"] == ["fast"]
    assert table["base"]["tied"] == [] and table["slow"]["tied"] == []


def test_verdict_section_marks_failed_runs_and_leaves_them_unranked():
    from acstudy.report_tables import verdict_section

    manifest, metrics = _known_result(failed=("fast", "b", 1))
    (table,) = tables("\n".join(verdict_section(manifest, metrics)))
    assert table["header"] == ["controller", "J `a`", "J `b`", "mean J", "tied with"]
    order = [key for key in table if key != "header"]
    assert order == ["1", "2", "3", "—"]  # close, base, slow, then fast with a failed run
    assert table["1"][0] == "`close`" and table["—"][0] == "`fast`"
    mean, half = _t_interval([0.60, 0.62])
    assert table["—"][2] == f"{mean:.3f} ± {half:.3f} (1 failed)"
    assert table["—"][3] == "—"


def test_verdict_of_the_fabricated_study(report):
    verdict = report.split("## Verdict across scenarios", 1)[1].split("\n## ", 1)[0]
    (table,) = tables(verdict)
    assert table["header"] == ["controller", "J `step`", "J `ramp`", "mean J", "tied with"]
    assert table["1"][0] == "`pid`"  # hinf failed its ramp run: no mean, no rank
    hinf_j = expected("hinf", "step", "J", "", relative=True)
    assert table["—"][:2] == ["`hinf`", f"{hinf_j:.3f} ± " + table["—"][1].split(" ± ")[1]]
    assert table["—"][2] == "— (1 failed)"


# -- the summary figure's axes ---------------------------------------------------------------

def _relative(values: dict[str, float]) -> pd.DataFrame:
    return pd.DataFrame([{"controller": "hinf", "scenario": "s", "metric": metric,
                          "signal": "", "relative": value} for metric, value in values.items()])


def _tick_boxes(fig) -> list:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    (ax,) = fig.axes
    labels = [t for t in ax.get_xticklabels() + ax.get_xticklabels(minor=True)
              if t.get_visible() and t.get_text()]
    return [label.get_window_extent(renderer) for label in labels], ax


@pytest.mark.parametrize("span", [(0.3, 2.5), (0.02, 3.0), (1e-3, 40.0), (1e-6, 1e4)])
def test_summary_log_axis_tick_labels_do_not_overlap(span):
    from acstudy.figures import MAX_TICKS, summary_figure

    low, high = span
    values = dict(zip(["J", "IAE", "ITAE", "IAVU"], np.geomspace(low, high, 4)))
    fig = summary_figure({"baseline": "pid", "controllers": ["hinf", "pid"]}, "s",
                         _relative(values))
    boxes, ax = _tick_boxes(fig)
    assert ax.get_xscale() == "log"
    assert 2 <= len(boxes) <= MAX_TICKS
    boxes.sort(key=lambda box: box.x0)
    for left, right in zip(boxes, boxes[1:]):
        assert left.x1 < right.x0, (left, right)
    ticks = ax.get_xticks()
    x0, x1 = ax.get_xlim()
    assert all(x0 <= t <= x1 for t in ticks) and x0 <= low and high <= x1


def test_summary_draws_zero_and_infinity_as_edge_markers():
    from acstudy.figures import summary_figure

    fig = summary_figure({"baseline": "pid", "controllers": ["hinf", "pid"]}, "s", _relative(
        {"J": 0.8, "IAE": 0.05, "settling_time": 0.0, "excursion": math.inf, "IAVU": 2.0}))
    (ax,) = fig.axes
    assert ax.get_xscale() == "log"
    widths = sorted(round(patch.get_width(), 9) for patch in ax.patches)
    assert widths == sorted(round(v - 1.0, 9) for v in (0.8, 0.05, 2.0))  # no bar for 0, inf
    x0, x1 = ax.get_xlim()
    markers = {line.get_marker(): line for line in ax.lines if len(line.get_xdata()) == 1}
    assert markers["<"].get_xdata()[0] == x0 and markers[">"].get_xdata()[0] == x1
    rows = [t.get_text() for t in ax.get_yticklabels()]
    assert markers["<"].get_ydata()[0] == pytest.approx(rows.index("settling_time"))
    assert markers[">"].get_ydata()[0] == pytest.approx(rows.index("excursion"))
    (legend,) = fig.legends
    texts = [t.get_text() for t in legend.get_texts()]
    assert "0, at the left edge (no bar on a log axis)" in texts
    assert "infinite, at the right edge" in texts


def test_summary_figure_leaves_compute_metrics_out():
    from acstudy.figures import summary_figure

    fig = summary_figure({"baseline": "pid", "controllers": ["hinf", "pid"]}, "s",
                         _relative({"J": 0.8, "IAE": 0.5, "time_ratio": 3.0}))
    assert [t.get_text() for t in fig.axes[0].get_yticklabels()] == ["J", "IAE"]


# -- the controllers' parameters and the compute section ------------------------------------

@pytest.fixture(scope="module")
def designed(tmp_path_factory) -> tuple[Path, str]:
    """The fabricated study with pid's declared params, a cached design of its gains, a
    design summary for hinf, and time ratios with the loop's wall times in the traces."""
    import pyarrow.parquet as pq
    import tomli_w

    result_dir = make_result_dir(tmp_path_factory.mktemp("designed"))
    declaration = __import__("tomllib").loads((result_dir / "study.toml").read_text())
    declaration["controllers"] = {
        "pid": {"plugin": "pid", "params": {"loops": [
            {"output": "pe", "input": "N_comp", "kp": -0.004, "ti": 1.1, "td": 0.0},
            {"output": "SH", "input": "valve", "tau_c": 20.0, "td": 0.0}]}},
        "hinf": {"plugin": "hinf-lpv", "params": {"model": "design", "noise": [5000.0, 0.5],
                                                  "schedule_filter": 1.0}}}
    (result_dir / "study.toml").write_text(tomli_w.dumps(declaration))
    cache = result_dir / "cache" / "controllers"
    cache.mkdir(parents=True)
    np.savez(cache / "pid-0123456789abcdef.npz", kc=np.array([-0.004, -0.11]),
             ti=np.array([1.1, 2.4]), bank=np.zeros((9, 4, 4)))
    # designed at another operating point: its kc on pe differs; the same design twice counts
    # once, a damaged file and another controller's (pid-fast) are left out
    np.savez(cache / "pid-fedcba9876543210.npz", kc=np.array([-0.005, -0.11]),
             ti=np.array([1.1, 2.4]), bank=np.ones((9, 4, 4)))
    np.savez(cache / "pid-00000000000000aa.npz", kc=np.array([-0.005, -0.11]),
             ti=np.array([1.1, 2.4]))
    (cache / "pid-1111111111111111.npz").write_bytes(b"PK\x03\x04 truncated")
    np.savez(cache / "pid-fast-0123456789abcdef.npz", kc=np.array([9.0, 9.0]),
             ti=np.array([9.0, 9.0]))
    manifest = json.loads((result_dir / "manifest.json").read_text())
    seconds = {}
    for index, run in enumerate(manifest["runs"]):
        if run["controller"] == "hinf":
            run["design"] = {"gamma": 2.5}
        if run["status"] == "ok":
            path = result_dir / run["trace"]
            table = pq.read_table(path)
            meta = json.loads(table.schema.metadata[b"acstudy"])
            seconds[run["run_id"]] = (0.5 + index, 0.25 * index)
            meta["run"] = {"controller_seconds": seconds[run["run_id"]][0],
                           "plant_seconds": seconds[run["run_id"]][1], "controller_steps": 100}
            pq.write_table(table.replace_schema_metadata(
                {b"acstudy": json.dumps(meta).encode()}), path)
    (result_dir / "manifest.json").write_text(json.dumps(manifest))
    metrics = pd.read_parquet(result_dir / "metrics.parquet")
    runs = metrics.drop_duplicates("run_id")[["run_id", "controller", "scenario", "seed"]]
    ratios = runs.assign(metric="time_ratio", signal="", unit="-",
                         value=[1e-3 * (i + 1) for i in range(len(runs))], relative=1.0)
    pd.concat([metrics, ratios]).to_parquet(result_dir / "metrics.parquet", index=False)
    return result_dir, build_report(result_dir).read_text(), seconds, ratios


def test_controller_parameters_with_units(designed):
    _, report, _, _ = designed
    part = report.split("## Controllers", 1)[1].split("\n## ", 1)[0]
    pid = {row[0]: row[1:] for row in [r for t in tables(part.split("### `pid`")[1])
                                       for r in [[k, *v] for k, v in t.items()]]}
    # units from the pid's params schema: kp in input unit / output unit, times in s
    assert pid["loops[pe -> N_comp].kp"] == ["-0.004", "rpm/Pa", "study"]
    assert pid["loops[pe -> N_comp].ti"] == ["1.1", "s", "study"]
    assert pid["loops[SH -> valve].tau_c"] == ["20", "s", "study"]
    assert "loops[SH -> valve].output" not in pid  # the loop's signals are its label
    # the cached designs: one row per loop, the range over the two distinct designs; the
    # 9 x 4 x 4 bank is no parameter to print
    assert pid["kc [pe -> N_comp]"] == ["-0.005 to -0.004", "—", "2 cached designs"]
    assert pid["kc [SH -> valve]"] == ["-0.11", "—", "2 cached designs"]
    assert pid["ti [SH -> valve]"] == ["2.4", "s", "2 cached designs"]
    assert not any(key.startswith("bank") for key in pid)
    (hinf,) = tables(part.split("### `hinf`")[1].split("### `pid`")[0])
    assert hinf["noise"] == ["[5000, 0.5]", "—", "study"]
    assert hinf["schedule_filter"] == ["1", "s", "study"]
    assert not any(key.startswith("kc") for key in hinf)  # it records a design summary


def test_compute_section_and_no_time_ratio_among_quality_indices(designed):
    _, report, seconds, ratios = designed
    for scenario in SCENARIOS:
        for table in tables(section(report, scenario)):
            assert not any("time_ratio" in cell for cell in table["header"])
    compute = report.split("## Compute", 1)[1].split("\n## ", 1)[0]
    (table,) = tables(compute)
    assert table["header"] == ["runs", "controller [s/run]", "plant [s/run]", "time ratio",
                               "largest time ratio"]
    for controller in CONTROLLERS:
        ids = [rid for rid in seconds if rid.startswith(f"{controller}__")]
        values = ratios[ratios["controller"] == controller]["value"].tolist()
        mean, half = _t_interval(values)
        assert table[f"`{controller}`"] == [
            str(len(ids)), f"{np.mean([seconds[i][0] for i in ids]):.3g}",
            f"{np.mean([seconds[i][1] for i in ids]):.3g}", f"{mean:.3g} ± {half:.3g}",
            f"{max(values):.3g}"]


def test_flat_panel_has_no_offset_notation(result_dir):
    """A signal constant up to rounding (e.g. the refrigerant charge) reads as its value, not
    as an offset plus 1e-13 ticks."""
    from dataclasses import replace

    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from acstudy import figures
    from acstudy.stored import load_manifest, read_declaration, read_traces
    from acstudy.traces import layout, study_units

    manifest = load_manifest(result_dir)
    traces = [t for t in read_traces(result_dir, manifest) if t.run["scenario"] == "step"]
    flat = [replace(t, columns={**t.columns, "output/T_eo": 281.0 + 1e-13 * np.sin(t.time)})
            for t in traces]
    drawn = {}
    figures.scenario_figures(manifest, "step", flat,
                             layout(manifest, read_declaration(result_dir), "step", flat),
                             study_units(flat), pd.DataFrame(columns=["controller", "metric",
                                                                      "signal", "relative"]),
                             lambda fig, name, caption: drawn.update({name: fig}))
    FigureCanvasAgg(drawn["others"]).draw()
    (panel,) = [ax for ax in drawn["others"].axes if ax.get_title() == "T_eo [degC]"]
    assert panel.yaxis.get_offset_text().get_text() == ""
    low, high = panel.get_ylim()
    assert low < 281.0 - 273.15 < high and high - low == pytest.approx(0.02 * 7.85, rel=1e-3)


def test_verdict_averages_each_seed_over_the_variants():
    from acstudy.report_tables import verdict

    manifest, metrics = _known_result()
    hot = metrics.assign(variant="hot", relative=metrics["relative"] * 3.0)
    hot["run_id"] = hot["run_id"] + "--hot"
    manifest["runs"] += [{**r, "run_id": r["run_id"] + "--hot", "variant": "hot"}
                         for r in manifest["runs"]]
    table = {row["controller"]: row for row in
             verdict(manifest, pd.concat([metrics, hot])).to_dict("records")}
    for c, by_scenario in KNOWN_J.items():  # (J + 3 J) / 2 per seed
        mean, half = _t_interval([2.0 * j for j in by_scenario["a"]])
        assert table[c][("a", "mean")] == pytest.approx(mean, rel=1e-12)
        assert table[c][("a", "half")] == pytest.approx(half, rel=1e-12)


def test_summary_with_a_negative_ratio_is_linear_and_shows_it():
    from acstudy.figures import summary_figure

    fig = summary_figure({"baseline": "pid", "controllers": ["hinf", "pid"]}, "s",
                         _relative({"J": 0.8, "min_SH": -0.5, "IAVU": 6.0}))
    (ax,) = fig.axes
    assert ax.get_xscale() == "linear"
    low, high = ax.get_xlim()
    assert low <= -0.5 and high >= 6.0
    assert sorted(round(p.get_width(), 9) for p in ax.patches) == [-1.5, -0.2, 5.0]
