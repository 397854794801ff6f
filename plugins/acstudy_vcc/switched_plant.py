"""The plant "vcc-switched": the moving-boundary cycle whose evaporator floods and recovers and
whose condenser gains and loses its superheated and subcooled zones (``switched_modes``), with a
compressor clutch (Nc = 0 allowed, optional thermostat), events located inside the sample
(``switched_simulator``) and the charge kept across every switch (``switched_maps``).

Varying parameters: those of "vcc-mbm" (``varying``), theta after [d; clutch; sigma] in every
mode's compiled functions; ``with_parameters`` shares the mode models and compiled code.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from functools import cache

import casadi as ca
import numpy as np

from acstudy import (Clutch, Linearization, OperatingPoint, PlantError, PlantSignals,
                     Signal)
from acstudy.codegen import bind, compile_library
from acstudy_vcc import varying
from acstudy_vcc.cycle import INPUTS, MASS_ROWS, STATE_SCALES, STATES
from acstudy_vcc.integrator import MERGED, exponential_functions
from acstudy_vcc.parameters import VccParams
from acstudy_vcc.plant import ROBUST_ITERATIONS, ROBUST_SUBSTEPS, VccPlant, plant_signals
from acstudy_vcc.properties import refrigerant
from acstudy_vcc.switched_maps import ResetMaps
from acstudy_vcc.switched_modes import (MODES, RUNNING, SWITCHED_DISTURBANCES, ModeModel,
                                        bound_mode, build_mode, charge_function)
from acstudy_vcc.switched_parameters import SwitchedParams
from acstudy_vcc.switched_simulator import (ModeRuntime, PartialSteps, SwitchedSimulator,
                                            mode_integrator)

STEP_TIME = 0.1  # s, the compiled integrator step (the usual sample time of the studies)
EQUALIZED = "flooded/two-phase"  # the mode of a stopped, equalized system
PROJECTION_ITERATIONS = 2  # onto the charge after each step (one leaves ~1e-8 in fast
#                            transients such as a draining condenser; a second with the first's
#                            gradient left 5.8e-9 in a restart: a full Newton step is needed)
INTERNALS = (
    Signal("evaporator_mode", "-", "evaporator mode: 1 two-phase + superheated, 2 flooded"),
    Signal("condenser_mode", "-", "condenser mode: 1 superheated + two-phase + subcooled, "
           "2 no subcooled zone, 3 no superheated zone, 4 two-phase only"),
    Signal("clutch", "-", "compressor clutch: 1 engaged, 0 released (thermostat)"),
    Signal("switches", "-", "mode and clutch switches inside the last sample"),
    Signal("switch_time", "s", "time of the last switch (-1 before any)"),
    Signal("x_eo", "-", "evaporator outlet quality (h_eo - h_f) / h_fg; above 1 superheated"),
    Signal("zeta_eq", "-", "superheated length (equivalent length in the flooded mode)"),
    Signal("x_co", "-", "condenser outlet quality (h_co - h_f) / h_fg; below 0 subcooled"),
    Signal("zeta_c3_eq", "-", "subcooled length (equivalent length without subcooled zone)"),
    Signal("T_ea_out", "K", "evaporator air outlet temperature (the thermostat's input)"),
    Signal("alpha_valve", "%", "expansion valve opening applied (params.valve_at_stop while "
           "the compressor is stopped)"),
    Signal("E_refrigerant", "J", "refrigerant internal energy H - p V in the heat exchangers"),
    Signal("E_wall", "J", "heat exchanger walls' energy C_w sum zeta_k Tw_k"),
    Signal("Q_e_air_int", "J", "heat from the evaporator air since the start"),
    Signal("Q_c_air_int", "J", "heat from the condenser air since the start (negative: to the "
           "air)"),
    Signal("W_c_int", "J", "compressor work since the start"),
    Signal("energy_throughput", "J", "integral of |Q_e_air| + |Q_c_air| + W_c since the start"),
    Signal("first_law_residual", "J", "change of E_refrigerant + E_wall since the start minus "
           "Q_e_air_int + Q_c_air_int + W_c_int"),
)
NC_CLUTCH = Signal("Nc", "rpm", "compressor speed (0: stopped)", 0.0, INPUTS[0].upper,
                   INPUTS[0].nominal)


def switched_signals(params: SwitchedParams) -> PlantSignals:
    """The "vcc-mbm" signals with Nc down to 0 (at its declared slew), the modes, the
    switching internals and the clutch (on Nc, reported as ``clutch``)."""
    base = plant_signals(params)
    nc = replace(NC_CLUTCH, slew=base.inputs[0].slew)
    return replace(base, inputs=(nc,) + base.inputs[1:], modes=MODES, internal=INTERNALS,
                   roles=replace(base.roles, clutch=Clutch("Nc", "clutch")))


@cache
def _models(structure: str, leakage_speed: float | None) -> dict[str, ModeModel]:
    """Every mode's model for the "vcc-mbm" parameters' ``varying.structure`` and the
    compressor's ``leakage_speed`` (rpm or None), the varying parameters in theta."""
    params = VccParams.model_validate_json(structure)
    return {mode: build_mode(params, mode, varying.GRAPH, leakage_speed) for mode in MODES}


@cache
def _charges(structure: str, leakage_speed: float | None) -> dict[str, ca.Function]:
    """``switched_modes.charge_function`` of every mode of ``_models``."""
    return {mode: charge_function(model)
            for mode, model in _models(structure, leakage_speed).items()}


@cache
def _saturation(fluid: str) -> ca.Function:
    """p (Pa) -> (T_sat K, h_f J/kg, h_g J/kg) of ``fluid``."""
    p = ca.MX.sym("p")
    sat = refrigerant(fluid).saturation(p)
    return ca.Function("sat", [p], [sat["T"], sat["h_f"], sat["h_g"]])


@cache
def _compiled(structure: str, leakage_speed: float | None, mode: str) -> tuple:
    params = VccParams.model_validate_json(structure)
    sim = params.simulation
    model = _models(structure, leakage_speed)[mode]
    nds = SWITCHED_DISTURBANCES + len(model.parameters)  # [d; clutch; sigma; theta]
    fns = exponential_functions(model.residual, model.storage, MASS_ROWS, len(STATES), 0,
                                len(INPUTS), nds, sample_time=STEP_TIME,
                                substeps=sim.substeps, newton_iterations=sim.newton_iterations,
                                robust_substeps=ROBUST_SUBSTEPS * sim.substeps,
                                robust_iterations=ROBUST_ITERATIONS,
                                state_scale=np.array(STATE_SCALES), system=model.system,
                                projection_iterations=PROJECTION_ITERATIONS, merge=True,
                                guard=model.guard)
    fns = fns + [model.outputs, model.guard, model.internals, _state_rate(model), model.audit]
    stem = "vcc_switched_" + mode.replace("/", "_").replace("-", "_")
    return fns, compile_library(fns, stem, sim.compile)


def _state_rate(model: ModeModel) -> ca.Function:
    """``state_rate(x, u, d_s) -> xdot``: the mode's state derivative (per unit of time scaled
    by sigma), for the dense output of a step (event location)."""
    x, u = ca.MX.sym("x", len(STATES)), ca.MX.sym("u", len(INPUTS))
    ds = ca.MX.sym("d", SWITCHED_DISTURBANCES + len(model.parameters))
    E, F = model.system.call([x, ca.MX(0, 1), u, ds], True, False)
    return ca.Function("state_rate", [x, u, ds], [ca.solve(E, F, "qr")], ["x", "u", "d"],
                       ["xdot"], MERGED)


class VccSwitchedPlant:
    """Moving-boundary A/C cycle with switching heat exchangers and a clutch (module doc).

    Trim and linearization are those of "vcc-mbm" in the mode "superheated/subcooled"; a trim
    at Nc = 0 gives the equalized stopped system (``equalized``). ``with_parameters``: as
    "vcc-mbm"'s (``VccPlant.with_parameters``), sharing the mode models and compiled code.
    """

    def __init__(self, params: SwitchedParams):
        self._structure = varying.structure(params.base())
        self._setup(params, None, switched_signals(params))

    def _setup(self, params: SwitchedParams, base: VccPlant | None,
               signals: PlantSignals) -> None:
        self.params = params
        self._base = base
        self.signals = signals
        self._theta = varying.theta(params, varying.GRAPH)
        models = _models(self._structure, params.compressor_leakage_speed)
        self.models = {mode: bound_mode(model, self._theta) for mode, model in models.items()}
        self._saturation = _saturation(params.refrigerant)
        self.maps = ResetMaps(models, params.base(),
                              lambda p: [float(v) for v in self._saturation(p)], self._theta,
                              _charges(self._structure, params.compressor_leakage_speed))

    @property
    def base(self) -> VccPlant:
        """The "vcc-mbm" plant of the running mode (trim, linearization), built on first use:
        a charge too small for a subcooled zone at its anchor point has none (PlantError), and
        the switched plant then starts from the equalized soak (Nc = 0)."""
        if self._base is None:
            try:
                self._base = VccPlant(self.params.base())
            except PlantError as exc:
                raise PlantError(f"vcc-switched at charge {self.params.charge:g} kg has no "
                                 f"running-mode ({RUNNING}) equilibrium to trim: {exc}; start "
                                 f"from the equalized soak (initial Nc = 0)") from exc
        return self._base

    def with_parameters(self, values: Mapping[str, float]) -> "VccSwitchedPlant":
        """This plant with the named varying parameters at ``values``, the others nominal
        (``VccPlant.with_parameters``), sharing this plant's mode models and compiled code."""
        full = varying.checked(self.signals.parameters, values)
        variant = object.__new__(type(self))
        variant._structure = self._structure
        variant._setup(varying.replaced(self.params, full), self.base.with_parameters(full),
                       self.signals)
        return variant

    def _point(self, op: OperatingPoint, mode: str) -> OperatingPoint:
        return OperatingPoint(self.signals, op.state, op.inputs, op.disturbances, op.outputs,
                              mode)

    def _ds(self, d) -> np.ndarray:
        """[d; clutch; sigma] of the running clutch at sigma = 1 (the simulator's d_s)."""
        return np.r_[d, 1.0, 1.0]

    def trim(self, targets: Mapping[str, float], disturbances: Mapping[str, float] | None = None,
             mode: str | None = None) -> OperatingPoint:
        """Equilibrium at the plant's charge: "vcc-mbm"'s in the running mode, or the equalized
        stopped system when ``targets`` has Nc = 0."""
        if targets.get("Nc") == 0.0:
            return self.equalized(targets, disturbances)
        if mode not in (None, RUNNING):
            raise PlantError(f"trim in mode {mode!r} is not available: vcc-switched trims the "
                             f"running mode {RUNNING!r} (or Nc = 0, the equalized system)")
        if self.params.compressor_leakage_speed is not None:
            raise PlantError("vcc-switched with params.compressor_leakage_speed has no running "
                             "trim (the running trim is vcc-mbm's, whose compressor map has no "
                             "low-speed leakage): start from the equalized soak (initial Nc = 0)")
        return self._point(self.base.trim(targets, disturbances), RUNNING)

    def equalized(self, targets: Mapping[str, float],
                  disturbances: Mapping[str, float] | None = None) -> OperatingPoint:
        """The stopped system in equilibrium with air at one temperature T: both pressures at
        Psat(T), walls at T, both heat exchangers two-phase. At equal pressure and temperature
        any split of the liquid is an equilibrium; ``params.soak_evaporator_charge`` declares
        the evaporator's share, by default the level equilibrium: the same mean density in both
        (the condenser from quality 1 to x, the evaporator fed at x up to quality 1)."""
        d = VccPlant._disturbances(self, disturbances)
        T = float(d[1])
        if abs(d[3] - T) > 1e-9:
            raise PlantError(f"an equalized (Nc = 0) initial point needs the air at one "
                             f"temperature: T_ea_in = {d[1]:g} K but T_ca_in = {d[3]:g} K")
        unknown = set(targets) - {"Nc", "alpha"}
        if unknown:
            raise PlantError(f"an equalized (Nc = 0) initial point takes the targets Nc and "
                             f"alpha only, not {', '.join(sorted(unknown))}")
        p = 2e5
        for _ in range(50):
            Tsat = float(self._saturation(p)[0])
            dT = float(self._saturation(p * 1.001)[0]) - Tsat
            step = (T - Tsat) / dT * 0.001 * p
            p += step
            if abs(step) < 1e-10 * p:
                break
        _, h_f, h_g = (float(v) for v in self._saturation(p))
        x = np.array([0.3, p, h_g, T, T, 0.0, 1.0, p, h_f + 0.3 * (h_g - h_f), T, T, T])
        share = self.params.soak_evaporator_charge
        storage = self.models[EQUALIZED].storage

        def fed(y):  # the flooded evaporator's inlet quality (slot 0): the condenser's x_co
            y[0] = (y[8] - h_f) / (h_g - h_f)
            return y
        if share is None:
            self._solve_slot(x, 8, lambda y: self.charge(fed(y), EQUALIZED), self.params.charge)
        else:  # the condenser's mass sets h_co, then the evaporator's its outlet quality
            self._solve_slot(x, 8, lambda y: float(storage(fed(y))[1]),
                             (1 - share) * self.params.charge)
            self._solve_slot(x, 2, lambda y: float(storage(fed(y))[0]),
                             share * self.params.charge)
        fed(x)
        evaporator_quality = (x[2] - h_f) / (h_g - h_f)
        if not (h_f < x[8] < h_g and 0 < evaporator_quality <= 1 + 1e-12):
            raise PlantError(f"the charge {self.params.charge:g} kg cannot be two-phase in both "
                             f"heat exchangers at {T:g} K"
                             + ("" if share is None else f" with {share:g} of it in the "
                                f"evaporator (params.soak_evaporator_charge)"))
        u = np.array([0.0, float(targets.get("alpha", self.signals.inputs[1].nominal))])
        y = np.asarray(self.models[EQUALIZED].outputs(x, u, self._ds(d)), float).ravel()
        return OperatingPoint(self.signals, x, u, d, y, EQUALIZED)

    @staticmethod
    def _solve_slot(x: np.ndarray, slot: int, mass, target: float) -> None:
        """x[slot] (an enthalpy, J/kg) such that mass(x) = target (kg), by secant-Newton."""
        for _ in range(50):
            m = mass(x)
            x[slot] += 1.0
            slope = mass(x) - m
            x[slot] -= 1.0
            step = (target - m) / slope
            x[slot] += step
            if abs(step) < 1e-9:
                break

    def linearize(self, point: OperatingPoint) -> Linearization:
        if point.mode not in (None, RUNNING):
            raise PlantError(f"linearize in mode {point.mode!r} is not available: vcc-switched "
                             f"linearizes the running mode {RUNNING!r} only")
        if self.params.compressor_leakage_speed is not None:
            raise PlantError("vcc-switched with params.compressor_leakage_speed has no "
                             "linearization (vcc-mbm's, whose compressor map has no low-speed "
                             "leakage)")
        return replace(self.base.linearize(point), mode=RUNNING)

    def symbolic_model(self):
        """The running mode's symbolic model ("vcc-mbm"'s, ``acstudy.symbolic``): what a
        model-based controller predicts with while the compressor runs with both zones; the
        other modes are not in it."""
        if self.params.compressor_leakage_speed is not None:
            raise PlantError("vcc-switched with params.compressor_leakage_speed has no "
                             "symbolic model (vcc-mbm's, whose compressor map has no "
                             "low-speed leakage)")
        return self.base.symbolic_model()

    def charge(self, state: np.ndarray, mode: str = RUNNING) -> float:
        """Refrigerant mass in the heat exchangers at ``state`` in ``mode``, kg."""
        return float(np.sum(np.asarray(self.models[mode].storage(state), float)))

    def switch_map(self, source: str, target: str, x: np.ndarray) -> np.ndarray:
        """The state of mode ``target`` with the same charge and wall energy as ``x`` in mode
        ``source`` (``switched_maps``), at the nominal disturbances."""
        return self.maps(source, target, x, np.zeros(len(INPUTS)),
                         self._ds(self.signals.nominal_disturbances()))

    def compiled(self, mode: str) -> tuple:
        """The mode's step compiled once for ``STEP_TIME`` (any sample time runs it
        time-scaled); built on first use, cached on disk and in the process."""
        return _compiled(self._structure, self.params.compressor_leakage_speed, mode)

    def simulator(self, sample_time: float) -> SwitchedSimulator:
        if not sample_time > 0:
            raise PlantError(f"sample_time must be positive, got {sample_time!r}")
        settings = self.params.simulation
        runtimes: dict[str, ModeRuntime] = {}

        def runtime(mode: str) -> ModeRuntime:
            if mode not in runtimes:
                compiled, theta = self.compiled(mode), self._theta
                main_fns, probe_fns = bind(*compiled), bind(*compiled)
                runtimes[mode] = ModeRuntime(
                    mode, mode_integrator(main_fns, sample_time, settings, _no_algebraic,
                                          parameters=theta),
                    mode_integrator(probe_fns, sample_time, settings, _no_algebraic,
                                    parameters=theta),
                    PartialSteps(bind(*compiled), STEP_TIME, theta), main_fns, theta)
            return runtimes[mode]

        thermostat = self.params.thermostat
        return SwitchedSimulator(self.signals, runtime, sample_time, STEP_TIME, self.maps,
                                 None if thermostat is None else
                                 (thermostat.off_below, thermostat.on_above),
                                 self.params.stopped_opening)


def _no_algebraic(point: OperatingPoint) -> np.ndarray:
    return np.zeros(0)


def make_switched(params: SwitchedParams | None = None) -> VccSwitchedPlant:
    """Factory of "vcc-switched"."""
    return VccSwitchedPlant(params or SwitchedParams())
