"""GridLPV: interpolation against closed forms, box errors, frozen systems, storage."""

import json

import control
import numpy as np
import pytest

from acstudy.lpv import GridLPV
from spectra import assert_same_set


def sample(function, axes, m=1, q=1, **kwargs):
    """GridLPV whose A(p) = function(*p) (n x n); B, C constant, D zero."""
    mesh = np.meshgrid(*axes.values(), indexing="ij")
    A = np.vectorize(function, signature="(),()->(n,n)")(*mesh)
    shape = A.shape[:-2]
    n = A.shape[-1]
    B = np.broadcast_to(np.arange(1.0, n * m + 1).reshape(n, m), shape + (n, m))
    C = np.broadcast_to(np.ones((q, n)), shape + (q, n))
    return GridLPV(axes, A, B, C, np.zeros(shape + (q, m)), **kwargs)


def smooth(a, b):
    return np.array([[np.sin(2 * a) * np.cos(b), a * b], [np.exp(-a), -1.0 - b ** 2]])


def bilinear(a, b):
    return np.array([[1 + 2 * a - 3 * b + 0.5 * a * b, a], [b, -a * b]])


BOX = {"a": (0.0, 1.5), "b": (-1.0, 2.0)}


def axes_with(points):
    return {name: np.linspace(lo, hi, points) for name, (lo, hi) in BOX.items()}


def random_points(count, seed=1):
    rng = np.random.default_rng(seed)
    return rng.uniform([lo for lo, _ in BOX.values()], [hi for _, hi in BOX.values()],
                       size=(count, 2))


def test_linear_interpolation_is_exact_for_bilinear_functions():
    model = sample(bilinear, axes_with(4))
    for a, b in random_points(50):
        assert np.allclose(model.evaluate({"a": a, "b": b}).A, bilinear(a, b), atol=1e-13)


def test_cubic_interpolation_is_exact_for_cubic_polynomials():
    def cubic(a, b):
        return np.array([[a ** 3 - 2 * a * b ** 2 + b ** 3, 1.0], [a ** 2 * b, b - a]])
    model = sample(cubic, axes_with(6), method="cubic")
    for a, b in random_points(50):
        assert np.allclose(model.evaluate([a, b]).A, cubic(a, b), atol=1e-11)


@pytest.mark.parametrize("method, order", [("linear", 2), ("cubic", 4)])
def test_interpolation_error_shrinks_with_the_grid_spacing(method, order):
    points = random_points(300)
    errors = []
    for size in (9, 17, 33, 65):  # spacing halves each time
        model = sample(smooth, axes_with(size), method=method)
        errors.append(max(np.abs(model.evaluate(p).A - smooth(*p)).max() for p in points))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all(ratios > 0.8 * 2 ** order), ratios
    if method == "linear":
        assert np.all(ratios < 1.2 * 2 ** order), ratios


def test_grid_points_are_reproduced_exactly():
    axes = axes_with(5)
    model = sample(smooth, axes, method="cubic")
    for i, a in enumerate(axes["a"]):
        for j, b in enumerate(axes["b"]):
            for method in ("linear", "cubic"):
                assert np.allclose(model.evaluate([a, b], method).A, model.A[i, j],
                                   atol=1e-13)


def test_outside_the_box_is_a_clear_error():
    model = sample(smooth, axes_with(3))
    with pytest.raises(ValueError, match=r"'b' = 2\.5 is outside the grid range \[-1, 2\]"):
        model.evaluate({"a": 0.5, "b": 2.5})
    with pytest.raises(ValueError, match=r"'a' = -0\.1 is outside the grid range \[0, 1\.5\]"):
        model.evaluate([-0.1, 0.0])
    with pytest.raises(ValueError, match="missing"):
        model.evaluate({"a": 0.5})
    with pytest.raises(ValueError, match="2 values"):
        model.evaluate([0.5])
    model.evaluate([1.5, 2.0])  # the box is closed


def test_frozen_system_is_the_statespace_of_the_evaluated_matrices():
    model = sample(smooth, axes_with(4), m=2, q=3, state_names=["x", "z"],
                   input_names=["u1", "u2"], output_names=["y1", "y2", "y3"])
    p = {"a": 0.7, "b": 0.3}
    A, B, C, D = model.evaluate(p)
    reference = control.ss(A, B, C, D)
    frozen = model.frozen(p)
    for name in "ABCD":
        assert np.array_equal(getattr(frozen, name), getattr(reference, name))
    assert frozen.input_labels == ["u1", "u2"]
    assert frozen.output_labels == ["y1", "y2", "y3"]
    assert frozen.state_labels == ["x", "z"]
    assert_same_set(frozen.poles(), np.linalg.eigvals(A), rtol=1e-12, atol=1e-12)


def test_disturbance_channels_and_descriptor_form():
    axes = axes_with(3)
    shape = (3, 3)
    mesh = np.meshgrid(*axes.values(), indexing="ij")
    A = np.broadcast_to(-np.eye(2), shape + (2, 2)).copy()
    E = np.zeros(shape + (2, 2))
    E[..., 0, 0] = 1.0 + mesh[0]
    E[..., 1, 1] = 2.0 + mesh[1]
    B = np.ones(shape + (2, 1))
    Bd = np.ones(shape + (2, 1)) * mesh[0][..., None, None]
    C = np.ones(shape + (1, 2))
    model = GridLPV(axes, A, B, C, np.zeros(shape + (1, 1)), Bd=Bd, E=E,
                    disturbance_names=["d"])
    assert model.Dd.shape == shape + (1, 1) and not model.Dd.any()
    a, b = 0.75, 0.5
    frozen = model.frozen([a, b], disturbances=True)
    E_p = np.diag([1.0 + a, 2.0 + b])
    assert np.allclose(frozen.A, np.linalg.solve(E_p, -np.eye(2)))
    assert np.allclose(frozen.B, np.linalg.solve(E_p, [[1.0, a], [1.0, a]]))
    assert frozen.input_labels == ["u0", "d"]


def test_index_one_descriptor_eliminates_the_algebraic_states():
    """x1' = -x1 + p x2, 0 = x2 - 2 x1 + u, y = x2  =>  x1' = (2p - 1) x1 - p u,
    y = 2 x1 - u; equations mixed by a rotation so E has no zero rows."""
    p = np.array([0.5, 1.0, 1.5])
    c, s = np.cos(0.3), np.sin(0.3)
    mix = np.array([[c, -s], [s, c]])
    E = np.broadcast_to(mix @ np.array([[1.0, 0.0], [0.0, 0.0]]), (3, 2, 2))
    A = np.array([mix @ np.array([[-1.0, x], [-2.0, 1.0]]) for x in p])
    B = np.broadcast_to(mix @ np.array([[0.0], [1.0]]), (3, 2, 1))
    model = GridLPV({"p": p}, A, B, np.broadcast_to([[0.0, 1.0]], (3, 1, 2)),
                    np.zeros((3, 1, 1)), E=E, state_names=["x1", "x2"])
    frozen = model.frozen([1.25])
    assert frozen.state_labels == ["x1"]
    assert np.allclose(frozen.A, [[1.5]]) and np.allclose(frozen.B, [[-1.25]])
    assert np.allclose(frozen.C, [[2.0]]) and np.allclose(frozen.D, [[-1.0]])
    singular = GridLPV({"p": p}, A, B, np.broadcast_to([[0.0, 1.0]], (3, 1, 2)),
                       np.zeros((3, 1, 1)), E=np.broadcast_to([[1.0, 1.0], [1.0, 1.0]], (3, 2, 2)))
    with pytest.raises(ValueError, match="not spanned by algebraic variables"):
        singular.frozen([1.0])


def test_resample_onto_a_denser_grid_interpolates():
    coarse = sample(bilinear, axes_with(3))
    dense = coarse.resample({"a": 11})
    assert dense.grid_shape == (11, 3)
    assert np.allclose(dense.axes["a"], np.linspace(0.0, 1.5, 11))
    for i, a in enumerate(dense.axes["a"]):
        for j, b in enumerate(dense.axes["b"]):
            assert np.allclose(dense.A[i, j], bilinear(a, b), atol=1e-13)
    with pytest.raises(ValueError, match="outside the grid range"):
        coarse.resample({"b": [-2.0, 0.0, 2.0]})
    with pytest.raises(ValueError, match="unknown scheduling names"):
        coarse.resample({"c": 4})


def test_invalid_construction_is_reported():
    axes = axes_with(3)
    with pytest.raises(ValueError, match="strictly increasing"):
        GridLPV({"a": [0.0, 0.0, 1.0]}, np.zeros((3, 1, 1)), np.zeros((3, 1, 1)),
                np.zeros((3, 1, 1)), np.zeros((3, 1, 1)))
    with pytest.raises(ValueError, match="B must have shape"):
        GridLPV(axes, np.zeros((3, 3, 2, 2)), np.zeros((3, 3, 3, 1)), np.zeros((3, 3, 1, 2)),
                np.zeros((3, 3, 1, 1)))
    with pytest.raises(ValueError, match="input_names"):
        sample(smooth, axes, input_names=["u", "v"])


def test_save_and_load_round_trip(tmp_path):
    model = sample(smooth, axes_with(4), m=2, q=2, method="cubic", state_names=["x", "z"],
                   input_names=["u", "v"], output_names=["y", "w"])
    model.save(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["grid_lpv.json", "grid_lpv.npz"]
    json.loads((tmp_path / "grid_lpv.json").read_text())
    with np.load(tmp_path / "grid_lpv.npz", allow_pickle=False) as data:
        assert all(data[key].dtype != object for key in data.files)
    loaded = GridLPV.load(tmp_path)
    assert loaded.names == model.names and loaded.method == "cubic"
    assert loaded.signal_names() == model.signal_names()
    assert np.array_equal(loaded.system_tensor, model.system_tensor)
    p = [0.4, 1.1]
    assert np.array_equal(loaded.evaluate(p).A, model.evaluate(p).A)
