"""acstudy.testing: the contract checks pass on the built-ins and catch broken components."""

import copy
import dataclasses

import numpy as np
import pytest
from acstudy_control.hold import Hold
from acstudy_control.pid import LoopParams, PidParams, make_pid
from acstudy_lti.plant import LtiParams, LtiPlant

from acstudy.testing import check_controller, check_plant

TWO_BY_TWO = dict(
    A=[[-1.0, 0.2], [0.1, -0.5]], B=[[1.0, 0.0], [0.3, 1.0]], C=[[1.0, 0.0], [0.0, 1.0]],
    D=[[0.0, 0.0], [0.0, 0.0]], states=[{"name": "x1"}, {"name": "x2"}],
    inputs=[{"name": "u1", "lower": -5, "upper": 5}, {"name": "u2"}],
    outputs=[{"name": "y1"}, {"name": "y2"}])


def plant():
    return LtiPlant(LtiParams(**copy.deepcopy(TWO_BY_TWO)))


def test_builtins_pass():
    check_plant(plant(), {"y1": 1.0, "u2": 0.5})
    loops = [LoopParams(output="y1", input="u1"), LoopParams(output="y2", input="u2", kp=0.5,
                                                              ti=2.0)]
    check_controller(make_pid, PidParams(loops=loops), plant(), {"y1": 1.0, "y2": -1.0})
    check_controller(Hold, None, plant(), {"y1": 1.0, "y2": -1.0}, tracked=())


class Jumpy(Hold):
    """Starts with a kick: not bumpless."""

    def step(self, t, measurements, references):
        return self._u + 1.0


class Forgetful(Hold):
    """reset does not reset its drift."""

    drift = 0.0

    def step(self, t, measurements, references):
        Forgetful.drift += 1e-3
        return self._u + (Forgetful.drift if t > 0 else 0.0)


class Drifting(LtiPlant):
    """Its simulator advances with 1 % more input than it is given: inconsistent with the
    trimmed equilibrium."""

    def simulator(self, sample_time):
        sim = super().simulator(sample_time)
        advance = sim.advance
        sim.advance = lambda inputs, disturbances: advance(1.01 * inputs, disturbances)
        return sim


@pytest.mark.parametrize("controller, message", [(Jumpy, "not bumpless"),
                                                 (Forgetful, "reset does not restore")])
def test_broken_controllers_are_caught(controller, message):
    with pytest.raises(AssertionError, match=message):
        check_controller(controller, None, plant(), {"y1": 1.0, "y2": -1.0}, tracked=())


def test_broken_plant_is_caught():
    with pytest.raises(AssertionError, match="drifts away"):
        check_plant(Drifting(LtiParams(**copy.deepcopy(TWO_BY_TWO))), {"y1": 1.0, "y2": 2.0})


def test_trim_targets_are_checked():
    class Lying(LtiPlant):
        def trim(self, targets, disturbances=None):
            point = super().trim(targets, disturbances)
            return type(point)(point.signals, point.state, point.inputs, point.disturbances,
                               point.outputs + np.array([0.1, 0.0]))
    with pytest.raises(AssertionError, match="misses its target"):
        check_plant(Lying(LtiParams(**copy.deepcopy(TWO_BY_TWO))), {"y1": 1.0, "y2": 2.0})


def _run(checks, name):
    return next(c for c in checks if c.name == name)


class WrongB(LtiPlant):
    """Linearization with a B 10 % off the simulated plant."""

    def linearize(self, point):
        lin = super().linearize(point)
        return type(lin)(lin.point, lin.states, lin.A, lin.B * 1.1, lin.Bd, lin.C, lin.D,
                         lin.Dd)


class Sticky(LtiPlant):
    """Its simulator's reset keeps the previous run's state."""

    def simulator(self, sample_time):
        sim = super().simulator(sample_time)
        first = sim.reset

        def reset(point, used=[]):
            if not used:
                used.append(1)
                first(point)
        sim.reset = reset
        return sim


def test_new_plant_checks_catch_what_they_name():
    from acstudy.testing import plant_checks
    good = {c.name for c in plant_checks(plant(), {"y1": 1.0, "u2": 0.5})}
    assert "plant: linearize matches a one-sample finite difference" in good
    wrong = WrongB(LtiParams(**copy.deepcopy(TWO_BY_TWO)))
    with pytest.raises(AssertionError, match="over one sample is"):
        _run(plant_checks(wrong, {"y1": 1.0, "u2": 0.5}),
             "plant: linearize matches a one-sample finite difference")()
    sticky = Sticky(LtiParams(**copy.deepcopy(TWO_BY_TWO)))
    with pytest.raises(AssertionError, match="reset does not restore a used simulator"):
        _run(plant_checks(sticky, {"y1": 1.0, "u2": 0.5}), "plant: reset of a used simulator")()
    for check in plant_checks(plant(), {"y1": 1.0, "u2": 0.5}):
        check()


def test_signal_and_metric_checks_catch_broken_ones():
    from acstudy.metrics import MetricValue
    from acstudy.signals import ConstantParams, constant
    from acstudy.testing import check_metric, check_signal, closed_loop
    check_signal(constant, ConstantParams(value=1.0))
    with pytest.raises(AssertionError, match="for a float differs"):
        check_signal(lambda params, context: (lambda t: np.asarray(t) * 0 + np.ndim(t)), None)
    p = plant()
    outcome = closed_loop(p, Hold(None, _hold_context(p)), duration=2.0, sample_time=0.1,
                          initial={"u1": 0.0, "u2": 0.0})
    assert outcome.status == "ok"

    def mutating(params):
        def metric(trace):
            trace.columns["output/y1"][:] = 99.0
            return [MetricValue("m", "y1", "-", 1.0)]
        return metric
    with pytest.raises(AssertionError, match="modified the trace"):
        check_metric(mutating, None, outcome.trace)


def _hold_context(p):
    from acstudy import ControllerContext
    return ControllerContext(plant=p, signals=p.signals, tracked=(), models={}, sample_time=0.1)


class Drifter:
    """An estimator whose estimate of y1 walks away from the equilibrium."""

    from acstudy import Signal as _Signal
    estimates = (_Signal("y1", ""),)

    def __init__(self, params, context):
        self.y0 = context.point["y1"]

    def reset(self, point):
        self.k = 0

    def update(self, t, measurements, inputs):
        self.k += 1
        return np.array([self.y0 + 0.01 * self.k])


def test_estimator_check_catches_a_drifting_estimate():
    from acstudy.testing import check_estimator
    with pytest.raises(AssertionError, match="estimate y1 leaves the equilibrium value"):
        check_estimator(Drifter, None, plant(), {"y1": 1.0, "u2": 0.5})


class Descriptor(LtiPlant):
    """The same plant linearized as an index-1 descriptor system: an algebraic z = x1 + u1,
    y1 = z - u1, the rows mixed by an invertible matrix (E singular, not diagonal)."""

    scale_B = 1.0

    def linearize(self, point):
        lin = super().linearize(point)
        n, m = lin.A.shape[0], lin.B.shape[1]
        E = np.zeros((n + 1, n + 1))
        E[:n, :n] = np.eye(n)
        A = np.zeros((n + 1, n + 1))
        A[:n, :n], A[n, 0], A[n, n] = lin.A, 1.0, -1.0
        B = np.vstack([lin.B * self.scale_B, np.eye(1, m)])
        Bd = np.vstack([lin.Bd, np.zeros((1, lin.Bd.shape[1]))])
        C = np.hstack([lin.C, np.zeros((lin.C.shape[0], 1))])
        C[0, 0], C[0, n] = 0.0, 1.0
        D = lin.D.copy()
        D[0, 0] -= 1.0
        mix = np.array([[1.0, 0.5, 0.2], [0.0, 2.0, -1.0], [0.3, 0.0, 1.0]])
        return type(lin)(lin.point, lin.states + (lin.states[0],), mix @ A, mix @ B, mix @ Bd,
                         C, D, lin.Dd, E=mix @ E)


class WrongDescriptor(Descriptor):
    scale_B = 1.1


def test_linearize_check_covers_index_one_descriptor_forms():
    from acstudy.testing import plant_checks
    name = "plant: linearize matches a one-sample finite difference"
    _run(plant_checks(Descriptor(LtiParams(**copy.deepcopy(TWO_BY_TWO))),
                      {"y1": 1.0, "u2": 0.5}), name)()
    with pytest.raises(AssertionError, match="over one sample is"):
        _run(plant_checks(WrongDescriptor(LtiParams(**copy.deepcopy(TWO_BY_TWO))),
                          {"y1": 1.0, "u2": 0.5}), name)()


def test_a_dead_time_plant_passes_once_it_declares_its_pade_horizon():
    """tests/deadtime_plant.py: the Pade linearization of an input delay passes every plant
    check when it declares the window where it holds, and fails the linearize check (naming
    the declaration) when it claims to be exact."""
    from deadtime_plant import DEAD_TIME, DeadTimePlant
    from acstudy.testing import plant_checks
    check_plant(DeadTimePlant(), {"y": 1.0})
    name = "plant: linearize matches a one-sample finite difference"
    undeclared = _run(plant_checks(DeadTimePlant(declare_horizon=False), {"y": 1.0}), name)
    with pytest.raises(AssertionError, match="over one sample.*Linearization.horizon"):
        undeclared()
    # the declared window is what is compared: one that starts inside the dead time fails
    early = DeadTimePlant()
    early.linearize = lambda point: dataclasses.replace(
        DeadTimePlant.linearize(early, point), horizon=(0.0, 4 * DEAD_TIME))
    with pytest.raises(AssertionError, match="of the declared horizon"):
        _run(plant_checks(early, {"y": 1.0}), name)()


class OffByFraction(Hold):
    """An LQI-like start: the first command is ``FRACTION`` of each input's range off the
    trimmed inputs (a rounding of its own trim), and stays there."""

    FRACTION = 2e-5

    def step(self, t, measurements, references):
        return self._u + self.FRACTION * np.array([10.0, 4.0])


def test_bumpless_tolerance_is_a_fraction_of_the_input_range():
    limited = copy.deepcopy(TWO_BY_TWO)
    limited["inputs"][1].update(lower=-2.0, upper=2.0)  # ranges 10 and 4
    tank = LtiPlant(LtiParams(**limited))
    check_controller(OffByFraction, None, tank, {"y1": 0.1, "y2": -0.1}, tracked=())

    class FarOff(OffByFraction):
        FRACTION = 1e-3
    with pytest.raises(AssertionError, match="not bumpless.*0.001 of the input range"):
        check_controller(FarOff, None, tank, {"y1": 0.1, "y2": -0.1}, tracked=())
