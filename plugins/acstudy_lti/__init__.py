"""Plant "lti": a continuous-time linear state-space plant declared in the study file."""

from acstudy import hookimpl


@hookimpl
def acstudy_register_plants(register):
    register("lti", "acstudy_lti.plant:LtiPlant", params="acstudy_lti.plant:LtiParams",
             signals="acstudy_lti.plant:lti_signals",
             summary="continuous-time state space from the study file or an .npz")
