"""What a study counts as a failed run in its robustness section (``[robustness]``): a run
that stopped, and the declared criteria on its metrics."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator


class FailureCriterion(BaseModel):
    """A run counts as failed when its ``metric`` (of ``signal``) is below ``below`` or above
    ``above`` (one of the two), or is missing."""

    model_config = ConfigDict(extra="forbid", strict=True)
    metric: str
    signal: str = ""
    below: float | None = None
    above: float | None = None

    @model_validator(mode="after")
    def _one_side(self):
        if (self.below is None) == (self.above is None):
            raise ValueError("give exactly one of below and above")
        return self


class RobustnessDecl(BaseModel):
    """``[robustness]``: what counts as a failed run beyond a run that stopped."""

    model_config = ConfigDict(extra="forbid", strict=True)
    failure: list[FailureCriterion] = Field(
        default_factory=list, description="Criteria on metrics, e.g. { metric = \"min_SH\", "
                                          "signal = \"SH\", below = 1.0 }.")
    bootstrap: Annotated[int, Field(ge=100, le=100_000)] = Field(
        2000, description="Bootstrap resamples of the paired comparison.")
