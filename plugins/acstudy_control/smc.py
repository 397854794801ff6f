"""Controller "smc": multivariable sliding-mode tracking with integral sliding surfaces.

Per tracked output i (as many as the plant has inputs), with e = y - r and sigma = int(e):

    s_i = e_i + lambda_i sigma_i

Control-oriented model (:mod:`acstudy_control.smc_model`, identified at design time from the
trim points and linearizations of a jacobian-grid model and scheduled on the grid's signals,
e.g. pe and SH): dy/dt = A(p) (y - y*(p)) + B(p) (u - u*(p) + d_u) + E(p) (d - d*(p)), d_u the
input disturbance. Setting ds/dt = v gives the equivalent control plus the switching term v
(:mod:`acstudy_control.smc_law`, boundary layer or super-twisting):

    u = u*(p) - d_u_hat + B(p)^-1 (dr/dt - Lambda e - A(p) (y - y*(p)) + v)

y and p are the estimator's estimates of the tracked and scheduling outputs when one is named
(else the measurements); d_u_hat its input-disturbance estimates d_<input> when it has them (an
estimator with disturbance_model = "input": the air-flow disturbance acts through them), else 0,
through a first-order low-pass of time constant ``disturbance_filter`` (backward Euler; 0:
none). The filter keeps the estimate's sample-to-sample noise, which the equivalent control
would pass to the inputs one to one, out of them; what it delays of a disturbance step decays
as exp(-t / tau_f) from at most the step's effect, which the disturbance part of the bound
(below) already covers.
dr/dt comes from a one-sample reference preview. The gains follow from the stated bounds
(``surfaces.*.model_error`` plus the effect of ``disturbance_range`` through max |E(p)| over
the grid): K = D + eta, layer phi = K tau.

Limits: the command is rate-limited (``rate_limits``) and clipped to the actuator limits.
Anti-windup: conditional integration, sigma (and the super-twisting integrator nu) held during
a sample in which an input was limited. Bumpless start: sigma (boundary layer) or nu
(super-twisting) set so that the first command is the operating point's input when the
references equal the outputs; with ``start = "on-surface"`` the first sample's sigma (and
nu) also take up the tracking error and its term -Lambda e of the equivalent control, so that
the first command is the input held whatever the error (``smc_law``, ``on_surface``):
integral sliding mode without a reaching phase (Utkin, Guldner & Shi,
docs/references.md), in which the error decays as e(0) exp(-lambda t) and sigma returns to its
start as it does, instead of integrating a start-up's whole error (a restart after a clutch
release, ``acstudy.clutch``).
Internal signals: the sliding variables s_<output>, switching terms v_<output> and, with an
estimator, the estimated outputs y_hat_<output> and disturbances d_hat_<input> the law uses.

Per sample the law is one CasADi function compiled to C (:mod:`acstudy.codegen`; the model
table, gains and limits are its inputs, so a new design reuses the cached library); the design
and the bumpless start are numpy.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from acstudy import ControllerContext, LpvGridModel, OperatingPoint, Signal
from acstudy.codegen import bind, compile_library
from acstudy_control.scheduling import grid_weights
from acstudy_control.smc_law import BoundaryLayer, SuperTwisting, surface_gains
from acstudy_control.smc_model import ScheduledModel, scheduled_model
from acstudy_control.smc_params import SmcParams

# inputs of the compiled law: the sample, its state, then the design
_INPUTS = ("source", "r", "r_next", "applied", "state", "axes", "model", "pole", "gains",
           "lower", "upper", "rate", "h", "d_gain")


@lru_cache(maxsize=16)
def _law_function(n_source: int, y_index: tuple[int, ...], p_index: tuple[int, ...],
                  d_index: tuple[int, ...] | None, counts: tuple[int, ...], switching: str,
                  log_y: bool, on_surface: bool = False) -> ca.Function:
    """One sample of the law (module docstring) as a CasADi function of ``_INPUTS`` to the
    command u, the next state and the internal signals. source: the estimates (or
    measurements) the law reads y (y_index), p (p_index) and d_u (d_index) from; state:
    [sigma, nu, d_f, unlimited command, e, s, started] of the last sample. First the
    conditional integration of the last sample (when its command was applied unlimited),
    then the new command; ``on_surface``: at the first sample sigma takes up the error (s at
    its bumpless value)."""
    q, G = len(y_index), int(np.prod(counts))
    term = BoundaryLayer if switching == "boundary-layer" else SuperTwisting
    sym = ca.SX.sym
    source, r, r_next, applied = sym("source", n_source), sym("r", q), sym("r_next", q), \
        sym("applied", q)
    state = sym("state", 6 * q + 1)
    axes, model = sym("axes", sum(counts)), sym("model", 2 * q + 2 * q * q, G)
    pole, gains, lower, upper, rate = (sym(name, size) for name, size in (
        ("pole", q), ("gains", 2 * q), ("lower", q), ("upper", q), ("rate", q)))
    h, d_gain = sym("h"), sym("d_gain")
    sigma, nu, d, command, e, s = (state[k * q:(k + 1) * q] for k in range(6))
    limited = ca.sum1(ca.fabs(applied - command) > 1e-9 * ca.fmax(1.0, ca.fabs(command))) > 0
    integrate = (state[6 * q] > 0.5) * (1 - limited)
    sigma = ca.if_else(integrate, sigma + h * e, sigma)
    nu = ca.if_else(integrate, term.advance(nu, s, h, gains), nu)
    pick = lambda index: ca.vertcat(*[source[i] for i in index])  # noqa: E731
    y, p = pick(y_index), pick(p_index)
    if d_index is not None:
        d = d + d_gain * (pick(d_index) - d)
    bounds = np.cumsum((0,) + counts)
    row = model @ grid_weights([axes[int(a):int(b)] for a, b in zip(bounds[:-1], bounds[1:])],
                               p)
    y_star, u_star = row[:q], row[q:2 * q]
    A = ca.reshape(row[2 * q:2 * q + q * q], q, q)
    B = ca.reshape(row[2 * q + q * q:], q, q)
    e = y - r
    if on_surface:  # the first sample: sigma (and nu) take up e and its term -Lambda e
        sigma, nu = (ca.if_else(state[6 * q] > 0.5, old, new) for old, new in
                     zip((sigma, nu), term.on_surface(sigma, nu, e, pole, gains)))
    s = e + pole * sigma
    v = term.term(s, nu, gains)
    w = (r_next - r) / h - pole * e - A @ (y - y_star)
    command = u_star - d + ca.solve(B, w + v)
    u = ca.fmin(ca.fmax(command, applied - rate), applied + rate)
    u = ca.fmin(ca.fmax(u, lower), upper)
    internals = [s, v] + ([y] if log_y else []) + ([d] if d_index is not None else [])
    symbols = dict(source=source, r=r, r_next=r_next, applied=applied, state=state, axes=axes,
                   model=model, pole=pole, gains=gains, lower=lower, upper=upper, rate=rate,
                   h=h, d_gain=d_gain)
    return ca.Function("acstudy_smc_law", [symbols[k] for k in _INPUTS],
                       [u, ca.vertcat(sigma, nu, d, command, e, s, 1.0), ca.vertcat(*internals)],
                       list(_INPUTS), ["u", "state_next", "internals"])


def _trim_record(params: SmcParams, context: ControllerContext):
    model = context.models[params.model]
    trim = getattr(model, "trim", None)
    if not isinstance(model, LpvGridModel) or trim is None:
        raise ValueError(f"smc: model {params.model!r} carries no trim points (use a "
                         "jacobian-grid model)")
    if model.E is not None:
        raise ValueError(f"smc: model {params.model!r} is a descriptor model; build it from "
                         "vcc-mbm")
    return trim


def smc_design(params: SmcParams, context: ControllerContext, trim) -> dict[str, np.ndarray]:
    """The scheduled first-order model's arrays (cached by the runner)."""
    s = context.signals
    return scheduled_model(trim, context.tracked, s.names("inputs"),
                           list(params.disturbance_range), params.fit).design_arrays()


class Smc:
    """The run-time law (see module docstring)."""

    preview = 1

    def __init__(self, params: SmcParams, context: ControllerContext):
        s = context.signals
        self.h = h = context.sample_time
        tracked, inputs = tuple(context.tracked), s.names("inputs")
        if len(tracked) != len(inputs):
            raise ValueError(f"smc needs one tracked output per input: tracked "
                             f"{', '.join(tracked) or 'none'}, inputs {', '.join(inputs)}")
        if set(params.surfaces) != set(tracked):
            raise ValueError(f"surfaces must name exactly the tracked outputs "
                             f"{list(tracked)}, got {sorted(params.surfaces)}")
        unknown = sorted(set(params.disturbance_range) - set(s.names("disturbances")))
        if unknown:
            raise ValueError(f"disturbance_range names {unknown} are not plant disturbances "
                             f"({', '.join(s.names('disturbances'))})")
        unknown = sorted(set(params.rate_limits) - set(inputs))
        if unknown:
            raise ValueError(f"rate_limits names {unknown} are not plant inputs "
                             f"({', '.join(inputs)})")
        for name, surface in params.surfaces.items():
            if surface.layer_time < 2 * h:
                raise ValueError(f"surfaces.{name}.layer_time {surface.layer_time:g} s is "
                                 f"below two sample times ({2 * h:g} s): the sampled boundary "
                                 "layer would chatter")
        trim = _trim_record(params, context)
        self.names = tuple(trim.model.names)
        self.model = ScheduledModel.from_arrays(
            context.design_cache(lambda: smc_design(params, context, trim)))
        surfaces = [params.surfaces[name] for name in tracked]
        ranges = np.array([params.disturbance_range[n] for n in params.disturbance_range])
        disturbance_bound = (np.abs(self.model.E) @ ranges).max(axis=0) if len(ranges) \
            else np.zeros(len(tracked))
        rates = None if params.switching == "boundary-layer" else [
            np.nan if p.model_error_rate is None else p.model_error_rate for p in surfaces]
        self.gains = g = surface_gains([p.pole for p in surfaces],
                                       [p.model_error for p in surfaces] + disturbance_bound,
                                       [p.margin for p in surfaces],
                                       [p.layer_time for p in surfaces], rates)
        self.switching = BoundaryLayer(g) if rates is None else SuperTwisting(g)
        self._lo = np.array([x.lower for x in s.inputs])
        self._hi = np.array([x.upper for x in s.inputs])
        self._rate = np.array([params.rate_limits.get(n, np.inf) for n in inputs]) * h
        self._outputs = [s.names("outputs").index(n) for n in tracked]
        self._sched_outputs = [s.names("outputs").index(n) for n in self.names]
        self._source(params, context, tracked, inputs)
        self._compile(params, len(context.measured) if self._estimator is None
                      else len(context.estimators[params.estimator].estimates))
        units = {x.name: x.unit for x in s.outputs}
        signals = [Signal(f"s_{n}", units[n], "sliding variable") for n in tracked]
        signals += [Signal(f"v_{n}", f"{units[n]}/s", "switching term") for n in tracked]
        if self._estimator is not None:
            signals += [Signal(f"y_hat_{n}", units[n], "estimated output in the law")
                        for n in tracked]
            if self._d_index is not None:
                signals += [Signal(f"d_hat_{x.name}", x.unit, "estimated input disturbance "
                                   "in the equivalent control") for x in s.inputs]
        self.internal_signals = tuple(signals)
        self._summary = self._design_summary(tracked, units, params, disturbance_bound)

    def _source(self, params, context, tracked, inputs) -> None:
        """Where y, p and d_u come from: the estimator's estimates or the measurements."""
        self._estimator = params.estimator
        self._d_index = None
        self._d_gain = self.h / (params.disturbance_filter + self.h)
        if params.estimator is None:
            missing = [n for n in tracked + self.names if n not in context.measured]
            if missing:
                raise ValueError(f"outputs {sorted(set(missing))} are not measured (measured: "
                                 f"{', '.join(context.measured)}); name an estimator")
            self._y_index = [context.measured.index(n) for n in tracked]
            self._p_index = [context.measured.index(n) for n in self.names]
            return
        names = [x.name for x in context.estimators[params.estimator].estimates]
        missing = [n for n in tracked + self.names if n not in names]
        if missing:
            raise ValueError(f"estimator {params.estimator!r} does not estimate "
                             f"{sorted(set(missing))} (it estimates {', '.join(names)})")
        self._y_index = [names.index(n) for n in tracked]
        self._p_index = [names.index(n) for n in self.names]
        if all(f"d_{n}" in names for n in inputs):
            self._d_index = [names.index(f"d_{n}") for n in inputs]

    def _design_summary(self, tracked, units, params, disturbance_bound) -> dict[str, float]:
        g, out = self.gains, {}
        for i, n in enumerate(tracked):
            u = units[n]
            out[f"{n}: surface pole [1/s]"] = float(g.pole[i])
            out[f"{n}: disturbance part of the bound [{u}/s]"] = float(disturbance_bound[i])
            out[f"{n}: bound D [{u}/s]"] = float(g.bound[i])
            out[f"{n}: reaching margin [{u}/s]"] = float(g.margin[i])
            if params.switching == "boundary-layer":
                out[f"{n}: gain K [{u}/s]"] = float(g.gain[i])
                out[f"{n}: layer phi [{u}]"] = float(g.layer[i])
                out[f"{n}: layer time [s]"] = float(g.layer[i] / g.gain[i])
            else:
                out[f"{n}: rate bound L [{u}/s^2]"] = float(g.rate_bound[i])
                out[f"{n}: k1 [{u}^0.5/s]"] = float(g.k1[i])
                out[f"{n}: k2 [{u}/s^2]"] = float(g.k2[i])
        out["model points"] = float(len(self.model.A))
        return out

    def design_summary(self) -> dict[str, float]:
        """Per surface the pole, the stated bound D (with its disturbance part) and margin, and
        the gains derived from them; the number of identified model points."""
        return dict(self._summary)

    # -- run --------------------------------------------------------------------------------
    def _compile(self, params: SmcParams, n_source: int) -> None:
        """The compiled law with the design written into its inputs."""
        d_index = None if self._d_index is None else tuple(self._d_index)
        fn = _law_function(n_source, tuple(self._y_index), tuple(self._p_index), d_index,
                           tuple(len(a) for a in self.model.axes), params.switching,
                           self._estimator is not None, params.start == "on-surface")
        self._law_fn = f = bind([fn], compile_library([fn], "acstudy_smc"))[fn.name()]
        design = dict(axes=np.concatenate(self.model.axes),
                      model=self.model.table().ravel(order="F"), pole=self.gains.pole,
                      gains=self.switching.constants(), lower=self._lo, upper=self._hi,
                      rate=self._rate, h=self.h, d_gain=self._d_gain)
        for name, value in design.items():
            f.inputs[_INPUTS.index(name)][:] = value
        self._in_source, self._in_r, self._in_r_next, self._in_applied, self._state = (
            f.inputs[_INPUTS.index(k)] for k in ("source", "r", "r_next", "applied", "state"))

    def reset(self, point: OperatingPoint) -> None:
        """Bumpless start: sigma (or nu) such that the first command is the point's input,
        the surface's integral term inside the boundary layer (|s| <= phi): a point the
        models cannot hold inside the layer (a restart far from the trim grid) starts at the
        layer's edge, its integral never beyond it."""
        u = np.array(point.inputs, dtype=float)
        y = point.outputs[self._outputs].astype(float)
        y_star, u_star, _, A, B, _ = self.model.evaluate(point.outputs[self._sched_outputs])
        s0, nu0 = self.switching.start(B @ (u - u_star) + A @ (y - y_star))
        s0 = np.clip(s0, -self.gains.layer, self.gains.layer)
        self._state[:] = 0.0
        q = len(y)
        self._state[:q], self._state[q:2 * q] = s0 / self.gains.pole, nu0
        self._in_applied[:] = u

    def step(self, t: float, measurements: np.ndarray, references: np.ndarray,
             estimates: dict[str, np.ndarray] | None = None,
             preview: np.ndarray | None = None) -> np.ndarray:
        f = self._law_fn
        self._in_source[:] = measurements if self._estimator is None \
            else estimates[self._estimator]
        self._in_r[:] = references
        self._in_r_next[:] = references if preview is None else preview[0]
        f()
        u, state, _ = f.outputs
        self._state[:] = state
        return u.copy()

    def applied(self, inputs: np.ndarray) -> None:
        self._in_applied[:] = inputs

    def internals(self) -> np.ndarray:
        return self._law_fn.outputs[2].copy()


def make_smc(params: SmcParams, context: ControllerContext) -> Smc:
    return Smc(params, context)
