"""The "jacobian-grid" and "tp-polytope" builders on an analytic nonlinear plant."""

from collections.abc import Mapping

import numpy as np
import pytest
from pydantic import ValidationError

from acstudy import (BuildContext, Linearization, OperatingPoint, PlantError, PlantSignals,
                     Signal)
from acstudy.lpv import GridLPV, TPModel
from acstudy.plugins import load_registry
from acstudy.testing import check_model_builder
from acstudy_lpv.jacobian_grid import JacobianGridParams
from acstudy_lpv.tp_polytope_params import TPPolytopeParams

SIGNALS = PlantSignals(
    states=(Signal("x1", "K"), Signal("x2", "Pa")),
    inputs=(Signal("u1", "W"), Signal("u2", "Pa/s")),
    disturbances=(Signal("d", "W", nominal=0.5),),
    outputs=(Signal("y1", "K"), Signal("y2", "Pa"), Signal("y3", "K Pa")),
)


class AnalyticPlant:
    """dx1/dt = -x1 - 0.2 x1^3 + u1 + 0.1 x2 u2 + d,  dx2/dt = -(1 + x1^2) x2 + u2,
    y = [x1, x2, x1 x2]. Trim for (y1, y2) = (s1, s2) in closed form: x = s,
    u2 = (1 + s1^2) s2, u1 = s1 + 0.2 s1^3 - 0.1 s2 u2 - d. Targets with y2 > unreachable
    raise PlantError."""

    signals = SIGNALS

    def __init__(self, unreachable: float = np.inf):
        self.unreachable = unreachable

    def trim(self, targets: Mapping[str, float],
             disturbances: Mapping[str, float] | None = None) -> OperatingPoint:
        s1, s2 = targets["y1"], targets["y2"]
        if s2 > self.unreachable:
            raise PlantError(f"y2 = {s2} is out of reach")
        d = (disturbances or {}).get("d", 0.5)
        u2 = (1 + s1 ** 2) * s2
        u1 = s1 + 0.2 * s1 ** 3 - 0.1 * s2 * u2 - d
        return OperatingPoint(SIGNALS, np.array([s1, s2]), np.array([u1, u2]), np.array([d]),
                              np.array([s1, s2, s1 * s2]))

    def linearize(self, point: OperatingPoint) -> Linearization:
        return Linearization(point, SIGNALS.states, *jacobians(*point.state, point.inputs[1]))

    def simulator(self, sample_time: float):
        raise NotImplementedError("not needed by model builders")


def jacobians(x1, x2, u2):
    """A, B, Bd, C, D, Dd of the analytic plant."""
    A = np.array([[-1 - 0.6 * x1 ** 2, 0.1 * u2], [-2 * x1 * x2, -(1 + x1 ** 2)]])
    B = np.array([[1.0, 0.1 * x2], [0.0, 1.0]])
    C = np.array([[1.0, 0.0], [0.0, 1.0], [x2, x1]])
    return A, B, np.array([[1.0], [0.0]]), C, np.zeros((3, 2)), np.zeros((3, 1))


def trimmed_jacobians(s1, s2):
    return jacobians(s1, s2, (1 + s1 ** 2) * s2)


GRID = {"scheduling": ["y1", "y2"], "trim": {"y1": [0.0, 2.0, 5], "y2": [1.0, 3.0, 3]},
        "dense": {"y1": 17, "y2": 9}}


def registered():
    """The model builders of the "lpv" plugin: name -> (factory, params model, summary)."""
    return {c.name: (c.factory, c.params, c.summary) for c in load_registry().all()
            if c.kind == "model_builder" and c.plugin == "lpv"}


def build_grid(plant=None, **changes):
    factory, params, _ = registered()["jacobian-grid"]
    return factory(params(**(GRID | changes))).build(BuildContext(plant or AnalyticPlant(), {}))


def test_the_builders_are_registered_with_params_and_summaries():
    builders = registered()
    assert set(builders) == {"jacobian-grid", "tp-polytope", "reduced-grid", "descriptor-grid"}
    assert builders["jacobian-grid"][1] is JacobianGridParams
    assert builders["tp-polytope"][1] is TPPolytopeParams
    assert all(summary for _, _, summary in builders.values())


def test_params_defaults_and_validation():
    params = JacobianGridParams()
    assert params.scheduling == ["pe", "SH"]
    assert params.trim == {"pe": (180e3, 220e3, 6), "SH": (2.0, 15.0, 3)}
    assert params.dense == {"pe": 30, "SH": 5} and params.interpolation == "linear"
    with pytest.raises(ValidationError, match="extra"):
        JacobianGridParams(grid=3)
    with pytest.raises(ValidationError, match="exactly the scheduling signals"):
        JacobianGridParams(scheduling=["pe"])
    other = JacobianGridParams(scheduling=["y1", "SH"], trim={"y1": [0, 1, 3], "SH": [2, 15, 3]})
    assert other.dense == {"SH": 5}
    with pytest.raises(ValidationError, match="not scheduling signals"):
        JacobianGridParams(scheduling=["y1"], trim={"y1": [0, 1, 3]}, dense={"pe": 4})
    with pytest.raises(ValidationError, match="coarser than the trim grid"):
        JacobianGridParams(trim={"pe": [180e3, 220e3, 6], "SH": [2.0, 15.0, 8]})
    with pytest.raises(ValidationError, match="lower < upper"):
        JacobianGridParams(trim={"pe": [2.0, 1.0, 3], "SH": [2.0, 15.0, 3]})
    tp = TPPolytopeParams(source="grid")
    assert tp.ranks == [3, 3] and tp.hull == "cno"
    with pytest.raises(ValidationError):
        TPPolytopeParams(source="grid", hull="convex")


def test_grid_matches_the_analytic_jacobians():
    model = build_grid()
    assert model.names == ("y1", "y2") and model.grid_shape == (17, 9)
    assert model.state_names == ("x1", "x2") and model.disturbance_names == ("d",)
    # at the trim points the coarse model holds the exact Jacobians
    trim = model.trim.model
    for index in np.ndindex(trim.grid_shape):
        s1, s2 = (axis[i] for axis, i in zip(trim.axes.values(), index))
        A, B, Bd, C, D, Dd = trimmed_jacobians(s1, s2)
        assert np.allclose(trim.A[index], A, atol=1e-14)
        assert np.allclose(trim.Bd[index], Bd) and np.allclose(trim.C[index], C)
    # off the grid: exact where the entries are bilinear in (s1, s2); elsewhere within the
    # bilinear-interpolation bound h^2/8 max|d2f/ds1^2| (coarse + dense grid)
    h_coarse, h_dense = 0.5, 0.125
    bound = (h_coarse ** 2 + h_dense ** 2) / 8
    rng = np.random.default_rng(0)
    for s1, s2 in rng.uniform([0.0, 1.0], [2.0, 3.0], size=(40, 2)):
        A, B, C, D = model.evaluate({"y1": s1, "y2": s2})
        A_ref, B_ref, _, C_ref, _, _ = trimmed_jacobians(s1, s2)
        error = np.abs(A - A_ref)
        assert error[1, 0] < 1e-12 and np.allclose(B, B_ref) and np.allclose(C, C_ref)
        assert error[0, 0] <= 1.2 * bound           # d2/ds1^2 (-1 - 0.6 s1^2) = -1.2
        assert error[0, 1] <= 0.2 * 3.0 * bound     # d2/ds1^2 0.1 (1 + s1^2) s2 = 0.2 s2
        assert error[1, 1] <= 2.0 * bound           # d2/ds1^2 -(1 + s1^2) = -2
        assert error.max() > 0                      # the interpolation is not trivially exact


def test_cubic_interpolation_is_exact_for_the_polynomial_jacobians():
    model = build_grid(interpolation="cubic")
    for s1, s2 in [(0.3, 1.7), (1.9, 2.2), (1.1, 2.9)]:
        A_ref = trimmed_jacobians(s1, s2)[0]
        assert np.allclose(model.evaluate([s1, s2]).A, A_ref, atol=1e-10)


def test_disturbances_are_passed_to_the_trim():
    model = build_grid(disturbances={"d": 2.0})
    assert np.all(model.trim.value("d") == 2.0)
    s1, s2 = model.trim.value("y1"), model.trim.value("y2")
    u2 = (1 + s1 ** 2) * s2
    assert np.allclose(model.trim.value("u1"), s1 + 0.2 * s1 ** 3 - 0.1 * s2 * u2 - 2.0)
    with pytest.raises(ValueError, match="unknown disturbances"):
        build_grid(disturbances={"wind": 1.0})


def test_failed_trims_are_listed_with_their_targets():
    with pytest.raises(PlantError) as failure:
        build_grid(AnalyticPlant(unreachable=2.5))
    message = str(failure.value)
    assert "5 of 15 trim points failed" in message
    for s1 in (0, 0.5, 1, 1.5, 2):
        assert f"[y1 = {s1:g}, y2 = 3]: y2 = 3.0 is out of reach" in message


def test_a_trim_that_misses_its_target_is_a_failure():
    class Sloppy(AnalyticPlant):
        def trim(self, targets, disturbances=None):
            return super().trim({"y1": targets["y1"] * 1.01, "y2": targets["y2"]},
                                disturbances)
    with pytest.raises(PlantError, match=r"\[y1 = 2, y2 = 1\]: trim returned y1 = 2\.02"):
        build_grid(Sloppy())


def test_scheduling_must_fit_the_plant():
    with pytest.raises(ValueError, match="1 scheduling signals.*2 plant inputs"):
        build_grid(scheduling=["y1"], trim={"y1": [0.0, 1.0, 3]}, dense={})
    with pytest.raises(ValueError, match="'u1' is not a plant output"):
        build_grid(scheduling=["u1", "y2"], trim={"u1": [0.0, 1.0, 3], "y2": [1.0, 3.0, 3]},
                   dense={})


def test_grid_model_save_and_load(tmp_path):
    factory, params, _ = registered()["jacobian-grid"]
    builder = factory(params(**GRID))

    def equal(a, b):
        return (np.array_equal(a.system_tensor, b.system_tensor) and a.names == b.names
                and a.signal_names() == b.signal_names()
                and np.array_equal(a.trim.model.system_tensor, b.trim.model.system_tensor)
                and all(np.array_equal(a.trim.values[k], b.trim.values[k]) for k in a.trim.values)
                and a.trim.units == b.trim.units)
    model = check_model_builder(builder, AnalyticPlant(), equal=equal)
    markdown = model.report(tmp_path)
    figures = [p.name for p in tmp_path.glob("*.png")]
    assert len(figures) == 1 and f"]({figures[0]})" in markdown
    assert markdown.count("\n| ") >= 2 + 15  # header, rule and one row per trim point


@pytest.fixture(scope="module")
def grid_model():
    return build_grid()


@pytest.mark.parametrize("hull", ["cno", "mvs"])
def test_tp_polytope_of_the_grid_model(grid_model, hull, tmp_path):
    factory, params, _ = registered()["tp-polytope"]
    builder = factory(params(source="grid", ranks=[3, 2], hull=hull, keep_ranks=True))
    context_models = {"grid": grid_model}

    def equal(a, b):
        return (np.array_equal(a.core, b.core) and a.ranks == b.ranks
                and all(np.array_equal(a.weight_matrices[n], b.weight_matrices[n])
                        for n in a.names))
    tp = check_model_builder(builder, AnalyticPlant(), context_models, equal=equal)
    assert isinstance(tp, TPModel) and tp.ranks == (3, 2) and tp.n_vertices == 6
    # the interpolated A(s) is piecewise quadratic in y1 and affine in y2: 3 x 2 is close
    error = tp.error(n_random=50)
    assert error.random_max < 0.02 * error.scale
    w = tp.weights({"y1": 0.7, "y2": 1.3})
    assert w.min() >= 0 and w.sum() == pytest.approx(1.0)
    markdown = tp.report(tmp_path)
    for name in sorted(p.name for p in tmp_path.glob("*.png")):
        assert f"]({name})" in markdown
    assert "random points, max" in markdown


def test_tp_polytope_scaling_from_the_trim_points(grid_model):
    factory, params, _ = registered()["tp-polytope"]
    tp = factory(params(source="grid", ranks=[5, 3], scaling="trim")).build(
        BuildContext(AnalyticPlant(), {"grid": grid_model}))
    variation = grid_model.trim.typical_variation()
    assert variation["y2"] == pytest.approx(2.0) and variation["d"] == pytest.approx(0.5)
    assert tp.col_scale[0] == pytest.approx(2.0)  # state x1 ranges over [0, 2]
    assert np.allclose(tp.evaluate([0.7, 1.3]).A, grid_model.evaluate([0.7, 1.3]).A)
    plain = GridLPV(grid_model.axes, *grid_model.matrices)
    with pytest.raises(TypeError, match="needs a source built from trim points"):
        factory(params(source="grid", scaling="trim")).build(
            BuildContext(AnalyticPlant(), {"grid": plain}))
    with pytest.raises(TypeError, match="not a grid LPV model"):
        factory(params(source="grid")).build(BuildContext(AnalyticPlant(), {"grid": object()}))
