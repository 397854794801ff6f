"""A study's scenario as a gymnasium environment (docs/gym.md): ``make(study, scenario)``.

One step is one sample of the scenario: the action sets the plant inputs held over
[t_k, t_k+1) (or, with ``controller``, corrects that study controller's command), the plant's
simulator advances one sample, and the observation is what a study's controller sees at t_k+1
(the noisy measurements, then the references). The reward is minus the step's share of the
study's overall index J (``StepCost``), so that an episode's return is -J up to the input
variation at the last sample. The episode is truncated at the scenario's duration and
terminated when the plant leaves its envelope (a ``PlantError``, a non-finite output, or an
output beyond its declared limits). Needs the ``gym`` extra (``pip install 'acstudy[gym]'``).
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path
from types import MappingProxyType

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as exc:  # the optional extra
    raise ImportError("acstudy.gym needs gymnasium: pip install 'acstudy[gym]'") from exc

from acstudy.limits import input_bounds
from acstudy.measurements import Measurements
from acstudy.metrics import NoParams, iae, iavu, itae, plateaus
from acstudy.plugins import default_registry
from acstudy.protocols import PlantError
from acstudy.signals import gaussian_noise
from acstudy.simulate import RunTrace, simulate
from acstudy.study import RunSpec, load_study, parse_toml
from acstudy.workspace import Workspace

#: the metrics of J that add up sample by sample (the reward's terms)
STEP_METRICS = MappingProxyType({"IAE": iae, "ITAE": itae, "IAVU": iavu})


def make(study: str | Path, scenario: str, controller: str | None = None, *,
         normalize: bool = False, duration: float | None = None, out: str | Path | None = None,
         failure_cost: float = 1.0) -> StudyEnv:
    """The environment of ``scenario`` of the study file ``study`` (nominal plant).

    controller: None, the action is the plant inputs; or a controller of the study, whose
    command the action corrects (a residual policy; zero action: the study's run).
    normalize: actions in [-1, 1] scaled by half each input's range (see ``StudyEnv``).
    duration: s, shortens (or lengthens) the episode and the baseline run that normalizes J.
    out: a folder for design caches (a study's results folder reuses its designs; default: a
    temporary folder removed by ``close``). failure_cost: minus the reward of the step where
    the plant leaves its envelope, in units of J. StudyError for an invalid study file,
    ValueError for a name the study does not declare.
    """
    path = Path(study)
    registry = default_registry()
    load_study(path, registry)
    data = parse_toml(path)
    scratch = None
    if out is None:
        scratch = tempfile.TemporaryDirectory(prefix="acstudy-gym-")
        out = scratch.name
    workspace = Workspace(data, path.resolve(), Path(out), registry)
    try:
        return StudyEnv(workspace, scenario, controller, normalize=normalize,
                        duration=duration, failure_cost=failure_cost, scratch=scratch)
    except BaseException:
        if scratch is not None:
            scratch.cleanup()
        raise


class StepCost:
    """The per-sample terms of J (docs/gym.md): for the interval [t_k, t_k+1],

        c_k = sum over m in {IAE, ITAE, IAVU} of w_m / W / n_m * sum_s inc_m,s,k / B_m,s

    with inc_IAE = (t_k+1 - t_k) (|e_k| + |e_k+1|) / 2, inc_ITAE the same with |e| weighted by
    the time since the start of the reference plateau both samples are in (0 across a reference
    change), inc_IAVU = |u_k - u_k-1| (u_-1 the trimmed inputs); e = reference - true output.
    B_m,s: the baseline's value of metric m on signal s; signals whose B is 0 or not finite are
    left out (n_m counts the others) as in J, and so is a metric with none (W sums the
    remaining weights w_m). ValueError when J weights another metric (not a per-sample sum).
    """

    def __init__(self, weights: dict[str, float], baseline: RunTrace, times: np.ndarray):
        other = sorted(m for m, w in weights.items() if w > 0 and m not in STEP_METRICS)
        if other:
            raise ValueError(f"index weights {other}, which are not sums over the samples; the "
                             f"reward has terms for {', '.join(STEP_METRICS)} only")
        values = {m: STEP_METRICS[m](NoParams())(baseline)
                  for m in STEP_METRICS if weights.get(m, 0.0) > 0}
        coefficients, total = {}, 0.0
        for metric, rows in values.items():
            defined = {v.signal: v.value for v in rows if np.isfinite(v.value) and v.value != 0}
            if defined:
                total += weights[metric]
                coefficients[metric] = {s: weights[metric] / len(defined) / b
                                        for s, b in defined.items()}
        if not total:
            raise ValueError("the baseline run has no finite, nonzero value of the index's "
                             "metrics to normalize J by")
        def per_signal(metric: str, order: tuple[str, ...]) -> np.ndarray:
            return np.array([coefficients.get(metric, {}).get(s, 0.0) / total for s in order])
        self.iae = per_signal("IAE", baseline.tracked)
        self.itae = per_signal("ITAE", baseline.tracked)
        self.iavu = per_signal("IAVU", baseline.inputs)
        self.times = times

    def plateau_starts(self, references: np.ndarray) -> np.ndarray:
        """Per sample and tracked output, the start time of its reference plateau (s; NaN off
        the plateaus) and the plateau's number (-1 off them), stacked: shape (2, N, q)."""
        start = np.full(references.shape, np.nan)
        number = np.full(references.shape, -1.0)
        for i in range(references.shape[1]):
            for j, (a, b) in enumerate(plateaus(references[:, i])):
                start[a:b, i], number[a:b, i] = self.times[a], j
        return np.stack([start, number])

    def __call__(self, k: int, e_k: np.ndarray, e_next: np.ndarray, du: np.ndarray,
                 plateau: np.ndarray) -> float:
        t0, t1 = self.times[k], self.times[k + 1]
        a, b = np.abs(e_k), np.abs(e_next)
        same = (plateau[1, k] == plateau[1, k + 1]) & (plateau[1, k] >= 0)
        start = np.where(same, plateau[0, k], t0)
        itae = np.where(same, (t1 - t0) * ((t0 - start) * a + (t1 - start) * b) / 2, 0.0)
        return float(self.iae @ ((t1 - t0) * (a + b) / 2) + self.itae @ itae
                     + self.iavu @ np.abs(du))


class StudyEnv(gymnasium.Env):
    """One scenario of a study on its nominal plant (build it with ``make``).

    action_space: a Box in the inputs' units, one entry per plant input in the plant's order
    (``action_names``): the inputs themselves within their limits, or with a controller the
    correction added to its command, within +- half each input's range. ``normalize``: a Box
    [-1, 1], u = (lower + upper) / 2 + a (upper - lower) / 2, or command + a (upper - lower) / 2
    with a controller (inputs with infinite limits cannot be normalized: ValueError). Applied
    inputs are clipped to the limits (narrowed by the scenario's ``limits``), then to the
    inputs' slews as in a study's run; inputs the scenario forces ignore the action.
    observation_space: an unbounded Box of the measurements (noisy and through the sensors'
    lags, as a study's controller gets them: the sensed outputs, then those derived from them)
    and the references of the tracked outputs (``observation_names``: ``measurement/NAME``,
    ``reference/NAME``).
    info: ``t`` (s), ``outputs`` (true output name -> value), and ``failure`` (the reason) on
    the step that terminates. ``reset(seed=s)`` draws the noise of a study's run of seed s.
    ``point``: the operating point every episode starts from (the scenario's initial trim).
    """

    metadata = {"render_modes": []}

    def __init__(self, workspace: Workspace, scenario: str, controller: str | None, *,
                 normalize: bool, duration: float | None, failure_cost: float,
                 scratch: tempfile.TemporaryDirectory | None = None):
        ws, self._scratch = workspace, scratch
        decl = ws.study.decl
        file = ws.study.path
        for kind, name, names in (("scenario", scenario, decl.scenarios),
                                  ("controller", controller, decl.controllers)):
            if name is not None and name not in names:
                raise ValueError(f"{file}: no {kind} {name!r} (the study has "
                                 f"{', '.join(names)})")
        baseline = ws.study.baseline
        if baseline is None:
            raise ValueError(f"{file}: no baseline controller, which the reward's J is "
                             "relative to")
        self._ws, self.scenario, self.controller_name = ws, scenario, controller
        self._spec = RunSpec("gym", controller or baseline, scenario, 0)
        setup = ws.setup(self._spec)
        if setup.clutch is not None or setup.startup is not None:
            raise ValueError(f"{file}: scenario {scenario!r} declares a clutch or a start-up "
                             "strategy, which the environment's loop does not run (the "
                             "controller is not frozen while released): use acstudy run")
        if duration is not None:
            if not duration > 0:
                raise ValueError(f"duration must be positive, got {duration}")
            setup = dataclasses.replace(setup, duration=float(duration))
        self._setup, plant = setup, ws.plant
        s = self._signals = plant.signals
        self.point = self._point = ws.initial_point(scenario)
        self._times = times = setup.times
        self._measure = Measurements(s, setup.measured, setup.noise_std, setup.bias,
                                     setup.sample_time)
        self._tracked = tuple(setup.references)
        self._out_tracked = [s.index("outputs", name) for name in self._tracked]
        self._references = np.column_stack([setup.references[r](times) for r in self._tracked]) \
            if self._tracked else np.zeros((len(times), 0))
        self._disturbances = np.tile(s.nominal_disturbances(), (len(times), 1))
        for name, source in setup.disturbances.items():
            self._disturbances[:, s.index("disturbances", name)] = source(times)
        self._forced = [(s.index("inputs", name), source(times))
                        for name, source in setup.forced_inputs.items()]
        self._lower = np.array([x.lower for x in s.inputs], dtype=float)
        self._slew = np.array([x.slew for x in s.inputs], dtype=float) * setup.sample_time
        self._upper = np.array([x.upper for x in s.inputs], dtype=float)
        self._bounds = input_bounds(s, setup.limits, times)[:2]  # the scenario's limits
        self._out_lower = np.array([x.lower for x in s.outputs], dtype=float)
        self._out_upper = np.array([x.upper for x in s.outputs], dtype=float)
        self._controller = self._estimators = None
        if controller is not None:
            self._controller = ws.controller(controller, scenario)
            self._estimators = ws.estimators(controller, scenario, self._point)
        self._cost = StepCost(dict(decl.index), self._baseline_trace(baseline), times)
        self._plateaus = self._cost.plateau_starts(self._references)
        self.failure_cost = float(failure_cost)
        self.normalize = normalize
        half = (self._upper - self._lower) / 2
        if normalize:
            infinite = [x.name for x, h in zip(s.inputs, half) if not np.isfinite(h)]
            if infinite:
                raise ValueError(f"inputs {infinite} have infinite limits: they cannot be "
                                 "normalized")
            self.action_space = spaces.Box(-1.0, 1.0, shape=(len(half),), dtype=np.float64)
        elif controller is None:
            self.action_space = spaces.Box(self._lower, self._upper, dtype=np.float64)
        else:
            self.action_space = spaces.Box(-half, half, dtype=np.float64)
        self._half = half
        self.action_names = s.names("inputs")
        self.observation_names = tuple(f"measurement/{n}" for n in self._measure.names) + \
            tuple(f"reference/{n}" for n in self._tracked)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(len(self.observation_names),),
                                            dtype=np.float64)
        self._k = None

    def _baseline_trace(self, baseline: str) -> RunTrace:
        """The baseline controller's run of seed 0 over this episode's duration."""
        ws = self._ws
        outcome = simulate(ws.plant, ws.controller(baseline, self.scenario), self._setup,
                           self._point, ws.estimators(baseline, self.scenario, self._point))
        if outcome.status != "ok":
            raise ValueError(f"the baseline run of {baseline!r} on {self.scenario!r}, which "
                             f"normalizes the reward, failed: {outcome.reason}")
        return outcome.trace

    def _observation(self) -> np.ndarray:
        return np.concatenate([self._measured, self._references[self._k]])

    def _info(self) -> dict:
        return {"t": float(self._times[self._k]),
                "outputs": dict(zip(self._signals.names("outputs"), self._y.tolist()))}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        run_seed = seed if seed is not None else int(self.np_random.integers(2**31))
        spec = dataclasses.replace(self._spec, seed=run_seed)
        self._noise = gaussian_noise(self._measure.noise_std, len(self._times),
                                     self._ws.setup(spec).noise_seed)
        point = self._point
        # a fresh simulator: two agree to the bit (a reset one only to round-off, as the
        # plant contract allows), and gymnasium expects seeded episodes to repeat exactly
        self._simulator = self._ws.plant.simulator(self._setup.sample_time)
        self._simulator.reset(point)
        if self._controller is not None:
            self._controller.reset(point)
            for estimator in self._estimators.values():
                estimator.reset(point)
        self._k, self._u = 0, np.array(point.inputs, dtype=float)
        self._y = np.asarray(self._simulator.outputs(point.inputs, self._disturbances[0]),
                             dtype=float)
        self._measure.reset()
        self._measured = self._measure(self._y, self._noise[0])
        return self._observation(), self._info()

    def _command(self) -> np.ndarray:
        """The controller's command at t_k (estimators updated first, as in a study's run)."""
        k, t = self._k, float(self._times[self._k])
        extra = {}
        if self._estimators:
            extra["estimates"] = {name: np.asarray(e.update(t, self._measured.copy(),
                                                            self._u.copy()), dtype=float)
                                  for name, e in self._estimators.items()}
        preview = int(getattr(self._controller, "preview", 0) or 0)
        if preview:
            rows = np.arange(k + 1, k + 1 + preview).clip(max=len(self._times) - 1)
            extra["preview"] = self._references[rows]
        return np.asarray(self._controller.step(t, self._measured.copy(),
                                                self._references[k].copy(), **extra),
                          dtype=float)

    def step(self, action):
        if self._k is None or self._k >= len(self._times) - 1:
            raise RuntimeError("the episode has ended: call reset()")
        a = np.asarray(action, dtype=float).reshape(self.action_space.shape)
        k = self._k
        if self.normalize:
            a = a * self._half
        if self._controller is not None:
            u = self._command() + a
        else:
            u = (self._lower + self._upper) / 2 + a if self.normalize else a
        u = u.clip(self._bounds[0][k], self._bounds[1][k])
        for index, series in self._forced:
            u[index] = series[k]
        u = u.clip(self._u - self._slew, self._u + self._slew)  # as acstudy.simulate
        if self._controller is not None:
            self._controller.applied(u.copy())
        try:
            self._simulator.advance(u, self._disturbances[k])
            y = np.asarray(self._simulator.outputs(u, self._disturbances[k + 1]), dtype=float)
            _envelope(y, self._signals.names("outputs"), self._out_lower, self._out_upper)
        except PlantError as exc:
            info = {**self._info(), "failure": str(exc)}
            self._k = len(self._times) - 1
            return self._observation(), -self.failure_cost, True, False, info
        e_k = self._references[k] - self._y[self._out_tracked]
        e_next = self._references[k + 1] - y[self._out_tracked]
        reward = -self._cost(k, e_k, e_next, u - self._u, self._plateaus)
        self._k, self._u, self._y = k + 1, u, y
        self._measured = self._measure(y, self._noise[k + 1])
        return (self._observation(), reward, False, self._k == len(self._times) - 1,
                self._info())

    def close(self):
        if self._scratch is not None:
            self._scratch.cleanup()
            self._scratch = None
        super().close()


def _envelope(y: np.ndarray, names: tuple[str, ...], lower: np.ndarray,
              upper: np.ndarray) -> None:
    """PlantError naming the outputs that are not finite or beyond their declared limits."""
    bad = ~np.isfinite(y) | (y < lower) | (y > upper)
    if np.any(bad):
        raise PlantError("outputs outside the envelope: " + ", ".join(
            f"{n} = {v:g}" for n, v, b in zip(names, y.tolist(), bad) if b))
