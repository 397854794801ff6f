"""The plants "vcc-mbm" (ODE Z(x) xdot = f) and "vcc-descriptor" (DAE E xdot = F, mass flows
algebraic): signals, trim, linearization and the compiled simulator.

Varying parameters (``varying``): a plant's cycle takes them as the runtime vector theta
(``cycle.build_cycle``), so every plant of one structure (the params apart from the varying
parameters and the nominal disturbances, ``varying.structure``) shares one ``_Model``: the
symbolic cycle, the trim rootfinders, the AD Jacobians and the compiled simulator code per
sample time. ``VccPlant.with_parameters`` gives a variant: the same ``_Model`` at other values
of theta and charge (one build, N trims).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Mapping
from dataclasses import replace
from functools import cache

import casadi as ca
import numpy as np

from acstudy import (DerivedMeasurement, Linearization, OperatingPoint, PlantError,
                     PlantSignals, Sensor, Signal)
from acstudy_vcc import linearize as lin
from acstudy_vcc import varying
from acstudy.codegen import bind, compile_library
from acstudy_vcc.cycle import (ALGEBRAIC, DESCRIPTOR_MASS_ROWS, DISTURBANCE_NAMES,
                               DISTURBANCE_TEXT, DISTURBANCE_UNITS, MASS_ROWS,
                               INPUTS, OUTPUTS, STATE_SCALES, STATES, Cycle, build_cycle)
from acstudy_vcc.integrator import exponential_functions
from acstudy_vcc.parameters import SimulationParams, VccParams
from acstudy_vcc.properties import refrigerant
from acstudy_vcc.roles import ROLES
from acstudy_vcc.simulator import ExponentialSimulator
from acstudy_vcc.trim import Trimmer, anchor_equilibrium

DISTURBANCE_LIMITS = ((0.03, 0.4), (263.15, 323.15), (0.1, 1.5), (263.15, 323.15))
ROBUST_SUBSTEPS = 10
ROBUST_ITERATIONS = 6


class _Model:
    """What the plants of one cycle share: the cycle, the trim problems (``Trimmer``'s
    ``problems``), the AD Jacobians and the simulator functions with their compiled library
    per (form, sample time), built on first use."""

    def __init__(self, cycle: Cycle):
        self.cycle = cycle
        self.problems: dict = {}
        self.ode_jacobians = lin.ode_jacobians(cycle)
        self._descriptor_jacobians: ca.Function | None = None
        self._simulators: dict[tuple[bool, float], tuple] = {}

    def descriptor_jacobians(self) -> ca.Function:
        if self._descriptor_jacobians is None:
            self._descriptor_jacobians = lin.descriptor_jacobians(self.cycle)
        return self._descriptor_jacobians

    def functions(self, descriptor: bool, sample_time: float, sim: SimulationParams) -> tuple:
        """(functions, library) of the simulator (``sim``: the plants' simulation params, the
        same for all plants of the model: they are part of its key)."""
        key = (descriptor, round(float(sample_time), 12))
        if key not in self._simulators:
            cycle = self.cycle
            nz = len(ALGEBRAIC) if descriptor else 0
            nd = len(DISTURBANCE_NAMES) + len(cycle.parameters)  # d = [d; theta]
            if descriptor:
                system, *forms = (cycle.descriptor, cycle.descriptor_residual,
                                  cycle.descriptor_mass_storage, DESCRIPTOR_MASS_ROWS)
            else:
                system, *forms = (cycle.implicit, cycle.residual, cycle.mass_storage,
                                  MASS_ROWS)
            x, u, d = (ca.MX.sym(n, k) for n, k in (("x", len(STATES)), ("u", len(INPUTS)),
                                                     ("d", nd)))
            outputs = ca.Function("outputs", [x, u, d], [cycle.outputs(x, u, d)])
            fns = exponential_functions(*forms, len(STATES), nz, len(INPUTS), nd,
                                        sample_time=sample_time, substeps=sim.substeps,
                                        newton_iterations=sim.newton_iterations,
                                        robust_substeps=ROBUST_SUBSTEPS * sim.substeps,
                                        robust_iterations=ROBUST_ITERATIONS,
                                        state_scale=np.array(STATE_SCALES), system=system,
                                        merge=True, outputs=outputs)
            stem = f"vcc_{'descriptor' if descriptor else 'mbm'}"
            fns = fns + [outputs]
            self._simulators[key] = (fns, compile_library(fns, stem, sim.compile))
        return self._simulators[key]


@cache
def _model(params_json: str, parametric: bool) -> _Model:
    """The shared model of ``params_json``: its ``varying.GRAPH`` parameters in theta
    (``parametric``, the key then ``varying.structure``), else all of them constants."""
    params = VccParams.model_validate_json(params_json)
    return _Model(build_cycle(params, varying.GRAPH if parametric else ()))


def declared_sensors(params: VccParams) -> tuple[Sensor, ...]:
    """The sensors of an automotive A/C loop: suction and discharge pressure transducers and the
    evaporator outlet temperature probe, with default noise (std, output unit) and the probe's
    time constant (``params.sensors``)."""
    return (Sensor("pe", 300.0), Sensor("pc", 2000.0),
            Sensor("T_eo", 0.05, params.sensors.T_eo_time_constant))


def input_signals(params: VccParams) -> tuple[Signal, ...]:
    """Nc and alpha with the declared slews (``params.actuators``)."""
    slews = (params.actuators.compressor_slew, params.actuators.valve_slew)
    return tuple(s if slew is None else replace(s, slew=slew) for s, slew in zip(INPUTS, slews))


class Superheat:
    """SH = T_eo - Tsat(pe) (K) from the pe (Pa) and T_eo (K) readings, on the plant's
    refrigerant tables (the saturation spline of the model's SH output, tabulated once on
    ``TABLE_POINTS`` log-spaced pressures over ``TABLE_RANGE`` Pa and interpolated linearly
    in log p: within 1e-4 K of the spline; the spline itself outside the range).

    Scalar code on floats (it runs at every sample): the interpolation is numpy's ``interp`` on
    the table done in Python floats, giving the same values."""

    TABLE_RANGE = (0.5e5, 10e5)
    TABLE_POINTS = 4001

    def __init__(self, fluid: str):
        self.fluid = fluid
        self._table = None

    def _build(self) -> None:
        p = ca.MX.sym("p")
        self._spline = ca.Function("tsat", [p], [refrigerant(self.fluid).saturation(p)["T"]])
        self._logp = np.linspace(*np.log(self.TABLE_RANGE), self.TABLE_POINTS)
        self._table = np.asarray(self._spline.map(self.TABLE_POINTS)(np.exp(self._logp)),
                                 dtype=float).ravel()
        self._x, self._y = self._logp.tolist(), self._table.tolist()

    def saturation_temperature(self, pe: float) -> float:
        if self._table is None:
            self._build()
        low, high = self.TABLE_RANGE
        if not low <= pe <= high:
            return float(self._spline(pe))
        x, xs, ys = math.log(pe), self._x, self._y
        j = bisect_right(xs, x) - 1  # xs[j] <= x < xs[j + 1]
        if j < 0:
            return ys[0]
        if j >= len(xs) - 1:
            return ys[-1]
        if xs[j] == x:
            return ys[j]
        return (ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j]) * (x - xs[j]) + ys[j]

    def __call__(self, pe: float, T_eo: float) -> float:
        return T_eo - self.saturation_temperature(pe)


def plant_signals(params: VccParams) -> PlantSignals:
    """The signals of "vcc-mbm" / "vcc-descriptor" at ``params``: the actuators' slews and the
    sensors' lags it declares, and the varying parameters (``varying.declared``)."""
    nominal = params.nominal
    disturbances = tuple(
        Signal(name, unit, text, lo, hi, getattr(nominal, name))
        for name, unit, text, (lo, hi) in zip(DISTURBANCE_NAMES, DISTURBANCE_UNITS,
                                              DISTURBANCE_TEXT, DISTURBANCE_LIMITS))
    return PlantSignals(states=STATES, inputs=input_signals(params), disturbances=disturbances,
                        outputs=OUTPUTS, sensors=declared_sensors(params),
                        derived=(DerivedMeasurement("SH", ("pe", "T_eo"),
                                                    Superheat(params.refrigerant)),),
                        parameters=varying.declared(params), roles=ROLES)


class VccPlant:
    """Moving-boundary A/C cycle (docs/model.md) at fixed refrigerant charge.

    ``descriptor=False``: "vcc-mbm"; linearize gives the charge-preserving 11-state model.
    ``descriptor=True``: "vcc-descriptor"; same physics as a DAE with the five mass flows
    (valve, evaporator boundary, compressor, two condenser boundaries) algebraic; linearize gives
    E, A, B, C, D on [11 reduced states; 5 mass flows].

    Varying parameters (``signals.parameters``, ``varying``): ``with_parameters`` gives the
    plant at other values of them, sharing this plant's cycle, trim problems, Jacobians and
    compiled simulator. ``parametric=False``: every parameter a constant of the graph (compiled
    per parameter set, no varying parameters): the reference the parametric plant is checked
    against. ``cycle``: the plant's cycle with theta fixed (functions of x, u and the four
    disturbances).
    """

    def __init__(self, params: VccParams, *, descriptor: bool = False, parametric: bool = True):
        self.descriptor = descriptor
        self._model = _model(varying.structure(params) if parametric
                             else params.model_dump_json(), parametric)
        signals = plant_signals(params)
        self._setup(params, signals if parametric else replace(signals, parameters=()), None)

    def _setup(self, params: VccParams, signals: PlantSignals, start) -> None:
        """The plant at ``params`` on the shared model; ``start``: an equilibrium of another
        plant of the model to reach this one's anchor from (None: from a guess). Where no anchor
        is found from ``start`` (e.g. a smaller valve coefficient empties the evaporator's
        superheated zone at the anchor's fixed inputs), ``start`` itself is the first known
        equilibrium: trims then continue from it in theta and charge as well."""
        self.params = params
        self.signals = signals
        cycle = self._model.cycle
        self._theta = varying.theta(params, cycle.parameters)
        self.cycle = cycle.bound(self._theta)
        self._trimmer = Trimmer(cycle, signals, self._theta, self._model.problems)
        args = (self._trimmer, params.refrigerant, signals.nominal_disturbances(), params.charge)
        if start is None:
            self._anchor = anchor_equilibrium(*args)
        else:
            try:
                self._anchor = anchor_equilibrium(*args, start)
            except PlantError:
                self._anchor = start
        self._trimmer.remember(self._anchor)

    def with_parameters(self, values: Mapping[str, float]) -> "VccPlant":
        """This plant with the named varying parameters at ``values`` and the others at their
        declared nominal values (``signals.parameters``, the same declaration for every variant),
        sharing this plant's compiled code. PlantError for an undeclared name or a value outside
        the parameter's bounds."""
        if not self.signals.parameters:
            raise PlantError("this plant was built with constant parameters (parametric=False): "
                             "it has no varying parameters")
        full = varying.checked(self.signals.parameters, values)
        variant = object.__new__(type(self))
        variant.descriptor = self.descriptor
        variant._model = self._model
        variant._setup(varying.replaced(self.params, full), self.signals, self._anchor)
        return variant

    # operating points -------------------------------------------------------------------------
    def _disturbances(self, disturbances: Mapping[str, float] | None) -> np.ndarray:
        d = self.signals.nominal_disturbances()
        for name, value in (disturbances or {}).items():
            d[self.signals.index("disturbances", name)] = float(value)
        for s, v in zip(self.signals.disturbances, d):
            if not s.lower <= v <= s.upper:
                raise PlantError(f"disturbance {s.name} = {v:g} {s.unit} is outside the "
                                 f"model's range {s.lower:g}-{s.upper:g} {s.unit}")
        return d

    def point(self, state: np.ndarray, inputs: np.ndarray,
              disturbances: np.ndarray) -> OperatingPoint:
        """The operating point (with outputs) at a given state, inputs and disturbances."""
        y = np.asarray(self.cycle.outputs(state, inputs, disturbances), float).ravel()
        return OperatingPoint(self.signals, np.asarray(state, float), np.asarray(inputs, float),
                              np.asarray(disturbances, float), y)

    def trim(self, targets: Mapping[str, float],
             disturbances: Mapping[str, float] | None = None) -> OperatingPoint:
        """Equilibrium at the plant's charge with the named inputs/outputs at ``targets``."""
        eq = self._trimmer.trim(targets, self._disturbances(disturbances), self.params.charge)
        return self.point(eq.state, eq.inputs, eq.disturbances)

    def symbolic_model(self):
        """The cycle as CasADi functions with theta (``acstudy.symbolic``; "vcc-mbm" and
        "vcc-descriptor" share the ODE form)."""
        from acstudy_vcc.symbolic import symbolic_model
        return symbolic_model(self._model.cycle, self.signals, self._theta)

    def charge(self, state: np.ndarray) -> float:
        """Refrigerant mass in the heat exchangers at ``state``, kg."""
        return float(self.cycle.charge(state))

    # linearization ----------------------------------------------------------------------------
    def full_jacobians(self, point: OperatingPoint) -> list[np.ndarray]:
        """A, B, Bd, C, D, Dd, dM/dx of the full 12-state model at ``point`` (AD)."""
        return lin.evaluate(self._model.ode_jacobians, point.state, point.inputs,
                            point.disturbances, self._theta)

    def linearize(self, point: OperatingPoint) -> Linearization:
        A, B, Bd, C, D, Dd, q = self.full_jacobians(point)
        if not self.descriptor:
            Ar, Br, Bdr, Cr, Dr, Ddr = lin.reduce_ode(A, B, Bd, C, D, Dd, q)
            return Linearization(point, lin.KEPT_STATES, Ar, Br, Bdr, Cr, Dr, Ddr)
        z = self.algebraic_flows(point)
        mats = lin.evaluate(self._model.descriptor_jacobians(), point.state, z, point.inputs,
                            point.disturbances, self._theta)
        E, Ad, Bdes, Bdd, Cd, Dd_, Ddd = lin.reduce_descriptor(*mats, q)
        return Linearization(point, lin.KEPT_STATES + ALGEBRAIC, Ad, Bdes, Bdd, Cd, Dd_, Ddd,
                             E=E)

    def algebraic_flows(self, point: OperatingPoint) -> np.ndarray:
        """The descriptor form's mass flows (kg/s, order of ALGEBRAIC) consistent with
        ``point``'s state, inputs and disturbances (also off equilibrium)."""
        z_sym = ca.MX.sym("z", len(ALGEBRAIC))
        Ex, F = self.cycle.descriptor(point.state, z_sym, point.inputs, point.disturbances)
        xdot = np.asarray(self.cycle.xdot(point.state, point.inputs, point.disturbances)).ravel()
        residual = ca.mtimes(Ex, ca.DM(xdot)) - F
        solve = ca.Function("flows", [z_sym], [residual, ca.jacobian(residual, z_sym)])
        r0, J = (np.asarray(v, float) for v in solve(np.zeros(len(ALGEBRAIC))))
        z, *_ = np.linalg.lstsq(J, -r0.ravel(), rcond=None)
        return z

    # simulation -------------------------------------------------------------------------------
    def _functions(self, sample_time: float) -> tuple:
        """(functions, library) of the simulator, shared by every plant of the model."""
        return self._model.functions(self.descriptor, sample_time, self.params.simulation)

    def simulator(self, sample_time: float) -> ExponentialSimulator:
        if not sample_time > 0:
            raise PlantError(f"sample_time must be positive, got {sample_time!r}")
        fns = bind(*self._functions(sample_time))
        initial = self.algebraic_flows if self.descriptor else (lambda point: np.zeros(0))
        return ExponentialSimulator(fns, sample_time, self.params.simulation, initial,
                                    outputs_in_step=True, parameters=self._theta)


def make_mbm(params: VccParams | None = None) -> VccPlant:
    """Factory of "vcc-mbm"."""
    return VccPlant(params or VccParams())


def make_descriptor(params: VccParams | None = None) -> VccPlant:
    """Factory of "vcc-descriptor"."""
    return VccPlant(params or VccParams(), descriptor=True)
