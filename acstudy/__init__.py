"""acstudy: comparative studies of automotive air-conditioning control.

Working from Python (see docs/api.md): ``run(study)`` runs a study (a path, TOML text or a
dict) and returns its ``Results``; ``load(directory)`` reads a results directory back;
``validate(study)`` checks one, raising ``StudyError``; a results directory in use raises
``ResultsBusy``, a damaged one ``ResultError``.

The public API for plugin authors (see docs/protocols.md and docs/plugin-guide.md):

- ``hookimpl`` marks hook implementations; the hooks are documented in ``acstudy.hookspecs``.
- Plants: ``Plant``, ``PlantSimulator``, ``PlantSignals``, ``Signal``, ``Sensor``,
  ``DerivedMeasurement``, ``OperatingPoint``,
  ``Linearization``, ``PlantError``; varying parameters: ``Parameter``, ``ParametricPlant``;
  signal roles: ``SignalRoles``, ``SafetyBound``, ``Clutch``.
- Design models: ``ModelBuilder``, ``BuildContext``, ``DesignModel``, ``ReportingModel``, and
  the model kinds ``LpvGridModel``, ``PolytopicModel``, ``TrimScaledModel``.
- Estimators and controllers: ``Estimator``, ``EstimatorContext``, ``Controller``,
  ``ControllerContext``, ``DesignSummary``; a switching controller's partition:
  ``SwitchingController``, ``SwitchingPartition``, ``SwitchingThreshold``.
- Signal kinds: ``SignalContext`` (what a factory gets), ``SignalSource`` (what it returns).
- Metrics: ``RunTrace`` (what a metric reads), ``MetricValue`` (what it returns), ``Metric``,
  ``plateaus`` (the constant segments of a reference).
- Compiled per-sample code: ``acstudy.codegen`` (``compile_library``, ``bind``: CasADi
  functions generated to C, compiled once and cached, called through ctypes buffers).
- Files: ``atomic_path``, ``atomic_write_bytes``, ``atomic_write_text`` (atomic writes).
- Params fields: ``ModelRef`` (names a design model; ``ModelRef[LpvGridModel]`` one with that
  capability), ``EstimatorRef`` (names an estimator), ``OutputRef``, ``InputRef``,
  ``DisturbanceRef``, ``StateRef`` (name a plant signal of that kind), ``DrivenInputRef`` (an
  input the component drives),
  ``StudyPath`` (a file relative to the study, inside its folder), ``Name`` (a name that may
  become a file name or a key).
"""

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version
from types import MappingProxyType

from acstudy.hookspecs import hookimpl
from acstudy.atomic import atomic_path, atomic_write_bytes, atomic_write_text
from acstudy.params import (DisturbanceRef, DrivenInputRef, EstimatorRef, InputRef, ModelRef, Name,
                            OutputRef, StateRef, StudyPath)
from acstudy.protocols import (
    BuildContext,
    Clutch,
    Controller,
    ControllerContext,
    DerivedMeasurement,
    DesignModel,
    DesignSummary,
    Estimator,
    EstimatorContext,
    Linearization,
    LpvGridModel,
    ModelBuilder,
    OperatingPoint,
    Parameter,
    ParametricPlant,
    Plant,
    PlantError,
    PlantSignals,
    PlantSimulator,
    PolytopicModel,
    ReportingModel,
    SafetyBound,
    Sensor,
    Signal,
    SignalRoles,
    SwitchingController,
    TrimScaledModel,
)
from acstudy.partition import SwitchingPartition, SwitchingThreshold

try:
    __version__ = version("acstudy")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"

#: exported name -> defining module, imported on first use (keeps ``import acstudy`` light)
_LAZY = MappingProxyType({
    "SignalContext": "acstudy.signals",
    "SignalSource": "acstudy.signals",
    "RunTrace": "acstudy.simulate",
    "MetricValue": "acstudy.metrics",
    "Metric": "acstudy.metrics",
    "plateaus": "acstudy.metrics",
    "run": "acstudy.api",
    "load": "acstudy.api",
    "validate": "acstudy.api",
    "tune": "acstudy.tuner",
    "Tuning": "acstudy.tuner",
    "Results": "acstudy.api",
    "StudyError": "acstudy.errors",
    "ResultError": "acstudy.results",
    "ResultsBusy": "acstudy.results",
})


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'acstudy' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)


__all__ = [
    "BuildContext", "Clutch", "Controller", "ControllerContext", "DerivedMeasurement",
    "DesignModel",
    "DesignSummary", "DisturbanceRef", "DrivenInputRef", "Estimator", "EstimatorContext",
    "EstimatorRef", "InputRef", "Linearization",
    "LpvGridModel", "Metric", "MetricValue", "ModelBuilder", "ModelRef", "Name",
    "OperatingPoint", "OutputRef", "Parameter", "ParametricPlant", "Plant", "PlantError", "PlantSignals", "PlantSimulator", "PolytopicModel",
    "ReportingModel", "ResultError", "Results", "ResultsBusy", "RunTrace", "SafetyBound",
    "Sensor", "Signal", "SignalContext",
    "SignalRoles", "SignalSource",
    "StateRef", "StudyError", "StudyPath", "SwitchingController", "SwitchingPartition",
    "SwitchingThreshold",
    "TrimScaledModel", "Tuning", "atomic_path", "atomic_write_bytes",
    "atomic_write_text", "hookimpl", "load", "plateaus", "run", "tune", "validate", "__version__",
]
