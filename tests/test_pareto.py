"""Sweeps and Pareto fronts: the sweep declaration's expansion and errors, the non-dominated set
against brute force, the equal-effort interpolation against a power law, and a swept PI on the
first-order plant of tests/conftest.py against its closed form.

The plant is a first-order lag (gain 1, tau 2 s) under a PI whose zero cancels its pole
(ti = tau): the loop is first order with time constant tau / kp, so a unit step (noise-free)
gives IAE = tau / kp and an input moving from 0 to kp then down to 1, a total variation
IAVU = 2 kp - 1 (1 <= kp <= 2, inside the input limits). Against a baseline kp_b the point of
kp is tracking kp_b / kp and effort (2 kp - 1) / (2 kp_b - 1).
"""

import copy
import itertools
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import acstudy
from acstudy.errors import StudyError
from acstudy.figures_pareto import pareto_figure
from acstudy.plugins import default_registry
from acstudy.report_pareto import (common_effort, front, non_dominated, scenario_points,
                                   tracking_at)
from acstudy.study import validate_study
from conftest import small_study

TAU = 2.0
KP_BASE = 1.0
KPS = [1.0, 1.25, 1.5, 2.0]


def swept_study(sweep=None, **controller):
    """The small study with "fast", a PI with its zero on the plant's pole, swept in kp."""
    study = small_study(index={"IAE": 1.0})
    del study["scenarios"]["step"]["noise"]
    study["controllers"] = {
        "pi": {"plugin": "pid", "baseline": True,
               "params": {"loops": [{"output": "y", "input": "u", "kp": KP_BASE, "ti": TAU}]}},
        "fast": {"plugin": "pid",
                 "params": {"loops": [{"output": "y", "input": "u", "kp": 1.0, "ti": TAU}]},
                 "sweep": {"loops.0.kp": KPS} if sweep is None else sweep} | controller}
    study["run"] = {"seeds": [0]}
    return study


def validated(study):
    return validate_study(study, Path("swept.toml"), default_registry())


def errors_of(study) -> list[str]:
    with pytest.raises(StudyError) as info:
        validated(study)
    return str(info.value).splitlines()


def test_sweep_expands_into_one_controller_per_point():
    study = swept_study({"loops.0.kp": [1.0, 2.0], "loops.0.ti": [2.0, 3.0]})
    study["run"]["controllers"] = ["fast", "pi"]
    result = validated(study)
    assert list(result.decl.controllers) == ["pi", "fast-s1", "fast-s2"]
    assert [s.controller for s in result.runs] == ["fast-s1", "fast-s2", "pi"]
    for k, (kp, ti) in enumerate([(1.0, 2.0), (2.0, 3.0)], start=1):
        loop = result.params[f"controllers.fast-s{k}"].loops[0]
        assert (loop.kp, loop.ti) == (kp, ti)
        assert result.decl.controllers[f"fast-s{k}"].sweep is None
    assert result.sweeps == {"fast": {"paths": ["loops.0.kp", "loops.0.ti"], "points": {
        "fast-s1": {"loops.0.kp": 1.0, "loops.0.ti": 2.0},
        "fast-s2": {"loops.0.kp": 2.0, "loops.0.ti": 3.0}}}}
    assert result.resolved()["sweeps"] == result.sweeps  # kept in the results' study.toml


@pytest.mark.parametrize("sweep, controller, expected", [
    ({"loops.0.kp": [1.0]}, {},
     'controllers.fast.sweep."loops.0.kp": 1 value(s): a sweep needs at least 2'),
    ({"loops.0.kp": [1.0, 2.0], "loops.0.ti": [1.0, 2.0, 3.0]}, {},
     'controllers.fast.sweep: the lists are zipped (point k takes the k-th value of each), '
     'so they must have one length; got "loops.0.kp" 2, "loops.0.ti" 3'),
    ({"loops.1.kp": [1.0, 2.0]}, {},
     "controllers.fast.sweep.\"loops.1.kp\": not in the params of controller 'fast' "
     "(no item 1)"),
    ({"loops.0.ti": [1.0, -2.0]}, {},
     "controllers.fast.sweep.\"loops.0.ti\".1: controller 'fast' refuses -2.0: "
     "controllers.fast.params.loops.0.ti: Input should be greater than 0"),
    ({"loops.0.kp": ["1", 2.0]}, {},
     "controllers.fast.sweep.\"loops.0.kp\".0: controller 'fast' refuses '1': "
     "controllers.fast.params.loops.0.kp: Input should be a valid number"),
    ({"loops.0.kp": [1.0, 2.0]}, {"baseline": True},
     "controllers.fast.baseline: the baseline cannot be swept"),
])
def test_sweep_errors_name_the_key(sweep, controller, expected):
    lines = errors_of(swept_study(sweep, **controller))
    assert any(line.startswith(f"swept.toml: {expected}") for line in lines), lines


def test_a_swept_param_left_at_its_default_is_set():
    result = validated(swept_study({"loops.0.td": [0.0, 0.5]}))
    assert [result.params[f"controllers.fast-s{k}"].loops[0].td for k in (1, 2)] == [0.0, 0.5]


def test_a_swept_controller_is_not_tuned():
    study = swept_study()
    study["scenarios"]["train"] = copy.deepcopy(study["scenarios"]["step"])
    study["run"]["scenarios"] = ["step"]
    study["tune"] = {"parameters": {"fast": {"loops.0.kp": [0.5, 2.0]}}, "scenarios": ["train"],
                     "budget": 10}
    assert "swept.toml: tune.parameters.fast: controller 'fast' is swept: tune one " \
           "controller, sweep another" in errors_of(study)


def test_sweep_point_names_must_be_free():
    study = swept_study({"loops.0.kp": [1.0, 2.0]})
    study["controllers"]["fast-s2"] = study["controllers"]["pi"] | {"baseline": False}
    assert "swept.toml: controllers.fast.sweep: point 2 would be named 'fast-s2', which is " \
           "already a declared controller" in errors_of(study)


def test_non_dominated_against_brute_force():
    rng = np.random.default_rng(7)
    for _ in range(50):
        n = int(rng.integers(1, 12))
        effort = rng.integers(1, 6, n).astype(float)  # integers: ties in both coordinates
        tracking = rng.integers(1, 6, n).astype(float)
        expected = [not any(effort[j] <= effort[i] and tracking[j] <= tracking[i]
                            and (effort[j], tracking[j]) != (effort[i], tracking[i])
                            for j in range(n)) for i in range(n)]
        assert non_dominated(effort, tracking).tolist() == expected
    assert non_dominated([1.0, math.nan, 2.0], [2.0, 0.1, 1.0]).tolist() == [True, False, True]


def test_front_is_sorted_by_effort_and_tracking_falls():
    x, y = front([3.0, 1.0, 2.0, 2.5, 1.0], [1.0, 3.0, 2.0, 2.5, 3.0])
    assert x.tolist() == [1.0, 2.0, 3.0] and y.tolist() == [3.0, 2.0, 1.0]


def test_equal_effort_interpolation_is_exact_on_a_power_law():
    c, k = 0.8, 0.6  # tracking = c effort^-k: a straight line in log-log
    effort = np.array([0.3, 0.7, 1.6, 4.0])
    tracking = c * effort ** -k
    for target in (0.3, 0.5, 1.0, 2.2, 4.0):
        assert tracking_at(effort, tracking, target) == pytest.approx(c * target ** -k,
                                                                      rel=1e-12)
    assert math.isnan(tracking_at(effort, tracking, 0.29))  # never extrapolated
    assert math.isnan(tracking_at(effort, tracking, 4.01))
    # past the front's end, up to the largest swept effort: the front's last point
    assert tracking_at(effort, tracking, 5.0, reach=6.0) == tracking[-1]
    assert math.isnan(tracking_at(effort, tracking, 6.5, reach=6.0))
    fronts = {"a": (effort, tracking), "b": (np.array([0.5, 9.0]), np.array([2.0, 1.0]))}
    assert common_effort(fronts) == (pytest.approx(math.sqrt(0.5 * 4.0)), ["a", "b"])
    # c shares 5-6 with b alone: the range of the most fronts, the wider of two pairs
    fronts["c"] = (np.array([5.0, 6.0]), np.array([1.0, 0.5]))
    assert common_effort(fronts) == (pytest.approx(math.sqrt(0.5 * 4.0)), ["a", "b"])
    # a's largest swept effort 5.5 (reach) brings a into 5-5.5: a, b and c share it
    assert common_effort(fronts, {"a": 5.5}) == (pytest.approx(math.sqrt(5.0 * 5.5)),
                                                 ["a", "b", "c"])
    assert math.isnan(common_effort({"a": fronts["a"], "c": fronts["c"]})[0])


@pytest.fixture(scope="module")
def swept_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pareto")
    return acstudy.run(swept_study(), out=folder)


def test_swept_pi_points_against_closed_form(swept_run):
    result_dir = Path(swept_run.directory)
    manifest = json.loads((result_dir / "manifest.json").read_text())
    declaration = tomllib.loads((result_dir / "study.toml").read_text())
    points = scenario_points(manifest, declaration, swept_run.metrics)
    swept = points[points["family"] == "fast"].reset_index(drop=True)
    kp = np.array(KPS)
    assert swept["tracking"].to_numpy() == pytest.approx(KP_BASE / kp, rel=0.03)
    assert swept["effort"].to_numpy() == pytest.approx((2 * kp - 1) / (2 * KP_BASE - 1),
                                                       rel=0.03)
    assert swept["non_dominated"].all()  # more effort, less error: every point on the front
    assert swept["label"].tolist() == [f"{v:g}" for v in KPS]
    base = points[points["controller"] == "pi"].iloc[0]
    assert (base["tracking"], base["effort"]) == (1.0, 1.0)
    # kp 1 is the baseline's own tuning: at the baseline's effort the front gives its IAE
    x, y = front(swept["effort"], swept["tracking"])
    assert tracking_at(x, y, 1.0) == pytest.approx(1.0, rel=1e-3)
    # between kp 1.5 (effort 2) and 2 (effort 3) the front is the chord in log-log
    middle = math.sqrt(2.0 * 3.0)
    expected = math.exp(np.interp(math.log(middle), np.log([2.0, 3.0]),
                                  np.log([1 / 1.5, 1 / 2.0])))
    assert tracking_at(x, y, middle) == pytest.approx(expected, rel=0.03)


def test_report_has_the_pareto_section_and_figure(swept_run):
    result_dir = Path(swept_run.directory)
    report = (result_dir / "report.md").read_text()
    assert "## Pareto fronts: tracking against effort" in report
    section = report.split("## Pareto fronts")[1].split("\n## ")[0]
    row = next(line for line in section.splitlines() if line.startswith("| `fast`"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == str(len(KPS))  # front points
    assert float(cells[4]) == pytest.approx(1.0, rel=1e-3)  # tracking at the baseline's effort
    assert cells[5] == "1.00"  # the only family: the least there
    assert (result_dir / "figures" / "step-pareto.png").stat().st_size > 10_000
    assert (result_dir / "figures" / "step-pareto.svg").is_file()
    designs = sorted(p.name.split("-")[1] for p in (result_dir / "cache" / "controllers")
                     .glob("fast-s*.npz"))
    assert designs == [f"s{k}" for k in range(1, len(KPS) + 1)]  # a design per value


def test_point_labels_cover_no_other_label_and_no_other_point():
    """Two fronts whose points nearly coincide (3 % apart), the baseline on one of them: at the
    default place (up right) their labels overlap; placed, no two label boxes intersect and no
    label box holds another point's centre."""
    rows = [{"controller": f"{family}{k}", "family": family, "point": k, "label": f"{10 * e:g}",
             "parameter": "w", "tracking": shift / e, "effort": shift * e, "non_dominated": True}
            for family, shift in (("a", 1.0), ("b", 1.03))
            for k, e in enumerate((0.5, 1.0, 2.0), start=1)]
    rows.append({"controller": "pid", "family": "pid", "point": 0, "label": "", "parameter": "",
                 "tracking": 1.0, "effort": 1.0, "non_dominated": True})
    points = pd.DataFrame(rows)
    fronts = {family: front(group["effort"], group["tracking"])
              for family, group in points[points["family"] != "pid"].groupby("family")}
    fig = pareto_figure("step", points, fronts, "pid", [1.0])
    fig.draw_without_rendering()
    renderer = fig.canvas.get_renderer()
    ax = fig.axes[0]
    labels = [text for text in ax.texts if text.get_text()]
    assert len(labels) == 6
    boxes = [text.get_window_extent(renderer) for text in labels]
    for i, j in itertools.combinations(range(len(boxes)), 2):
        assert not boxes[i].overlaps(boxes[j]), (labels[i].get_text(), labels[j].get_text())
    centres = ax.transData.transform(points[["effort", "tracking"]].to_numpy(float))
    for text, box in zip(labels, boxes):
        own = ax.transData.transform(text.xy)
        assert not any(box.contains(*c) for c in centres if not np.allclose(c, own))
