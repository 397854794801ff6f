"""Refrigerant properties as CasADi B-spline tables generated from CoolProp (HEOS).

Tables (cubic B-splines, MX graphs, differentiable to any order by AD):

- saturation on ``log p``: T_sat (K), rho_f (kg/m3), log rho_g, h_f, h_g (J/kg), s_g (J/kg/K);
  pressure derivatives (h_g', rho_f', ...) are the AD derivatives of these splines;
- superheated vapour on ``(log p, h - h_g(p))``: log rho, T, s;
- subcooled liquid on ``(log p, h - h_f(p))``: rho, T;
- isentropic vapour on ``(log p, s - s_g(p))``: h - h_g (for the compressor's h(p, s)).

The tabulated data are computed once per table definition and stored as ``.npz`` (no pickle)
under ``user_cache_dir()/properties``; the file name carries a hash of the definition and the
CoolProp version, so a changed definition or CoolProp release builds a new table.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from dataclasses import asdict, dataclass
from functools import cache
from importlib.metadata import version
from pathlib import Path

import casadi as ca
import numpy as np

from acstudy import atomic_path
from acstudy.paths import cached_json, mark_used, user_cache_dir

TABLE_FORMAT = 1


@dataclass(frozen=True)
class TableDefinition:
    """Grids of the property tables. Pressures in Pa, enthalpy offsets J/kg, entropy J/kg/K."""

    fluid: str = "R134a"
    p_min: float = 0.5e5
    p_max_fraction: float = 0.84
    n_sat: int = 200
    vapour_dh_max: float = 160e3
    n_vapour_p: int = 90
    n_vapour_h: int = 90
    liquid_p_min: float = 2e5
    liquid_dh_min: float = -90e3
    n_liquid_p: int = 60
    n_liquid_h: int = 40
    isentropic_ds_max: float = 700.0
    n_isentropic_p: int = 90
    n_isentropic_s: int = 60

    def key(self) -> str:
        """Hash of the definition, the table format and the CoolProp version."""
        text = json.dumps({**asdict(self), "format": TABLE_FORMAT,
                           "coolprop": version("CoolProp")}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def grids(self, p_critical: float) -> dict[str, np.ndarray]:
        """Table grids; the upper pressure is ``p_max_fraction`` x the critical pressure (Pa)."""
        lo, hi = np.log(self.p_min), np.log(self.p_max_fraction * p_critical)
        return {
            "sat_logp": np.linspace(lo, hi, self.n_sat),
            "vap_logp": np.linspace(lo, hi, self.n_vapour_p),
            "vap_dh": np.linspace(0.0, self.vapour_dh_max, self.n_vapour_h),
            "liq_logp": np.linspace(np.log(self.liquid_p_min), hi, self.n_liquid_p),
            "liq_dh": np.linspace(self.liquid_dh_min, 0.0, self.n_liquid_h),
            "ise_logp": np.linspace(lo, hi, self.n_isentropic_p),
            "ise_ds": np.linspace(0.0, self.isentropic_ds_max, self.n_isentropic_s),
        }


def _saturation(state, p: float) -> tuple[float, ...]:
    """T, rho_f, rho_g, h_f, h_g, s_g at saturation pressure p (Pa) from a CoolProp state."""
    import CoolProp.CoolProp as CP
    state.update(CP.PQ_INPUTS, p, 0.0)
    T, rho_f, h_f = state.T(), state.rhomass(), state.hmass()
    state.update(CP.PQ_INPUTS, p, 1.0)
    return T, rho_f, state.rhomass(), h_f, state.hmass(), state.smass()


def compute_tables(definition: TableDefinition) -> dict[str, np.ndarray]:
    """Evaluate CoolProp (HEOS) on the table grids. Arrays are (n_p, n_second, n_outputs).

    CoolProp is imported here (and by ``saturation_guess``) only: importing it takes seconds,
    and cached tables need none."""
    import CoolProp.CoolProp as CP
    try:
        state = CP.AbstractState("HEOS", definition.fluid)
    except ValueError as err:
        raise ValueError(f"CoolProp does not know refrigerant {definition.fluid!r}: {err}") from err
    if not 0.0 < definition.p_max_fraction < 1.0:
        raise ValueError("p_max_fraction must lie in (0, 1): the tables stay subcritical")
    g = definition.grids(state.p_critical())
    sat = np.array([_saturation(state, p) for p in np.exp(g["sat_logp"])])
    sat[:, 2] = np.log(sat[:, 2])

    def single_phase(logp, offsets, base_index, inputs, outputs):
        out = np.empty((len(logp), len(offsets), len(outputs)))
        for i, p in enumerate(np.exp(logp)):
            base = _saturation(state, p)[base_index]
            for j, d in enumerate(offsets):
                if inputs == "ph":
                    state.update(CP.HmassP_INPUTS, base + d, p)
                else:
                    state.update(CP.PSmass_INPUTS, p, base + d)
                out[i, j] = [fn(state) for fn in outputs]
        return out

    vapour = single_phase(g["vap_logp"], g["vap_dh"], 4, "ph",
                          [lambda s: np.log(s.rhomass()), lambda s: s.T(), lambda s: s.smass()])
    liquid = single_phase(g["liq_logp"], g["liq_dh"], 3, "ph",
                          [lambda s: s.rhomass(), lambda s: s.T()])
    isentropic = single_phase(g["ise_logp"], g["ise_ds"], 5, "ps", [lambda s: s.hmass()])
    isentropic[:, :, 0] -= np.array([_saturation(state, p)[4]
                                     for p in np.exp(g["ise_logp"])])[:, None]
    return {**g, "p_critical": np.array(state.p_critical()), "sat": sat, "vapour": vapour,
            "liquid": liquid, "isentropic": isentropic}


def load_tables(definition: TableDefinition) -> dict[str, np.ndarray]:
    """Tabulated data for ``definition``, computed on first use and cached on disk (computed
    again when the file is missing or cannot be read)."""
    path = table_path(definition)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with np.load(path, allow_pickle=False) as data:
            tables = {k: data[k] for k in data.files}
        mark_used(path)
        return tables
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        pass
    tables = compute_tables(definition)
    with atomic_path(path) as tmp, open(tmp, "wb") as handle:
        np.savez(handle, **tables)
    return tables


class UniformCubicBSpline:
    """Tensor-product cubic B-spline on uniform knots, evaluated inside the CasADi MX graph.

    Interpolates the tabulated values (clamped end conditions, end slopes from 4th-order one-sided
    differences); the coefficients are a constant lookup table fetched with a parametric index,
    the basis weights are cubic polynomials, so AD gives exact derivatives of the spline at the
    cost of a few multiply-adds. Outside the grid the end polynomials are extended.
    """

    def __init__(self, grids: list[np.ndarray], values: np.ndarray):
        self.origin = np.array([g[0] for g in grids])
        self.step = np.array([g[1] - g[0] for g in grids])
        self.n_intervals = [len(g) - 1 for g in grids]
        coef = values
        for axis, g in enumerate(grids):
            coef = _interpolation_coefficients(g, coef, axis)
        self.shape = coef.shape  # (n1 + 2, [n2 + 2,] m)
        self.m = coef.shape[-1]
        self.coefficients = ca.DM(coef.ravel())  # C order: last axis fastest
        strides = np.cumprod((1,) + coef.shape[::-1])[::-1][1:]
        offsets = [0]
        for axis in range(len(grids)):
            offsets = [o + k * strides[axis] for o in offsets for k in range(4)]
        self.block = ca.DM([o + j for o in offsets for j in range(self.m)])
        self.strides = strides

    def __call__(self, *args) -> list[ca.MX]:
        """Outputs (list of m MX scalars) at the point ``args`` (one MX scalar per grid axis)."""
        weights = None
        start = 0
        for axis, arg in enumerate(args):
            s = (arg - self.origin[axis]) / self.step[axis]
            i = ca.fmin(ca.fmax(ca.floor(s), 0), self.n_intervals[axis] - 1)
            t = s - i
            t2, t3 = t * t, t * t * t
            w = ca.vertcat(1 - 3 * t + 3 * t2 - t3, 4 - 6 * t2 + 3 * t3,
                           1 + 3 * t + 3 * t2 - 3 * t3, t3) / 6
            weights = w if weights is None else ca.vec(ca.mtimes(ca.repmat(weights, 1, 1),
                                                                 w.T).T)
            start = start + i * int(self.strides[axis])
        c = ca.MX(self.coefficients)[start + ca.MX(self.block)]
        out = ca.mtimes(ca.reshape(c, self.m, -1), weights)
        return ca.vertsplit(out)


def _interpolation_coefficients(grid: np.ndarray, values: np.ndarray, axis: int) -> np.ndarray:
    """Uniform-knot cubic B-spline coefficients interpolating ``values`` along ``axis``.

    At knot x_i the spline is (c_i + 4 c_(i+1) + c_(i+2)) / 6 and its slope
    (c_(i+2) - c_i) / (2 h); the two end slopes come from 4th-order one-sided differences.
    """
    n, h = len(grid), grid[1] - grid[0]
    y = np.moveaxis(values, axis, 0).reshape(n, -1)
    stencil = np.array([-25, 48, -36, 16, -3]) / (12 * h)
    M = np.zeros((n + 2, n + 2))
    rhs = np.zeros((n + 2, y.shape[1]))
    for i in range(n):
        M[i, i:i + 3] = (1 / 6, 4 / 6, 1 / 6)
    M[n, [0, 2]] = (-1 / (2 * h), 1 / (2 * h))
    M[n + 1, [n - 1, n + 1]] = (-1 / (2 * h), 1 / (2 * h))
    rhs[:n] = y
    rhs[n] = stencil @ y[:5]
    rhs[n + 1] = -stencil @ y[::-1][:5]
    coef = np.linalg.solve(M, rhs).reshape((n + 2,) + np.moveaxis(values, axis, 0).shape[1:])
    return np.moveaxis(coef, 0, axis)


class Refrigerant:
    """R134a, R1234yf, ... properties as CasADi expressions (MX only: B-splines have no SX form).

    Every method takes MX pressures (Pa) and enthalpies (J/kg) and returns MX expressions.
    """

    def __init__(self, definition: TableDefinition):
        self.definition = definition
        t = load_tables(definition)
        self._sat = UniformCubicBSpline([t["sat_logp"]], t["sat"])
        self._vapour = UniformCubicBSpline([t["vap_logp"], t["vap_dh"]], t["vapour"])
        self._liquid = UniformCubicBSpline([t["liq_logp"], t["liq_dh"]], t["liquid"])
        self._isentropic = UniformCubicBSpline([t["ise_logp"], t["ise_ds"]], t["isentropic"])

    @property
    def name(self) -> str:
        return self.definition.fluid

    def saturation(self, p) -> dict[str, ca.MX]:
        """T (K), rho_f, rho_g (kg/m3), h_f, h_g (J/kg), s_g (J/kg/K) at saturation pressure p."""
        v = self._sat(ca.log(p))
        return {"T": v[0], "rho_f": v[1], "rho_g": ca.exp(v[2]), "h_f": v[3], "h_g": v[4],
                "s_g": v[5]}

    def vapour(self, p, h, sat: dict | None = None) -> dict[str, ca.MX]:
        """Superheated vapour at (p, h): rho (kg/m3), T (K), s (J/kg/K)."""
        sat = sat or self.saturation(p)
        v = self._vapour(ca.log(p), h - sat["h_g"])
        return {"rho": ca.exp(v[0]), "T": v[1], "s": v[2]}

    def liquid(self, p, h, sat: dict | None = None) -> dict[str, ca.MX]:
        """Subcooled liquid at (p, h): rho (kg/m3), T (K)."""
        sat = sat or self.saturation(p)
        v = self._liquid(ca.log(p), h - sat["h_f"])
        return {"rho": v[0], "T": v[1]}

    def vapour_enthalpy_ps(self, p, s, sat: dict | None = None) -> ca.MX:
        """Vapour enthalpy (J/kg) at pressure p and entropy s (s >= s_g(p))."""
        sat = sat or self.saturation(p)
        return sat["h_g"] + self._isentropic(ca.log(p), s - sat["s_g"])[0]


@cache
def refrigerant(fluid: str = "R134a") -> Refrigerant:
    """The property tables of ``fluid`` (a CoolProp fluid name), built once per process."""
    return Refrigerant(TableDefinition(fluid=fluid))


def table_path(definition: TableDefinition) -> Path:
    """Where the cached tables of ``definition`` live."""
    return user_cache_dir() / "properties" / f"{definition.fluid}-{definition.key()}.npz"


def saturation_guess(fluid: str, T_e: float, T_c: float) -> tuple[float, float, float, float]:
    """CoolProp's (p_sat(T_e), p_sat(T_c), h(p_sat(T_e), T_e + 5 K), h(p_sat(T_c), T_c - 5 K))
    (Pa, Pa, J/kg, J/kg): a trim's first guess (``trim.guess_state``). Computed on first use
    and cached on disk beside the tables (``acstudy.paths.cached_json``), keyed by the arguments
    and the CoolProp version (the floats exactly, as JSON holds them), so a process that finds
    them imports no CoolProp (about 4 s)."""
    text = json.dumps({"fluid": fluid, "T_e": T_e, "T_c": T_c, "coolprop": version("CoolProp")},
                      sort_keys=True)
    key = f"guess-{fluid}-{hashlib.sha256(text.encode()).hexdigest()[:16]}"
    return tuple(cached_json("properties", key, lambda: _coolprop_guess(fluid, T_e, T_c),
                             lambda values: isinstance(values, list) and len(values) == 4
                             and all(isinstance(v, float) for v in values)))


def _coolprop_guess(fluid: str, T_e: float, T_c: float) -> tuple[float, float, float, float]:
    import CoolProp.CoolProp as CP
    p_e = CP.PropsSI("P", "T", T_e, "Q", 1, fluid)
    p_c = CP.PropsSI("P", "T", T_c, "Q", 0, fluid)
    return (p_e, p_c, CP.PropsSI("H", "P", p_e, "T", T_e + 5.0, fluid),
            CP.PropsSI("H", "P", p_c, "T", T_c - 5.0, fluid))
