"""Time-domain comparison of TP models with their grid model (acstudy_lpv.time_domain): the
trajectory and inputs, a full-rank TP model (equal to the linear grid), and on the A/C plant
(slow) the error against the grid falling with the number of kept singular values."""

import numpy as np
import pytest

from acstudy import BuildContext
from acstudy.lpv import GridLPV, tp_transform
from acstudy.plugins import UnknownComponent, load_registry
from acstudy_lpv.time_domain import compare, compared_outputs, input_pulses, sweep


def small_grid(method="cubic", seed=0):
    """A random stable 3-state grid model over (a, b) in [0, 1] x [-1, 1], outputs y0..y2 with
    y1 named like the scheduling parameter "b"."""
    rng = np.random.default_rng(seed)
    axes = {"a": np.linspace(0.0, 1.0, 5), "b": np.linspace(-1.0, 1.0, 4)}
    a, b = np.meshgrid(*axes.values(), indexing="ij")
    A = np.diag([-4.0, -1.0, -0.3]) + 0.2 * rng.normal(size=(5, 4, 3, 3))
    A[..., 0, 1] += 0.5 * a * b
    return GridLPV(axes, A, rng.normal(size=(5, 4, 3, 2)), rng.normal(size=(5, 4, 3, 3)),
                   np.zeros((5, 4, 3, 2)), output_names=["y0", "b", "y2"], method=method)


def test_sweep_covers_every_range_and_the_pulses_take_turns():
    time = np.linspace(0.0, 120.0, 601)
    p = sweep({"pe": (180e3, 220e3), "SH": (2.0, 15.0)}, time)
    assert np.allclose(p[[0, -1], 0], [180e3, 220e3]) and np.all(np.diff(p[:, 0]) > 0)
    assert np.allclose(p[[0, 300, 600], 1], [2.0, 15.0, 2.0])
    u = input_pulses(time, np.array([100.0, 2.0]))
    on = u != 0.0
    assert np.allclose(u[on[:, 0], 0], 100.0) and np.allclose(u[on[:, 1], 1], 2.0)
    assert not np.any(on[:, 0] & on[:, 1])  # one input at a time
    assert time[on[:, 0]][[0, -1]] == pytest.approx([12.0, 41.8])
    assert time[on[:, 1]][[0, -1]] == pytest.approx([72.0, 101.8])


def test_full_rank_tp_model_equals_the_linear_grid_in_the_time_domain():
    grid = small_grid()
    tp = tp_transform(grid, ranks=[5, 4], hull="cno", keep_ranks=True)
    assert compared_outputs(tp) == [1]  # the output named like a scheduling parameter
    comparison = compare(tp, duration=30.0, sample_time=0.1)
    assert list(comparison.references) == ["grid, linear", "grid, cubic"]
    linear, cubic = comparison.references.values()
    assert np.abs(comparison.tp - linear).max() < 1e-9 * np.abs(linear).max()
    assert np.abs(comparison.tp - cubic).max() > 1e-4 * np.abs(cubic).max()
    rows = comparison.error_rows()
    assert [row[:2] for row in rows] == [["b", "grid, linear"], ["b", "grid, cubic"]]
    truncated = compare(tp_transform(grid, ranks=[2, 2], hull="cno", keep_ranks=True),
                        duration=30.0, sample_time=0.1)
    assert np.abs(truncated.tp - truncated.references["grid, linear"]).max() > \
        1e3 * np.abs(comparison.tp - linear).max()


def test_without_tracked_outputs_the_first_outputs_are_compared():
    grid = small_grid(method="linear")
    plain = GridLPV(grid.axes, *grid.matrices, method="linear")
    tp = tp_transform(plain, ranks=[3, 2], hull="cno", keep_ranks=True)
    assert compared_outputs(tp) == [0, 1]  # as many as inputs
    assert list(compare(tp, duration=5.0).references) == ["grid, linear"]


@pytest.mark.slow
def test_ac_tp_models_approach_the_grid_with_the_rank():
    """The paper's comparison: TP models keeping 2, 3 and 4 singular values per parameter of the
    A/C grid model (6 x 3 trim points -> 30 x 5, cubic), each simulated along the sweep."""
    registry = load_registry()
    try:
        component = registry.get("plant", "vcc-mbm")
    except UnknownComponent:
        pytest.skip("the A/C plant 'vcc-mbm' is not registered")
    plant = component.factory(component.params())

    def build(plugin, models=None, **params):
        builder = registry.get("model_builder", plugin)
        return builder.factory(builder.params(**params)).build(BuildContext(plant, models or {}))

    grid = build("jacobian-grid", interpolation="cubic")
    errors = {}
    for rank in (2, 3, 4):
        tp = build("tp-polytope", {"grid": grid}, source="grid", ranks=[rank, rank],
                   hull="cno", scaling="trim", keep_ranks=True)
        comparison = compare(tp)
        assert comparison.outputs == ("pe", "SH")
        errors[rank] = {label: np.abs(comparison.tp - reference).max(axis=0)
                        / np.abs(reference).max(axis=0)
                        for label, reference in comparison.references.items()}
    print("\nmax |y_TP - y_grid| / peak |y_grid| for (pe, SH):")
    for rank, by_reference in errors.items():
        print(f"  TP {rank} x {rank}: " + "; ".join(
            f"{label} " + " ".join(f"{v:.2e}" for v in value)
            for label, value in by_reference.items()))
    linear = {rank: errors[rank]["grid, linear"] for rank in errors}
    cubic = {rank: errors[rank]["grid, cubic"] for rank in errors}
    # the truncation error alone falls by an order of magnitude per kept singular value
    assert np.all(linear[2] > 10 * linear[3]) and np.all(linear[3] > 10 * linear[4])
    assert np.all(linear[3] < 0.01)
    # against the cubic grid the linear interpolation of the weights leaves a floor
    assert np.all(cubic[2] > cubic[3]) and np.all(cubic[3] >= 0.95 * cubic[4])
