"""Controllers: "pid" (multi-loop PID, the industrial baseline), "hinf-lpv" (self-scheduled,
sampled-data H-inf LPV on a TP polytope or a grid LPV model), "hinf-descriptor" (the same
scheduling, designed on a descriptor grid model), "switched-lpv" (switched LPV
with hysteresis over overlapping subsets), "smc" (sliding-mode control with a scheduled
first-order model), "nmpc" (nonlinear MPC on the plant's symbolic model), "hold" (open
loop); estimators "kalman" (linear Kalman filter at the operating point), "ukf" (unscented Kalman filter on a
local-model network) and "ekf" (extended Kalman filter on the same network), all with
offset-free disturbance states."""

from acstudy import hookimpl

# "module:attribute" references: each is imported when its component is first used


@hookimpl
def acstudy_register_controllers(register):
    register("pid", "acstudy_control.pid:make_pid", params="acstudy_control.pid:PidParams",
             summary="multi-loop PID with back-calculation anti-windup; SIMC tuning")
    register("hinf-lpv", "acstudy_control.hinf_lpv:make_hinf_lpv",
             params="acstudy_control.hinf_lpv_params:HinfLpvParams",
             summary="self-scheduled sampled-data H-inf LPV: polytopic on a TP model "
                     "or gridded (constant / rate-bounded Lyapunov) on a grid model")
    register("hinf-descriptor", "acstudy_control.hinf_descriptor:make_hinf_descriptor",
             params="acstudy_control.hinf_descriptor_params:HinfDescriptorParams",
             summary="gridded LPV H-inf designed on a descriptor model E(p) x' = A(p) x + "
                     "B(p) u (descriptor bounded real lemma), scheduled as hinf-lpv")
    register("switched-lpv", "acstudy_control.switched_lpv:make_switched_lpv",
             params="acstudy_control.switched_lpv_params:SwitchedLpvParams",
             summary="switched LPV H-inf with hysteresis over overlapping subsets of a grid "
                     "model's box, one parameter-dependent Lyapunov matrix per subset")
    register("smc", "acstudy_control.smc:make_smc", params="acstudy_control.smc_params:SmcParams",
             summary="multivariable sliding-mode control: integral surfaces, equivalent "
                     "control from a scheduled first-order model, boundary layer or "
                     "super-twisting")
    register("nmpc", "acstudy_control.nmpc:make_nmpc",
             params="acstudy_control.nmpc_params:NmpcParams",
             summary="nonlinear MPC on the plant's symbolic model: Radau collocation, soft "
                     "output bounds, real-time iteration (qpOASES/OSQP) or IPOPT")
    register("hold", "acstudy_control.hold:Hold",
             summary="holds the inputs of the initial operating point")


@hookimpl
def acstudy_register_estimators(register):
    register("kalman", "acstudy_control.estimators:make_kalman",
             params="acstudy_control.estimators:KalmanParams",
             summary="linear Kalman filter (filterpy) on a design model at the operating point, "
                     "integrating output or input disturbances")
    register("ukf", "acstudy_control.ukf:make_ukf",
             params="acstudy_control.estimators:UkfParams",
             summary="unscented Kalman filter (filterpy) on the local-model network of a "
                     "jacobian-grid model, integrating disturbances")
    register("ekf", "acstudy_control.ekf:make_ekf",
             params="acstudy_control.estimators:EkfParams",
             summary="extended Kalman filter (filterpy) on the local-model network of a "
                     "jacobian-grid model (the ukf's), integrating disturbances")
