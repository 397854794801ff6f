"""TP model transformation: ranks, singular values, exactness, convexity, closed-form hulls."""

import warnings

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from acstudy.lpv import GridLPV, TPModel, tp_transform
from acstudy.lpv.hosvd import unfold

CONVEX = ("snnn", "ino", "rno", "cno", "mvs")
RNG = np.random.default_rng(7)
A0, A1, A2, A3 = (RNG.normal(size=(3, 3)) for _ in range(4))
B0, C0 = RNG.normal(size=(3, 2)), RNG.normal(size=(2, 3))


def model_2d(function, a=np.linspace(0.0, 2.0, 21), b=np.linspace(-1.0, 1.0, 11), **kwargs):
    """GridLPV over (a, b) with A(a, b) = function(a, b); B, C constant, D zero."""
    P, Q = np.meshgrid(a, b, indexing="ij")
    A = np.array([[function(x, y) for x, y in zip(row_p, row_q)] for row_p, row_q in zip(P, Q)])
    shape = P.shape
    return GridLPV({"a": a, "b": b}, A, np.broadcast_to(B0, shape + B0.shape),
                   np.broadcast_to(C0, shape + C0.shape), np.zeros(shape + (2, 2)), **kwargs)


def model_1d(function, p, **kwargs):
    A = np.array([function(x) for x in p])
    return GridLPV({"p": p}, A, np.broadcast_to(B0, (len(p),) + B0.shape),
                   np.broadcast_to(C0, (len(p),) + C0.shape), np.zeros((len(p), 2, 2)),
                   **kwargs)


def nonlinear(a, b):
    """Functions of a: {1, sin a, a^2}; of b: {1, b, exp(b)} -> ranks 3 x 3."""
    return A0 + np.sin(a) * A1 + a ** 2 * np.exp(b) * A2 + b * A3


def stacked(model, p):
    return np.block([[model.evaluate(p).A, model.evaluate(p).B],
                     [model.evaluate(p).C, model.evaluate(p).D]])


def test_affine_dependence_has_rank_two():
    grid = model_1d(lambda p: A0 + p * A1, np.linspace(-2.0, 3.0, 17))
    tp = tp_transform(grid, hull="hosvd")
    assert tp.ranks == (2,)
    s = tp.singular_values["p"]
    assert s[1] > 1e-3 * s[0] and s[2] < 1e-12 * s[0]


def test_sine_plus_square_has_rank_three():
    grid = model_1d(lambda p: A0 + np.sin(p) * A1 + p ** 2 * A2, np.linspace(0.0, 3.0, 25))
    assert tp_transform(grid, hull="hosvd").ranks == (3,)


def test_products_of_one_dimensional_functions_give_the_ranks_per_dimension():
    grid = model_2d(nonlinear)
    assert tp_transform(grid, hull="hosvd").ranks == (3, 3)
    # functions of a: {1, a}, of b: {1, cos b, b^3}
    grid = model_2d(lambda a, b: A0 + a * np.cos(b) * A1 + b ** 3 * A2)
    assert tp_transform(grid, hull="hosvd").ranks == (2, 3)


def test_singular_values_of_a_separable_tensor_are_the_product_of_norms():
    a, b = np.linspace(0.5, 2.0, 7), np.linspace(0.0, 1.0, 4)
    f, g = np.exp(a), 1.0 + b ** 2
    M = RNG.normal(size=(2, 2))
    A = np.einsum("i,j,kl->ijkl", f, g, M)
    zeros = np.zeros((7, 4, 2, 1))
    grid = GridLPV({"a": a, "b": b}, A, zeros, np.zeros((7, 4, 1, 2)), np.zeros((7, 4, 1, 1)))
    tp = tp_transform(grid, hull="hosvd")
    expected = np.linalg.norm(f) * np.linalg.norm(g) * np.linalg.norm(M)
    for name in ("a", "b"):
        s = tp.singular_values[name]
        assert s[0] == pytest.approx(expected, rel=1e-12)
        assert np.all(s[1:] < 1e-12 * expected)
    assert tp.ranks == (1, 1)


@pytest.mark.parametrize("hull", ("hosvd",) + CONVEX)
def test_full_rank_reconstructs_the_grid(hull):
    rng = np.random.default_rng(3)
    grid = GridLPV({"a": np.linspace(0, 1, 5), "b": np.linspace(0, 1, 4)},
                   rng.normal(size=(5, 4, 2, 2)), rng.normal(size=(5, 4, 2, 1)),
                   rng.normal(size=(5, 4, 1, 2)), rng.normal(size=(5, 4, 1, 1)))
    tp = tp_transform(grid, ranks=[5, 4], hull=hull)
    error = tp.error(n_random=20)
    assert error.grid_max <= 1e-10 * error.scale
    assert error.random_max <= 1e-10 * error.scale  # linear weights = multilinear grid
    for i, a in enumerate(grid.axes["a"]):
        for j, b in enumerate(grid.axes["b"]):
            A, B, C, D = tp.evaluate([a, b])
            assert np.allclose(A, grid.A[i, j], rtol=1e-10, atol=1e-10 * error.scale)


def test_truncation_error_is_bounded_by_the_discarded_singular_values():
    grid = model_2d(lambda a, b: A0 + np.sin(3 * a) * np.cos(2 * b) * A1 + np.exp(a * b) * A2)
    tp = tp_transform(grid, ranks=[2, 2], hull="hosvd")
    discarded = sum(np.sum(s[r:] ** 2) for s, r in zip(tp.singular_values.values(), tp.ranks))
    residual = tp._reconstruct_grid() - grid.system_tensor
    assert np.linalg.norm(residual) <= np.sqrt(discarded) * (1 + 1e-9)
    assert tp.error(n_random=0).grid_max <= np.sqrt(discarded) * (1 + 1e-9)
    assert tp.error(n_random=0).grid_max > 0


@pytest.fixture(scope="module")
def convex_models():
    grid = model_2d(nonlinear)
    return {hull: tp_transform(grid, hull=hull) for hull in CONVEX}


@settings(max_examples=60, deadline=None)
@given(a=st.floats(0.0, 2.0), b=st.floats(-1.0, 1.0))
def test_convex_hulls_give_non_negative_weights_summing_to_one(convex_models, a, b):
    for hull, tp in convex_models.items():
        w = tp.weights({"a": a, "b": b})
        assert w.shape == (9,)
        assert w.min() >= -1e-12, hull
        assert abs(w.sum() - 1.0) <= 1e-12, hull
        assert np.allclose(stacked(tp, [a, b]), stacked(tp.source, [a, b]), atol=1e-9), hull


def test_hull_properties_on_the_grid(convex_models):
    for hull, tp in convex_models.items():
        for name, W in tp.weight_matrices.items():
            assert W.min() >= 0.0 and np.allclose(W.sum(axis=1), 1.0, atol=1e-13), hull
            if hull in ("ino", "cno", "mvs"):
                assert np.allclose(W.min(axis=0), 0.0, atol=1e-12), (hull, name)
            if hull == "rno":
                assert np.allclose(W.max(axis=0), W.max(), atol=1e-12)


def simplex_volume(W, coordinates):
    """Volume of the simplex whose barycentric coordinates are W, in ``coordinates``."""
    vertices = np.linalg.lstsq(W, coordinates, rcond=None)[0]
    return abs(np.linalg.det(np.column_stack([vertices, np.ones(len(vertices))])))


def test_cno_is_closer_to_normal_and_cno_mvs_tighter_than_ino(convex_models):
    a, b = (convex_models["ino"].axes[name] for name in ("a", "b"))
    coordinates = {"a": np.column_stack([np.sin(a), a ** 2]),
                   "b": np.column_stack([b, np.exp(b)])}
    for name in ("a", "b"):
        ino, cno, mvs = (convex_models[hull].weight_matrices[name]
                         for hull in ("ino", "cno", "mvs"))
        assert cno.max(axis=0).min() >= ino.max(axis=0).min() - 1e-12
        ino_volume = simplex_volume(ino, coordinates[name])
        assert simplex_volume(cno, coordinates[name]) <= ino_volume * (1 + 1e-9)
        assert simplex_volume(mvs, coordinates[name]) <= ino_volume * (1 + 1e-9)


@pytest.mark.parametrize("hull", CONVEX)
def test_ranks_above_the_numerical_rank_keep_the_hull_proper(hull):
    # rank 3 along a, asked for 6: the extra singular vectors carry no data
    grid = model_2d(nonlinear, a=np.linspace(0.0, 2.0, 9))
    tp = tp_transform(grid, ranks=[6, 3], hull=hull)
    assert tp.ranks == (6, 3)
    assert np.linalg.cond(tp.weight_matrices["a"]) < 1e4
    error = tp.error(n_random=10)
    assert error.grid_max < 1e-9 * error.scale


@pytest.mark.parametrize("hull", ["ino", "rno", "cno", "mvs"])
def test_affine_dependence_gives_the_two_endpoint_systems(hull):
    lo, hi = -2.0, 3.0
    p = np.linspace(lo, hi, 11)
    grid = model_1d(lambda x: A0 + x * A1, p)
    tp = tp_transform(grid, hull=hull)
    assert tp.ranks == (2,) and not tp.added_vertex["p"]
    first = int(np.argmax(tp.axis_weights("p", [lo])[0]))  # the vertex at the lower end
    x = np.linspace(lo, hi, 37)
    weights = tp.axis_weights("p", x)
    assert np.allclose(weights[:, first], (hi - x) / (hi - lo), atol=1e-12)
    assert np.allclose(weights[:, 1 - first], (x - lo) / (hi - lo), atol=1e-12)
    assert np.allclose(tp.vertices[first].A, A0 + lo * A1, atol=1e-12)
    assert np.allclose(tp.vertices[1 - first].A, A0 + hi * A1, atol=1e-12)


def test_bilinear_dependence_gives_corner_vertices_in_c_order():
    a, b = np.linspace(0.0, 2.0, 9), np.linspace(-1.0, 1.0, 5)
    grid = model_2d(lambda x, y: A0 + x * A1 + y * A2 + x * y * A3, a, b)
    tp = tp_transform(grid, hull="ino")
    assert tp.ranks == (2, 2) and tp.n_vertices == 4
    for r in range(4):
        i, j = tp.vertex_index(r)
        assert r == i * 2 + j
        # the corner where both 1-D weights of this vertex equal 1
        corner_a = a[np.argmax(tp.weight_matrices["a"][:, i])]
        corner_b = b[np.argmax(tp.weight_matrices["b"][:, j])]
        assert tp.weights([corner_a, corner_b])[r] == pytest.approx(1.0)
        expected = A0 + corner_a * A1 + corner_b * A2 + corner_a * corner_b * A3
        assert np.allclose(tp.vertices[r].A, expected, atol=1e-12)
    p = [0.7, 0.2]
    w_a, w_b = tp.axis_weights("a", [p[0]])[0], tp.axis_weights("b", [p[1]])[0]
    assert np.allclose(tp.weights(p), np.outer(w_a, w_b).ravel())


def test_mvs_of_a_parabola_is_the_minimal_triangle():
    """The minimal triangle around {(x, x^2): |x| <= 1} has area 8 sqrt(3) / 9, vertices
    (0, -1/3) and (+-2/sqrt(3), 1) (sides tangent at x = +-1/sqrt(3), base on the chord)."""
    grid = model_1d(lambda x: A0 + x * A1 + x ** 2 * A2, np.linspace(-1.0, 1.0, 401))
    tp = tp_transform(grid, hull="mvs")
    basis = np.column_stack([A1.ravel(), A2.ravel()])
    vertices = np.array([np.linalg.lstsq(basis, (v.A - A0).ravel(), rcond=None)[0]
                         for v in tp.vertices])
    area = 0.5 * abs(np.linalg.det(np.column_stack([vertices, np.ones(3)])))
    assert area == pytest.approx(8 * np.sqrt(3) / 9, rel=1e-3)
    expected = np.array([[0.0, -1 / 3], [-2 / np.sqrt(3), 1.0], [2 / np.sqrt(3), 1.0]])
    for vertex in expected:
        assert np.min(np.linalg.norm(vertices - vertex, axis=1)) < 5e-3


def test_a_missing_constant_function_adds_a_vertex_and_says_so():
    grid = model_2d(nonlinear)
    with pytest.warns(UserWarning, match="added one"):
        tp = tp_transform(grid, ranks=[2, 2], hull="cno")
    assert tp.ranks == (3, 3) and tp.added_vertex == {"a": True, "b": True}
    w = tp.weights([1.3, 0.4])
    assert w.min() >= 0.0 and w.sum() == pytest.approx(1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        kept = tp_transform(grid, ranks=[2, 2], hull="cno", keep_ranks=True)
        assert tp_transform(grid, ranks=[2, 2], hull="hosvd").ranks == (2, 2)
    assert kept.ranks == (2, 2) and kept.added_vertex == {"a": False, "b": False}
    assert kept.weights([1.3, 0.4]).min() >= 0.0


def test_scaling_changes_what_is_kept_and_vertices_stay_in_physical_units():
    a = np.linspace(0.0, 1.0, 15)
    f1, f2, g = (np.cos(2 * np.pi * a), np.sin(2 * np.pi * a), np.cos(4 * np.pi * a))
    C = np.zeros((15, 2, 2))
    C[:, 0, 0], C[:, 0, 1] = 1e6 * f1, 1e5 * f2  # output "big" (e.g. in Pa)
    C[:, 1, 1] = g                               # output "small" (e.g. in K)
    grid = GridLPV({"a": a}, np.broadcast_to(-1e-3 * np.eye(2), (15, 2, 2)),
                   np.zeros((15, 2, 1)), C, np.zeros((15, 2, 1)), output_names=["big", "small"])

    def errors(tp):
        """Largest errors of C[0, 1] relative to 1e5 and of C[1, 1] relative to 1."""
        return (max(abs(tp.evaluate([x]).C[0, 1] / 1e5 - np.sin(2 * np.pi * x)) for x in a),
                max(abs(tp.evaluate([x]).C[1, 1] - np.cos(4 * np.pi * x)) for x in a))

    # unscaled, rank 2 keeps f1 and f2 (large in Pa) and loses g
    big_error, small_error = errors(tp_transform(grid, ranks=[2], hull="hosvd"))
    assert big_error < 1e-9 and small_error > 0.5
    # with "big" scaled by 1e6, f2 (0.1 of f1) is the weaker direction: g is kept instead
    scaled = tp_transform(grid, ranks=[2], hull="hosvd", scaling={"big": 1e6})
    big_error, small_error = errors(scaled)
    assert big_error > 0.5 and small_error < 1e-6
    full = tp_transform(grid, ranks=[4], hull="cno", scaling={"big": 1e6})
    assert np.allclose(full.evaluate([0.37]).C, grid.evaluate([0.37]).C, rtol=1e-10)
    with pytest.raises(ValueError, match="not signals of the model"):
        tp_transform(grid, scaling={"nope": 1.0})


def test_vertex_systems_are_statespace_of_the_vertices(convex_models):
    tp = convex_models["cno"]
    for vertex, system in zip(tp.vertices, tp.vertex_systems()):
        reference = control.ss(*vertex)
        assert np.array_equal(system.A, reference.A) and np.array_equal(system.D, reference.D)


def test_invalid_requests_are_reported():
    grid = model_2d(nonlinear)
    with pytest.raises(ValueError, match="one entry per scheduling parameter"):
        tp_transform(grid, ranks=[3])
    with pytest.raises(ValueError, match=r"rank along 'b' must be an integer in \[1, 11\]"):
        tp_transform(grid, ranks=[3, 12])
    with pytest.raises(ValueError, match="hull must be one of"):
        tp_transform(grid, hull="convex")
    tp = tp_transform(grid, hull="cno")
    with pytest.raises(ValueError, match=r"'a' = 2\.5 is outside the grid range \[0, 2\]"):
        tp.weights([2.5, 0.0])


def test_unfolding_matches_the_definition():
    T = np.arange(24.0).reshape(2, 3, 4)
    X = unfold(T, 1)
    assert X.shape == (3, 8)
    assert X[2, 4 * 1 + 3] == T[1, 2, 3]


def test_save_and_load_round_trip(tmp_path, convex_models):
    tp = convex_models["mvs"]
    tp.save(tmp_path)
    loaded = TPModel.load(tmp_path)
    assert loaded.hull == "mvs" and loaded.ranks == tp.ranks
    assert loaded.added_vertex == tp.added_vertex
    assert np.array_equal(loaded.core, tp.core)
    for name in tp.names:
        assert np.array_equal(loaded.singular_values[name], tp.singular_values[name])
    p = [0.3, -0.6]
    assert np.array_equal(loaded.weights(p), tp.weights(p))
    assert loaded.error(n_random=5) == tp.error(n_random=5)


def test_disturbance_channels_and_descriptor_matrix_are_transformed_too():
    a = np.linspace(0.0, 1.0, 6)
    E = np.array([np.diag([1.0 + x, 2.0 + x ** 2]) for x in a])
    Bd = np.array([[[x], [1.0]] for x in a])
    grid = GridLPV({"a": a}, np.broadcast_to(-np.eye(2), (6, 2, 2)), np.ones((6, 2, 1)),
                   np.ones((6, 1, 2)), np.zeros((6, 1, 1)), Bd=Bd, E=E,
                   disturbance_names=["d"])
    tp = tp_transform(grid, hull="cno")
    assert tp.ranks == (3,)  # E brings {1, a, a^2}
    x = 0.37
    vertex_sum = sum(w * v.E for w, v in zip(tp.weights([x]), tp.vertices))
    assert np.allclose(vertex_sum, grid.evaluate([x]).E, atol=1e-12)
    assert np.allclose(tp.evaluate([x]).Bd, [[x], [1.0]], atol=1e-12)
    system = tp.vertex_systems(disturbances=True)[0]
    assert system.input_labels == ["u0", "d"]
    vertex = tp.vertices[0]
    assert np.allclose(system.A, np.linalg.solve(vertex.E, vertex.A))


@pytest.mark.parametrize("hull", ["snnn", "ino", "rno", "cno", "mvs"])
def test_constant_model_has_one_vertex_of_weight_one(hull):
    axes = {"a": np.linspace(0.0, 1.0, 4), "b": np.linspace(-1.0, 1.0, 3)}
    A = np.broadcast_to(np.array([[-1.0, 0.3], [0.0, -2.0]]), (4, 3, 2, 2))
    B = np.broadcast_to(np.array([[1.0], [0.5]]), (4, 3, 2, 1))
    C = np.broadcast_to(np.array([[1.0, 0.0]]), (4, 3, 1, 2))
    D = np.zeros((4, 3, 1, 1))
    tp = tp_transform(GridLPV(axes, A, B, C, D), ranks=[1, 1], hull=hull)
    assert tp.n_vertices == 1
    assert tp.weights([0.3, 0.2]) == pytest.approx([1.0])
    assert np.allclose(tp.vertices[0].A, A[0, 0])
