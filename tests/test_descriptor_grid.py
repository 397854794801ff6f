"""The "descriptor-grid" model builder on the A/C plant (slow: builds two vcc plants)."""

import numpy as np
import pytest
from scipy.linalg import eigvals

from acstudy import BuildContext
from acstudy.plugins import default_registry
from acstudy.synthesis.descriptor import admissibility

pytestmark = pytest.mark.slow

GRID = {"scheduling": ["pe", "SH"], "trim": {"pe": [180e3, 220e3, 2], "SH": [4.0, 12.0, 2]},
        "dense": {"pe": 2, "SH": 2}}


def _make(kind, name, values):
    component = default_registry().get(kind, name, code=True)
    return component.factory(component.params.model_validate(values))


def test_descriptor_grid_of_vcc_descriptor_in_a_vcc_mbm_study(tmp_path):
    """E(p) of rank 11 (five algebraic mass flows), index 1, stable pencils; the explicit form
    of the grid equals vcc-mbm's own linearization (same physics) to the builder's tolerance;
    the poles of the pencil are those of vcc-mbm's explicit model."""
    mbm = _make("plant", "vcc-mbm", {})
    builder = _make("model_builder", "descriptor-grid", {**GRID, "plant": "vcc-descriptor"})
    model = builder.build(BuildContext(mbm, {}))
    assert model.E is not None and model.equivalence < 1e-3
    for point in model.grid_points():
        frozen = model.evaluate(point)
        adm = admissibility(frozen.E, frozen.A)
        assert (adm.rank_E, adm.index, adm.stable) == (11, 1, True)
        lin = mbm.linearize(mbm.trim(dict(zip(model.names, map(float, point)))))
        explicit = np.linalg.eigvals(lin.A)
        pencil = eigvals(frozen.A, frozen.E)
        pencil = pencil[np.isfinite(pencil)]
        for part in (np.real, lambda z: np.abs(np.imag(z))):  # conjugates may swap order
            assert np.allclose(np.sort(part(pencil)), np.sort(part(explicit)), rtol=1e-3,
                               atol=1e-6)
    loaded = builder.load(_saved(model, tmp_path))
    assert loaded.equivalence == model.equivalence
    assert "index" in loaded.report(tmp_path)


def test_descriptor_grid_refuses_an_explicit_plant():
    mbm = _make("plant", "vcc-mbm", {})
    builder = _make("model_builder", "descriptor-grid", GRID)
    with pytest.raises(ValueError, match="not in descriptor form"):
        builder.build(BuildContext(mbm, {}))


def _saved(model, directory):
    model.save(directory / "model")
    return directory / "model"
