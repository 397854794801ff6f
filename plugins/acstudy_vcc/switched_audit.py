"""The first-law metric of "vcc-switched" runs (docs/model.md, "First law").

``first_law``: the run's ``first_law_residual`` at its end (J: the change of the stored energy,
refrigerant and walls, minus the integrated heat from the air and compressor work) and its
largest magnitude relative to the ``energy_throughput`` (the integral of |Q_e_air| + |Q_c_air|
+ W_c), from the plant's internal signals; nothing for a plant without them.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict

from acstudy import MetricValue, RunTrace

RESIDUAL = "internal/plant.first_law_residual"
THROUGHPUT = "internal/plant.energy_throughput"


class FirstLawParams(BaseModel):
    """No parameters."""

    model_config = ConfigDict(extra="forbid")


def first_law(params: FirstLawParams):
    def metric(trace: RunTrace) -> list[MetricValue]:
        if RESIDUAL not in trace.columns or THROUGHPUT not in trace.columns:
            return []
        residual = trace.columns[RESIDUAL]
        throughput = float(trace.columns[THROUGHPUT][-1])
        relative = float(np.abs(residual).max()) / throughput if throughput > 0 else np.nan
        return [MetricValue("first_law_residual", "", "J", float(residual[-1])),
                MetricValue("first_law_relative", "", "-", relative)]
    return metric
