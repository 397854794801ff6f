"""A validated study as a typed graph of its components, and every cache key and run hash
derived by one walk of it.

Nodes: the plant, each design model, estimator, controller, scenario, variant and signal kind,
the metric set and the simulation loop. A node's key hashes its resolved declaration, the code
of its component and the keys of the nodes it needs (a model needs the plant and the models it
names; an estimator or controller the plant, its models and, for a controller, its estimators;
a scenario its signal kinds; a variant the plant). A run's hash is the key of a run node that
needs its controller, scenario, variant and the loop; a design's key adds what the design was
made at (scenario's tracked outputs, sample time and measured outputs, the operating point).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

from acstudy.cache import digest
from acstudy.plugins import Registry
from acstudy.protocols import OperatingPoint
from acstudy.provenance import source_digest
from acstudy.study import RunSpec, Study
from acstudy.variants import Variant


@dataclass(frozen=True)
class Node:
    """kind: "plant", "model", "estimator", "controller", "scenario", "variant", "signal",
    "metrics" or "loop"; needs: the (kind, name) of the nodes it depends on."""

    kind: str
    name: str
    declaration: Any
    code: str
    needs: tuple[tuple[str, str], ...] = ()


class StudyGraph:
    """The nodes of ``study`` (its variants resolved) and their keys."""

    def __init__(self, study: Study, registry: Registry, variants: dict[str, Variant]):
        self.study = study
        decl, resolved = study.decl, study.resolved()
        code = registry.code_fingerprint
        nodes = [Node("plant", "", resolved["plant"],
                      code(registry.get("plant", decl.plant.plugin)))]
        for section, kind, component_kind in (("models", "model", "model_builder"),
                                              ("estimators", "estimator", "estimator"),
                                              ("controllers", "controller", "controller")):
            for name, comp in getattr(decl, section).items():
                needs = [("plant", "")] + [("model", m) for m in
                                           study.model_refs.get(f"{section}.{name}", [])]
                needs += [("estimator", e) for e in
                          study.estimator_refs.get(f"{section}.{name}", [])]
                nodes.append(Node(kind, name, resolved[section][name],
                                  code(registry.get(component_kind, comp.plugin)),
                                  tuple(needs)))
        kinds: set[str] = set()
        for name, scenario in decl.scenarios.items():
            used = sorted({s["kind"] for group in (scenario.references, scenario.disturbances,
                                                   scenario.inputs) for s in group.values()}
                          | {s["kind"] for limit in scenario.limits.values()
                             for s in limit.signals().values()}
                          | ({"constant"} if any(v.disturbances for v in variants.values())
                             else set()))
            kinds.update(used)
            nodes.append(Node("scenario", name, resolved["scenarios"][name], "",
                              tuple(("signal", k) for k in used)))
        nodes += [Node("signal", k, None, code(registry.get("signal", k))) for k in sorted(kinds)]
        nodes += [Node("variant", v.name, v.record(), "", (("plant", ""),))
                  for v in variants.values()]
        nodes.append(Node("metrics", "", resolved["metrics"], digest({
            name: code(registry.get("metric", name)) for name in study.metric_names()})))
        nodes.append(Node("loop", "", None, registry.modules_fingerprint("acstudy.simulate")
                          + source_digest("acstudy.execute") + source_digest("acstudy.workspace")))
        self.nodes = {(n.kind, n.name): n for n in nodes}
        self._keys: dict[tuple[str, str], str] = {}

    def key(self, kind: str, name: str = "") -> str:
        """The node's key: its declaration, code and the keys of what it needs."""
        if (kind, name) not in self._keys:
            node = self.nodes[(kind, name)]
            self._keys[(kind, name)] = digest(node.declaration, node.code,
                                              [self.key(*need) for need in node.needs])
        return self._keys[(kind, name)]

    @cached_property
    def model_keys(self) -> dict[str, str]:
        return {name: self.key("model", name) for name in self.study.decl.models}

    def design_key(self, kind: str, name: str, scenario: str, measured: tuple[str, ...],
                   point: OperatingPoint, variant: str | None, *extra: Any) -> str:
        """Key of an estimator's or controller's design for ``scenario`` at ``point``
        (``variant``: the variant it was designed on, None for the nominal plant)."""
        decl = self.study.decl.scenarios[scenario]
        return digest(self.key(kind, name), tuple(decl.references), decl.sample_time,
                      measured, point_key(point),
                      None if variant is None else self.key("variant", variant), *extra)

    def run_hash(self, spec: RunSpec) -> str:
        """Hash of everything a run's trace depends on."""
        return digest(self.key("controller", spec.controller),
                      self.key("scenario", spec.scenario), self.key("variant", spec.variant),
                      self.study.decl.seed, spec.seed, self.key("loop"))

    def metrics_hash(self) -> str:
        return self.key("metrics")


def point_key(point: OperatingPoint) -> list[list[str]]:
    """The operating point's numbers, for cache keys (repr round-trips every float)."""
    return [[repr(float(v)) for v in values]
            for values in (point.state, point.inputs, point.disturbances)]
