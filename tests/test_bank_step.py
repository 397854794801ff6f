"""The compiled sample of a scheduled controller (acstudy_control.bank_step): its weights are
product_weights' to the bit, its output at a frozen point is python-control's discrete response
of the blended Tustin controllers, over a trace that crosses the grid cells it equals the bank's
numpy step to round-off (in the compiled library and in CasADi's virtual machine); its
low-passes follow the first-order step response and its integrators ramp at h v and hold while
an input is saturated against the rate (conditional integration)."""

import control
import numpy as np
import pytest
from acstudy_control.bank import ControllerBank
from acstudy_control.bank_step import ScheduledBank, ScheduledStep
from acstudy_control.scheduling import GridSchedule

from acstudy.lpv import product_weights

H = 0.1
BOX = {"pe": (180e3, 220e3), "SH": (4.0, 12.0)}
COUNTS = {"pe": 3, "SH": 4}


def _controllers(rng, count, n=4, m=2, q=2):
    """Stable continuous controllers (A Hurwitz) with a direct feedthrough."""
    out = []
    for _ in range(count):
        A = rng.standard_normal((n, n))
        A -= (np.max(np.linalg.eigvals(A).real) + 1.0) * np.eye(n)
        out.append((A, rng.standard_normal((n, m)), rng.standard_normal((q, n)),
                    rng.standard_normal((q, m))))
    return out


def _tp_tables(rng):
    """Tables like a TP model's: per axis a nonnegative W whose rows sum to 1."""
    tables = []
    for lo, hi, points, rank in ((180e3, 220e3, 5, 2), (4.0, 12.0, 4, 3)):
        W = rng.random((points, rank))
        tables.append((np.linspace(lo, hi, points).tolist(), (W / W.sum(1)[:, None]).tolist()))
    return tables


def _points(rng, count):
    """Scheduling points over the box and a little outside it, the grid nodes included."""
    pe = rng.uniform(175e3, 225e3, count)
    sh = rng.uniform(3.0, 13.0, count)
    pe[:4], sh[:4] = [180e3, 200e3, 220e3, 200e3], [4.0, 4.0 + 8 / 3, 12.0, 12.0]
    return np.column_stack([pe, sh])


def _bank_step(bank: ScheduledBank, **options) -> ScheduledStep:
    """The step with the front end out of the way (unless ``options`` say otherwise): the
    measurements are [y0, y1, p...], the references the errors (y = 0), no filters, unit
    scales, an unbounded box, u0 = 0 and no integral action, so u is the bank's output."""
    s = len(bank.counts)
    settings = dict(n_measured=2 + s, tracked=[0, 1], schedule=list(range(2, 2 + s)),
                    lower=[-np.inf] * s, upper=[np.inf] * s, output_scale=[1.0, 1.0],
                    input_scale=[1.0, 1.0], reference_pole=[0.0, 0.0], schedule_pole=[0.0] * s,
                    integral=False, sample_time=H)
    step = ScheduledStep(bank, **{**settings, **options})
    step.reset([0.0, 0.0], [0.0, 0.0], [0.0] * s)
    return step


def _step(step: ScheduledStep, p, e, y=(0.0, 0.0)) -> np.ndarray:
    """One sample at scheduling point p and references e (measured tracked outputs y)."""
    step.measurements[:] = [*y, *p]
    step.references[:] = e
    step()
    step.commit()
    return step.command.copy()


@pytest.mark.parametrize("kind", ["grid", "tp"])
def test_compiled_weights_are_product_weights_bit_for_bit(kind):
    rng = np.random.default_rng(0)
    tables = GridSchedule(BOX, COUNTS).tables if kind == "grid" else _tp_tables(rng)
    size = int(np.prod([len(W[0]) for _, W in tables]))
    scheduled = ScheduledBank(ControllerBank(_controllers(rng, size), H), tables)
    step = _bank_step(scheduled)
    for p in _points(rng, 300):
        clipped = [min(max(v, axis[0]), axis[-1]) for v, (axis, _) in zip(p, tables)]
        _step(step, p, [0.0, 0.0])
        assert np.array_equal(step.weights, product_weights(tables, clipped))
        assert np.array_equal(scheduled.weights_at(p), step.weights)


def test_frozen_point_is_python_controls_discrete_response_of_the_blend():
    # at a fixed p the bank is the LTI system sum_i w_i c2d(K_i, tustin), w the closed-form
    # multilinear weights of p in its cell
    rng = np.random.default_rng(1)
    schedule = GridSchedule(BOX, {"pe": 2, "SH": 2})
    systems = _controllers(rng, 4)
    step = _bank_step(ScheduledBank(ControllerBank(systems, H), schedule.tables))
    p = [190e3, 10.0]
    fp, fs = (190e3 - 180e3) / 40e3, (10.0 - 4.0) / 8.0
    w = [(1 - fp) * (1 - fs), (1 - fp) * fs, fp * (1 - fs), fp * fs]  # C order, SH fastest
    discrete = [control.c2d(control.ss(*K), H, method="tustin") for K in systems]
    blend = control.ss(*[sum(wi * np.asarray(getattr(s, part)) for wi, s in zip(w, discrete))
                         for part in "ABCD"], H)
    e = rng.standard_normal((40, 2))
    ours = np.array([_step(step, p, ek) for ek in e])
    reference = control.forced_response(blend, T=np.arange(40) * H, U=e.T).outputs.T
    np.testing.assert_allclose(ours, reference, rtol=1e-10, atol=1e-10)


def _replay(scheduled: ScheduledBank, reference: ControllerBank, points, errors):
    step, ours, theirs = _bank_step(scheduled), [], []
    for p, e in zip(points, errors):
        ours.append(_step(step, p, e))
        theirs.append(reference.step(scheduled.weights_at(p), e))
    return np.array(ours), np.array(theirs), step


@pytest.mark.parametrize("kind", ["grid", "tp"])
def test_step_equals_the_numpy_bank_over_a_trace_crossing_the_cells(kind):
    rng = np.random.default_rng(2)
    tables = GridSchedule(BOX, COUNTS).tables if kind == "grid" else _tp_tables(rng)
    size = int(np.prod([len(W[0]) for _, W in tables]))
    systems = _controllers(rng, size)
    scheduled, reference = ScheduledBank(ControllerBank(systems, H), tables), \
        ControllerBank(systems, H)
    k = np.arange(3000)
    points = np.column_stack([200e3 + 22e3 * np.sin(k / 150), 8.0 + 4.5 * np.cos(k / 97)])
    errors = rng.standard_normal((len(k), 2))
    ours, theirs, step = _replay(scheduled, reference, points, errors)
    cells = {tuple(min(max(int(np.searchsorted(axis, v, side="right")) - 1, 0), len(axis) - 2)
                   for v, (axis, _) in zip(p, tables)) for p in points}
    assert len(cells) >= 6
    scale = np.max(np.abs(theirs), axis=0)
    assert np.max(np.abs(ours - theirs) / scale) < 1e-12
    np.testing.assert_allclose(step.x, reference.state, rtol=1e-11, atol=1e-12)


def test_virtual_machine_fallback_gives_the_same_step(tmp_path, monkeypatch):
    rng = np.random.default_rng(3)
    tables = GridSchedule(BOX, {"pe": 2, "SH": 3}).tables
    systems = _controllers(rng, 6)
    compiled = _bank_step(ScheduledBank(ControllerBank(systems, H), tables))
    monkeypatch.setenv("ACSTUDY_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    with pytest.warns(RuntimeWarning) as caught:
        vm = _bank_step(ScheduledBank(ControllerBank(systems, H), tables))
    assert any("virtual machine" in str(w.message) for w in caught)
    points = _points(rng, 50)
    errors = rng.standard_normal((50, 2))
    a = [_step(compiled, p, e) for p, e in zip(points, errors)]
    b = [_step(vm, p, e) for p, e in zip(points, errors)]
    np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)


def test_loading_another_bank_keeps_the_state():
    # a switched controller's subsets share the step's state; the loaded bank steps it
    rng = np.random.default_rng(4)
    tables = GridSchedule(BOX, {"pe": 2, "SH": 2}).tables
    first, second = _controllers(rng, 4), _controllers(rng, 4)
    step = _bank_step(ScheduledBank(ControllerBank(first, H), tables))
    reference = ControllerBank(first, H)
    p, e = [205e3, 6.0], np.array([0.3, -0.1])
    for _ in range(5):
        _step(step, p, e)
        reference.step(np.array(step.weights), e)
    other = ScheduledBank(ControllerBank(second, H), tables)
    step.load(other)
    other.bank.state = reference.state
    np.testing.assert_allclose(_step(step, p, e), other.bank.step(other.weights_at(p), e),
                               rtol=1e-11)
    with pytest.raises(ValueError, match="one size only"):
        step.load(ScheduledBank(ControllerBank(_controllers(rng, 6), H),
                                GridSchedule(BOX, {"pe": 2, "SH": 3}).tables))


def _static_step(integral, **options):
    """A one-point bank with the static controller v = e (A = -I, B = C = 0, D = I) on pe
    alone: what reaches v is the front end's error."""
    bank = ScheduledBank(ControllerBank([(-np.eye(1), np.zeros((1, 2)), np.zeros((2, 1)),
                                          np.eye(2))], H), [([180e3, 220e3], [[1.0], [1.0]])])
    return _bank_step(bank, integral=integral, **options)


def test_reference_low_pass_follows_the_first_order_step_response():
    # reference filter tau = 2 s, 0.5 s per channel, started at the point's outputs (r0); then
    # a reference step r: rf_k = r + (r0 - r) exp(-k h / tau) (k = 1 at the first sample);
    # u = u0 + s_u (rf - y) / s_y
    tau, r0, r = np.array([2.0, 0.5]), np.array([1.0, -2.0]), np.array([3.0, 1.0])
    s_y, s_u, u0, y = np.array([2.0, 0.5]), np.array([10.0, 0.1]), np.array([5.0, 7.0]), \
        np.array([0.5, -1.0])
    step = _static_step(False, reference_pole=np.exp(-H / tau), output_scale=s_y,
                        input_scale=s_u)
    step.reset(u0, r0, [200e3])
    for k in range(1, 60):
        rf = r + (r0 - r) * np.exp(-k * H / tau)
        np.testing.assert_allclose(_step(step, [200e3], r, y), u0 + s_u * (rf - y) / s_y,
                                   rtol=1e-12)


def test_schedule_low_pass_and_box_clip_drive_the_weights():
    # p clipped to the box [190, 210] kPa, then low-passed (tau = 1 s) from the point's p0:
    # pf_k = pc + (p0 - pc) exp(-k h / tau); the two-point grid's weights are linear in pf
    bank = ScheduledBank(ControllerBank(_controllers(np.random.default_rng(6), 2), H),
                         [([180e3, 220e3], np.eye(2).tolist())])
    step = _bank_step(bank, lower=[190e3], upper=[210e3], schedule_pole=[np.exp(-H / 1.0)])
    step.reset([0.0, 0.0], [0.0, 0.0], [195e3])
    for k in range(1, 40):
        _step(step, [230e3], [0.0, 0.0])
        pf = 210e3 + (195e3 - 210e3) * np.exp(-k * H / 1.0)
        f = (pf - 180e3) / 40e3
        np.testing.assert_allclose(step.weights, [1 - f, f], rtol=1e-12)
        assert step.schedule_point[0] == pytest.approx(pf, rel=1e-13)


def test_integrators_ramp_and_hold_while_saturated_against_the_rate():
    # v = e = r - y (unit scales); u_k = u0 + s z_k, z_{k+1} = z_k + h v_k; an input applied
    # below its command while v > 0 (or above it while v < 0) holds its z
    s_u, u0 = np.array([2.0, 1.0]), np.array([1.0, 0.0])
    step = _static_step(True, input_scale=s_u)
    step.reset(u0, [0.0, 0.0], [200e3])
    v = np.array([1.0, -1.0])
    for k in range(5):   # unsaturated: both ramp
        u = _step(step, [200e3], v)
        np.testing.assert_allclose(u, u0 + s_u * H * v * k, rtol=1e-12)
        step.applied[:] = u
    z = H * v * 5
    u = _step(step, [200e3], v)
    np.testing.assert_allclose(u, u0 + s_u * z, rtol=1e-12)
    step.applied[:] = [u[0] - 0.5, u[1] + 0.5]  # 0 below (v > 0): held; 1 above (v < 0): held
    u = _step(step, [200e3], v)
    np.testing.assert_allclose(u, u0 + s_u * z, rtol=1e-12)
    step.applied[:] = [u[0] + 0.5, u[1] - 0.5]  # limited along the rate: both integrate
    u = _step(step, [200e3], v)
    np.testing.assert_allclose(u, u0 + s_u * (z + H * v), rtol=1e-12)


def test_step_refuses_a_bank_of_another_size():
    rng = np.random.default_rng(7)
    bank = ScheduledBank(ControllerBank(_controllers(rng, 4, q=3), H),
                         GridSchedule(BOX, {"pe": 2, "SH": 2}).tables)
    with pytest.raises(ValueError, match="maps 2 errors to 3 outputs"):
        _bank_step(bank)


def test_tables_must_match_the_bank():
    rng = np.random.default_rng(5)
    with pytest.raises(ValueError, match="give 4 weights for a bank of 6 controllers"):
        ScheduledBank(ControllerBank(_controllers(rng, 6), H),
                      GridSchedule(BOX, {"pe": 2, "SH": 2}).tables)
