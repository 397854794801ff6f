"""Contract checks of a design-model builder: build, save without pickle, load back."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np

from acstudy.protocols import BuildContext, DesignModel, ModelBuilder, Plant
from acstudy.testing.check import Check


def model_builder_checks(builder: ModelBuilder, plant: Plant,
                         models: Mapping[str, DesignModel] | None = None,
                         equal: Callable[[DesignModel, DesignModel], bool] | None = None,
                         slow: bool = False) -> Iterator[Check]:
    """Build, save without pickle, load back (and compare with ``equal`` if given)."""
    def run() -> None:
        check_model_builder(builder, plant, models, equal)
    yield Check("model builder: build, save, load", run,
                frozenset({"model_builder", *({"slow"} if slow else set())}))


def check_model_builder(builder: ModelBuilder, plant: Plant,
                        models: Mapping[str, DesignModel] | None = None,
                        equal: Callable[[DesignModel, DesignModel], bool] | None = None
                        ) -> DesignModel:
    """Builds a model, saves it, loads it back; ``equal`` (if given) must hold for the pair.
    Checks that saving writes no pickle (every .npz loads with allow_pickle=False)."""
    assert isinstance(builder, ModelBuilder), "builder lacks build/load"
    model = builder.build(BuildContext(plant, models or {}))
    assert isinstance(model, DesignModel), "built model lacks save(directory)"
    with TemporaryDirectory() as tmp:
        directory = Path(tmp)
        model.save(directory)
        for path in directory.rglob("*.npz"):
            with np.load(path, allow_pickle=False) as data:
                for key in data.files:
                    data[key]
        loaded = builder.load(directory)
    if equal is not None:
        assert equal(model, loaded), "the loaded model differs from the saved one"
    return model
