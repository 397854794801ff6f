"""The params of model builder "jacobian-grid" (apart from its build code, so that validating
a study does not import the LPV toolkit)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class JacobianGridParams(BaseModel):
    """Params of the "jacobian-grid" model builder."""

    model_config = ConfigDict(extra="forbid")

    scheduling: list[str] = Field(
        default_factory=lambda: ["pe", "SH"], min_length=1,
        description="scheduling signals: plant outputs, one per plant input (they are the trim "
                    "targets); their order is the order of the grid dimensions")
    trim: dict[str, tuple[float, float, int]] = Field(
        default_factory=lambda: {"pe": (180e3, 220e3, 6), "SH": (2.0, 15.0, 3)},
        description="per scheduling signal [lower, upper, points] of the trim grid, in the "
                    "signal's unit (Pa, K, ...); every grid point is trimmed and linearized")
    dense: dict[str, int] = Field(
        default_factory=lambda: {"pe": 30, "SH": 5},
        description="per scheduling signal the number of points of the dense grid the model "
                    "is interpolated onto (evenly spaced over the trim range; a signal not "
                    "named keeps its trim grid); the default applies to pe and SH when they "
                    "are scheduling signals")
    disturbances: dict[str, float] | None = Field(
        default=None,
        description="disturbance values for the trim (SI units); unnamed disturbances take "
                    "the plant's nominal values")
    interpolation: Literal["linear", "cubic"] = Field(
        default="linear",
        description="interpolation between trim points (resampling) and between dense grid "
                    "points (evaluation)")

    @model_validator(mode="after")
    def _consistent(self) -> JacobianGridParams:
        if len(set(self.scheduling)) != len(self.scheduling):
            raise ValueError(f"scheduling names repeat: {self.scheduling}")
        if set(self.trim) != set(self.scheduling):
            raise ValueError(f"trim must give a [lower, upper, points] range for exactly the "
                             f"scheduling signals {self.scheduling}, got {sorted(self.trim)}")
        for name, (lower, upper, points) in self.trim.items():
            if not lower < upper or points < 2:
                raise ValueError(f"trim.{name} = [{lower}, {upper}, {points}] needs "
                                 f"lower < upper and at least 2 points")
        if "dense" not in self.model_fields_set:
            self.dense = {name: n for name, n in self.dense.items() if name in self.scheduling}
        unknown = set(self.dense) - set(self.scheduling)
        if unknown:
            raise ValueError(f"dense names {sorted(unknown)} are not scheduling signals "
                             f"{self.scheduling}")
        for name, points in self.dense.items():
            if points < self.trim[name][2]:
                raise ValueError(f"dense.{name} = {points} is coarser than the trim grid "
                                 f"({self.trim[name][2]} points): resampling would discard "
                                 f"linearizations")
        return self
