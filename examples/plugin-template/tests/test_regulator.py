"""The template's own tests: acstudy's controller contract on a small LTI plant."""

from acstudy_lti.plant import LtiParams, LtiPlant
from acstudy_template.regulator import RegulatorParams, TuningRegulator

from acstudy.testing import check_controller


def test_contract():
    plant = LtiPlant(LtiParams(
        A=[[-1.0, 0.0], [0.5, -2.0]], B=[[1.0, 0.0], [0.0, 1.0]], C=[[1.0, 0.0], [0.0, 1.0]],
        D=[[0.0, 0.0], [0.0, 0.0]],
        states=[{"name": "x1"}, {"name": "x2"}], inputs=[{"name": "u1"}, {"name": "u2"}],
        outputs=[{"name": "y1"}, {"name": "y2"}]))
    check_controller(TuningRegulator, RegulatorParams(epsilon=0.5), plant, {"y1": 1.0, "y2": 2.0})
