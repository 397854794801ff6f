"""acstudy-template: registers the controller "tuning-regulator"."""

from acstudy import hookimpl
from acstudy_template.regulator import RegulatorParams, TuningRegulator


@hookimpl
def acstudy_register_controllers(register):
    register("tuning-regulator", TuningRegulator, params=RegulatorParams,
             summary="Davison's tuning regulator: decoupled integral control (template plugin)")
