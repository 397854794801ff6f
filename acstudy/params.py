"""Types for component params models."""

from pathlib import Path
from typing import Annotated

from pydantic import AfterValidator, ValidationInfo


class _ModelRefMarker:
    """Marks a params field whose value names a design model declared in the study."""

    def __repr__(self) -> str:
        return "ModelRef"


MODEL_REF = _ModelRefMarker()

ModelRef = Annotated[str, MODEL_REF]
"""A params field typed ``ModelRef`` names a ``[models.NAME]`` section; the study validator checks
it and the runner builds that model first and passes it in the component's context."""


class _EstimatorRefMarker:
    """Marks a params field whose value names an estimator declared in the study."""

    def __repr__(self) -> str:
        return "EstimatorRef"


ESTIMATOR_REF = _EstimatorRefMarker()

EstimatorRef = Annotated[str, ESTIMATOR_REF]
"""A controller params field typed ``EstimatorRef`` names an ``[estimators.NAME]`` section; the
runner designs that estimator at the run's operating point, passes it in the controller's context
and feeds it the measurements and applied inputs each sample."""


def _resolve_study_path(value: Path, info: ValidationInfo) -> Path:
    base = (info.context or {}).get("study_dir")
    path = Path(value).expanduser()
    if not path.is_absolute() and base is not None:
        path = Path(base) / path
    if not path.is_file():
        raise ValueError(f"file not found: {path}")
    return path.resolve()


StudyPath = Annotated[Path, AfterValidator(_resolve_study_path)]
"""A params field typed ``StudyPath`` is a file path relative to the study file; it must exist."""
