"""Types for component params models."""

from typing import Annotated


class _ModelRefMarker:
    """Marks a params field whose value names a design model declared in the study."""

    def __repr__(self) -> str:
        return "ModelRef"


MODEL_REF = _ModelRefMarker()

ModelRef = Annotated[str, MODEL_REF]
"""A params field typed ``ModelRef`` names a ``[models.NAME]`` section; the study validator checks
it and the runner builds that model first and passes it in the component's context."""
