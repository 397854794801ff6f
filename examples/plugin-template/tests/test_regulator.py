"""acstudy's controller contract for the tuning regulator, on the template's own plant."""

from acstudy_template.regulator import RegulatorParams, TuningRegulator
from acstudy_template.tanks import QuadrupleTank, TankParams

from acstudy.testing import check_controller


def test_contract():
    check_controller(TuningRegulator, RegulatorParams(epsilon=0.005), QuadrupleTank(TankParams()),
                     {"h1": 0.124, "h2": 0.127})
