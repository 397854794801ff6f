"""acstudy: comparative studies of automotive air-conditioning control."""

from importlib.metadata import PackageNotFoundError, version

import pluggy

from acstudy.params import EstimatorRef, ModelRef, StudyPath
from acstudy.protocols import (
    BuildContext,
    Controller,
    ControllerContext,
    DesignModel,
    Estimator,
    EstimatorContext,
    Linearization,
    ModelBuilder,
    OperatingPoint,
    Plant,
    PlantError,
    PlantSignals,
    PlantSimulator,
    Signal,
)

try:
    __version__ = version("acstudy")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"

hookimpl = pluggy.HookimplMarker("acstudy")

__all__ = [
    "BuildContext", "Controller", "ControllerContext", "DesignModel", "Estimator",
    "EstimatorContext", "EstimatorRef", "Linearization",
    "ModelBuilder", "ModelRef", "StudyPath", "OperatingPoint", "Plant", "PlantError", "PlantSignals",
    "PlantSimulator", "Signal", "hookimpl", "__version__",
]
