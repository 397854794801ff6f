"""The parts every contract check shares: ``Check`` (a named check with capability tags), the
rules on declared signals, the trim at the checks' targets."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field

from acstudy.protocols import OperatingPoint, Plant, Signal


@dataclass(frozen=True)
class Check:
    """One named contract check; ``check()`` runs it (AssertionError on failure)."""

    name: str
    run: Callable[[], None] = field(repr=False)
    tags: frozenset[str] = frozenset()

    def __call__(self) -> None:
        self.run()

    def __str__(self) -> str:
        return self.name


def run_all(checks: Iterator[Check]) -> None:
    """Run every check of ``checks``."""
    for check in checks:
        check()


def check_signals(kind: str, signals: tuple[Signal, ...]) -> None:
    """Distinct identifier names, each an acstudy.Signal with lower <= upper."""
    names = [s.name for s in signals]
    assert len(set(names)) == len(names), f"duplicate {kind} names: {names}"
    for s in signals:
        assert isinstance(s, Signal), f"{kind} entry {s!r} is not an acstudy.Signal"
        assert s.name.isidentifier(), f"{kind} name {s.name!r} is not an identifier"
        assert s.lower <= s.upper, f"{kind} {s.name}: lower limit above upper limit"


def trim(plant: Plant, targets: Mapping[str, float]) -> OperatingPoint:
    """The plant trimmed at ``targets``."""
    return plant.trim(dict(targets))
