"""Pointwise balanced reduction into output coordinates (acstudy.lpv.reduce_grid) and the
"reduced-grid" builder, against python-control and closed forms."""

import control
import numpy as np
import pytest

from acstudy import BuildContext
from acstudy.lpv import GridLPV, ReductionError, reduce_grid, reduce_system, tp_transform
from acstudy.plugins import load_registry
from acstudy_lpv.reduction_error import reduction_errors


def random_stable(rng, n, m, q):
    """A random stable, minimal (A, B, C, D = 0)."""
    system = control.rss(n, q, m, strictly_proper=True)
    while np.max(np.linalg.eigvals(system.A).real) > -1e-2:
        system = control.rss(n, q, m, strictly_proper=True)
    return (np.asarray(system.A), np.asarray(system.B), np.asarray(system.C),
            np.zeros((q, m)))


def transfer_at(A, B, C, D, s):
    return C @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B) + D


def one_point_grid(A, B, C, D, names=("y0", "y1")):
    """A 2 x 2 grid holding the same system at every point (with output names)."""
    shape = (2, 2)

    def tile(M):
        return np.broadcast_to(M, shape + M.shape).copy()
    return GridLPV({"a": [0.0, 1.0], "b": [0.0, 1.0]}, tile(A), tile(B), tile(C), tile(D),
                   output_names=names)


@pytest.mark.parametrize("method", ["residualization", "truncation"])
def test_reduction_is_exact_for_a_system_already_of_that_order(method):
    np.random.seed(1)
    A, B, C, D = random_stable(None, 2, 2, 2)
    reduced = reduce_system(A, B, C, D, 2, method)
    for s in (0.0, 0.3j, 2.0 + 1j, 50j):
        assert np.allclose(transfer_at(reduced.A, reduced.B, reduced.C, reduced.D, s),
                           transfer_at(A, B, C, D, s), rtol=1e-8, atol=1e-10)
    assert np.allclose(reduced.C, np.eye(2))


def test_residualization_keeps_the_dc_gain_and_truncation_matches_python_control():
    np.random.seed(2)
    A, B, C, D = random_stable(None, 7, 2, 2)
    full = control.ss(A, B, C, D)
    residualized = reduce_system(A, B, C, D, 2, "residualization")
    reduced = control.ss(residualized.A, residualized.B, residualized.C, residualized.D)
    assert np.allclose(control.dcgain(reduced), control.dcgain(full), rtol=1e-9, atol=1e-12)
    # balanced truncation: the same transfer function as python-control's balred (slycot)
    truncated = reduce_system(A, B, C, D, 2, "truncation")
    reference = control.balred(full, 2, method="truncate")
    for s in (0.0, 0.5j, 3j):
        assert np.allclose(transfer_at(truncated.A, truncated.B, truncated.C, truncated.D, s),
                           transfer_at(*(np.asarray(M) for M in (reference.A, reference.B,
                                                                reference.C, reference.D)), s),
                           rtol=1e-6, atol=1e-9)
    # Hankel singular values against python-control
    assert np.allclose(residualized.hankel, control.hsvd(full), rtol=1e-6)


def test_truncation_error_is_within_the_twice_the_tail_bound():
    """||G - G_r||_inf <= 2 sum of the discarded Hankel singular values (Glover 1984)."""
    np.random.seed(3)
    A, B, C, D = random_stable(None, 6, 2, 2)
    for method in ("truncation", "residualization"):
        red = reduce_system(A, B, C, D, 2, method)
        error = control.norm(control.ss(A, B, C, D) - control.ss(red.A, red.B, red.C, red.D),
                             "inf")
        assert error <= 2 * red.hankel[2:].sum() * (1 + 1e-6)


def test_output_coordinates_are_the_same_for_every_realization():
    """A grid of one transfer function in differently scaled (and rotated) state coordinates
    reduces to equal matrices everywhere, so its TP vertices are equal too."""
    np.random.seed(4)
    A, B, C, D = random_stable(None, 5, 2, 2)
    rng = np.random.default_rng(0)
    shape = (3, 2)
    blocks = {k: np.empty(shape + M.shape) for k, M in zip("ABCD", (A, B, C, D))}
    for index in np.ndindex(shape):
        T = np.diag(10.0 ** rng.uniform(-1, 1, 5)) @ np.linalg.qr(rng.normal(size=(5, 5)))[0]
        Ti = np.linalg.inv(T)
        for key, M in zip("ABCD", (Ti @ A @ T, Ti @ B, C @ T, D)):
            blocks[key][index] = M
    grid = GridLPV({"a": [0.0, 0.5, 1.0], "b": [0.0, 1.0]}, blocks["A"], blocks["B"],
                   blocks["C"], blocks["D"], output_names=("pe", "SH"))
    reduced, _ = reduce_grid(grid, 2, outputs=["pe", "SH"])
    system = reduced.system_tensor
    assert np.allclose(system, system[0, 0], rtol=1e-6, atol=1e-8)
    tp = tp_transform(reduced, [1, 1], 1e-10, "cno")
    vertices = [np.block([[v.A, v.B], [v.C, v.D]]) for v in tp.vertices]
    assert np.allclose(vertices, vertices[0], rtol=1e-6, atol=1e-8)


def test_reduction_error_report_on_a_known_system():
    """The reported errors of a truncation equal the errors of python-control's balred
    (slycot) truncation computed here independently: H-inf by python-control's norm, steps by
    scipy's lsim, DC gains by python-control; an already-minimal order gives zero errors."""
    import scipy.signal
    np.random.seed(6)
    A, B, C, D = random_stable(None, 5, 2, 2)
    full = one_point_grid(A, B, C, D)
    reduced, _ = reduce_grid(full, 2, outputs=["y0", "y1"], method="truncation")
    errors = reduction_errors(full, reduced, {})
    G = control.ss(A, B, C, D)
    Gr = control.balred(G, 2, method="truncate")
    assert np.allclose(errors.hinf, control.norm(G - Gr, "inf") / control.norm(G, "inf"),
                       rtol=1e-5)
    dc = control.dcgain(G)
    assert np.allclose(errors.dc, np.max(np.abs(dc - control.dcgain(Gr))) / np.max(np.abs(dc)),
                       rtol=1e-6)
    time = np.linspace(0, 5 / np.min(np.abs(np.linalg.eigvals(A).real)), 4000)
    worst = top = 0.0
    for j in range(2):
        u = np.zeros((time.size, 2))
        u[:, j] = 1.0
        y = scipy.signal.lsim((A, B, C, D), u, time)[1]
        yr = scipy.signal.lsim(tuple(np.asarray(M) for M in (Gr.A, Gr.B, Gr.C, Gr.D)), u,
                               time)[1]
        worst, top = max(worst, np.max(np.abs(y - yr))), max(top, np.max(np.abs(y)))
    assert np.allclose(errors.step, worst / top, rtol=2e-2)
    minimal = one_point_grid(*random_stable(None, 2, 2, 2))
    exact, _ = reduce_grid(minimal, 2, outputs=["y0", "y1"])
    zero = reduction_errors(minimal, exact, {})
    assert np.all(zero.hinf < 1e-7) and np.all(zero.step < 1e-7) and np.all(zero.dc < 1e-9)


def test_refusals():
    A = np.diag([-1.0, 0.5])
    B, C, D = np.eye(2), np.eye(2), np.zeros((2, 2))
    with pytest.raises(ReductionError, match="stable"):
        reduce_system(A, B, C, D, 2)
    with pytest.raises(ValueError, match="number of kept outputs"):
        reduce_system(np.diag([-1.0, -2.0, -3.0]), np.ones((3, 1)), np.ones((2, 3)),
                      np.zeros((2, 1)), 1)
    grid = one_point_grid(np.diag([-1.0, -2.0]), B, C, D)
    with pytest.raises(ValueError, match="not outputs"):
        reduce_grid(grid, 1, outputs=["pe"])


def test_reduced_grid_builder_registered_and_round_trips(tmp_path):
    registry = load_registry()
    component = registry.get("model_builder", "reduced-grid")
    np.random.seed(5)
    source = one_point_grid(*random_stable(None, 4, 2, 2), names=("pe", "SH"))
    builder = component.factory(component.params(source="grid", outputs=["pe", "SH"], scaling="none"))
    model = builder.build(BuildContext(plant=None, models={"grid": source}))
    assert model.dims.n_states == 2 and model.state_names == ("x_pe", "x_SH")
    model.save(tmp_path)
    loaded = builder.load(tmp_path)
    assert np.array_equal(loaded.system_tensor, model.system_tensor)
    assert np.array_equal(loaded.errors.hinf, model.errors.hinf)
    assert "relative H-inf error" in loaded.report(tmp_path)
    with pytest.raises(TypeError, match="built from trim"):
        component.factory(component.params(source="grid", outputs=["pe", "SH"])).build(
            BuildContext(plant=None, models={"grid": source}))
