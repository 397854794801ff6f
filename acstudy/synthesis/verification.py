"""A posteriori checks: the frozen loops of every design (:func:`frozen_norms`), and the
blending of vertex systems and checks inside the polytope of polytopic (self-scheduled) designs.

The scheduled controller at convex weights alpha (alpha_i >= 0, sum 1) is
``K(alpha) = sum_i alpha_i K_i`` matrix-wise (all K_i share one state coordinate system), run on
the plant ``P(alpha) = sum_i alpha_i P_i``. The checks compute closed-loop H-inf norms with
:func:`acstudy.synthesis.hinf_norm`, independently of the LMIs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import control
import numpy as np

from acstudy.synthesis.lmi import InfeasibleError
from acstudy.synthesis.norm import hinf_norm
from acstudy.synthesis.plant import Partition, closed_loop
from acstudy.synthesis.reconstruction import Matrices


VERIFY_TOL = 1e-3  # a frozen closed-loop norm may exceed gamma by this (relative)


def frozen_norms(plants: Sequence[Partition], controllers: Sequence[Matrices],
                 gamma: float) -> np.ndarray:
    """The closed-loop H-inf norms of ``controllers[g]`` = (AK, BK, CK, DK) on ``plants[g]``
    (D22 ignored, as the design's); InfeasibleError when a loop is unstable or its norm exceeds
    gamma (1 + ``VERIFY_TOL``)."""
    norms = np.array([hinf_norm(closed_loop(p.without_d22(), control.StateSpace(*K)))
                      for p, K in zip(plants, controllers)])
    if not np.all(norms <= gamma * (1 + VERIFY_TOL)):
        g = int(np.argmax(norms))
        where = f" at point {g}" if len(plants) > 1 else ""
        raise InfeasibleError("controller reconstruction",
                              f"the controller does not achieve gamma = {gamma:.6g} a "
                              f"posteriori{where} (closed-loop norm {norms[g]:.6g}; numerical "
                              f"trouble)")
    return norms


def blend(systems: Sequence[control.StateSpace], weights: Sequence[float]) -> control.StateSpace:
    """``sum_i weights[i] * systems[i]`` matrix-wise (A, B, C, D); weights must be convex."""
    w = np.asarray(weights, dtype=float)
    if w.shape != (len(systems),):
        raise ValueError(f"{w.size} weights for {len(systems)} systems")
    if np.any(w < -1e-12) or abs(w.sum() - 1) > 1e-9:
        raise ValueError(f"weights must be nonnegative and sum to 1, got {w}")
    mats = [sum(wi * np.asarray(getattr(s, k), dtype=float) for wi, s in zip(w, systems))
            for k in ("A", "B", "C", "D")]
    return control.StateSpace(*mats)


class _Scheduled(Protocol):
    gamma: float
    controllers: list[control.StateSpace]


@dataclass(frozen=True, eq=False)
class Verification:
    """Closed-loop H-inf norms (:func:`~acstudy.synthesis.hinf_norm`) at the vertices and at
    random interior points.

    interior_weights: (n_random x n_vertices) convex weights of the interior points;
    max_pole_real: largest closed-loop pole real part over all checked points;
    passed: every closed loop stable and every norm <= gamma (1 + tol).
    """

    gamma: float
    tol: float
    vertex_norms: np.ndarray
    interior_weights: np.ndarray
    interior_norms: np.ndarray
    max_pole_real: float
    passed: bool

    @property
    def worst_norm(self) -> float:
        return float(np.max(np.concatenate([self.vertex_norms, self.interior_norms])))


def verify(result: _Scheduled, vertices: Sequence[control.StateSpace], *, n_random: int = 20,
           tol: float = 1e-3, seed: int = 0) -> Verification:
    """Check a scheduled design at every vertex and ``n_random`` Dirichlet-random interior points.

    ``result`` has ``controllers`` (one per vertex, y -> u, same order) and ``gamma``.
    """
    Ks = result.controllers
    if len(Ks) != len(vertices):
        raise ValueError(f"{len(Ks)} controllers for {len(vertices)} vertices")
    nmeas, ncon = Ks[0].ninputs, Ks[0].noutputs
    rng = np.random.default_rng(seed)
    weights = rng.dirichlet(np.ones(len(vertices)), size=n_random)
    poles: list[float] = []

    def norm_at(P: control.StateSpace, K: control.StateSpace) -> float:
        cl = closed_loop(Partition.from_statespace(P, nmeas, ncon), K)
        poles.append(float(np.max(np.linalg.eigvals(cl.A).real)))
        return hinf_norm(cl)

    vertex_norms = np.array([norm_at(P, K) for P, K in zip(vertices, Ks)])
    interior_norms = np.array([norm_at(blend(vertices, w), blend(Ks, w)) for w in weights])
    bound = result.gamma * (1 + tol)
    passed = bool(max(poles) < 0 and np.all(vertex_norms <= bound)
                  and np.all(interior_norms <= bound))
    return Verification(gamma=result.gamma, tol=tol, vertex_norms=vertex_norms,
                        interior_weights=weights, interior_norms=interior_norms,
                        max_pole_real=max(poles), passed=passed)
