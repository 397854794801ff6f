"""Contract checks of a plant: signals, measurements, trim, linearization (against a finite
difference of the simulator over one sample, or over the horizon an approximate linearization
declares), simulator equilibrium and reset, modes."""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping

import numpy as np
import scipy.linalg

from acstudy.measurements import Measurements
from acstudy.protocols import Linearization, OperatingPoint, Plant, PlantSimulator
from acstudy.testing.check import Check, check_signals, run_all, trim


def plant_checks(plant: Plant, targets: Mapping[str, float], *, sample_time: float = 0.1,
                 steps: int = 20, linearize_tolerance: float = 0.02,
                 slow: bool = False) -> Iterator[Check]:
    """Checks of a plant at the trim at ``targets``: signals and measurements, trim,
    linearization shapes, linearize against a one-sample finite-difference simulation, the
    simulator at equilibrium, determinism, reset of a used simulator, and modes (when the
    plant declares them). ``slow`` tags every check "slow" (an expensive plant)."""
    extra = {"slow"} if slow else set()

    def tagged(name, run, *tags):
        return Check(name, run, frozenset({"plant", *tags, *extra}))

    cache: dict[str, OperatingPoint] = {}

    def point() -> OperatingPoint:
        if "point" not in cache:
            cache["point"] = trim(plant, targets)
        return cache["point"]

    yield tagged("plant: protocol and signals", lambda: _plant_signals(plant))
    yield tagged("plant: measurements", lambda: _plant_measurements(plant, point()),
                 "measurements")
    yield tagged("plant: trim meets its targets", lambda: _plant_trim(plant, point(), targets))
    yield tagged("plant: linearization shapes", lambda: _linearization_shapes(plant, point()),
                 "linearize")
    yield tagged("plant: linearize matches a one-sample finite difference",
                 lambda: _linearize_vs_simulation(plant, point(), sample_time,
                                                  linearize_tolerance),
                 "linearize", "simulator")
    yield tagged("plant: simulator holds the equilibrium, deterministically",
                 lambda: _simulator_equilibrium(plant, point(), sample_time, steps),
                 "simulator")
    yield tagged("plant: reset of a used simulator", lambda: _simulator_reset(
        plant, point(), sample_time, steps), "simulator")
    yield tagged("plant: modes", lambda: _plant_modes(plant, point(), targets, sample_time),
                 "modes")


def check_plant(plant: Plant, targets: Mapping[str, float], *, sample_time: float = 0.1,
                steps: int = 20) -> OperatingPoint:
    """Run every plant check; returns the trimmed point."""
    run_all(plant_checks(plant, targets, sample_time=sample_time, steps=steps))
    return trim(plant, targets)


def _plant_signals(plant: Plant) -> None:
    assert isinstance(plant, Plant), "plant lacks signals/trim/linearize/simulator"
    s = plant.signals
    for kind in ("states", "inputs", "disturbances", "outputs"):
        check_signals(kind, getattr(s, kind))
    check_signals("plant internal signal", tuple(s.internal))
    assert len(set(s.modes)) == len(s.modes), f"duplicate mode names: {s.modes}"


def _plant_measurements(plant: Plant, point: OperatingPoint) -> None:
    s = plant.signals
    outputs = s.names("outputs")
    for sensor in s.sensors:
        assert sensor.output in outputs, f"sensor on {sensor.output!r}, which is not an output"
        assert sensor.noise_std >= 0, f"sensor {sensor.output}: negative noise"
    measure = Measurements(s)
    values = measure(point.outputs, np.zeros(len(measure.sensed)))
    for derived, value in zip(measure.derived, values[len(measure.sensed):]):
        truth = point[derived.output]
        assert np.isclose(value, truth, rtol=1e-4, atol=1e-6 * max(1.0, abs(truth))), \
            f"derived measurement {derived.output} = {value} from noise-free readings, but " \
            f"the output is {truth}"


def _plant_trim(plant: Plant, point: OperatingPoint, targets: Mapping[str, float]) -> None:
    assert isinstance(point, OperatingPoint), "trim must return an OperatingPoint"
    s = plant.signals
    for name, size in (("state", len(s.states)), ("inputs", len(s.inputs)),
                       ("disturbances", len(s.disturbances)), ("outputs", len(s.outputs))):
        assert np.shape(getattr(point, name)) == (size,), f"trim: {name} has wrong shape"
    for name, value in targets.items():
        assert np.isclose(point[name], value, rtol=1e-6, atol=1e-9), \
            f"trim: {name} = {point[name]} misses its target {value}"


def _linearization_shapes(plant: Plant, point: OperatingPoint) -> Linearization:
    s = plant.signals
    lin = plant.linearize(point)
    assert isinstance(lin, Linearization), "linearize must return a Linearization"
    nx, m, nd, p = len(lin.states), len(s.inputs), len(s.disturbances), len(s.outputs)
    for name, shape in (("A", (nx, nx)), ("B", (nx, m)), ("Bd", (nx, nd)), ("C", (p, nx)),
                        ("D", (p, m)), ("Dd", (p, nd))):
        assert np.shape(getattr(lin, name)) == shape, \
            f"linearize: {name} has shape {np.shape(getattr(lin, name))}, expected {shape}"
        assert np.all(np.isfinite(getattr(lin, name))), f"linearize: {name} is not finite"
    assert lin.mode == point.mode, f"linearize: mode {lin.mode!r} at a point in {point.mode!r}"
    return lin


def _explicit_form(lin: Linearization):
    """(A, B, Bd, C, D, Dd) of the explicit form: the model itself, or for a descriptor form
    E x' = A x + ... its slow subsystem in the SVD coordinates of E (E = U S V^T, xi = V^T x),
    the algebraic part (rows of zero singular value) solved for and eliminated; None when that
    part is singular (index above 1)."""
    if lin.E is None:
        return lin.A, lin.B, lin.Bd, lin.C, lin.D, lin.Dd
    U, sv, Vt = np.linalg.svd(lin.E)
    r = int(np.sum(sv > sv[0] * max(lin.E.shape) * np.finfo(float).eps))  # numpy's rank rule
    A = U.T @ lin.A @ Vt.T
    B = U.T @ np.hstack([lin.B, lin.Bd])
    C = lin.C @ Vt.T
    A22 = A[r:, r:]
    if r < len(A) and np.linalg.cond(A22) > 1e12:
        return None
    K = np.linalg.solve(A22, np.hstack([A[r:, :r], B[r:]])) if r < len(A) else \
        np.zeros((0, r + B.shape[1]))
    slow = (np.hstack([A[:r, :r], B[:r]]) - A[:r, r:] @ K) / sv[:r, None]
    out = np.hstack([C[:, :r], np.hstack([lin.D, lin.Dd])]) - C[:, r:] @ K
    m = lin.B.shape[1]
    return (slow[:, :r], slow[:, r:r + m], slow[:, r + m:], out[:, :r], out[:, r:r + m],
            out[:, r + m:])


def _linearize_vs_simulation(plant: Plant, point: OperatingPoint, h: float,
                             tolerance: float) -> None:
    """Central finite difference of the simulator, per input and disturbance, against the ZOH
    step response of the linearization, x_(j+1) = e^(A h) x_j + Gamma B du, dy_j = C x_j + D du,
    Gamma = int_0^h exp(A s) ds (coordinate-free: the outputs, not the states, are compared;
    a descriptor form through its explicit slow subsystem, ``_explicit_form``). Compared at
    the first sample, or at every sample of ``Linearization.horizon`` when the plant declares
    one, each output's error relative to its largest predicted response there (floored at
    1e-3 of the largest over the outputs)."""
    lin = plant.linearize(point)
    explicit = _explicit_form(lin)
    if explicit is None:  # a descriptor form of index above 1: no explicit form to compare
        return
    A, B, Bd, C, Du, Dd = explicit
    n = len(A)
    block = np.zeros((2 * n, 2 * n))
    block[:n, :n], block[:n, n:] = A * h, np.eye(n) * h
    phi = scipy.linalg.expm(block)
    Ad, gamma = phi[:n, :n], phi[:n, n:]
    if lin.horizon is None:
        samples = [1]
    else:
        start, end = lin.horizon
        assert 0 <= start <= end, f"linearize: horizon {lin.horizon} is not 0 <= start <= end"
        first = max(math.ceil(start / h - 1e-9), 1)
        samples = list(range(first, math.floor(end / h + 1e-9) + 1))
        assert samples, f"linearize: horizon {lin.horizon} holds no sample of {h:g} s"
    s = plant.signals
    for kind, names, G, D, base in (("input", s.names("inputs"), B, Du, point.inputs),
                                    ("disturbance", s.names("disturbances"), Bd, Dd,
                                     point.disturbances)):
        for j, name in enumerate(names):
            lo, hi = (getattr(s, kind + "s")[j].lower, getattr(s, kind + "s")[j].upper)
            step = 1e-4 * max(abs(base[j]), 1.0)
            if base[j] + step > hi or base[j] - step < lo:
                continue
            x, predicted = np.zeros(n), []
            for k in range(1, samples[-1] + 1):
                x = Ad @ x + gamma @ G[:, j]
                if k >= samples[0]:
                    predicted.append(C @ x + D[:, j])
            predicted = np.array(predicted)
            responses = []
            for sign in (1.0, -1.0):
                u, d = point.inputs.copy(), point.disturbances.copy()
                (u if kind == "input" else d)[j] += sign * step
                sim = plant.simulator(h)
                sim.reset(point)
                outputs = []
                for k in range(1, samples[-1] + 1):
                    sim.advance(u, d)
                    if k >= samples[0]:
                        outputs.append(np.asarray(sim.outputs(u, d), dtype=float))
                responses.append(np.array(outputs))
            measured = (responses[0] - responses[1]) / (2 * step)
            peak = np.max(np.abs(predicted), axis=0)
            scale = np.maximum(peak, 1e-3 * np.max(peak) + 1e-12)
            error = np.max(np.abs(measured - predicted), axis=0) / scale
            worst = int(np.argmax(error))
            k = int(np.argmax(np.abs(measured[:, worst] - predicted[:, worst])))
            where = "over one sample" if lin.horizon is None else \
                f"at t = {samples[k] * h:g} s of the declared horizon {lin.horizon}"
            hint = "" if lin.horizon is not None else \
                " (an approximate linearization, e.g. a dead time by Pade, declares the " \
                "window where it holds: Linearization.horizon)"
            assert error[worst] <= tolerance, \
                f"linearize: d{s.outputs[worst].name}/d{name} {where} is " \
                f"{measured[k, worst]:.6g} by simulation, {predicted[k, worst]:.6g} by the " \
                f"linearization: {error[worst]:.3g} of its largest response, tolerance " \
                f"{tolerance:g}{hint}"


def _simulator_equilibrium(plant: Plant, point: OperatingPoint, h: float, steps: int) -> None:
    runs = []
    for _ in range(2):
        sim = plant.simulator(h)
        assert isinstance(sim, PlantSimulator), "simulator lacks reset/advance/outputs/state"
        sim.reset(point)
        y0 = sim.outputs(point.inputs, point.disturbances)
        assert np.shape(y0) == (len(plant.signals.outputs),), \
            f"simulator outputs have shape {np.shape(y0)}"
        assert np.allclose(y0, point.outputs, rtol=1e-6, atol=1e-9), \
            "simulator outputs at the trimmed state differ from the trim's outputs"
        for _ in range(steps):
            sim.advance(point.inputs, point.disturbances)
        runs.append(np.array(sim.state))
    scale = np.maximum(np.abs(point.state), 1.0)
    assert np.all(np.abs(runs[0] - point.state) <= 1e-5 * scale), \
        "simulator drifts away from the trimmed equilibrium"
    assert np.array_equal(runs[0], runs[1]), "simulator is not deterministic"


def _excitation(plant: Plant, point: OperatingPoint, steps: int) -> np.ndarray:
    """Inputs stepping 1 % of their range (or of their value) around the point, in limits."""
    s = plant.signals
    lower = np.array([sig.lower for sig in s.inputs])
    upper = np.array([sig.upper for sig in s.inputs])
    span = np.where(np.isfinite(upper - lower), 0.01 * (upper - lower),
                    0.01 * np.maximum(np.abs(point.inputs), 1.0))
    signs = np.where(np.arange(steps)[:, None] % 4 < 2, 1.0, -1.0)
    return np.clip(point.inputs + signs * span, lower, upper)


def _simulator_reset(plant: Plant, point: OperatingPoint, h: float, steps: int) -> None:
    u = _excitation(plant, point, steps)

    def trajectory(sim) -> np.ndarray:
        sim.reset(point)
        states = []
        for k in range(steps):
            sim.advance(u[k], point.disturbances)
            states.append(np.array(sim.state))
        return np.array(states)
    used = plant.simulator(h)
    first = trajectory(used)
    again = trajectory(used)  # the same simulator, reset after use
    fresh = trajectory(plant.simulator(h))
    assert np.array_equal(first, fresh), "two fresh simulators disagree"
    assert np.allclose(again, fresh, rtol=1e-12, atol=0), \
        "reset does not restore a used simulator (it keeps state from the last run)"


def _plant_modes(plant: Plant, point: OperatingPoint, targets: Mapping[str, float],
                 h: float) -> None:
    s = plant.signals
    if not s.modes:
        assert point.mode is None, f"a single-mode plant's trim gave mode {point.mode!r}"
        assert plant.linearize(point).mode is None, "a single-mode plant linearized in a mode"
        return
    assert point.mode in s.modes, f"trim gave mode {point.mode!r}, not one of {s.modes}"
    again = plant.trim(dict(targets), mode=point.mode)
    assert again.mode == point.mode and np.allclose(again.state, point.state), \
        "trim(mode=its own mode) gives another point"
    assert plant.linearize(point).mode == point.mode, "linearize ignores the point's mode"
    sim = plant.simulator(h)
    sim.reset(point)
    if s.internal:
        values = np.asarray(sim.internals(), dtype=float)
        assert values.shape == (len(s.internal),), \
            f"simulator internals() has shape {values.shape}, expected ({len(s.internal)},)"
