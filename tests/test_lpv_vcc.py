"""The jacobian-grid / tp-polytope builders on the A/C plant "vcc-mbm" (slow; skipped until the
plant is registered). Prints the grid model's error against direct linearizations."""

import numpy as np
import pytest

from acstudy import BuildContext
from acstudy.plugins import UnknownComponent, load_registry

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def registry():
    return load_registry()


@pytest.fixture(scope="module")
def plant(registry):
    try:
        component = registry.get("plant", "vcc-mbm")
    except UnknownComponent:
        pytest.skip("the A/C plant 'vcc-mbm' is not registered")
    params = component.params() if component.params is not None else None
    return component.factory(params)


def build(registry, plugin, plant, models=None, **params):
    component = registry.get("model_builder", plugin)
    return component.factory(component.params(**params)).build(
        BuildContext(plant, models or {}))


def stacked(A, B, C, D):
    return np.block([[A, B], [C, D]])


def scaled_error(grid, matrices, reference, variation):
    """||L (S - S_ref) R||_2 / ||L S_ref R||_2 with the trim-range signal scaling."""
    def scales(names):
        return np.array([variation.get(name, 1.0) for name in names])
    sx = scales(grid.state_names)
    L = np.r_[1 / sx, 1 / scales(grid.output_names)]
    R = np.r_[sx, scales(grid.input_names)]
    difference = L[:, None] * (stacked(*matrices) - reference) * R
    return np.linalg.norm(difference, 2) / np.linalg.norm(L[:, None] * reference * R, 2)


def off_grid_errors(plant, model, points):
    variation = model.trim.typical_variation()
    raw, scaled = [], []
    for pe, sh in points:
        lin = plant.linearize(plant.trim({"pe": pe, "SH": sh}))
        reference = stacked(lin.A, lin.B, lin.C, lin.D)
        matrices = model.evaluate({"pe": pe, "SH": sh})
        raw.append(np.linalg.norm(stacked(*matrices) - reference, 2)
                   / np.linalg.norm(reference, 2))
        scaled.append(scaled_error(model, matrices, reference, variation))
    return np.array(raw), np.array(scaled)


def test_grid_model_against_direct_linearization_off_the_grid(registry, plant):
    rng = np.random.default_rng(0)
    points = rng.uniform([180e3, 2.0], [220e3, 15.0], size=(12, 2))
    paper = build(registry, "jacobian-grid", plant)  # 6 x 3 trim points -> 30 x 5
    # at the trim points the model holds the plant's own Jacobians
    trim = paper.trim.model
    pe, sh = trim.axes["pe"][2], trim.axes["SH"][1]
    lin = plant.linearize(plant.trim({"pe": pe, "SH": sh}))
    assert np.allclose(trim.A[2, 1], lin.A, rtol=1e-9, atol=1e-12 * np.abs(lin.A).max())
    results = {"paper grid 6 x 3, linear": off_grid_errors(plant, paper, points)}
    finer = build(registry, "jacobian-grid", plant, interpolation="cubic",
                  trim={"pe": [180e3, 220e3, 6], "SH": [2.0, 15.0, 6]}, dense={"pe": 30, "SH": 6})
    results["trim grid 6 x 6, cubic"] = off_grid_errors(plant, finer, points)
    print("\nrelative 2-norm error of [A B; C D] at 12 random off-grid trim points")
    for label, (raw, scaled) in results.items():
        print(f"  {label:28s} unscaled max {raw.max():.3f} mean {raw.mean():.3f}; "
              f"trim-range scaled max {scaled.max():.3f} mean {scaled.mean():.3f}")
    paper_scaled = results["paper grid 6 x 3, linear"][1]
    finer_scaled = results["trim grid 6 x 6, cubic"][1]
    assert paper_scaled.mean() < 1.0
    assert finer_scaled.max() < 0.5 * paper_scaled.max()


def test_tp_polytope_of_the_ac_model(registry, plant):
    grid = build(registry, "jacobian-grid", plant)
    tp = build(registry, "tp-polytope", plant, {"grid": grid}, source="grid",
               scaling="trim", keep_ranks=True)
    error = tp.error(n_random=100).relative()
    sv = {name: s[:4] / s[0] for name, s in tp.singular_values.items()}
    print(f"\nTP 3 x 3 ({tp.hull}, trim-range scaling): relative error grid max "
          f"{error['grid_max']:.2e}, random max {error['random_max']:.2e}; singular values "
          + "; ".join(f"{name} {np.array2string(s, precision=3)}" for name, s in sv.items()))
    assert tp.n_vertices == 9
    assert error["random_max"] < 0.01  # docs/scenarios.md (TP model study): < 1 % keeping 3 x 3
    for p in ([181e3, 2.5], [219e3, 14.0], [200e3, 8.0]):
        w = tp.weights(p)
        assert w.min() >= 0 and w.sum() == pytest.approx(1.0)


def test_frozen_stability_of_the_interpolated_models(registry, plant):
    """Prints where the paper-grid model's interpolated frozen systems are unstable while the
    plant's own linearizations are stable: the explicit 11-state form (A interpolated
    entrywise; its eigenvalues are very sensitive) vs the descriptor form (E, A interpolated,
    then the algebraic states eliminated)."""
    try:
        component = registry.get("plant", "vcc-descriptor")
    except UnknownComponent:
        pytest.skip("the descriptor plant 'vcc-descriptor' is not registered")
    descriptor_plant = component.factory(component.params())
    pe, sh = np.linspace(181e3, 219e3, 13), np.linspace(2.3, 14.7, 13)
    for label, source in (("vcc-mbm (explicit)", plant),
                          ("vcc-descriptor (E, A interpolated)", descriptor_plant)):
        model = build(registry, "jacobian-grid", source)
        largest = np.array([[model.frozen([x, y]).poles().real.max() for y in sh] for x in pe])
        print(f"\n{label}: frozen systems unstable at {100 * np.mean(largest > 0):.0f} % of "
              f"13 x 13 off-grid points, largest real part {largest.max():.3g} 1/s")
        assert np.all(np.isfinite(largest))
    direct = plant.linearize(plant.trim({"pe": 203e3, "SH": 7.0}))
    assert np.linalg.eigvals(direct.A).real.max() < 0
