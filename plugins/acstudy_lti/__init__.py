"""Plant "lti": a continuous-time linear state-space plant declared in the study file."""

from acstudy import hookimpl
from acstudy_lti.plant import LtiParams, LtiPlant


@hookimpl
def acstudy_register_plants(register):
    register("lti", LtiPlant, params=LtiParams,
             summary="continuous-time state space from the study file or an .npz")
