"""The compiled scheduled bank step (acstudy_control.bank_step): its weights are
product_weights' to the bit, its output at a frozen point is python-control's discrete response
of the blended Tustin controllers, and over a trace that crosses the grid cells it equals the
bank's numpy step to round-off (in the compiled library and in CasADi's virtual machine)."""

import control
import numpy as np
import pytest
from acstudy_control.bank import ControllerBank
from acstudy_control.bank_step import ScheduledBank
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


@pytest.mark.parametrize("kind", ["grid", "tp"])
def test_compiled_weights_are_product_weights_bit_for_bit(kind):
    rng = np.random.default_rng(0)
    tables = GridSchedule(BOX, COUNTS).tables if kind == "grid" else _tp_tables(rng)
    size = int(np.prod([len(W[0]) for _, W in tables]))
    scheduled = ScheduledBank(ControllerBank(_controllers(rng, size), H), tables)
    for p in _points(rng, 300):
        clipped = [min(max(v, axis[0]), axis[-1]) for v, (axis, _) in zip(p, tables)]
        scheduled.step(p.tolist(), [0.0, 0.0])
        assert np.array_equal(scheduled.weights, product_weights(tables, clipped))
        assert np.array_equal(scheduled.weights_at(p), scheduled.weights)


def test_frozen_point_is_python_controls_discrete_response_of_the_blend():
    # at a fixed p the bank is the LTI system sum_i w_i c2d(K_i, tustin), w the closed-form
    # multilinear weights of p in its cell
    rng = np.random.default_rng(1)
    schedule = GridSchedule(BOX, {"pe": 2, "SH": 2})
    systems = _controllers(rng, 4)
    scheduled = ScheduledBank(ControllerBank(systems, H), schedule.tables)
    p = [190e3, 10.0]
    fp, fs = (190e3 - 180e3) / 40e3, (10.0 - 4.0) / 8.0
    w = [(1 - fp) * (1 - fs), (1 - fp) * fs, fp * (1 - fs), fp * fs]  # C order, SH fastest
    discrete = [control.c2d(control.ss(*K), H, method="tustin") for K in systems]
    blend = control.ss(*[sum(wi * np.asarray(getattr(s, part)) for wi, s in zip(w, discrete))
                         for part in "ABCD"], H)
    e = rng.standard_normal((40, 2))
    ours = np.array([scheduled.step(p, ek).copy() for ek in e])
    reference = control.forced_response(blend, T=np.arange(40) * H, U=e.T).outputs.T
    np.testing.assert_allclose(ours, reference, rtol=1e-10, atol=1e-10)


def _replay(scheduled: ScheduledBank, reference: ControllerBank, points, errors):
    ours, theirs = [], []
    for p, e in zip(points, errors):
        ours.append(scheduled.step(p.tolist(), e.tolist()).copy())
        theirs.append(reference.step(scheduled.weights_at(p), e))
    return np.array(ours), np.array(theirs)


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
    ours, theirs = _replay(scheduled, reference, points, errors)
    cells = {tuple(min(max(int(np.searchsorted(axis, v, side="right")) - 1, 0), len(axis) - 2)
                   for v, (axis, _) in zip(p, tables)) for p in points}
    assert len(cells) >= 6
    scale = np.max(np.abs(theirs), axis=0)
    assert np.max(np.abs(ours - theirs) / scale) < 1e-12
    np.testing.assert_allclose(scheduled.bank.state, reference.state, rtol=1e-11, atol=1e-12)


def test_virtual_machine_fallback_gives_the_same_step(tmp_path, monkeypatch):
    rng = np.random.default_rng(3)
    tables = GridSchedule(BOX, {"pe": 2, "SH": 3}).tables
    systems = _controllers(rng, 6)
    compiled = ScheduledBank(ControllerBank(systems, H), tables)
    monkeypatch.setenv("ACSTUDY_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    with pytest.warns(RuntimeWarning) as caught:
        vm = ScheduledBank(ControllerBank(systems, H), tables)
    assert any("virtual machine" in str(w.message) for w in caught)
    points = _points(rng, 50)
    errors = rng.standard_normal((50, 2))
    a = [compiled.step(p.tolist(), e.tolist()).copy() for p, e in zip(points, errors)]
    b = [vm.step(p.tolist(), e.tolist()).copy() for p, e in zip(points, errors)]
    np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)


def test_bank_state_is_the_compiled_state():
    # reset, continuous_state and set_continuous_state of the bank act on the compiled step
    rng = np.random.default_rng(4)
    tables = GridSchedule(BOX, {"pe": 2, "SH": 2}).tables
    systems = _controllers(rng, 4)
    scheduled, reference = ScheduledBank(ControllerBank(systems, H), tables), \
        ControllerBank(systems, H)
    p, e = [205e3, 6.0], np.array([0.3, -0.1])
    for _ in range(5):
        scheduled.step(p, e)
        reference.step(scheduled.weights_at(p), e)
    w = scheduled.weights_at(p)
    xc = reference.continuous_state(w, e)
    np.testing.assert_allclose(scheduled.bank.continuous_state(w, e), xc, rtol=1e-12)
    scheduled.bank.reset()
    scheduled.bank.set_continuous_state(w, e, xc)
    np.testing.assert_allclose(scheduled.step(p, e), reference.step(w, e), rtol=1e-11)
    scheduled.bank.reset()
    assert not np.any(scheduled.bank.state)
    np.testing.assert_allclose(scheduled.step(p, e), (reference.blend(w)[3] @ e), rtol=1e-12)


def test_tables_must_match_the_bank():
    rng = np.random.default_rng(5)
    with pytest.raises(ValueError, match="give 4 weights for a bank of 6 controllers"):
        ScheduledBank(ControllerBank(_controllers(rng, 6), H),
                      GridSchedule(BOX, {"pe": 2, "SH": 2}).tables)
