"""Measured outputs: sensors with default noise, derived measurements, scenario overrides;
controllers see only measurements, traces see every output; the A/C plant's superheat is
computed from its pe and T_eo sensors (against CoolProp)."""

import copy
from dataclasses import replace

import numpy as np
import pytest
from acstudy_control.hold import Hold
from conftest import small_study
from acstudy_lti.plant import LtiParams, LtiPlant

from acstudy import ControllerContext, DerivedMeasurement, Sensor
from acstudy.measurements import MeasurementError, Measurements
from acstudy.plugins import default_registry
from acstudy.simulate import RunSetup, simulate
from acstudy.study import StudyError, validate_study

TWO = dict(A=[[-1.0, 0.0], [0.0, -2.0]], B=[[1.0], [1.0]], C=[[1.0, 0.0], [0.0, 1.0]],
           D=[[0.0], [0.0]], states=[{"name": "x1"}, {"name": "x2"}],
           inputs=[{"name": "u"}], outputs=[{"name": "y1"}, {"name": "y2"}])


class SensedLti(LtiPlant):
    """y1 is sensed (noise 0.1 by default); ``gap`` = y1 - 1 is derived; y2 is not measured."""

    def __init__(self):
        super().__init__(LtiParams(**copy.deepcopy(TWO)))
        self.signals = replace(self.signals, sensors=(Sensor("y1", 0.1),), derived=(
            DerivedMeasurement("y2", ("y1",), lambda y1: 2.0 * y1 - 1.0),))


def test_sensors_noise_defaults_overrides_and_derived():
    signals = SensedLti().signals
    m = Measurements(signals)
    assert m.names == ("y1", "y2") and m.sensed == ("y1",)
    assert np.array_equal(m.noise_std, [0.1])
    assert np.allclose(m(np.array([3.0, 99.0]), np.array([0.5])), [3.5, 6.0])
    assert m.noise_at(np.array([3.0, 99.0]))["y2"] == pytest.approx(0.2, rel=1e-6)
    assert np.array_equal(Measurements(signals, noise_std={"y1": 0.0}).noise_std, [0.0])
    both = Measurements(signals, sensed=["y1", "y2"])  # y2 sensed directly: nothing derived
    assert both.names == ("y1", "y2") and both.derived == ()
    with pytest.raises(MeasurementError, match="y2 is computed from y1: give their noise"):
        Measurements(signals, noise_std={"y2": 1.0})
    with pytest.raises(MeasurementError, match="no output 'z'"):
        Measurements(signals, sensed=["z"])
    plain = Measurements(LtiPlant(LtiParams(**copy.deepcopy(TWO))).signals)
    assert plain.names == ("y1", "y2") and np.array_equal(plain.noise_std, [0.0, 0.0])


class Recording(Hold):
    def step(self, t, measurements, references):
        self.seen = measurements.copy()
        return super().step(t, measurements, references)


def test_controllers_get_measurements_and_traces_get_every_output():
    p = SensedLti()
    point = p.trim({"u": 1.0})
    context = ControllerContext(plant=p, signals=p.signals, tracked=(), models={},
                                sample_time=0.1, measured=("y1", "y2"))
    controller = Recording(None, context)
    outcome = simulate(p, controller, RunSetup(duration=1.0, sample_time=0.1, references={}),
                       point)
    trace = outcome.trace
    y1 = trace.column("measurement", "y1")
    assert 0.03 < np.std(y1 - trace.column("output", "y1")) < 0.3  # the sensor's default
    assert np.allclose(trace.column("measurement", "y2"), 2 * y1 - 1)  # derived from y1
    assert np.allclose(trace.column("output", "y2"), point["y2"])  # the truth is logged
    assert np.allclose(controller.seen, [y1[-1], 2 * y1[-1] - 1])


class Preview(Hold):
    preview = 3

    def step(self, t, measurements, references, *, preview):
        self.previews.append(preview.copy())
        return super().step(t, measurements, references)


def test_reference_preview():
    from acstudy.signals import SignalContext, StepsParams, steps
    p = LtiPlant(LtiParams(**copy.deepcopy(TWO)))
    controller = Preview(None, ControllerContext(plant=p, signals=p.signals, tracked=("y1",),
                                                 models={}, sample_time=0.1))
    controller.previews = []
    ref = steps(StepsParams(initial=0.0, steps=[(0.25, 1.0)]), SignalContext(None))
    simulate(p, controller, RunSetup(duration=0.5, sample_time=0.1, references={"y1": ref}),
             p.trim({"u": 0.0}))
    assert np.array_equal(controller.previews[0][:, 0], [0.0, 0.0, 1.0])  # t = 0.1, 0.2, 0.3
    assert np.array_equal(controller.previews[-1][:, 0], [1.0, 1.0, 1.0])  # past the end
    assert controller.previews[0].shape == (3, 1)


def test_study_checks_the_measured_names(tmp_path):
    data = small_study()
    data["scenarios"]["step"]["measured"] = ["nope"]
    with pytest.raises(StudyError, match=r"scenarios\.step\.measured\.nope: the plant has no "
                                         r"output 'nope'"):
        validate_study(data, tmp_path / "s.toml", default_registry())


@pytest.mark.slow
def test_ac_superheat_is_computed_from_pe_and_T_eo():
    import CoolProp.CoolProp as CP
    from acstudy_vcc.plant import make_mbm
    plant = make_mbm()
    m = Measurements(plant.signals)
    assert m.names == ("pe", "pc", "T_eo", "SH")
    point = plant.trim({"pe": 2.1e5, "SH": 6.0})
    values = m(point.outputs, np.zeros(3))
    assert values[3] == pytest.approx(point["SH"], abs=1e-4)  # the model's own SH output
    reference = point["T_eo"] - CP.PropsSI("T", "P", point["pe"], "Q", 1, "R134a")
    assert values[3] == pytest.approx(reference, abs=0.02)  # CoolProp's saturation curve
    # first-order noise propagation: dTsat/dpe (Clausius-Clapeyron slope from CoolProp)
    slope = (CP.PropsSI("T", "P", 2.1e5 + 50, "Q", 1, "R134a")
             - CP.PropsSI("T", "P", 2.1e5 - 50, "Q", 1, "R134a")) / 100
    expected = np.hypot(0.05, slope * 300.0)
    assert m.noise_at(point.outputs)["SH"] == pytest.approx(expected, rel=0.02)


def test_superheat_table_against_its_spline_numpy_interp_and_coolprop():
    import CoolProp.CoolProp as CP
    from acstudy_vcc.plant import Superheat
    superheat = Superheat("R134a")
    low, high = Superheat.TABLE_RANGE
    pressures = np.r_[np.geomspace(low, high, 397), 1.7e5 + 1e3 * np.arange(61), low, high]
    tsat = np.array([superheat.saturation_temperature(p) for p in pressures.tolist()])
    spline = np.array([float(superheat._spline(p)) for p in pressures.tolist()])
    assert np.max(np.abs(tsat - spline)) < 1e-4  # the documented table accuracy
    # the same linear interpolation in log p as numpy's (to round-off: math.log vs np.log)
    interp = np.interp(np.log(pressures), superheat._logp, superheat._table)
    assert np.max(np.abs(tsat - interp)) < 1e-10
    coolprop = np.array([CP.PropsSI("T", "P", p, "Q", 1, "R134a") for p in pressures.tolist()])
    assert np.max(np.abs(tsat - coolprop)) < 0.02  # the plant's saturation curve
    # SH from the (pe, T_eo) readings; outside the table the spline itself
    assert superheat(2.1e5, 280.0) == pytest.approx(280.0 - CP.PropsSI("T", "P", 2.1e5, "Q", 1,
                                                                       "R134a"), abs=0.02)
    assert superheat(0.3e5, 250.0) == 250.0 - float(superheat._spline(0.3e5))
