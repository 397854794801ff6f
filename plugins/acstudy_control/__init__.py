"""Controllers: "pid" (multi-loop PID, the industrial baseline), "hinf-lpv" (self-scheduled,
sampled-data H-inf LPV on a TP polytope or a grid LPV model), "hold" (open loop); estimators
"kalman" (linear Kalman filter at the operating point) and "ukf" (unscented Kalman filter on a
local-model network), both with offset-free disturbance states."""

from acstudy import hookimpl
from acstudy_control.estimators import KalmanParams, UkfParams, make_kalman
from acstudy_control.hinf_lpv import HinfLpvParams, make_hinf_lpv
from acstudy_control.hold import Hold
from acstudy_control.pid import PidParams, make_pid
from acstudy_control.ukf import make_ukf


@hookimpl
def acstudy_register_controllers(register):
    register("pid", make_pid, params=PidParams,
             summary="multi-loop PID with back-calculation anti-windup; SIMC tuning")
    register("hinf-lpv", make_hinf_lpv, params=HinfLpvParams,
             summary="self-scheduled sampled-data H-inf LPV: polytopic on a TP model "
                     "or gridded (constant / rate-bounded Lyapunov) on a grid model")
    register("hold", Hold, summary="holds the inputs of the initial operating point")


@hookimpl
def acstudy_register_estimators(register):
    register("kalman", make_kalman, params=KalmanParams,
             summary="linear Kalman filter (filterpy) on a design model at the operating point, "
                     "integrating output or input disturbances")
    register("ukf", make_ukf, params=UkfParams,
             summary="unscented Kalman filter (filterpy) on the local-model network of a "
                     "jacobian-grid model, integrating disturbances")
