"""The params of model builder "descriptor-grid" (apart from its build code)."""

from __future__ import annotations

from pydantic import Field

from acstudy_lpv.jacobian_grid_params import JacobianGridParams


class DescriptorGridParams(JacobianGridParams):
    """Params of "descriptor-grid": those of "jacobian-grid" plus the descriptor plant."""

    plant: str | None = Field(
        default=None,
        description="registered plant whose linearizations are in descriptor form (E dx/dt = "
                    "A dx + ...), e.g. \"vcc-descriptor\", when the study's plant is not one "
                    "(e.g. \"vcc-mbm\"); its trim points and explicit form are checked against "
                    "the study plant's. None: the study's plant")
    plant_params: dict = Field(
        default_factory=dict,
        description="params of that plant (the study plant's, e.g. { system = "
                    "\"automotive-r134a\" })")
