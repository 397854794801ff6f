"""Plant "lti": a continuous-time linear state-space plant declared in the study file."""
