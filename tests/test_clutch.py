"""The clutch contract (acstudy.clutch) on the quadruple tank with a scheduled clutch on v1:
while released the clutch's input is 0, the other input held, nothing commanded and the
controllers' integrators frozen; at the restart each built-in controller's integrator starts
from its reset value (within its limits); the start-up metric against closed forms; and, slow,
the closed-loop start-up and clutch-cycling studies on vcc-switched (every controller: SH
within 1 K after each start-up, never below 1 K for more than 5 s after the first 30 s)."""

import copy
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_components import HINF, SMC_SURFACES, TANK_STUDY, grid_model, params, plant

from acstudy import Clutch, ControllerContext, StudyError, validate
from acstudy.clutch import ENGAGED
from acstudy.metrics_startup import StartupParams, startup
from acstudy.plugins import default_registry
from acstudy.simulate import RunSetup, RunTrace, simulate

ROOT = Path(__file__).resolve().parents[1]
REGISTRY = default_registry()
H = 0.5
OFF, ON, END = 20.0, 40.0, 60.0  # s: released from OFF to ON


class ScheduledTank:
    """The quadruple tank with a clutch on v1 that only a scenario's schedule releases."""

    def __init__(self):
        self._plant = plant("lti", copy.deepcopy(TANK_STUDY["params"]))
        s = self._plant.signals
        self.signals = replace(s, roles=replace(s.roles, clutch=Clutch("v1")))

    def __getattr__(self, name):
        return getattr(self._plant, name)


def controller(name, values, tank, point):
    c = REGISTRY.get("controller", name)
    context = ControllerContext(plant=tank, signals=tank.signals, tracked=("y1", "y2"),
                                models={"grid": grid_model()}, sample_time=H, point=point)
    return c.factory(c.params.model_validate(values), context)


def run(name, values):
    """The loop with a reference step at 2 s and the clutch released over [OFF, ON)."""
    tank = ScheduledTank()
    point = tank.trim({"y1": 0.2, "y2": -0.1})
    setup = RunSetup(END, H, {"y1": lambda t: np.where(np.asarray(t) < 2.0, 0.2, 0.5),
                              "y2": lambda t: np.full(np.shape(t), -0.1)},
                     clutch=lambda t: np.where((np.asarray(t) >= OFF) & (np.asarray(t) < ON),
                                               0.0, 1.0))
    built = controller(name, values, tank, point)
    outcome = simulate(tank, built, setup, point)
    assert outcome.status == "ok", outcome.reason
    return outcome.trace, built


def samples(trace):
    t = trace.time
    return np.flatnonzero((t >= OFF) & (t < ON)), int(np.flatnonzero(t >= ON)[0])


def test_released_inputs_and_a_frozen_pid_that_restarts_from_zero():
    trace, pid = run("pid", {"loops": [{"output": "y1", "input": "v1"},
                                       {"output": "y2", "input": "v2"}]})
    released, restart = samples(trace)
    engaged = trace.column("internal", ENGAGED.name)
    assert np.all(engaged[released] == 0) and engaged[restart] == 1
    assert np.all(trace.column("input", "v1")[released] == 0.0)
    v2 = trace.column("input", "v2")
    assert np.all(v2[released] == v2[released[0] - 1])
    assert np.isnan(trace.column("command", "v1")[released]).all()
    for loop, (i, y) in enumerate((("v1", "y1"), ("v2", "y2"))):
        integral = trace.column("internal", f"I_{i}")
        assert np.all(integral[released] == integral[released[0] - 1])  # frozen
        # restarted from I = 0: one back-calculation step, I = Kc Ts/Ti e + Ts/Tt (u - v)
        e = trace.column("reference", y)[restart] - trace.column("measurement", y)[restart]
        v = trace.column("command", i)[restart] - trace.column("input", i)[restart - 1]
        u = trace.column("input", i)[restart] - trace.column("input", i)[restart - 1]
        kc, ti, tt = pid.kc[loop], pid.ti[loop], pid.tt[loop]
        assert integral[restart] == pytest.approx(kc * H / ti * e + H / tt * (u - v),
                                                  rel=1e-9, abs=1e-12)
    # not the state held since the release: the v1 loop had integrated the step to 0.029 V
    held = trace.column("internal", "I_v1")[restart - 1]
    assert held > 0.02 and trace.column("internal", "I_v1")[restart] < 0.1 * held


def test_hinf_lpv_integrators_restart_at_the_held_input():
    """u = u0 + s z: at the restart z = 0, so the command is the input held (v1 = 0)."""
    trace, _ = run("hinf-lpv", HINF)
    released, restart = samples(trace)
    for name in ("v1", "v2"):
        assert trace.column("command", name)[restart] == pytest.approx(
            trace.column("input", name)[restart - 1], abs=1e-12)


def test_smc_integral_restarts_inside_its_boundary_layer():
    """The integral of the surface s = e + lambda sigma restarts at its bumpless value, inside
    the layer: |lambda sigma| = |s - e| <= phi (e = y - r, measured)."""
    trace, smc = run("smc", {"model": "grid", "surfaces": SMC_SURFACES,
                             "disturbance_range": {"q1": 0.1}})
    released, restart = samples(trace)
    for k, name in enumerate(("y1", "y2")):
        s = trace.column("internal", f"s_{name}")
        assert np.all(s[released] == s[released[0] - 1])
        e = trace.column("measurement", name) - trace.column("reference", name)
        assert abs(s[restart] - e[restart]) <= smc.gains.layer[k]


class Recorder:
    """A controller that records the points it is reset at and the arguments of its steps."""

    def __init__(self, controller):
        self._controller, self.points, self.steps = controller, [], []

    def reset(self, point):
        self.points.append(point)
        self._controller.reset(point)

    def step(self, t, measurements, references, **extra):
        self.steps.append((t, measurements.copy(), np.array(references),
                           {k: np.array(v) for k, v in extra.items()}))
        return self._controller.step(t, measurements, references, **extra)

    def __getattr__(self, name):
        return getattr(self._controller, name)


WINDUP = {"pid": {"loops": [{"output": "y1", "input": "v1"}, {"output": "y2", "input": "v2"}]},
          "hinf-lpv": HINF,
          "smc": {"model": "grid", "surfaces": SMC_SURFACES, "disturbance_range": {"q1": 0.1}}}


@pytest.mark.parametrize("name", sorted(WINDUP))
def test_no_integrator_winds_up_while_released(name):
    """The y1 reference steps from 0.2 to 0.6 while the clutch is released (a controller
    stepped on would integrate 15 s of that error, and the v1 loop with its input at 0): at
    the restart every built-in controller with an integrator commands what the same design
    reset at the restart point commands (nothing carried over from before the release), within
    the input limits; the PI's integrals and smc's surface integrals lie within their
    limits there (PI: one back-calculation step from 0, inside the inputs' range; smc: its
    integral term inside the boundary layer)."""
    tank = ScheduledTank()
    point = tank.trim({"y1": 0.2, "y2": -0.1})
    setup = RunSetup(END, H, {"y1": lambda t: np.where(np.asarray(t) < OFF + 5.0, 0.2, 0.6),
                              "y2": lambda t: np.full(np.shape(t), -0.1)},
                     clutch=lambda t: np.where((np.asarray(t) >= OFF) & (np.asarray(t) < ON),
                                               0.0, 1.0))
    built = Recorder(controller(name, WINDUP[name], tank, point))
    outcome = simulate(tank, built, setup, point)
    assert outcome.status == "ok", outcome.reason
    trace = outcome.trace
    released, restart = samples(trace)
    assert len(built.points) == 2  # the start and the restart
    t, measured, references, extra = next(s for s in built.steps
                                          if s[0] == trace.time[restart])
    fresh = controller(name, WINDUP[name], tank, point)
    fresh.reset(built.points[-1])
    command = np.array([trace.column("command", i)[restart] for i in ("v1", "v2")])
    np.testing.assert_allclose(command, fresh.step(t, measured, references, **extra),
                               rtol=1e-12, atol=1e-12)
    inputs = tank.signals.inputs
    held = built.points[-1].inputs
    if name == "pid":
        for k, i in enumerate(("v1", "v2")):
            integral = trace.column("internal", f"I_{i}")[restart]
            assert inputs[k].lower - held[k] <= integral <= inputs[k].upper - held[k]
    if name == "smc":
        for k, y in enumerate(("y1", "y2")):
            e = trace.column("measurement", y)[restart] - trace.column("reference", y)[restart]
            s = trace.column("internal", f"s_{y}")[restart]
            assert abs(s - e) <= built.gains.layer[k]


def test_a_scenario_clutch_needs_a_plant_clutch(tmp_path):
    from conftest import small_study
    study = small_study()
    study["scenarios"]["step"]["clutch"] = {"kind": "constant", "value": 1.0}
    with pytest.raises(StudyError, match="scenarios.step.clutch.*the plant declares none"):
        validate(study)


def trace_of(time, y, reference, engaged, quality=None, peak=None):
    columns = {"output/SH": y, "reference/SH": reference, f"internal/{ENGAGED.name}": engaged}
    outputs = ("SH",)
    if quality is not None:
        columns["internal/plant.x_eo"] = quality
    if peak is not None:
        columns["output/T_dis"] = peak
        outputs += ("T_dis",)
    return RunTrace(time, columns, {"output/SH": "K", "output/T_dis": "K"}, ("SH",), (),
                    outputs, float(time[1] - time[0]))


def values(trace, **options):
    out = startup(StartupParams(output="SH", quality="plant.x_eo", peak="T_dis",
                                per_startup=True, **options))(trace)
    return {v.metric: v.value for v in out}


def test_startup_metric_closed_forms():
    """Two start-ups over 0-20 s and 30-60 s (h = 0.1 s): SH rises at 1 K/s from 5 K to its
    reference 8 K and holds (within 1 K from 2 s on); the second, judged although the run's
    end cuts it (shortest_judged 0), ends outside the band."""
    h = 0.1
    t = np.arange(601) * h
    engaged = ((t < 20) | (t >= 30)).astype(float)
    y = np.where(t < 20, np.minimum(5.0 + t, 8.0), 0.0)
    y = np.where(t >= 30, np.minimum(0.5 + (t - 30), 8.0), y)
    y[t >= 59] = 5.0  # the second start-up ends 3 K off
    quality = np.where((t >= 30) & (t < 31.5), 0.9, 1.05)
    peak = 350.0 + np.where(t < 20, 10.0, 20.0) * np.exp(-((t % 30) - 1.0) ** 2)
    v = values(trace_of(t, y, np.full(len(t), 8.0), engaged, quality, peak),
               shortest_judged=0.0)
    assert v["startups"] == 2
    assert v["settle_start1"] == pytest.approx(2.0, abs=h / 2)
    assert v["settle_start2"] == np.inf and v["startup_settle"] == np.inf
    assert v["wet_start1"] == 0.0 and v["wet_start2"] == pytest.approx(1.5, abs=h / 2)
    assert v["startup_wet"] == pytest.approx(1.5, abs=h / 2)
    assert v["peak_start1"] == pytest.approx(360.0) and v["peak_start2"] == pytest.approx(370.0)
    # below 1 K while engaged after 30 s: the second start-up's first 0.5 s, then from 59 s?
    # (5 K: not low) -> 0.5 s; the first start-up is inside the 30 s grace
    assert v["longest_low"] == pytest.approx(0.5, abs=h / 2)
    assert values(trace_of(t, y, np.full(len(t), 8.0), engaged), grace=0.0)["longest_low"] \
        == pytest.approx(0.5, abs=h / 2)


def test_startup_reach_excursion_and_a_start_up_cut_by_the_run_end():
    """One start-up over 0-60 s (h = 0.1 s), reference 8 K: SH rises at 1 K/s from 5 K (in
    the 1 K band from 2 s), leaves it over 5-7 s (6 K) and over 40-45 s (10.5 K: 2.5 K off),
    else holds 8 K. Strictly settled at 45 s; entering the band for 10 s first at 7 s (the
    stretch from 2 s lasts 3 s), for 2 s at 2 s; 2.5 K the largest error after either. The
    clutch engages again for the run's last 0.6 s (SH 0): too short to be judged, so it is
    counted apart and not read as never settling, unless shortest_judged is 0."""
    h = 0.1
    t = np.arange(1001) * h
    engaged = ((t < 60) | (t > 99.45)).astype(float)
    y = np.minimum(5.0 + t, 8.0)
    y[(t > 4.95) & (t < 6.95)] = 6.0
    y[(t > 39.95) & (t < 44.95)] = 10.5
    y[t > 59.95] = 0.0
    trace = trace_of(t, y, np.full(len(t), 8.0), engaged)
    v = values(trace, hold=10.0)
    assert v["startups"] == 2 and v["startups_cut"] == 1
    assert v["settle_start1"] == pytest.approx(45.0, abs=h / 2)
    assert v["reach_start1"] == pytest.approx(7.0, abs=h / 2)
    assert v["excursion_start1"] == pytest.approx(2.5)
    assert np.isnan(v["settle_start2"]) and np.isnan(v["reach_start2"])
    assert v["startup_settle"] == pytest.approx(45.0, abs=h / 2)
    assert v["startup_reach"] == pytest.approx(7.0, abs=h / 2)
    assert v["startup_excursion"] == pytest.approx(2.5)
    assert values(trace, hold=2.0)["startup_reach"] == pytest.approx(2.0, abs=h / 2)
    strict = values(trace, hold=10.0, shortest_judged=0.0)
    assert strict["startups_cut"] == 0 and strict["startup_settle"] == np.inf
    assert strict["startup_reach"] == np.inf
    assert "startup_reach" not in values(trace)  # no hold, no reach


def test_startup_metric_needs_the_engagement_column():
    t = np.arange(10) * 0.1
    trace = RunTrace(t, {"output/SH": t, "reference/SH": t}, {}, ("SH",), (), ("SH",), 0.1)
    assert startup(StartupParams())(trace) == []


CONTROLLERS = ("pid", "hinf-lpv", "hinf-tp", "smc")


def study_metrics(name, tmp_path_factory):
    """Per controller, the status, failure reason and metrics (metric -> value) of its run
    of studies/NAME.toml."""
    from acstudy import run as run_study
    results = run_study(ROOT / "studies" / f"{name}.toml", out=tmp_path_factory.mktemp(name),
                        jobs=2)
    m, runs = results.metrics, results.runs.set_index("controller")
    return {c: (runs.loc[c, "status"], runs.loc[c, "reason"],
                m[m.controller == c].set_index("metric")["value"]) for c in CONTROLLERS}


@pytest.fixture(scope="module")
def startup_study(tmp_path_factory):
    """startup-closed-loop's metrics (about 20 min of CPU)."""
    return study_metrics("startup-closed-loop", tmp_path_factory)


@pytest.fixture(scope="module")
def cycling_study(tmp_path_factory):
    """clutch-cycling-closed-loop's metrics (about 20 min of CPU)."""
    return study_metrics("clutch-cycling-closed-loop", tmp_path_factory)


@pytest.mark.slow
@pytest.mark.parametrize("name", CONTROLLERS)
def test_startup_closed_loop_settles_after_each_start(startup_study, name):
    """Every controller on startup-closed-loop: SH within 1 K of its reference after each of
    the two start-ups (from the equalized soak at t = 0 and after the 400 s stop) within
    2 min, SH never below 1 K for more than 5 s after the first 30 s."""
    status, reason, m = startup_study[name]
    assert status == "ok", reason
    assert m["startups"] == 2
    assert 0 < m["settle_start1"] < 120 and 0 < m["settle_start2"] < 120
    assert m["longest_low"] <= 5.0


@pytest.mark.slow
@pytest.mark.parametrize("name", CONTROLLERS)
def test_clutch_cycling_closed_loop_settles_after_each_start(cycling_study, name):
    """Every controller on clutch-cycling-closed-loop: the thermostat cycles the clutch (a
    start-up every 100 s: 90 s on, 10 s off; the seventh engages at the run's last sample,
    too short to be judged), SH reaches its reference's 1 K band and holds it for 10 s within
    the 90 s of every judged start-up, and never stays below 1 K for more than 5 s after the
    first 30 s."""
    status, reason, m = cycling_study[name]
    assert status == "ok", reason
    assert m["startups"] == 7 and m["startups_cut"] == 1
    assert m["startup_reach"] < 90.0
    assert m["longest_low"] <= 5.0


def test_smc_on_surface_start_takes_up_the_error():
    """start = "on-surface": the first command is the held input even with a tracking error
    (s starts at its bumpless value), and the error then decays with the surface pole while
    the law holds it on the surface; the default start sees the error as a step."""
    tank = ScheduledTank()
    point = tank.trim({"y1": 0.2, "y2": -0.1})
    setup = RunSetup(30.0, H, {"y1": lambda t: np.full(np.shape(t), 0.3),
                               "y2": lambda t: np.full(np.shape(t), -0.1)})
    first = {}
    for start in ("bumpless", "on-surface"):
        built = controller("smc", {"model": "grid", "surfaces": SMC_SURFACES,
                                   "disturbance_range": {"q1": 0.1}, "start": start},
                           tank, point)
        trace = simulate(tank, built, setup, point).trace
        first[start] = np.array([trace.column("command", n)[0] for n in ("v1", "v2")])
        if start == "on-surface":
            s = trace.column("internal", "s_y1")
            assert abs(s[0]) <= built.gains.layer[0]
    assert first["on-surface"] == pytest.approx(point.inputs, abs=1e-9)
    assert np.max(np.abs(first["bumpless"] - point.inputs)) > 1e-3
