"""hinf-lpv on a plant with a constant model (one TP vertex, or a grid of equal points: the
quadruple tank): the sampled-data design agrees with SLICOT's Riccati synthesis of the same
w-plane generalized plant where SLICOT applies; with integral action (input integrators: jw-axis
modes that SLICOT rejects) the LMI design still solves and the scheduled loop tracks without
steady-state error; the grid synthesis on equal points gives the LTI optimum."""

import json
import multiprocessing as mp
from pathlib import Path

import control
import numpy as np
import pytest
import tomli_w
import tomllib
from acstudy_control.bank import ControllerBank
from acstudy_control.hinf_lpv import HinfLpvParams, make_hinf_lpv
from acstudy_control.weights import DesignWeights, sampled_generalized_plant

from acstudy.runner import run_study
from acstudy.workspace import Workspace
from acstudy.signals import SignalContext, StepsParams, steps
from acstudy.simulate import RunSetup, initial_point, simulate
from acstudy.synthesis import hinf_lti, hinf_norm
from acstudy.testing import check_controller

ROOT = Path(__file__).resolve().parents[1]
HINF = {"model": "tp", "disturbances": ["q1", "q2"],
        "scales": {"y1": 1.0, "y2": 1.0, "v1": 1.0, "v2": 1.0, "q1": 1.0, "q2": 1.0},
        "error_gain": [1.0], "error_pole": [0.01], "control_weight": [0.5], "noise": [0.02],
        "pole_limit": 0.0}
# Input filter bandwidth (rad/s) for the w-plane feedthrough D22, without a pole region. Without
# one the reconstructed controller has w-plane poles up to ~1e13 1/s and the closed-loop norms
# python-control computes for the same system disagree (measured 4.06 / 4.77 / 5.87 at 80 rad/s),
# so the a posteriori check fails at 10, 40, 80 rad/s here; with a pole region it passes at
# every bandwidth below the region (test_filtered_design_with_a_pole_region).
BANDWIDTH = {False: 100.0, True: 20.0}
SAMPLE_TIME = 0.5  # the lti-demo scenarios' sample time


def workspace(tmp, integral_action, design="polytopic", models=None, tp_source="grid",
              **extra):
    data = tomllib.loads((ROOT / "studies" / "lti-demo.toml").read_text())
    data["models"] = {
        "grid": {"plugin": "jacobian-grid", "params": {
            "scheduling": ["y1", "y2"], "trim": {"y1": [-1.0, 1.0, 2], "y2": [-1.0, 1.0, 2]},
            "dense": {"y1": 3, "y2": 3}}},
        **(models or {}),
        "tp": {"plugin": "tp-polytope", "params": {"source": tp_source, "ranks": [1, 1],
                                                   "hull": "snnn"}}}
    params = {**HINF, "integral_action": integral_action}
    if design == "grid":
        params.update(model="grid", synthesis="grid", design_points={"y1": 2, "y2": 2})
    else:
        params["actuator_bandwidth"] = BANDWIDTH[integral_action]
    params.update(extra)
    data["controllers"] = {"hinf": {"plugin": "hinf-lpv", "params": params}}
    tmp.mkdir(parents=True, exist_ok=True)
    path = tmp / "study.toml"
    path.write_text(tomli_w.dumps(data))
    return Workspace(data, path, tmp / "out")


def generalized(ws, integral_action):
    plant = ws.plant
    lin = plant.linearize(plant.trim({"y1": 0.0, "y2": 0.0}))
    weights = DesignWeights(np.ones(2), np.full(2, 0.01), np.full(2, 0.5), np.full(2, 0.02),
                            integral_action=integral_action)
    return sampled_generalized_plant(lin.A, lin.B, lin.Bd, lin.C, lin.D, lin.Dd, weights,
                                     SAMPLE_TIME)


def _slicot(matrices, queue):
    try:
        K, CL, gamma, _ = control.hinfsyn(control.ss(*matrices), 2, 2)
        queue.put(("ok", float(gamma), hinf_norm(CL)))
    except Exception as exc:
        queue.put(("error", str(exc), None))


def slicot(P):
    """control.hinfsyn in a separate process under a time limit (it can hang)."""
    context = mp.get_context("spawn")
    queue = context.Queue()
    process = context.Process(target=_slicot, args=((P.A, P.B, P.C, P.D), queue))
    process.start()
    process.join(240)  # ~15 s alone, 40 s on a loaded 2-core machine
    if process.is_alive():
        process.kill()
        return ("timeout", None, None)
    return queue.get(timeout=5)


def test_design_agrees_with_slicot(tmp_path):
    ws = workspace(tmp_path, integral_action=False)
    controller = ws.controller("hinf", "steps")
    P = generalized(ws, integral_action=False)
    status, slicot_gamma, slicot_achieved = slicot(P)
    assert status == "ok", slicot_gamma
    assert slicot_achieved <= slicot_gamma * (1 + 1e-3)  # SLICOT achieves what it reports
    # the LMI optimum matches SLICOT's; the implemented level is the 3 % back-off
    assert controller.gamma / 1.03 == pytest.approx(slicot_gamma, rel=2e-3)
    loop = P.lft(controller.controllers[0])
    assert np.all(np.linalg.eigvals(loop.A).real < 0)
    assert hinf_norm(loop) <= controller.gamma * (1 + 1e-3)


def test_integral_action_where_slicot_fails(tmp_path):
    ws = workspace(tmp_path, integral_action=True)
    P = generalized(ws, integral_action=True)
    assert slicot(P)[0] in ("error", "timeout")
    controller = ws.controller("hinf", "steps")
    plant = ws.plant
    ref = steps(StepsParams(initial=0.0, steps=[(10.0, 0.5)]), SignalContext(None))
    setup = RunSetup(duration=2000.0, sample_time=0.5, references={"y1": ref, "y2": ref})
    outcome = simulate(plant, controller, setup, initial_point(plant, setup))
    assert outcome.status == "ok"
    trace = outcome.trace
    for name in ("y1", "y2"):
        error = np.abs(0.5 - trace.column("output", name))
        assert error[-1] < 1e-4
        assert error[-1] < error[len(error) // 2]  # still converging: no offset
    assert np.allclose(trace.column("internal", "w0"), 1.0)


def test_grid_synthesis_on_equal_points_gives_the_lti_optimum(tmp_path):
    ws = workspace(tmp_path, integral_action=True, design="grid")
    controller = ws.controller("hinf", "steps")
    assert len(controller.internal_signals) == 4
    P = generalized(ws, integral_action=True)
    lti = hinf_lti(P, 2, 2)
    assert controller.gamma / 1.03 == pytest.approx(lti.gamma / 1.03, rel=2e-3)
    for K in controller.controllers:
        loop = P.lft(K)
        assert hinf_norm(loop) <= controller.gamma * (1 + 1e-3)


def test_affine_lyapunov_on_equal_points_matches_the_constant_design(tmp_path):
    ws = workspace(tmp_path, integral_action=True, design="grid", lyapunov="affine",
                   rate_bounds={"y1": 0.01, "y2": 0.01})
    controller = ws.controller("hinf", "steps")
    lti = hinf_lti(generalized(ws, integral_action=True), 2, 2)
    assert controller.gamma / 1.03 == pytest.approx(lti.gamma / 1.03, rel=2e-3)


@pytest.mark.parametrize("params, message", [
    ({"synthesis": "grid"}, "not a grid LPV model"),
    ({"model": "grid"}, "not a polytope model"),
    ({"model": "grid", "synthesis": "grid", "lyapunov": "affine"}, "needs rate_bounds"),
    ({"model": "grid", "synthesis": "grid", "design_points": {"q": 3}}, "not scheduling"),
])
def test_model_and_synthesis_mismatches_are_named(tmp_path, params, message):
    ws = workspace(tmp_path, integral_action=True, **params)
    with pytest.raises(ValueError, match=message):
        ws.controller("hinf", "steps")


@pytest.mark.parametrize("integral_action", [False, True])
def test_filtered_design_with_a_pole_region(tmp_path, integral_action):
    ws = workspace(tmp_path, integral_action, pole_limit=40.0, actuator_bandwidth=10.0)
    controller = ws.controller("hinf", "steps")  # raises if the a posteriori check fails
    loop = generalized(ws, integral_action).lft(controller.controllers[0])
    assert np.min(np.linalg.eigvals(loop.A).real) > -40.0 * (1 + 1e-6)
    assert hinf_norm(loop) <= controller.gamma * (1 + 1e-3)


def test_design_summary_reaches_the_run_record_and_the_report(tmp_path):
    ws = workspace(tmp_path, integral_action=True, design="grid")
    study = tmp_path / "study.toml"
    data = tomllib.loads(study.read_text())
    data["run"] = {"controllers": ["hinf"], "scenarios": ["steps"], "seeds": [0]}
    study.write_text(tomli_w.dumps(data))
    assert run_study(study, tmp_path / "results") == 0
    out = tmp_path / "results" / data["name"]
    record = json.loads(next((out / "runs").glob("hinf--*.json")).read_text())
    controller = ws.controller("hinf", "steps")
    assert record["design"]["gamma"] == pytest.approx(controller.gamma)
    assert record["design"]["worst checked norm"] <= controller.gamma * (1 + 1e-3)
    assert record["design"]["design points"] == 4
    assert "### Controller designs" in (out / "report.md").read_text()


def test_passes_the_controller_contract(tmp_path):
    ws = workspace(tmp_path, integral_action=True, design="grid")
    params = HinfLpvParams(**{**HINF, "model": "grid", "synthesis": "grid",
                              "design_points": {"y1": 2, "y2": 2}})
    check_controller(make_hinf_lpv, params, ws.plant, {"y1": 0.2, "y2": -0.1},
                     models={"grid": ws.model("grid")}, sample_time=SAMPLE_TIME)


def test_schedule_filter_smooths_the_scheduling_signals(tmp_path):
    ws = workspace(tmp_path, integral_action=True, design="grid", schedule_filter=2.0)
    controller = ws.controller("hinf", "steps")
    plant = ws.plant
    point = plant.trim({"y1": 0.0, "y2": 0.0})
    controller.reset(point)
    measured = np.array(point.outputs, dtype=float)
    measured[plant.signals.index("outputs", "y1")] = 0.5
    a = np.exp(-SAMPLE_TIME / 2.0)
    for k in range(1, 4):
        controller.step(k * SAMPLE_TIME, measured, np.zeros(2))
        p = np.array([(1 - a ** k) * 0.5, 0.0])
        assert np.allclose(controller.internals(), controller.schedule.weights(p))


def test_bank_is_python_controls_tustin_at_a_vertex_and_blends_linearly():
    rng = np.random.default_rng(1)
    h = 0.2
    systems = [control.rss(3, 2, 2, strictly_proper=False) for _ in range(2)]
    bank = ControllerBank([(K.A, K.B, K.C, K.D) for K in systems], h)
    e = rng.standard_normal((30, 2))
    for i, K in enumerate(systems):
        w = np.eye(2)[i]
        bank.reset()
        ours = np.array([bank.step(w, ek) for ek in e])
        reference = control.forced_response(control.c2d(K, h, method="tustin"),
                                            T=np.arange(30) * h, U=e.T).outputs.T
        assert np.allclose(ours, reference, atol=1e-9)
    mixed = bank.blend(np.array([0.25, 0.75]))
    for part, a, b in zip(mixed, bank.blend(np.eye(2)[0]), bank.blend(np.eye(2)[1])):
        assert np.allclose(part, 0.25 * a + 0.75 * b)


@pytest.mark.parametrize("gain", [0.5, -5.0])
def test_the_schedule_verification_closes_the_tustin_bank_around_the_plant(gain):
    # x' = -x + w1 + u, z = [x, u], y = x + w2; K = -gain 10/(s + 10): the bank's blend mapped
    # back to the w-plane is K itself, so the norm is that of the continuous loop (SLICOT).
    # Characteristic polynomial (s + 1)(s + 10) + 10 gain: stable iff gain > -1
    from acstudy.synthesis.plant import Partition, closed_loop
    from acstudy_control.lpv_design import verify_schedule
    P = control.ss([[-1.0]], [[1.0, 0.0, 1.0]], [[1.0], [0.0], [1.0]],
                   [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    K = control.ss([[-10.0]], [[10.0]], [[-gain]], [[0.0]])
    check = lambda: verify_schedule([K], lambda p: np.array([1.0]), lambda p: P,  # noqa: E731
                                    np.zeros((2, 1)), (1, 1), 0.1, "the test plant")
    if gain > -1:
        loop = closed_loop(Partition.from_statespace(P, 1, 1), K)
        assert check() == pytest.approx(float(control.norm(loop, "inf", tol=1e-10)), rel=1e-6)
    else:
        with pytest.raises(ValueError, match="does not stabilize the test plant at"):
            check()
