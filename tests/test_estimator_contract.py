"""The estimator contract: what simulate feeds an estimator and when, what the controller gets,
how a study declares estimators, and how the runner designs them at the operating point."""

import copy
import sys

import control
import numpy as np
import pytest
from acstudy_control.hold import Hold
from acstudy_control.pid import LoopParams, Pid, PidParams
from acstudy_lti.plant import LtiParams, LtiPlant
from conftest import FIRST_ORDER, small_study
from pydantic import BaseModel

from acstudy import (ControllerContext, Estimator, EstimatorContext, EstimatorRef, Signal,
                     hookimpl)
from acstudy.plugins import load_registry
from acstudy.workspace import Workspace
from acstudy.signals import SignalContext, StepsParams, steps
from acstudy.simulate import RunSetup, initial_point, simulate
from acstudy.study import StudyError, validate_study

TS = 0.1


def plant():
    return LtiPlant(LtiParams(**copy.deepcopy(FIRST_ORDER["params"])))


class Predictor:
    """Open-loop ZOH model of the first-order plant (python-control's c2d): its estimate equals
    the true state only if it gets the inputs applied over the last sample."""

    estimates = (Signal("x", "K"), Signal("u_seen", "W"))

    def __init__(self, params, context: EstimatorContext):
        lin = context.plant.linearize(context.point)
        sys = control.c2d(control.ss(lin.A, np.hstack([lin.B, lin.Bd]), lin.C, 0), TS, "zoh")
        self.A, self.B = np.asarray(sys.A), np.asarray(sys.B)
        self.context = context
        self.calls = []

    def reset(self, point):
        self.x = point.state.copy()
        self.d = point.disturbances.copy()
        self.first = True

    def update(self, t, measurements, inputs):
        self.calls.append((t, measurements.copy(), inputs.copy()))
        if not self.first:
            self.x = self.A @ self.x + self.B @ np.r_[inputs, self.d]
        self.first = False
        return np.r_[self.x, inputs]


class EstimatePid(Pid):
    """PI on the estimate instead of the measurement."""

    def step(self, t, measurements, references, *, estimates):
        self.seen = estimates
        return super().step(t, estimates["pred"][:1], references)


def test_estimator_gets_measurements_and_last_applied_inputs():
    p = plant()
    setup = RunSetup(duration=5.0, sample_time=TS, references={"y": steps(
        StepsParams(initial=0.0, steps=[(1.0, 1.0)]), SignalContext(None))},
        noise_std={"y": 0.05})
    point = initial_point(p, setup)
    estimator = Predictor(None, EstimatorContext(p, p.signals, ("y",), {"y": 0.05}, {}, point,
                                                 TS))
    assert isinstance(estimator, Estimator)
    context = ControllerContext(plant=p, signals=p.signals, tracked=("y",), models={},
                                sample_time=TS, point=point, estimators={"pred": estimator})
    controller = EstimatePid(PidParams(loops=[LoopParams(output="y", input="u", kp=1.0,
                                                         ti=2.0)]), context)
    outcome = simulate(p, controller, setup, point, {"pred": estimator})
    assert outcome.status == "ok", outcome.reason
    trace = outcome.trace
    # the open-loop model tracks the true state exactly when fed u(k-1)
    assert np.allclose(trace.column("internal", "pred.x"), trace.column("state", "x"),
                       rtol=0, atol=1e-12)
    applied = trace.column("input", "u")
    assert np.array_equal(trace.column("internal", "pred.u_seen")[1:], applied[:-1])
    assert trace.column("internal", "pred.u_seen")[0] == point.inputs[0]
    measured = np.array([m[0] for _, m, _ in estimator.calls])
    assert np.array_equal(measured, trace.column("measurement", "y"))
    assert not np.array_equal(measured, trace.column("output", "y"))  # noisy
    assert trace.units["internal/pred.x"] == "K" and trace.units["state/x"] == "K"
    assert np.array_equal(controller.seen["pred"], np.r_[trace.column("state", "x")[-1],
                                                          applied[-2]])


class BadShape(Predictor):
    def update(self, t, measurements, inputs):
        return np.zeros(3)


def test_estimate_shape_is_checked_at_run_time():
    p = plant()
    setup = RunSetup(duration=1.0, sample_time=TS, references={})
    point = p.trim({"u": 0.0})
    estimator = BadShape(None, EstimatorContext(p, p.signals, ("y",), {}, {}, point, TS))
    hold = Hold(None, ControllerContext(plant=p, signals=p.signals, tracked=(), models={},
                                        sample_time=TS))
    hold.step = lambda t, measurements, references, estimates: hold._u.copy()
    outcome = simulate(p, hold, setup, point, {"bad": estimator})
    assert outcome.status == "failed"
    assert "estimator 'bad' estimates has shape (3,), expected (2,) at t = 0 s" in outcome.reason


class PredictorParams(BaseModel):
    pass


class UsesEstimator(BaseModel):
    loops: list[LoopParams]
    estimator: EstimatorRef


def make_estimate_pid(params, context):
    return EstimatePid(PidParams(loops=params.loops), context)


@hookimpl
def acstudy_register_estimators(register):
    register("predictor", Predictor, params=PredictorParams)


@hookimpl
def acstudy_register_controllers(register):
    register("estimate-pid", make_estimate_pid, params=UsesEstimator)


def registry_():
    """The installed plugins plus this module's estimator and controller."""
    return load_registry(extra=(("estimator-test", sys.modules[__name__]),))


def study_data(estimator="pred"):
    data = small_study()
    data["estimators"] = {"pred": {"plugin": "predictor"}}
    data["controllers"]["est"] = {"plugin": "estimate-pid", "params": {
        "loops": [{"output": "y", "input": "u", "kp": 1.0, "ti": 2.0}],
        "estimator": estimator}}
    return data


def test_study_declares_estimators_and_controllers_name_them(tmp_path):
    registry = registry_()
    study = validate_study(study_data(), tmp_path / "s.toml", registry)
    assert study.estimator_refs["controllers.est"] == ["pred"]
    with pytest.raises(StudyError, match=r"controllers\.est\.params\.estimator: names estimator "
                                         r"'nope', which is not declared \(declared estimators: "
                                         r"pred\)"):
        validate_study(study_data("nope"), tmp_path / "s.toml", registry)
    data = study_data()
    data["estimators"]["pred"]["plugin"] = "no-such"
    with pytest.raises(StudyError, match=r"estimators\.pred\.plugin: no estimator plugin named"):
        validate_study(data, tmp_path / "s.toml", registry)


def test_workspace_designs_estimators_at_the_scenario_point(tmp_path):
    registry = registry_()
    data = study_data()
    data["scenarios"]["step"]["disturbances"] = {"d": {"kind": "constant", "value": 0.2}}
    ws = Workspace(data, tmp_path / "s.toml", tmp_path / "out", registry)
    point = ws.initial_point("step")
    assert point["d"] == pytest.approx(0.2) and point["y"] == pytest.approx(0.0)
    estimators = ws.estimators("est", "step", point)
    assert estimators["pred"].context.point is point
    assert estimators["pred"].context.noise_std == {"y": 0.01}
    controller = ws.controller("est", "step", point, estimators)
    spec = next(r for r in ws.study.runs if r.controller == "est")
    outcome = simulate(ws.plant, controller, ws.setup(spec), point, estimators)
    assert outcome.status == "ok"
    assert np.allclose(outcome.trace.column("internal", "pred.x"),
                       outcome.trace.column("state", "x"), atol=1e-12)
