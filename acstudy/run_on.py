"""A controller's part of the run matrix: ``[controllers.NAME] run_on = { scenarios = [...],
seeds = [...] }`` runs NAME on only these of the study's scenarios (``run.scenarios``, default
every declared one) and seeds (``run.seeds``); either list left out keeps the study's. A swept
controller's points inherit it, so a Pareto sweep can run on one scenario and seed of a study
that ranks its other controllers on many (studies/comparison.toml).

A controller that does not run every scenario and seed of the study is not ranked across the
scenarios (``acstudy.report_tables.verdict``): its mean over them would average other scenarios
than the ranked controllers'.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from acstudy.params import Name


class RunOnDecl(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)

    scenarios: list[Name] | None = Field(
        None, min_length=1, description="Scenarios of the study's run this controller runs "
                                        "(default: all of them).")
    seeds: list[Annotated[int, Field(ge=0, lt=2**32)]] | None = Field(
        None, min_length=1, description="Seeds of run.seeds this controller runs (default: "
                                        "all of them).")


def run_on_errors(decl) -> list[tuple[str, str]]:
    """(key, message) for every scenario or seed a controller's ``run_on`` names that the
    study does not run (``decl``: a ``StudyDecl``)."""
    scenarios = decl.run.scenarios or list(decl.scenarios)
    errors = []
    for name, comp in decl.controllers.items():
        if comp.run_on is None:
            continue
        key = f"controllers.{name}.run_on"
        for i, scenario in enumerate(comp.run_on.scenarios or []):
            if scenario not in scenarios:
                errors.append((f"{key}.scenarios.{i}", f"{scenario!r} is not a scenario the "
                               f"study runs (run.scenarios: {', '.join(scenarios)})"))
        for i, seed in enumerate(comp.run_on.seeds or []):
            if seed not in decl.run.seeds:
                errors.append((f"{key}.seeds.{i}", f"{seed} is not in run.seeds "
                               f"({', '.join(map(str, decl.run.seeds))})"))
    return errors


def runs_here(comp, scenario: str, seed: int) -> bool:
    """Whether the controller declaration ``comp`` runs ``scenario`` with ``seed``."""
    run_on = comp.run_on
    return run_on is None or ((run_on.scenarios is None or scenario in run_on.scenarios)
                              and (run_on.seeds is None or seed in run_on.seeds))
