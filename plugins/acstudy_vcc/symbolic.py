"""The symbolic model of "vcc-mbm" (``acstudy.symbolic``): the cycle's Z(x) xdot = f(x, u, d)
with its varying parameters as theta (``cycle.build_cycle``), so every variant of one plant
structure shares the same functions (and whatever a controller compiles from them)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from acstudy.symbolic import SymbolicModel
from acstudy_vcc.cycle import INPUTS, STATE_SCALES, STATES


def symbolic_model(cycle, signals, theta: np.ndarray) -> SymbolicModel:
    """The model of ``cycle`` (unbound: d is [d; theta]) with ``signals``' inputs, disturbances
    and outputs, at parameter values ``theta``."""
    nd = len(signals.disturbances)
    x, v = ca.MX.sym("x", len(STATES)), ca.MX.sym("xdot", len(STATES))
    u, d = ca.MX.sym("u", len(INPUTS)), ca.MX.sym("d", nd)
    th = ca.MX.sym("theta", len(cycle.parameters))
    dt = ca.vertcat(d, th)
    no_z = ca.MX(0, 1)
    return SymbolicModel(
        states=STATES, inputs=signals.inputs, disturbances=signals.disturbances,
        outputs=signals.outputs,
        residual=ca.Function("residual", [x, v, u, d, th], [cycle.residual(x, v, no_z, u, dt)],
                             ["x", "xdot", "u", "d", "theta"], ["r"]),
        xdot=ca.Function("xdot", [x, u, d, th], [cycle.xdot(x, u, dt)],
                         ["x", "u", "d", "theta"], ["xdot"]),
        output_function=ca.Function("outputs", [x, u, d, th], [cycle.outputs(x, u, dt)],
                                    ["x", "u", "d", "theta"], ["y"]),
        state_scales=np.array(STATE_SCALES, dtype=float),
        parameters=tuple(cycle.parameters), theta=np.asarray(theta, dtype=float))
