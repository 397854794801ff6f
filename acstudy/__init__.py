"""acstudy: comparative studies of automotive air-conditioning control."""

from importlib.metadata import PackageNotFoundError, version

import pluggy

from acstudy.params import EstimatorRef, ModelRef, StudyPath
from acstudy.protocols import (
    BuildContext,
    Controller,
    ControllerContext,
    DesignModel,
    DesignSummary,
    Estimator,
    EstimatorContext,
    Linearization,
    LpvGridModel,
    ModelBuilder,
    OperatingPoint,
    Plant,
    PlantError,
    PlantSignals,
    PlantSimulator,
    PolytopicModel,
    ReportingModel,
    Signal,
    TrimScaledModel,
)

try:
    __version__ = version("acstudy")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"

hookimpl = pluggy.HookimplMarker("acstudy")

__all__ = [
    "BuildContext", "Controller", "ControllerContext", "DesignModel", "DesignSummary",
    "Estimator", "EstimatorContext", "EstimatorRef", "Linearization", "LpvGridModel",
    "ModelBuilder", "ModelRef", "OperatingPoint", "Plant", "PlantError", "PlantSignals",
    "PlantSimulator", "PolytopicModel", "ReportingModel", "Signal", "StudyPath",
    "TrimScaledModel", "hookimpl", "__version__",
]
