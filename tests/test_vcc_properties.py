"""R134a / R1234yf B-spline property tables against CoolProp (HEOS) at random points."""

import json
import os
import subprocess
import sys

import casadi as ca
import CoolProp.CoolProp as CP
import numpy as np
import pytest

from acstudy.paths import user_cache_dir
from acstudy_vcc.properties import TableDefinition, load_tables, refrigerant, table_path

rng = np.random.default_rng(1)
P_RANGE = (0.8e5, 30e5)  # operating range of the cycle, Pa


def _functions(fluid):
    props = refrigerant(fluid)
    p, h, s = ca.MX.sym("p"), ca.MX.sym("h"), ca.MX.sym("s")
    sat = props.saturation(p)
    vap = props.vapour(p, h)
    liq = props.liquid(p, h)
    return {
        "sat": ca.Function("sat", [p], [ca.vertcat(*sat.values())]),
        "dsat": ca.Function("dsat", [p], [ca.jacobian(ca.vertcat(sat["rho_f"], sat["rho_g"],
                                                                 sat["h_f"], sat["h_g"],
                                                                 sat["T"]), p)]),
        "vap": ca.Function("vap", [p, h], [ca.vertcat(vap["rho"], vap["T"], vap["s"])]),
        "dvap": ca.Function("dvap", [p, h], [ca.jacobian(vap["rho"], ca.vertcat(p, h))]),
        "liq": ca.Function("liq", [p, h], [ca.vertcat(liq["rho"], liq["T"])]),
        "dliq": ca.Function("dliq", [p, h], [ca.jacobian(liq["rho"], ca.vertcat(p, h))]),
        "ise": ca.Function("ise", [p, s], [props.vapour_enthalpy_ps(p, s)]),
    }


@pytest.mark.parametrize("fluid", ["R134a", "R1234yf"])
def test_tables_match_coolprop(fluid):
    f = _functions(fluid)
    state = CP.AbstractState("HEOS", fluid)
    p_range = (P_RANGE[0], min(P_RANGE[1], 0.82 * state.p_critical()))  # inside the table
    err = {k: 0.0 for k in ("T_sat", "rho_f", "rho_g", "h_f", "h_g", "rho_vap", "T_vap",
                            "rho_liq", "T_liq", "h_ps")}
    for _ in range(300):
        p = float(np.exp(rng.uniform(*np.log(p_range))))
        T, rho_f, rho_g, h_f, h_g, s_g = np.asarray(f["sat"](p)).ravel()
        state.update(CP.PQ_INPUTS, p, 0.0)
        ref_f = (state.T(), state.rhomass(), state.hmass())
        state.update(CP.PQ_INPUTS, p, 1.0)
        ref_g = (state.rhomass(), state.hmass(), state.smass())
        err["T_sat"] = max(err["T_sat"], abs(T / ref_f[0] - 1))
        err["rho_f"] = max(err["rho_f"], abs(rho_f / ref_f[1] - 1))
        err["h_f"] = max(err["h_f"], abs(h_f / ref_f[2] - 1))
        err["rho_g"] = max(err["rho_g"], abs(rho_g / ref_g[0] - 1))
        err["h_g"] = max(err["h_g"], abs(h_g / ref_g[1] - 1))

        h = ref_g[1] + rng.uniform(0.0, 120e3)
        state.update(CP.HmassP_INPUTS, h, p)
        rho, Tv, _ = np.asarray(f["vap"](p, h)).ravel()
        err["rho_vap"] = max(err["rho_vap"], abs(rho / state.rhomass() - 1))
        err["T_vap"] = max(err["T_vap"], abs(Tv - state.T()))
        s = ref_g[2] + rng.uniform(0.0, 600.0)
        state.update(CP.PSmass_INPUTS, p, s)
        err["h_ps"] = max(err["h_ps"], abs(float(f["ise"](p, s)) - state.hmass()))
        if p > 3e5:
            h = ref_f[2] - rng.uniform(0.0, 80e3)
            state.update(CP.HmassP_INPUTS, h, p)
            rho, Tl = np.asarray(f["liq"](p, h)).ravel()
            err["rho_liq"] = max(err["rho_liq"], abs(rho / state.rhomass() - 1))
            err["T_liq"] = max(err["T_liq"], abs(Tl - state.T()))
    print(fluid, {k: f"{v:.2e}" for k, v in err.items()})
    for key in ("rho_f", "rho_g", "h_f", "h_g", "T_sat", "rho_vap", "rho_liq"):
        assert err[key] <= 1e-5, (key, err[key])
    assert err["T_vap"] < 1e-3 and err["T_liq"] < 1e-3  # K
    assert err["h_ps"] < 1.0  # J/kg


def test_ad_derivatives_match_coolprop():
    f = _functions("R134a")
    state = CP.AbstractState("HEOS", "R134a")
    worst = {"sat": 0.0, "vap": 0.0, "liq": 0.0}
    for _ in range(100):
        p = float(np.exp(rng.uniform(*np.log(P_RANGE))))
        d = np.asarray(f["dsat"](p)).ravel()
        ref = []
        for q, key in ((0.0, CP.iDmass), (1.0, CP.iDmass), (0.0, CP.iHmass), (1.0, CP.iHmass),
                       (0.0, CP.iT)):
            state.update(CP.PQ_INPUTS, p, q)
            ref.append(state.first_saturation_deriv(key, CP.iP))
        worst["sat"] = max(worst["sat"], np.max(np.abs(d - ref) / np.abs(ref)))
        state.update(CP.PQ_INPUTS, p, 1.0)
        h = state.hmass() + rng.uniform(2e3, 120e3)
        state.update(CP.HmassP_INPUTS, h, p)
        ref = np.array([state.first_partial_deriv(CP.iDmass, CP.iP, CP.iHmass),
                        state.first_partial_deriv(CP.iDmass, CP.iHmass, CP.iP)])
        worst["vap"] = max(worst["vap"], np.max(np.abs(np.asarray(f["dvap"](p, h)).ravel() - ref)
                                                / np.abs(ref)))
        if p > 3e5:
            state.update(CP.PQ_INPUTS, p, 0.0)
            h = state.hmass() - rng.uniform(2e3, 80e3)
            state.update(CP.HmassP_INPUTS, h, p)
            ref = np.array([state.first_partial_deriv(CP.iDmass, CP.iP, CP.iHmass),
                            state.first_partial_deriv(CP.iDmass, CP.iHmass, CP.iP)])
            got = np.asarray(f["dliq"](p, h)).ravel()
            # (d rho / d p)_h of the liquid is tiny: compare it against rho / p scale
            scale = np.array([state.rhomass() / p, abs(ref[1])])
            worst["liq"] = max(worst["liq"], np.max(np.abs(got - ref) / scale))
    print({k: f"{v:.2e}" for k, v in worst.items()})
    assert worst["sat"] < 5e-4
    assert worst["vap"] < 2e-3
    assert worst["liq"] < 2e-3


def test_cache_file_keyed_by_definition():
    base = TableDefinition()
    refrigerant("R134a")
    assert table_path(base).exists()
    assert table_path(base).parent.parent == user_cache_dir()  # outside the repository
    changed = TableDefinition(n_sat=150)
    assert base.key() != changed.key()
    assert table_path(base) != table_path(changed)


def test_unknown_refrigerant_is_a_clear_error():
    with pytest.raises(ValueError, match="R9999"):
        refrigerant("R9999")


def test_the_trim_guess_is_coolprops_and_a_cached_one_imports_no_coolprop(tmp_path):
    """saturation_guess in two fresh processes sharing a cache: both give CoolProp's values
    exactly (computed here), the second without importing CoolProp (it costs seconds)."""
    script = ("import json, sys; from acstudy_vcc.properties import saturation_guess; "
              "print(json.dumps([saturation_guess('R134a', 263.15, 326.15), "
              "'CoolProp' in sys.modules]))")
    env = {**os.environ, "ACSTUDY_CACHE_DIR": str(tmp_path)}
    runs = [json.loads(subprocess.run([sys.executable, "-c", script], env=env, check=True,
                                      capture_output=True, text=True).stdout)
            for _ in range(2)]
    p_e = CP.PropsSI("P", "T", 263.15, "Q", 1, "R134a")
    p_c = CP.PropsSI("P", "T", 326.15, "Q", 0, "R134a")
    expected = [p_e, p_c, CP.PropsSI("H", "P", p_e, "T", 268.15, "R134a"),
                CP.PropsSI("H", "P", p_c, "T", 321.15, "R134a")]
    assert [values for values, _ in runs] == [expected, expected]
    assert [imported for _, imported in runs] == [True, False]


def test_a_damaged_table_file_is_computed_again(tmp_path, monkeypatch):
    monkeypatch.setenv("ACSTUDY_CACHE_DIR", str(tmp_path))
    small = TableDefinition(n_sat=20, n_vapour_p=8, n_vapour_h=8, n_liquid_p=6, n_liquid_h=6,
                            n_isentropic_p=8, n_isentropic_s=6)
    fresh = load_tables(small)
    path = table_path(small)
    path.write_bytes(path.read_bytes()[:100])  # truncated: not a readable archive
    again = load_tables(small)
    assert again.keys() == fresh.keys()
    assert all(np.array_equal(again[k], fresh[k]) for k in fresh)
    with np.load(path) as stored:  # and stored whole again
        assert all(np.array_equal(stored[k], fresh[k]) for k in fresh)
