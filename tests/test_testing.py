"""acstudy.testing: the contract checks pass on the built-ins and catch broken components."""

import copy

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
    def simulator(self, sample_time):
        sim = super().simulator(sample_time)
        sim._Bu = sim._Bu * 1.01  # inconsistent with the trimmed equilibrium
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
