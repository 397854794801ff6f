"""Handing acstudy's models to python-control: a plant's linearization and an LPV H-inf design
frozen at a scheduling point become named StateSpace objects whose DC gain, stability and H-inf
norm are checked against numpy and python-control's own computations."""

import tomllib
from pathlib import Path

import control
import numpy as np
import pytest

from acstudy.workspace import Workspace

ROOT = Path(__file__).resolve().parents[1]


def workspace(tmp_path, study):
    path = ROOT / "studies" / f"{study}.toml"
    return Workspace(tomllib.loads(path.read_text()), path, tmp_path / "out")


def dc_gain_by_numpy(lin):
    """-C A^-1 [B Bd] + [D Dd], from the linearization's own matrices."""
    B = np.hstack([lin.B, lin.Bd])
    D = np.hstack([lin.D, lin.Dd])
    return -lin.C @ np.linalg.solve(lin.A, B) + D


def check_named_statespace(lin, signals):
    sys = lin.to_statespace()
    assert isinstance(sys, control.StateSpace)
    assert sys.isctime(strict=True)
    assert sys.input_labels == list(signals.names("inputs") + signals.names("disturbances"))
    assert sys.output_labels == list(signals.names("outputs"))
    assert sys.state_labels == [s.name for s in lin.states]
    expected = dc_gain_by_numpy(lin)
    assert np.allclose(control.dcgain(sys), expected, rtol=1e-9,
                       atol=1e-12 * np.max(np.abs(expected)))
    return sys


def test_lti_demo_linearization_is_the_declared_plant(tmp_path):
    ws = workspace(tmp_path, "lti-demo")
    plant = ws.plant
    lin = plant.linearize(plant.trim({"y1": 0.0, "y2": 0.0}))
    sys = check_named_statespace(lin, plant.signals)
    params = tomllib.loads((ROOT / "studies" / "lti-demo.toml").read_text())["plant"]["params"]
    assert np.array_equal(sys.A, np.array(params["A"]))
    assert sys.state_labels == ["h1", "h2", "h3", "h4"]
    # the quadruple tank's DC gain from the pumps (Johansson 2000): y1 = 0.5 h1, h1 = ...
    G = control.dcgain(sys[["y1", "y2"], ["v1", "v2"]])
    A, B, C = (np.array(params[k]) for k in ("A", "B", "C"))
    assert np.allclose(G, -C @ np.linalg.inv(A) @ B, rtol=1e-12)


def test_vcc_linearization_at_its_nominal_trim(tmp_path):
    from acstudy_vcc import VccParams, make_mbm
    plant = make_mbm(VccParams(nominal={"T_ea_in": 300.15}))
    point = plant.trim({"Nc": 1500.0, "SH": 5.0})
    lin = plant.linearize(point)
    sys = check_named_statespace(lin, plant.signals)
    assert "pe" in sys.output_labels and "Nc" in sys.input_labels
    # the DC gain is the equilibrium's own sensitivity: a small compressor speed step, trimmed
    # again with the valve held, moves pe by the gain (to first order)
    step = 5.0
    moved = plant.trim({"Nc": 1500.0 + step, "alpha": point["alpha"]})
    gain = control.dcgain(sys[["pe"], ["Nc"]])
    assert float(gain) * step == pytest.approx(moved["pe"] - point["pe"], rel=2e-2)


# a small gridded LPV H-inf design on lti-demo's tank (2 x 2 design points), with scales that
# differ from 1 so that design units and physical units differ
SCALES = {"y1": 0.5, "y2": 0.25, "v1": 2.0, "v2": 1.5, "q1": 1.0, "q2": 2.0}
HINF = {"model": "grid", "synthesis": "grid", "design_points": {"y1": 2, "y2": 2},
        "disturbances": ["q1", "q2"], "scales": SCALES, "error_gain": [1.0],
        "error_pole": [0.01], "control_weight": [0.5], "noise": [0.02], "pole_limit": 0.0,
        "integral_action": True}
H = 0.5  # s, the lti-demo scenarios' sample time


# the TP route on the same plant (one vertex), without integral action: a controller with
# feedthrough from the error to the input
POLYTOPIC = {**HINF, "model": "tp", "synthesis": "polytopic", "design_points": {},
             "integral_action": False, "actuator_bandwidth": 100.0}


@pytest.fixture(scope="module", params=[HINF, POLYTOPIC], ids=["grid", "polytopic"])
def hinf(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("hinf")
    data = tomllib.loads((ROOT / "studies" / "lti-demo.toml").read_text())
    data["models"] = {
        "grid": {"plugin": "jacobian-grid", "params": {
            "scheduling": ["y1", "y2"], "trim": {"y1": [-1.0, 1.0, 2], "y2": [-1.0, 1.0, 2]},
            "dense": {"y1": 3, "y2": 3}}},
        "tp": {"plugin": "tp-polytope", "params": {"source": "grid", "ranks": [1, 1],
                                                   "hull": "snnn"}}}
    data["controllers"] = {"hinf": {"plugin": "hinf-lpv", "params": request.param}}
    ws = Workspace(data, tmp / "study.toml", tmp / "out")
    return ws, ws.controller("hinf", "steps"), request.param


def weighted_closed_loop(system, K, integral):
    """The design's performance loop, built here from docs/controllers.md's generalized plant:
    exogenous w = [d, r, n] and outputs z = [z_e, z_u] in design units (value / scale), the
    plant held over each sample (ZOH) with its error weights W_e = K_e / (s + eps_e) on the
    measured error e_m = r - y - W_n n, and z_u = W_u v on the input rate v = du_(k+1) - du_k
    over h with integral action (K then strictly proper), else z_u = W_u du. K: the frozen
    controller in physical units."""
    sy = np.array([SCALES["y1"], SCALES["y2"]])
    su = np.array([SCALES["v1"], SCALES["v2"]])
    sd = np.array([SCALES["q1"], SCALES["q2"]])
    noise = np.full(2, HINF["noise"][0])  # physical units
    ke, eps, wu = HINF["error_gain"][0], HINF["error_pole"][0], HINF["control_weight"][0]
    A, B, Bd, C = system.A, system.B, system.Bd, system.C
    n, q, m = len(A), 2, 2
    # continuous states [x, s_e]; inputs [d, r, n (design units), du (physical)];
    # outputs [z_e, e (physical)]
    e_w = np.hstack([np.zeros((q, 2)), np.diag(sy), -np.diag(noise)])  # e = sy r - y - noise n
    Ac = np.block([[A, np.zeros((n, q))], [-C / sy[:, None], -eps * np.eye(q)]])
    Bc = np.block([[Bd * sd, np.zeros((n, 2 * q)), B],
                   [e_w / sy[:, None], np.zeros((q, m))]])
    Cc = np.block([[np.zeros((q, n)), ke * np.eye(q)], [-C, np.zeros((q, q))]])
    Dc = np.block([[np.zeros((q, 2 + 2 * q + m))], [e_w, np.zeros((q, m))]])
    P = control.c2d(control.ss(Ac, Bc, Cc, Dc), H, method="zoh")
    Ap, Bw, Bu = P.A, P.B[:, :2 + 2 * q], P.B[:, 2 + 2 * q:]
    Cz, Ce, Dzw, Dew = P.C[:q], P.C[q:], P.D[:q, :2 + 2 * q], P.D[q:, :2 + 2 * q]
    assert np.allclose(P.D[:, 2 + 2 * q:], 0)  # no feedthrough from du: u = K e is explicit
    Ak, Bk, Ck, Dk = K.A, K.B, K.C, K.D
    Acl = np.block([[Ap + Bu @ Dk @ Ce, Bu @ Ck], [Bk @ Ce, Ak]])
    Bcl = np.vstack([Bw + Bu @ Dk @ Dew, Bk @ Dew])
    Cu, Du = np.hstack([Dk @ Ce, Ck]), Dk @ Dew  # du = Cu x_cl + Du w
    if integral:
        assert np.allclose(Dk, 0)
        Czu, Dzu = Cu @ (Acl - np.eye(len(Acl))) / H, Cu @ Bcl / H  # du_(k+1) - du_k over h
    else:
        Czu, Dzu = Cu, Du
    Ccl = np.vstack([np.hstack([Cz, np.zeros((q, len(Ak)))]), wu / su[:, None] * Czu])
    Dcl = np.vstack([Dzw, wu / su[:, None] * Dzu])
    return control.ss(Acl, Bcl, Ccl, Dcl, H)


def test_frozen_design_closes_a_stable_loop_within_gamma(hinf):
    ws, controller, params = hinf
    grid = ws.model("grid")
    gamma = controller.design_summary()["gamma"]
    for p in ({"y1": -1.0, "y2": -1.0}, {"y1": 1.0, "y2": -1.0}):
        K = controller.to_statespace(p)
        assert K.dt == H
        assert K.input_labels == ["e_y1", "e_y2"] and K.output_labels == ["v1", "v2"]
        system = grid.evaluate([p["y1"], p["y2"]])
        G = control.c2d(control.ss(system.A, system.B, system.C, system.D,
                                   inputs=["v1", "v2"], outputs=["y1", "y2"]), H, "zoh")
        loop = control.feedback(G, K)  # u = -K y: the loop of u = K (r - y) at r = 0
        assert np.max(np.abs(loop.poles())) < 1.0
        norm = control.norm(weighted_closed_loop(system, K, params["integral_action"]),
                            p="inf")
        assert norm <= gamma * (1 + 1e-6)
        # the tank is LTI (every grid point is the same system): no controller does better
        # than the LTI optimum gamma_opt
        assert norm >= controller.design_summary()["gamma_opt"] * (1 - 1e-3)


def test_frozen_design_is_the_run_time_controller_at_a_fixed_point(hinf):
    """Measurements held at p (so the schedule stays at p), references moving: the commands
    are u0 + the frozen system's response to e = r - p."""
    ws, controller, _ = hinf
    p = {"y1": 0.3, "y2": -0.6}
    point = ws.plant.trim(p)
    controller.reset(point)
    rng = np.random.default_rng(0)
    e = 0.05 * rng.standard_normal((40, 2))
    y = np.array([p["y1"], p["y2"]])
    commands = []
    for k in range(len(e)):
        commands.append(controller.step(k * H, y, y + e[k]))
        controller.applied(commands[-1])  # unsaturated: the integrators run
    commands = np.array(commands)
    K = controller.to_statespace(p)
    response = control.forced_response(K, T=np.arange(len(e)) * H, U=e.T).outputs.T
    assert np.allclose(commands - point.inputs, response, rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(response)) > 1e-3  # the references moved the inputs


@pytest.mark.parametrize("p, message", [({"y1": 0.0}, "scheduling signals"),
                                        ({"y1": 0.0, "y2": 2.0}, "outside the design box")])
def test_frozen_design_refuses_a_point_it_was_not_designed_for(hinf, p, message):
    with pytest.raises(ValueError, match=message):
        hinf[1].to_statespace(p)
