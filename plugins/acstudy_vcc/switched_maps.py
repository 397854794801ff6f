"""Reset maps of "vcc-switched": the state of the new mode at a switch, with the same total
refrigerant charge, the same refrigerant internal energy U = H - p V and the same wall energy
of the heat exchanger that switched.

One heat exchanger switches at a time; the other one's slots and pressure are kept. The new
mode's geometry is set in closed form, then one slot (below) and the switching exchanger's
pressure are polished by Newton until the charge and the refrigerant energy of the new mode
equal the old ones to round-off (the totals, not the exchanger's: the condenser's
superheated-zone storages move with the discharge enthalpy, which depends on the evaporator
outlet). A zone lumped into its neighbour at the same volume, mass and energy (a rigid,
adiabatic rearrangement) changes the pressure slightly, as it would physically (about 10 Pa
when a 1 % superheated fringe is lumped):

- evaporator floods: the zeta_e1 slot takes the flooded zone's inlet quality, the valve's
  (h_co - h_f) / h_fg at pe clipped to [0, 1] (the superheated mode's two-phase inlet), both
  walls at the mean wall temperature; unknown h_eo;
- evaporator recovers: zeta_e2 = zeta_eq (mass-equivalent length), h_eo kept (the lumped fringe's
  slight superheat); the new zone's wall starts at its balance between the air and the
  refrigerant (``_superheated_wall``: with the two-phase wall's temperature it would get no
  heat and collapse at once), the two-phase wall takes the rest of the wall energy; unknown
  zeta_e1;
- condenser superheated zone vanishes: the two-phase zone takes its length; unknown zeta_c2
  (or h_co where there is no subcooled zone);
- superheated zone appears with length ``NEW_ZONE`` taken from the two-phase zone; unknown
  zeta_c2 (the subcooled zone makes up the mass) or h_co;
- subcooled zone vanishes: the two-phase zone takes its length; unknown h_co (now the
  two-phase outlet's, slightly below h_f);
- subcooled zone appears with its mass-equivalent length zeta_c3_eq, h_co kept; unknown zeta_c2;
- two-phase only <-> vapour only: unknown h_co.

Condenser walls (the evaporator's: above; flooding merges them into their mean): the two-phase zone's wall takes whatever keeps sum zeta_k Tw_k, an appearing
zone starts at its temperature, the pseudo walls of absent zones are set to it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from acstudy import PlantError
from acstudy_vcc import switched_condenser as sc
from acstudy_vcc.parameters import VccParams
from acstudy_vcc.switched_modes import ModeModel, charge_function, split

MAP_ITERATIONS = 30
MAP_TOLERANCE = 1e-13  # relative charge and energy error a map may leave (round-off of the sums)
ZE1, PE, HEO, TWE1, TWE2, ZC1, ZC2, PC, HCO, TWC1, TWC2, TWC3 = range(12)
EVAPORATOR_SLOTS = range(5)


class ResetMaps:
    """``maps(source, target, x, u, d_s) -> x'`` over the plant's mode models, d_s = [d; clutch;
    sigma]. ``theta``: the plant's values of the models' varying parameters (``params`` holds
    them too); ``charges``: the models' ``charge_function`` by mode (built here if None)."""

    def __init__(self, models: dict[str, ModeModel], params: VccParams, saturation,
                 theta: Sequence[float] = (),
                 charges: dict[str, object] | None = None):
        self._models = models
        self._params = params
        self._theta = np.asarray(theta, dtype=float)
        self._theta_args = [self._theta] if self._theta.size else []
        self._charge = charges if charges is not None else \
            {name: charge_function(m) for name, m in models.items()}
        self._saturation = saturation  # p (Pa) -> (T_sat K, h_f J/kg, h_g J/kg)

    def _internals(self, mode: str, y, u, ds) -> np.ndarray:
        """The mode's internals at d_s (theta appended)."""
        return np.asarray(self._models[mode].internals(y, u, np.r_[ds, self._theta]),
                          float).ravel()

    def _h_f(self, p: float) -> float:
        return float(self._saturation(p)[1])

    def _T_sat(self, p: float) -> float:
        return float(self._saturation(p)[0])

    def storages(self, mode: str, x) -> np.ndarray:
        """[charge kg, refrigerant internal energy J] of the state x in ``mode``."""
        return np.asarray(self._charge[mode](x, *self._theta_args)[0], float).ravel()

    def charge(self, mode: str, x) -> float:
        return float(self.storages(mode, x)[0])

    def __call__(self, source: str, target: str, x, u, ds) -> np.ndarray:
        (e0, c0), (e1, c1) = split(source), split(target)
        y = np.array(x, float)
        walls = sum(z * y[k] for z, k in zip(sc.lengths(c0, y[ZC1], y[ZC2]), CONDENSER_WALLS))
        if e0 != e1:
            unknown = self._evaporator(e1, source, y, u, ds)
        else:
            unknown = self._condenser(c0, c1, source, y, u, ds)
        self._polish(source, target, x, y, unknown)
        if c0 != c1:
            _keep_wall_energy(c0, c1, y, walls)
        if e1 == "superheated" and e0 != e1:  # the polished zeta_e1: the two-phase wall
            y[TWE1] = (x[TWE1] - (1.0 - y[ZE1]) * y[TWE2]) / y[ZE1]  # takes the rest
        return y

    def _evaporator(self, target: str, source: str, y, u, ds) -> int:
        if target == "flooded":
            wall = y[ZE1] * y[TWE1] + (1 - y[ZE1]) * y[TWE2]
            _, h_f, h_g = self._saturation(y[PE])
            y[ZE1] = min(max((y[HCO] - h_f) / (h_g - h_f), 0.0), 1.0)
            y[TWE1], y[TWE2] = wall, wall
            return HEO
        zeta_eq = float(self._internals(source, y, u, ds)[1])
        wall = y[TWE1]
        y[ZE1], y[TWE2] = 1.0 - zeta_eq, self._superheated_wall(y[PE], ds[0], ds[1])
        y[TWE1] = (wall - zeta_eq * y[TWE2]) / (1.0 - zeta_eq)
        return ZE1

    def _superheated_wall(self, pe: float, air_flow: float, air_temperature: float) -> float:
        """Wall temperature (K) of a new superheated zone in balance between the air and
        refrigerant at saturation: (k_a T_air + k_r T_sat) / (k_a + k_r) with k_a = eps m_a c_p,
        k_r = alpha_2 A_i (both per unit zone length)."""
        par, cp = self._params.evaporator, self._params.air_cp
        k_air = (1 - np.exp(-par.ua_air / (air_flow * cp))) * air_flow * cp
        k_ref = par.alpha_superheated * par.inner_area
        return (k_air * air_temperature + k_ref * self._T_sat(pe)) / (k_air + k_ref)

    def _condenser(self, c0: str, c1: str, source: str, y, u, ds) -> int:
        z1, z2, z3 = sc.lengths(c0, y[ZC1], y[ZC2])
        if "vapour" in (c0, c1):  # vapour only <-> two-phase only: the same slots
            return HCO
        if sc.HAS_SUPERHEATED[c0] != sc.HAS_SUPERHEATED[c1]:
            z1_new = sc.NEW_ZONE if sc.HAS_SUPERHEATED[c1] else 0.0
            z2, z1 = z2 + z1 - z1_new, z1_new
            unknown = ZC2 if sc.HAS_SUBCOOLED[c1] else HCO
        elif sc.HAS_SUBCOOLED[c1]:  # the subcooled zone appears, h_co kept
            z2 -= float(self._internals(source, y, u, ds)[3])
            unknown = ZC2
        else:  # the subcooled zone vanishes
            y[HCO] = self._h_f(y[PC])
            unknown = HCO
        y[ZC1], y[ZC2] = z1, z2
        return unknown

    def _polish(self, source: str, target: str, x, y, unknown: int) -> None:
        """Newton on (``unknown``, the switching exchanger's pressure) until the charge and
        the refrigerant energy of ``target`` at y are those of ``source`` at x."""
        pressure = PE if unknown in EVAPORATOR_SLOTS else PC
        goal = self.storages(source, x)
        scale = np.array([goal[0], abs(goal[1])])
        slots = [unknown, pressure]
        best, best_error = y[slots].copy(), np.full(2, np.inf)
        for _ in range(MAP_ITERATIONS):
            m, grad = (np.asarray(v, float) for v in self._charge[target](y, *self._theta_args))
            error = m.ravel() - goal
            if np.max(np.abs(error) / scale) < np.max(np.abs(best_error) / scale):
                best, best_error = y[slots].copy(), error
            if np.all(np.abs(error) <= 4 * np.finfo(float).eps * scale):
                break
            y[slots] -= np.linalg.solve(grad.reshape(2, -1, order="F")[:, slots], error)
        y[slots] = best
        if not abs(best_error[0]) <= MAP_TOLERANCE * scale[0] or \
                not abs(best_error[1]) <= MAP_TOLERANCE * scale[1]:
            raise PlantError(f"the {source} -> {target} reset map did not keep the charge and "
                             f"the refrigerant energy ({best_error[0]:.3g} kg, "
                             f"{best_error[1]:.3g} J off)", state=np.array(x, float))


CONDENSER_WALLS = (TWC1, TWC2, TWC3)


def _keep_wall_energy(c0: str, c1: str, y, walls: float) -> None:
    """Condenser walls after a switch c0 -> c1 (module docstring): sum zeta_k Tw_k = walls."""
    z1, z2, z3 = sc.lengths(c1, y[ZC1], y[ZC2])
    kept_sh = sc.HAS_SUPERHEATED[c0] and sc.HAS_SUPERHEATED[c1]
    kept_sc = sc.HAS_SUBCOOLED[c0] and sc.HAS_SUBCOOLED[c1]
    others = (z1 * y[TWC1] if kept_sh else 0.0) + (z3 * y[TWC3] if kept_sc else 0.0)
    shared = z2 + (0.0 if kept_sh else z1) + (0.0 if kept_sc else z3)
    y[TWC2] = (walls - others) / shared
    if not kept_sh:
        y[TWC1] = y[TWC2]
    if not kept_sc:
        y[TWC3] = y[TWC2]
