"""acstudy-template: registers the plant "quadruple-tank" and the controller "tuning-regulator"."""

from acstudy import hookimpl
from acstudy_template.regulator import RegulatorParams, TuningRegulator
from acstudy_template.tanks import QuadrupleTank, TankParams


@hookimpl
def acstudy_register_plants(register):
    register("quadruple-tank", QuadrupleTank, params=TankParams,
             summary="Johansson's quadruple-tank process, nonlinear (template plugin)")


@hookimpl
def acstudy_register_controllers(register):
    register("tuning-regulator", TuningRegulator, params=RegulatorParams,
             summary="Davison's tuning regulator: decoupled integral control (template plugin)")
