"""One closed-loop run as a study does it, without a study file."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from acstudy.protocols import Controller, Estimator, OperatingPoint, Plant
from acstudy.signals import SignalSource
from acstudy.simulate import RunOutcome, RunSetup, initial_point, simulate


def closed_loop(plant: Plant, controller: Controller, *, duration: float, sample_time: float,
                references: Mapping[str, SignalSource | float] | None = None,
                disturbances: Mapping[str, SignalSource | float] | None = None,
                initial: Mapping[str, float] | None = None,
                noise_std: Mapping[str, float] | None = None, seed: int = 0,
                estimators: Mapping[str, Estimator] | None = None,
                point: OperatingPoint | None = None) -> RunOutcome:
    """Run ``controller`` on ``plant`` as a study run does: from the trim at ``initial``
    (default: the references at t = 0) or from ``point``, with references and disturbances
    (signal sources, or constants), sensor noise and the estimators. Returns the RunOutcome
    (``outcome.trace`` has every column of a study's trace)."""
    def source(value):
        return value if callable(value) else (lambda t, v=float(value): np.full(np.shape(t), v))
    references = {k: source(v) for k, v in (references or {}).items()}
    disturbances = {k: source(v) for k, v in (disturbances or {}).items()}
    setup = RunSetup(duration=duration, sample_time=sample_time, references=references,
                     disturbances=disturbances, noise_std=dict(noise_std or {}),
                     noise_seed=np.random.SeedSequence(seed), initial=initial)
    if point is None:
        point = initial_point(plant, setup)
    return simulate(plant, controller, setup, point, estimators)
