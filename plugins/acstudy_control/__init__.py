"""Controllers: "pid" (multi-loop PID, the industrial baseline), "hold" (open loop)."""

from acstudy import hookimpl
from acstudy_control.hold import Hold
from acstudy_control.pid import PidParams, make_pid


@hookimpl
def acstudy_register_controllers(register):
    register("pid", make_pid, params=PidParams,
             summary="multi-loop PID with back-calculation anti-windup; SIMC tuning")
    register("hold", Hold, summary="holds the inputs of the initial operating point")
