"""A scenario's start-up strategy (``acstudy.clutch.StartupDecl``) on the quadruple tank with a
clutch on v1 (``test_clutch.ScheduledTank``), against closed forms: the references ramped from
the restart point at the declared rate, the start values taken while released, the open-loop
hand-over until the measured output is in its range, and the loop thermostat's band and
minimum on and off times."""

from dataclasses import replace

import numpy as np
import pytest
from test_clutch import END, H, OFF, ON, ScheduledTank, controller, samples

from acstudy import Signal, StudyError, validate
from acstudy.clutch import ENGAGED, StartupDecl
from acstudy.simulate import RunSetup, simulate

PI = {"loops": [{"output": "y1", "input": "v1"}, {"output": "y2", "input": "v2"}]}
RELEASE = staticmethod(lambda t: np.where((np.asarray(t) >= OFF) & (np.asarray(t) < ON),
                                          0.0, 1.0))


def run(startup, plant=None, clutch=RELEASE.__func__, duration=END):
    tank = plant or ScheduledTank()
    point = tank.trim({"y1": 0.2, "y2": -0.1})
    setup = RunSetup(duration, H, {"y1": lambda t: np.full(np.shape(t), 0.5),
                                   "y2": lambda t: np.full(np.shape(t), -0.1)},
                     clutch=clutch, startup=StartupDecl.model_validate(startup))
    outcome = simulate(tank, controller("pid", PI, tank, point), setup, point)
    assert outcome.status == "ok", outcome.reason
    return outcome.trace


def test_references_ramp_from_the_restart_point_at_the_declared_rate():
    """At t = 0 and at the restart the y1 reference starts at the measured y1 and moves to
    the set-point 0.5 at 0.02 /s: r(t) = 0.5 + sign(d) max(|d| - 0.02 (t - t0), 0), d the
    measured y1 minus 0.5 at t0; y2 (no ramp) keeps its set-point."""
    trace = run({"ramps": {"y1": 0.02}})
    t, r = trace.time, trace.column("reference", "y1")
    y = trace.column("measurement", "y1")
    _, restart = samples(trace)
    for t0, start, stop in ((0, 0, int(OFF / H)), (ON, restart, len(t))):
        d = y[start] - 0.5
        expected = 0.5 + np.sign(d) * np.maximum(abs(d) - 0.02 * (t[start:stop] - t0), 0.0)
        np.testing.assert_allclose(r[start:stop], expected, rtol=0, atol=1e-12)
    assert abs(y[restart] - 0.5) > 0.1  # the restart is a ramp, not a step
    assert np.all(trace.column("reference", "y2") == -0.1)


def test_start_values_while_released():
    trace = run({"inputs": {"v2": 0.1}})
    released, restart = samples(trace)
    assert np.all(trace.column("input", "v2")[released] == 0.1)
    assert np.all(trace.column("input", "v1")[released] == 0.0)  # a stop


def test_handover_waits_for_the_measured_output_in_its_range():
    """After each engagement control stays off, the inputs at their start values, until the
    measured y1 reads in [0.3, 1.0] (the first start: from 0.2); the controller then restarts
    there, its first command the start values when the references equal the outputs."""
    trace = run({"inputs": {"v1": 1.0, "v2": 0.0}, "handover": {"y1": (0.3, 1.0)},
                 "ramps": {"y1": 1.0, "y2": 1.0}})
    engaged = trace.column("internal", ENGAGED.name)
    y1 = trace.column("measurement", "y1")
    inside = (y1 >= 0.3) & (y1 <= 1.0)
    first = int(np.argmax(inside))
    assert first * H > 2.0 and np.all(engaged[:first] == 0.5) and engaged[first] == 1
    assert np.all(trace.column("input", "v1")[:first] == 1.0)
    assert np.isnan(trace.column("command", "v1")[:first]).all()
    # the y1 reference ramps from the hand-over's y1; y2 starts at its own reading
    assert trace.column("reference", "y1")[first] == pytest.approx(y1[first], abs=1e-12)


def test_handover_hold_keeps_control_off_until_the_ranges_held_that_long():
    """handover_hold 1.5 s (3 samples): the controller restarts 1.5 s after the measured y1
    reads in [0.3, 1.0] (at the first start from 0.2 outside, at the restart from the
    engagement, y1 inside then), having stayed inside since."""
    trace = run({"inputs": {"v1": 1.0, "v2": 0.0}, "handover": {"y1": (0.3, 1.0)},
                 "handover_hold": 1.5, "ramps": {"y1": 1.0, "y2": 1.0}})
    engaged = trace.column("internal", ENGAGED.name)
    y1 = trace.column("measurement", "y1")
    inside = (y1 >= 0.3) & (y1 <= 1.0)
    _, restart = samples(trace)
    hold = round(1.5 / H)
    for start in (0, restart):
        first = start + int(np.argmax(inside[start:]))
        assert np.all(inside[first:first + hold + 1])
        assert np.all(engaged[start:first + hold] == 0.5) and engaged[first + hold] == 1
    assert not inside[0] and inside[restart]


def test_a_run_starting_inside_the_handover_ranges_starts_controlled():
    """From the trim (y1 0.2 inside [0.1, 1.0]) the hold is waived at t = 0, not after the
    restart (y1 inside at the engagement, controlled 1.5 s later)."""
    trace = run({"handover": {"y1": (0.1, 1.0)}, "handover_hold": 1.5})
    engaged = trace.column("internal", ENGAGED.name)
    _, restart = samples(trace)
    assert engaged[0] == 1
    assert np.all(engaged[restart:restart + 3] == 0.5) and engaged[restart + 3] == 1


def test_handover_time_bounds_the_open_loop_start():
    trace = run({"handover": {"y1": (5.0, 6.0)}, "handover_time": 3.0})
    engaged = trace.column("internal", ENGAGED.name)
    assert np.flatnonzero(engaged == 1.0)[0] == round(3.0 / H)
    assert np.all(engaged[:round(3.0 / H)] == 0.5)


class ThermostatTank(ScheduledTank):
    """The tank whose simulator reports "cool" = -y1 (a temperature that falls as the
    controller raises y1), for a loop thermostat."""

    def __init__(self):
        super().__init__()
        self.signals = replace(self.signals, internal=(Signal("cool", "m"),))

    def simulator(self, sample_time):
        sim = self._plant.simulator(sample_time)
        tank = self

        class Reporting:
            def __getattr__(self, name):
                return getattr(sim, name)

            def outputs(self, u, d):
                tank.last = np.asarray(sim.outputs(u, d))
                return tank.last

            def internals(self):
                return np.array([-tank.last[0]])
        return Reporting()


def test_thermostat_band_and_minimum_times():
    """The controller raises y1 toward 0.5; the thermostat releases (a stop: v1 = 0) when
    -y1 < -0.35 after at least 60 s on and engages when -y1 > -0.3 after at least 15 s off
    (both bind: -y1 crosses before them): at every release -y1 is below -0.35, at every
    engagement above -0.3, every stretch on lasts >= 60 s and off >= 15 s."""
    thermostat = {"signal": "cool", "off_below": -0.35, "on_above": -0.3, "min_on": 60.0,
                  "min_off": 15.0}
    trace = run({"thermostat": thermostat}, ThermostatTank(), clutch=None, duration=400.0)
    engaged = trace.column("internal", ENGAGED.name)
    cool = trace.column("internal", "plant.cool")
    edges = np.flatnonzero(np.diff(engaged)) + 1
    assert len(edges) >= 4 and edges[0] * H == pytest.approx(60.0)
    # both bind: below off_below before 60 s on, above on_above before 15 s off
    assert np.any(cool[:edges[0]] < -0.35)
    assert np.any(cool[edges[0]:edges[0] + round(15.0 / H)] > -0.3)
    for k in edges:
        if engaged[k] == 0:
            assert cool[k] < -0.35
        else:
            assert cool[k] > -0.3
    stretches = np.diff(np.r_[0, edges])
    for k, length in zip(np.r_[0, edges[:-1]], stretches):
        assert length * H >= (60.0 if engaged[k] == 1 else 15.0) - 1e-9
    assert np.all(trace.column("input", "v1")[engaged == 0] == 0.0)


def test_startup_names_what_the_run_has(tmp_path):
    from conftest import small_study
    study = small_study()
    study["scenarios"]["step"]["startup"] = {"ramps": {"y1": 0.1}}
    with pytest.raises(StudyError, match="scenarios.step.startup.*the plant declares none"):
        validate(study)
    with pytest.raises(ValueError, match="rates must be positive"):
        StartupDecl.model_validate({"ramps": {"y1": 0.0}})
    with pytest.raises(ValueError, match="on_above .* must be above off_below"):
        StartupDecl.model_validate({"thermostat": {"signal": "T", "off_below": 2.0,
                                                   "on_above": 1.0}})
