"""Operating points (equilibria) of the cycle at fixed refrigerant charge.

Unknowns: the 12 states and the inputs that are not targets, scaled by typical magnitudes.
Residuals (scaled): the 12 rows of f = 0 with the condenser total-mass row (which equals minus
the evaporator's at equilibrium) replaced by ``charge(x) = charge``, plus one row per output
target. Solved by a CasADi Newton rootfinder; the residuals are checked after every solve (a
Newton that stops early is a failure, never a result). When a solve from the nearest known
equilibrium fails, the targets are approached by continuation from there; an unreachable target
raises PlantError naming it and the range of the target that the inputs' limits allow.

A parametric cycle's theta (``cycle.parameters``) enters each problem as a parameter beside the
disturbances and the charge, so one problem per choice of targets serves every variant of the
plant (``Trimmer(problems=...)`` shares them); continuation moves theta too, from the starting
equilibrium's to the trimmer's.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from acstudy import PlantError, PlantSignals
from acstudy_vcc.cycle import (INPUT_SCALES, OUTPUT_SCALES, OUTPUTS, STATE_SCALES, STATES,
                               Cycle)
from acstudy_vcc.properties import saturation_guess

ROW_SCALES = np.array([1e3, 1e-2, 1e3, 1e2, 1e2, 1e3, 1e3, 1e-2, 1e3, 1e2, 1e2, 1e2])
CHARGE_ROW = 7          # condenser total-mass row, replaced by the charge equation
RESIDUAL_TOLERANCE = 1e-8  # max |scaled residual| accepted
STATE_INDEX = {s.name: i for i, s in enumerate(STATES)}


@dataclass(frozen=True)
class Equilibrium:
    """An equilibrium at ``disturbances``, ``charge`` (kg) and theta = ``parameters``."""

    state: np.ndarray
    inputs: np.ndarray
    disturbances: np.ndarray
    charge: float
    parameters: np.ndarray


class _Problem:
    """Rootfinder for one choice of target names."""

    def __init__(self, cycle: Cycle, signals: PlantSignals, targets: tuple[str, ...]):
        self.targets = targets
        inputs = signals.names("inputs")
        self.fixed_inputs = [i for i, n in enumerate(inputs) if n in targets]
        self.free_inputs = [i for i, n in enumerate(inputs) if n not in targets]
        self.output_targets = [signals.index("outputs", n) for n in targets if n not in inputs]
        nx, nf = len(STATES), len(self.free_inputs)
        self.scale = np.r_[STATE_SCALES, np.asarray(INPUT_SCALES)[self.free_inputs]]
        xi = ca.MX.sym("xi", nx + nf)
        nd = len(signals.disturbances) + len(cycle.parameters)
        par = ca.MX.sym("par", len(targets) + nd + 1)
        values = par[:len(targets)]
        d = par[len(targets):-1]  # [d; theta]
        charge = par[-1]
        unknown = xi * self.scale
        x = unknown[:nx]
        u_parts: list = [None] * len(inputs)
        for k, i in enumerate(self.free_inputs):
            u_parts[i] = unknown[nx + k]
        for i in self.fixed_inputs:
            u_parts[i] = values[targets.index(inputs[i])]
        u = ca.vertcat(*u_parts)
        _, f = cycle.ode(x, u, d)
        rows = f / ROW_SCALES
        theta = [d[len(signals.disturbances):]] if cycle.parameters else []
        rows = ca.vertcat(rows[:CHARGE_ROW], (cycle.charge(x, *theta) - charge) / 1e-2,
                          rows[CHARGE_ROW + 1:])
        y = cycle.outputs(x, u, d)
        for k, name in enumerate(targets):
            if name not in inputs:
                j = signals.index("outputs", name)
                rows = ca.vertcat(rows, (y[j] - values[k]) / OUTPUT_SCALES[name])
        self.residual = ca.Function("trim_residual", [xi, par], [rows])
        self.solver = ca.rootfinder("trim", "newton", self.residual, {
            "abstol": 1e-11, "max_iter": 30, "error_on_fail": False,
            "linear_solver": "csparse"})
        self.input_of = ca.Function("trim_inputs", [xi, par], [u])

    def solve(self, guess: Equilibrium, values: np.ndarray, disturbances: np.ndarray,
              charge: float, parameters: np.ndarray) -> Equilibrium | None:
        """Newton from ``guess``; None unless the residuals are below tolerance and valid."""
        start = np.r_[guess.state, guess.inputs[self.free_inputs]] / self.scale
        par = np.r_[values, disturbances, parameters, charge]
        sol = np.asarray(self.solver(start, par)).ravel()
        residual = np.asarray(self.residual(sol, par)).ravel()
        if not np.all(np.isfinite(residual)) or np.max(np.abs(residual)) > RESIDUAL_TOLERANCE:
            return None
        x = sol[:len(STATES)] * self.scale[:len(STATES)]
        if not physical(x):
            return None
        u = np.asarray(self.input_of(sol, par)).ravel()
        return Equilibrium(x, u, np.asarray(disturbances, float), charge,
                           np.asarray(parameters, float))


def physical(x: np.ndarray, margin: float = 1e-4) -> bool:
    """Every zone has positive length and the pressures are ordered."""
    ze1, zc1, zc2 = x[STATE_INDEX["zeta_e1"]], x[STATE_INDEX["zeta_c1"]], x[STATE_INDEX["zeta_c2"]]
    lengths = (ze1, 1 - ze1, zc1, zc2, 1 - zc1 - zc2)
    return min(lengths) > margin and x[STATE_INDEX["pc"]] > x[STATE_INDEX["pe"]] > 0


class Trimmer:
    """Finds equilibria at theta = ``parameters`` (one value per ``cycle.parameters``);
    remembers solved points as starting guesses for later ones. ``problems``: a dict of the
    rootfinders to share with other trimmers of the same cycle (variants), else its own."""

    def __init__(self, cycle: Cycle, signals: PlantSignals,
                 parameters: np.ndarray | None = None,
                 problems: dict[tuple[str, ...], _Problem] | None = None):
        self.cycle = cycle
        self.signals = signals
        self.parameters = np.zeros(0) if parameters is None else np.asarray(parameters, float)
        if len(self.parameters) != len(cycle.parameters):
            raise ValueError(f"the cycle has {len(cycle.parameters)} parameters, got "
                             f"{len(self.parameters)} values")
        self._problems = {} if problems is None else problems
        self._known: list[Equilibrium] = []

    def remember(self, eq: Equilibrium) -> None:
        """Keep ``eq`` as a starting guess (the first one is never forgotten)."""
        self._known.append(eq)
        if len(self._known) > 64:
            del self._known[1]

    def problem(self, targets: Sequence[str]) -> _Problem:
        key = self._ordered(targets)
        if key not in self._problems:
            self._problems[key] = _Problem(self.cycle, self.signals, key)
        return self._problems[key]

    def _ordered(self, targets: Sequence[str]) -> tuple[str, ...]:
        order = self.signals.names("inputs") + self.signals.names("outputs")
        return tuple(sorted(targets, key=order.index))

    def values_at(self, eq: Equilibrium, names: Sequence[str]) -> np.ndarray:
        """Values of inputs/outputs ``names`` at ``eq``."""
        y = np.asarray(self.cycle.outputs(eq.state, eq.inputs,
                                          np.r_[eq.disturbances, eq.parameters])).ravel()
        inputs = self.signals.names("inputs")
        return np.array([eq.inputs[inputs.index(n)] if n in inputs
                         else y[self.signals.index("outputs", n)] for n in names])

    def _nearest(self, disturbances: np.ndarray, charge: float) -> list[Equilibrium]:
        scale = np.abs(self.signals.nominal_disturbances()) + 1e-9
        theta_scale = np.abs(self.parameters) + 1e-9

        def distance(eq):
            return np.sum(((eq.disturbances - disturbances) / scale) ** 2) + \
                ((eq.charge - charge) / charge) ** 2 + \
                np.sum(((eq.parameters - self.parameters) / theta_scale) ** 2)
        return sorted(self._known, key=distance)[:3]

    def continuation(self, start: Equilibrium, targets: tuple[str, ...], values: np.ndarray,
                     disturbances: np.ndarray, charge: float,
                     max_steps: int = 40) -> tuple[Equilibrium, float]:
        """Move from ``start`` to the targets along a straight parameter path (targets,
        disturbances, charge and theta, from ``start``'s to the trimmer's).

        Returns the last equilibrium reached and the path fraction (1.0 = arrived).
        """
        problem = self.problem(targets)
        p0 = np.r_[self.values_at(start, targets), start.disturbances, start.parameters,
                   start.charge]
        p1 = np.r_[values, disturbances, self.parameters, charge]
        current, lam, step = start, 0.0, 0.25
        n, nd = len(targets), len(disturbances)
        for _ in range(max_steps):
            trial = min(1.0, lam + step)
            p = p0 + trial * (p1 - p0)
            found = problem.solve(current, p[:n], p[n:n + nd], p[-1], p[n + nd:-1])
            if found is None:
                step /= 2
                if step < 1e-3:
                    break
                continue
            current, lam = found, trial
            if lam >= 1.0:
                break
            step = min(2 * step, 0.5)
        return current, lam

    def trim(self, targets: Mapping[str, float], disturbances: np.ndarray,
             charge: float) -> Equilibrium:
        """Equilibrium with ``targets`` (input/output name -> value) at ``charge`` (kg)."""
        names = self._check_targets(targets)
        values = np.array([float(targets[n]) for n in names])
        disturbances = np.asarray(disturbances, float)
        problem = self.problem(names)
        found = next((eq for eq in (problem.solve(guess, values, disturbances, charge,
                                                  self.parameters)
                                    for guess in self._nearest(disturbances, charge))
                      if eq is not None), None)
        for start in ([] if found else self._nearest(disturbances, charge)[:1]):
            eq, lam = self.continuation(start, names, values, disturbances, charge,
                                        max_steps=25)
            if lam >= 1.0:
                found = eq
                break
        violation = self._limit_violation(found) if found else ""
        if found and not violation:
            self.remember(found)
            return found
        raise PlantError(violation + self._unreachable_message(names, values, disturbances,
                                                               charge))

    def _limit_violation(self, eq: Equilibrium) -> str:
        """'needs Nc = ... outside its limits; ' for an input beyond its limits, else ''."""
        for i, signal in enumerate(self.signals.inputs):
            if not signal.lower <= eq.inputs[i] <= signal.upper:
                return (f"the equilibrium needs {signal.name} = {eq.inputs[i]:.4g} "
                        f"{signal.unit}, outside its limits {signal.lower:g}-{signal.upper:g} "
                        f"{signal.unit}; ")
        return ""

    def _check_targets(self, targets: Mapping[str, float]) -> tuple[str, ...]:
        inputs, outputs = self.signals.names("inputs"), self.signals.names("outputs")
        unknown = [n for n in targets if n not in inputs and n not in outputs]
        if unknown:
            raise PlantError(f"trim targets {unknown} are neither inputs ({', '.join(inputs)}) "
                             f"nor outputs ({', '.join(outputs)})")
        if len(targets) != len(inputs):
            raise PlantError(f"trim needs exactly {len(inputs)} targets (as many as inputs), "
                             f"got {dict(targets)}")
        if "charge" in targets:
            raise PlantError("the charge is fixed by the plant parameters (params.charge), "
                             "not a trim target")
        for name in targets:
            if name in inputs:
                s = self.signals.inputs[inputs.index(name)]
                if not s.lower <= targets[name] <= s.upper:
                    raise PlantError(f"trim target {name} = {targets[name]:g} {s.unit} is "
                                     f"outside its limits {s.lower:g}-{s.upper:g} {s.unit}")
        return self._ordered(list(targets))

    def _unreachable_message(self, names, values, disturbances, charge) -> str:
        wanted = ", ".join(f"{n} = {v:g}" for n, v in zip(names, values))
        inputs = self.signals.names("inputs")
        fixed = {n: v for n, v in zip(names, values) if n in inputs}
        free = [s for s in self.signals.inputs if s.name not in fixed]
        outputs = [n for n in names if n not in inputs]
        found: list[np.ndarray] = []
        grids = [np.linspace(s.lower, s.upper, 5 if len(free) == 1 else 4) for s in free]
        mesh = np.meshgrid(*grids, indexing="ij") if grids else []
        combos = np.stack([m.ravel() for m in mesh], axis=1) if grids else np.zeros((1, 0))
        previous = None
        for combo in combos:
            u = dict(fixed)
            u.update({s.name: c for s, c in zip(free, combo)})
            uvals = np.array([u[n] for n in inputs])
            start = previous or self._nearest(disturbances, charge)[0]
            eq, lam = self.continuation(start, inputs, uvals, disturbances, charge, max_steps=10)
            previous = eq if lam >= 1.0 else previous
            if lam >= 1.0:
                found.append(self.values_at(eq, outputs))
        if not outputs:
            return (f"trim target {wanted}: no two-zone evaporator / three-zone condenser "
                    f"equilibrium at charge {charge:g} kg (a zone vanishes)")
        if not found:
            return f"trim target {wanted} is unreachable: no equilibrium found in the input limits"
        arr = np.array(found)
        ranges = ", ".join(
            f"{n} {arr[:, k].min():.4g}-{arr[:, k].max():.4g} "
            f"{OUTPUTS[self.signals.index('outputs', n)].unit}" for k, n in enumerate(outputs))
        over = ", ".join(f"{s.name} {s.lower:g}-{s.upper:g} {s.unit}" for s in free)
        fixed_text = f" with {', '.join(f'{k} = {v:g}' for k, v in fixed.items())}" if fixed else ""
        return (f"trim target {wanted} is unreachable{fixed_text}: over {over} the reachable "
                f"range found is {ranges}")


REFERENCE_DISTURBANCES = np.array([0.12, 300.15, 0.5, 308.15])
ANCHOR_INPUTS = np.array([1500.0, 42.0])


def guess_state(fluid: str, disturbances: np.ndarray) -> np.ndarray:
    """A rough equilibrium state from the air inlet temperatures (four CoolProp values,
    ``properties.saturation_guess``).

    Saturation temperatures about 37 K below the evaporator air and 18 K above the condenser
    air, 5 K superheat and subcooling, zone lengths and wall temperatures typical of the default
    system at 1500 rpm.
    """
    _, T_ea, _, T_ca = disturbances
    Te, Tc = max(T_ea - 37.0, 235.0), T_ca + 18.0
    pe, pc, h_eo, h_co = saturation_guess(fluid, float(Te), float(Tc))
    return np.array([0.94, pe, h_eo, Te + 1.5, T_ea - 20.0, 0.19, 0.73, pc, h_co,
                     Tc - 4.0, Tc - 3.3, T_ca + 7.6])


def anchor_equilibrium(trimmer: Trimmer, fluid: str, disturbances: np.ndarray,
                       charge: float, start: Equilibrium | None = None) -> Equilibrium:
    """Equilibrium at 1500 rpm / 42 % for ``disturbances``: from ``start`` (another plant's
    anchor, e.g. the plant a variant is derived from: Newton, else continuation in charge and
    theta) when given, else Newton from ``guess_state``, else continuation from the reference
    conditions (27 C evaporator air, 35 C condenser air)."""
    names = trimmer.signals.names("inputs")
    problem = trimmer.problem(names)
    theta = trimmer.parameters
    if start is not None:
        found = problem.solve(start, ANCHOR_INPUTS, disturbances, charge, theta)
        if found is None:
            found, lam = trimmer.continuation(start, names, ANCHOR_INPUTS, disturbances, charge)
            found = found if lam >= 1.0 else None
        if found is not None:
            return found
    for d in (disturbances, REFERENCE_DISTURBANCES):
        guess = Equilibrium(guess_state(fluid, d), ANCHOR_INPUTS, d, charge, theta)
        found = problem.solve(guess, ANCHOR_INPUTS, d, charge, theta)
        if found is None:
            continue
        if d is disturbances:
            return found
        found, lam = trimmer.continuation(found, names, ANCHOR_INPUTS, disturbances, charge)
        if lam >= 1.0:
            return found
    raise PlantError(f"no equilibrium of the {fluid} system at 1500 rpm / 42 % for the nominal "
                     f"disturbances {disturbances.tolist()} and charge {charge:g} kg: check the "
                     "parameters")
