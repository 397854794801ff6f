"""Controller "smc" on a first-order plant dy/dt = -0.5 y + 0.5 u + d with a bounded matched
disturbance d: the boundary layer's reaching time against the closed-form bound
(|s(0)| - phi) / eta and the sliding variable held in the layer afterwards; super-twisting's
finite-time convergence against the quadratic-Lyapunov bound (Moreno & Osorio) computed here
with an LMI; anti-windup after a saturated transient; the identified first-order model against
closed forms; clear errors."""

import copy

import cvxpy as cp
import numpy as np
import pytest
from conftest import FIRST_ORDER

from acstudy import BuildContext, ControllerContext
from acstudy.plugins import default_registry
from acstudy.testing import closed_loop

REGISTRY = default_registry()
H = 0.1
DISTURBANCE = 0.3                      # |d| <= 0.3 K/s
PERIOD = 5.0                           # s: |dd/dt| <= 0.3 * 2 pi / 5 = 0.377 K/s^2


def component(kind, name, values):
    c = REGISTRY.get(kind, name)
    return c.factory(c.params.model_validate(values))


def first_order(limit=2.0):
    values = copy.deepcopy(FIRST_ORDER["params"])
    values["inputs"][0].update(lower=-limit, upper=limit)
    return component("plant", "lti", values)


def grid(plant):
    builder = component("model_builder", "jacobian-grid", {
        "scheduling": ["y"], "trim": {"y": [-1.0, 2.0, 2]}, "dense": {"y": 2}})
    return builder.build(BuildContext(plant, {}))


def smc(plant, point, **values):
    params = {"model": "grid", "disturbance_range": {"d": DISTURBANCE}, **values}
    c = REGISTRY.get("controller", "smc")
    return c.factory(c.params.model_validate(params), ControllerContext(plant=plant, signals=plant.signals, tracked=("y",),
                          models={"grid": grid(plant)}, sample_time=H, point=point))


def disturbance(t):
    return DISTURBANCE * np.sin(2 * np.pi * np.asarray(t, dtype=float) / PERIOD)


def run(plant, controller, point, reference, duration, d=disturbance):
    outcome = closed_loop(plant, controller, duration=duration, sample_time=H,
                          references={"y": reference}, disturbances={"d": d}, point=point)
    assert outcome.status == "ok", outcome.reason
    trace = outcome.trace
    return trace.time, trace.column("output", "y"), trace.column("input", "u"), trace


def sliding_variable(t, y, reference, pole):
    """s_k = e_k + lambda h sum_{j<k} e_j, from the true output (no limit was hit)."""
    e = y - reference
    return e + pole * H * np.concatenate([[0.0], np.cumsum(e)[:-1]])


def test_law_is_the_closed_form_of_the_exact_first_order_model_at_several_points():
    """For dy/dt = -0.5 y + 0.5 u + d the identified model is exact: A = -0.5, B = 0.5,
    E = 1 and the trim y* = u* = p over the grid's box [-1, 2] (p clipped to it), so
    u = u*(p) + (dr/dt - lambda e - A (y - y*(p)) + v) / B with v = -K sat(s / phi),
    s = e + lambda sigma, sigma the sum of h e over the past samples, K = D + eta with
    D = max |E| x 0.3 (disturbance_range) and phi = K tau. Stepped by hand: inside the box,
    at its ends and outside it (where A shows); limits far away."""
    plant = first_order(limit=1e3)
    point = plant.trim({"y": 0.0})
    pole, margin, tau = 0.2, 0.3, 1.0
    law = smc(plant, point, surfaces={"y": {
        "pole": pole, "model_error": 0.0, "margin": margin, "layer_time": tau}})
    gain = 1.0 * DISTURBANCE + margin
    layer = gain * tau
    law.reset(point)
    ys = [0.0, -0.5, 0.7, -1.0, 2.0, 3.0, -2.0, 0.4]
    rs = [0.0, 0.2, 0.9, -0.8, 1.9, 2.5, -1.0, 0.4, 0.4]
    sigma, last_e = 0.0, None
    for k, y in enumerate(ys):
        r, r_next = rs[k], rs[k + 1]
        u = law.step(k * H, np.array([y]), np.array([r]), preview=np.array([[r_next]]))
        law.applied(u)
        if last_e is not None:
            sigma += H * last_e
        p = min(max(y, -1.0), 2.0)
        e = y - r
        s = e + pole * sigma
        v = -gain * min(max(s / layer, -1.0), 1.0)
        expected = p + ((r_next - r) / H - pole * e + 0.5 * (y - p) + v) / 0.5
        assert u[0] == pytest.approx(expected, rel=1e-12, abs=1e-12), (k, y)
        assert law.internals()[:2] == pytest.approx([s, v], rel=1e-12, abs=1e-12), (k, y)
        last_e = e


@pytest.mark.parametrize("fit", ["residence", "moments"])
def test_first_order_fit_matches_dc_gain_and_first_moments(fit):
    import control
    from acstudy_control.smc_model import first_order_model
    A = np.array([[-0.3, 0.1, 0.0, 0.05], [0.0, -1.0, 0.2, 0.0], [0.1, 0.0, -4.0, 0.3],
                  [0.0, 0.2, 0.0, -9.0]])
    B = np.array([[1.0, 0.2], [0.3, 1.5], [0.5, -0.4], [2.0, 1.0]])
    C = np.array([[1.0, 0.0, 0.5, 0.0], [0.0, 1.0, 0.0, 0.3]])
    Bd = np.array([[0.5], [0.1], [0.0], [1.0]])
    Am, Bm, Em = first_order_model(A, B, Bd, C, np.zeros((2, 2)), np.zeros((2, 1)), fit)
    full, reduced = control.ss(A, B, C, 0), control.ss(Am, Bm, np.eye(2), 0)
    assert np.allclose(control.dcgain(reduced), control.dcgain(full), rtol=1e-9)
    eps = 1e-4  # G'(0) by central differences of the frequency response at s = +-eps

    def slope(sys):
        return np.real(sys(eps) - sys(-eps)) / (2 * eps)
    matched = np.ones((2, 2), bool) if fit == "moments" else np.eye(2, dtype=bool)
    assert np.allclose(slope(reduced)[matched], slope(full)[matched], rtol=1e-5)
    if fit == "residence":
        assert np.count_nonzero(Am - np.diag(np.diag(Am))) == 0
    assert np.allclose(-np.linalg.solve(Am, Em), control.dcgain(control.ss(A, Bd, C, 0)),
                       rtol=1e-9)


def test_reaching_time_within_the_bound_and_sliding_in_the_layer():
    plant = first_order(limit=10.0)
    point = plant.trim({"y": 0.0})
    pole, margin, tau = 0.2, 0.3, 0.5
    controller = smc(plant, point, surfaces={"y": {
        "pole": pole, "model_error": 0.0, "margin": margin, "layer_time": tau}})
    gain = DISTURBANCE + margin                       # K = D + eta
    phi = gain * tau
    summary = controller.design_summary()
    assert summary["y: gain K [K/s]"] == pytest.approx(gain)
    assert summary["y: layer phi [K]"] == pytest.approx(phi)
    t, y, u, trace = run(plant, controller, point, 1.0, 20.0)
    s = sliding_variable(t, y, 1.0, pole)
    assert np.allclose(s, trace.column("internal", "s_y"), atol=1e-12)
    bound = (abs(s[0]) - phi) / margin                # closed-form reaching time
    reached = t[np.argmax(np.abs(s) <= phi)]
    assert 0 < reached <= bound + H, (reached, bound)
    after = t >= reached
    assert np.abs(s[after]).max() <= phi
    # inside the layer ds/dt = -s / tau + d: |s| settles below tau D
    assert np.abs(s[t >= reached + 5 * tau]).max() <= tau * DISTURBANCE * 1.05
    # with e = -lambda sigma on the layer, the error follows and y tracks within a few tau D
    assert np.abs(y[t >= 15.0] - 1.0).max() < 2 * tau * DISTURBANCE


def finite_time_bound(k1, k2, L, s0, z0):
    """Moreno & Osorio's quadratic Lyapunov function V = zeta' P zeta, zeta = (|s|^1/2 sign s,
    z): if [[A'P + PA + eps P + L^2 c'c, PB], [B'P, -1]] <= 0 then dV/dt <= -eps
    lambda_min(P)^1/2 V^1/2 for every |dDelta/dt| <= L, and s = 0 within
    2 V(0)^1/2 / (eps lambda_min(P)^1/2). Best bound over a grid of eps."""
    A = np.array([[-k1 / 2, 0.5], [-k2, 0.0]])
    B = np.array([[0.0], [1.0]])
    c = np.array([[1.0, 0.0]])
    zeta0 = np.array([np.sqrt(abs(s0)) * np.sign(s0), z0])
    best = np.inf
    for eps in np.geomspace(0.02, 2.0, 25):
        P = cp.Variable((2, 2), symmetric=True)
        M = cp.bmat([[A.T @ P + P @ A + eps * P + L ** 2 * c.T @ c, P @ B],
                     [B.T @ P, -np.ones((1, 1))]])
        problem = cp.Problem(cp.Minimize(cp.trace(P)),
                             [P >> 1e-6 * np.eye(2), (M + M.T) / 2 << 0])
        problem.solve(solver=cp.CLARABEL)
        if problem.status != "optimal":
            continue
        Pv = P.value
        best = min(best, 2 * np.sqrt(zeta0 @ Pv @ zeta0)
                   / (eps * np.sqrt(np.linalg.eigvalsh(Pv)[0])))
    return best


def test_super_twisting_converges_in_finite_time():
    plant = first_order(limit=10.0)
    point = plant.trim({"y": 0.0})
    L, pole = 0.4, 0.2                                  # |dd/dt| <= 0.377 <= L
    controller = smc(plant, point, switching="super-twisting", disturbance_range={},
                     surfaces={"y": {"pole": pole, "model_error": 0.0, "margin": 0.1,
                                     "layer_time": 1.0, "model_error_rate": L}})
    gains = controller.gains
    assert gains.k2[0] == pytest.approx(2 * L)
    t, y, u, trace = run(plant, controller, point, 0.5, 30.0)
    s = sliding_variable(t, y, 0.5, pole)
    # the perturbation of ds/dt is the disturbance itself (the model is exact): z(0) = d(0)
    bound = finite_time_bound(gains.k1[0], gains.k2[0], L, s[0], float(disturbance(0.0)))
    assert np.isfinite(bound) and bound < 20.0
    band = 5 * gains.k2[0] * H ** 2                     # sampled super-twisting: |s| = O(h^2)
    settled = t >= bound + H
    assert np.abs(s[settled]).max() <= band, (np.abs(s[settled]).max(), band)
    # the boundary layer of the same bound only gets within tau D asymptotically
    assert band < 0.5 * 2.0 * DISTURBANCE


class _PlainBoundaryLayer:
    """The boundary-layer law of the exact first-order model (u* = y* = y at p = y, so
    A (y - y*) = 0; B = 0.5) with sigma integrated at every sample whatever the limits did,
    rate-limited and clipped as smc's command: the reference without anti-windup."""

    internal_signals = ()

    def __init__(self, pole, gain, layer, rate, limit):
        self.pole, self.gain, self.layer, self.rate, self.limit = pole, gain, layer, rate, limit

    def reset(self, point):
        self.sigma, self.e, self.u = 0.0, None, float(point.inputs[0])

    def step(self, t, measurements, references):
        y, r = float(measurements[0]), float(references[0])
        if self.e is not None:
            self.sigma += H * self.e
        self.e = e = y - r
        v = -self.gain * np.clip((e + self.pole * self.sigma) / self.layer, -1.0, 1.0)
        command = y + (-self.pole * e + v) / 0.5
        u = np.clip(command, self.u - self.rate, self.u + self.rate)
        return np.array([np.clip(u, -self.limit, self.limit)])

    def applied(self, inputs):
        self.u = float(inputs[0])

    def internals(self):
        return np.zeros(0)


def test_anti_windup_after_a_saturated_transient():
    plant = first_order(limit=2.0)                      # u in [-2, 2]; y = 1.5 needs u = 1.5
    point = plant.trim({"y": 0.0})
    values = dict(disturbance_range={}, rate_limits={"u": 1.0}, surfaces={"y": {
        "pole": 1.0, "model_error": 0.0, "margin": 2.0, "layer_time": 0.5}})
    overshoot = {}
    laws = {"conditional integration": smc(plant, point, **values),
            "none": _PlainBoundaryLayer(pole=1.0, gain=2.0, layer=1.0, rate=1.0 * H, limit=2.0)}
    for name, law in laws.items():
        t, y, u, _ = run(plant, law, point, 1.5, 40.0, d=0.0)
        assert np.max(np.abs(np.diff(u))) <= 1.0 * H * (1 + 1e-9)   # rate limit
        assert np.all(np.abs(u) <= 2.0)
        assert np.max(u) == pytest.approx(2.0)                      # the transient saturates
        overshoot[name] = (y.max() - 1.5) / 1.5
    assert overshoot["conditional integration"] < 0.01, overshoot
    assert overshoot["none"] > 0.1, overshoot          # the check can tell windup


def test_errors_name_the_problem():
    plant = first_order()
    point = plant.trim({"y": 0.0})
    surface = {"pole": 0.2, "model_error": 0.0, "margin": 0.3, "layer_time": 1.0}
    with pytest.raises(ValueError, match="surfaces must name exactly the tracked outputs"):
        smc(plant, point, surfaces={"z": surface})
    with pytest.raises(ValueError, match="below two sample times"):
        smc(plant, point, surfaces={"y": {**surface, "layer_time": 0.1}})
    with pytest.raises(ValueError, match="not plant inputs"):
        smc(plant, point, surfaces={"y": surface}, rate_limits={"v": 1.0})
    with pytest.raises(ValueError, match="needs model_error_rate"):
        smc(plant, point, surfaces={"y": surface}, switching="super-twisting")


def test_disturbance_filter_is_a_first_order_low_pass_of_the_estimate():
    """The input-disturbance estimate enters the equivalent control through the backward-Euler
    low-pass d_f[k] = d_f[k-1] + h / (tau_f + h) (d[k] - d_f[k-1]): after a unit step of the
    estimate, d_f = 1 - (tau_f / (tau_f + h))^j at the j-th sample, and the command differs
    from the unfiltered law's by exactly d - d_f."""
    from acstudy_control.estimators import KalmanEstimator, KalmanParams

    from acstudy import EstimatorContext
    plant = first_order(limit=10.0)
    point = plant.trim({"y": 0.5})
    kf = KalmanEstimator(KalmanParams(disturbance_model="input", measurement_noise={"y": 0.01}),
                         EstimatorContext(plant=plant, signals=plant.signals, measured=("y",),
                                          noise_std={}, models={}, point=point, sample_time=H))
    names = [e.name for e in kf.estimates]
    assert "d_u" in names and "y" in names
    surfaces = {"y": {"pole": 0.2, "model_error": 0.0, "margin": 0.3, "layer_time": 1.0}}
    tau_f = 0.7
    laws = {}
    for tf in (tau_f, 0.0):
        c = REGISTRY.get("controller", "smc")
        laws[tf] = c.factory(c.params.model_validate({
            "model": "grid", "estimator": "kf", "disturbance_filter": tf,
            "surfaces": surfaces}), ControllerContext(
                plant=plant, signals=plant.signals, tracked=("y",),
                models={"grid": grid(plant)}, sample_time=H, point=point,
                measured=("y",), estimators={"kf": kf}))
        laws[tf].reset(point)
    estimate = np.zeros(len(names))
    estimate[names.index("y")] = 0.5
    ratio = tau_f / (tau_f + H)
    for k in range(30):
        estimate[names.index("d_u")] = 1.0 if k >= 10 else 0.0
        u = {tf: law.step(k * H, np.array([0.5]), np.array([0.5]),
                          estimates={"kf": estimate.copy()}, preview=np.array([[0.5]]))
             for tf, law in laws.items()}
        expected = 1.0 - ratio ** (k - 9) if k >= 10 else 0.0
        d_f = laws[tau_f].internals()[-1]
        assert d_f == pytest.approx(expected, abs=1e-12)
        assert u[tau_f][0] - u[0.0][0] == pytest.approx(
            estimate[names.index("d_u")] - expected, abs=1e-9)
        for tf, law in laws.items():
            law.applied(u[tf])
