"""Quadratic self-scheduled H-inf synthesis over a polytope of plants (Apkarian & Gahinet 1995).

Plants ``P(alpha) = sum_i alpha_i P_i`` (convex weights alpha) with B2, C2, D12, D21 the same at
every vertex and D22 = 0. Common X, Y and per-vertex Ahat_i, Bhat_i, Chat_i, Dhat_i; the vertex
controllers K_i share one state coordinate system and ``K(alpha) = sum_i alpha_i K_i``
(:func:`acstudy.synthesis.blend`) guarantees ``||T_zw|| <= gamma`` for any, even arbitrarily fast,
variation of alpha(t). Conventions in :mod:`acstudy.synthesis.plant`.

Vertex-dependent B2, D12, D22 columns or C2, D21 rows break the vertex property: products
such as ``B2(alpha) Chat(alpha)`` are not affine in alpha. Two ways out (``vertex_io``):

- ``"filter"`` (default): those channels are moved behind first-order filters
  (:mod:`acstudy.synthesis.filters`); each filter adds a state.
- ``"common"``: no states added; instead the unknowns multiplying a varying block are the same
  at every vertex. Chat is common when B2 or D12 varies, Bhat when C2 or D21 varies, and
  Dhat = 0 when both vary. Every term of the LMIs is then affine in alpha, so the vertex LMIs
  hold on the whole polytope. The reconstructed BK = N^-1 (Bhat - X B2 DK) and
  CK = (Chat - DK C2 Y) M^-T are affine in alpha too, so blending the vertex controllers gives
  exactly the controller of the blended variables. A D22 != 0 needs DK = 0 and common BK and
  CK: the controller acts on y - D22(alpha) u, i.e. its vertex state matrices are
  AK_i - BK D22_i CK, which is again exact under blending. This restricts the controller
  class, so gamma may be higher than with filters; the LMIs are smaller (the design faster).

``controllers`` always map the real measurements to the real plant inputs, with any filters
included.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import control
import numpy as np

from acstudy.synthesis.cov import ControllerConstraints
from acstudy.synthesis.design import design
from acstudy.synthesis.filters import IOFilter
from acstudy.synthesis.lmi import DEFAULT_SOLVERS
from acstudy.synthesis.plant import Partition, partitions
from acstudy.synthesis.regions import LMIRegion
from acstudy.synthesis.scaling import Scaling
from acstudy.synthesis.verification import Verification, verify


@dataclass(frozen=True, eq=False)
class PolytopicResult:
    """Result of :func:`hinf_polytopic`.

    gamma: level certified for the scheduled controller (backoff * gamma_opt);
    gamma_opt: optimal quadratic level; controllers: vertex controllers y -> u (filters included),
    same order as the vertices; core_controllers: the controllers of the augmented plant
    (yhat -> uc, equal to ``controllers`` without filters); filter: the filters added (None if
    none was needed); verification: a posteriori checks (None when ``n_verify`` < 0);
    diagnostics: solver, solve_seconds, coupling, coupling_condition, backoff (the one used).
    """

    gamma: float
    gamma_opt: float
    controllers: list[control.StateSpace]
    core_controllers: list[control.StateSpace]
    filter: IOFilter | None
    verification: Verification | None
    diagnostics: dict

    @property
    def filtered_inputs(self) -> tuple[int, ...]:
        """Indices of the control inputs that got an actuator filter."""
        return () if self.filter is None else self.filter.inputs

    @property
    def filtered_outputs(self) -> tuple[int, ...]:
        """Indices of the measurements that got a sensor filter."""
        return () if self.filter is None else self.filter.outputs

    def augment(self, plant: control.StateSpace) -> control.StateSpace:
        """``plant`` (a vertex-shaped generalized plant) with the filters: the synthesis plant."""
        if self.filter is None:
            return plant
        nmeas, ncon = self.controllers[0].ninputs, self.controllers[0].noutputs
        return self.filter.augment(Partition.from_statespace(plant, nmeas, ncon)).to_statespace()


def hinf_polytopic(vertices: Sequence[control.StateSpace], nmeas: int, ncon: int, *,
                   backoff: float = 1.03, pole_region: LMIRegion | None = None,
                   filter_bandwidth: float | None = None, vertex_io: str = "filter",
                   strictly_proper: bool = False,
                   n_verify: int = 20, verify_tol: float = 1e-3,
                   solvers: Sequence[str] = DEFAULT_SOLVERS) -> PolytopicResult:
    """Quadratic H-inf synthesis over ``co{vertices}`` (change-of-variables LMIs, common X, Y).

    Stages as :func:`acstudy.synthesis.hinf_lti` (gamma minimization, then back-off with trace
    minimization). ``pole_region`` holds for the closed loop at every point of the polytope.
    When B2, D12, D22 columns / C2, D21 rows vary (or D22 != 0), those channels are filtered with
    bandwidth ``filter_bandwidth`` (rad/s; default 10 x the largest |eigenvalue| of the vertex A
    matrices) with ``vertex_io = "filter"``, or handled by common unknowns with ``"common"``
    (module docstring). ``n_verify`` random interior points (plus all vertices) are checked a
    posteriori (:func:`acstudy.synthesis.verify`, tolerance ``verify_tol``); ``n_verify < 0``
    skips the check.
    """
    if vertex_io not in ("filter", "common"):
        raise ValueError(f'vertex_io must be "filter" or "common", got {vertex_io!r}')
    parts = partitions(vertices, nmeas, ncon)
    io_filter, common = None, frozenset()
    if vertex_io == "filter":
        io_filter = _filter_for(parts, filter_bandwidth)
    else:
        common, proper = _common_unknowns(parts)
        strictly_proper = strictly_proper or not proper
    design_parts = parts if io_filter is None else [io_filter.augment(p) for p in parts]
    scaling = Scaling.fit(design_parts)
    sol = design([scaling.apply(p) for p in design_parts],
                 controller=ControllerConstraints(pole_region, strictly_proper, common),
                 backoff=backoff, solvers=solvers,
                 what=f"polytopic H-inf synthesis ({len(parts)} vertices)")
    core = [control.StateSpace(*scaling.controller(*K)) for K in sol.controllers]
    if vertex_io == "common":  # act on y - D22_i u (DK = 0, BK and CK common when D22 != 0)
        core = [control.StateSpace(K.A - K.B @ p.D22 @ K.C, K.B, K.C, K.D)
                for K, p in zip(core, parts)]
    full = core if io_filter is None else [io_filter.wrap(K) for K in core]
    result = PolytopicResult(
        gamma=sol.gamma, gamma_opt=sol.gamma_opt, controllers=full, core_controllers=core,
        filter=io_filter, verification=None,
        diagnostics=sol.diagnostics())
    if n_verify < 0:
        return result
    check = verify(result, vertices, n_random=n_verify, tol=verify_tol)
    return replace(result, verification=check)


def _varies(blocks: Sequence[np.ndarray], axis: int) -> np.ndarray:
    """Boolean per column (axis 0) or row (axis 1) of the blocks: differs between vertices."""
    stack = np.stack(blocks)
    scale = max(1.0, float(np.abs(stack).max()))
    return np.any(np.abs(stack - stack[0]) > 1e-10 * scale, axis=(0, 1 + axis))


def _common_unknowns(parts: Sequence[Partition]) -> tuple[frozenset[str], bool]:
    """(the unknowns to share, whether Dhat may be nonzero) for ``vertex_io = "common"``."""
    b_varies = bool(np.any(_varies([np.vstack([p.B2, p.D12]) for p in parts], 0)))
    c_varies = bool(np.any(_varies([np.hstack([p.C2, p.D21]) for p in parts], 1)))
    d22 = any(np.any(p.D22 != 0) for p in parts)
    common = {"Chat"} if b_varies or d22 else set()
    common |= {"Bhat"} if c_varies or d22 else set()
    return frozenset(common), not ((b_varies and c_varies) or d22)


def _filter_for(parts: Sequence[Partition], bandwidth: float | None) -> IOFilter | None:
    """The filters needed to make B2, C2, D12, D21 vertex-independent and D22 zero."""
    nu, ny = parts[0].nu, parts[0].ny
    cols = [np.vstack([p.B2, p.D12, p.D22]) for p in parts]
    d22_used = np.any([np.any(p.D22 != 0, axis=0) for p in parts], axis=0)
    inputs = np.flatnonzero(_varies(cols, 0) | d22_used)
    if bandwidth is None:
        bandwidth = 10.0 * max(float(np.max(np.abs(np.linalg.eigvals(p.A)))) for p in parts)
        bandwidth = max(bandwidth, 1.0)
    elif bandwidth <= 0:
        raise ValueError(f"filter_bandwidth must be positive, got {bandwidth}")
    probe = IOFilter(bandwidth, tuple(int(i) for i in inputs), (), nu, ny)
    aug = [probe.augment(p) for p in parts]
    outputs = np.flatnonzero(_varies([np.hstack([p.C2, p.D21]) for p in aug], 1))
    if inputs.size == 0 and outputs.size == 0:
        return None
    return IOFilter(bandwidth, probe.inputs, tuple(int(i) for i in outputs), nu, ny)
