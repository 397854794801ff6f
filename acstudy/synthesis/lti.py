"""LMI H-inf output-feedback synthesis for one LTI generalized plant.

Conventions in :mod:`acstudy.synthesis.plant` (last ``nmeas`` outputs measured, last ``ncon``
inputs controlled, ``u = K y``). No rank or orthogonality assumptions on D12 / D21; D11 and D22
may be nonzero (D22 by the loop shift K = K0 (I + D22 K0)^-1 of a design for D22 = 0).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np

from acstudy.synthesis.cov import ControllerConstraints
from acstudy.synthesis.design import design
from acstudy.synthesis.lmi import DEFAULT_SOLVERS
from acstudy.synthesis.norm import hinf_norm
from acstudy.synthesis.plant import Partition, closed_loop, shift_d22
from acstudy.synthesis.regions import LMIRegion
from acstudy.synthesis.scaling import Scaling


@dataclass(frozen=True, eq=False)
class HinfResult:
    """Result of :func:`hinf_lti`.

    gamma: level the LMI certifies for ``controller`` (backoff * gamma_opt, or backoff x the
    floor when gamma_opt is about 0), checked a posteriori;
    gamma_opt: optimal level (infimum over full-order controllers, within the pole region);
    controller: full-order controller (n states), u = K y;
    achieved: closed-loop H-inf norm with ``controller`` on the given plant
    (:func:`acstudy.synthesis.hinf_norm`; the design verified it <= gamma (1 + 1e-3) on the
    scaled plant); closed_loop_poles: eigenvalues of the closed loop;
    diagnostics: solver, solve_seconds, coupling (tau of ``[Y tau I; tau I X] >= 0`` in the
    back-off stage), coupling_condition (cond(I - X Y), scaled coordinates), method ("projected"
    or "change of variables"), backoff (the one used).
    """

    gamma: float
    gamma_opt: float
    controller: control.StateSpace
    achieved: float
    closed_loop_poles: np.ndarray
    diagnostics: dict


def hinf_lti(P: control.StateSpace, nmeas: int, ncon: int, *, backoff: float = 1.03,
             pole_region: LMIRegion | None = None, strictly_proper: bool = False,
             solvers: Sequence[str] = DEFAULT_SOLVERS) -> HinfResult:
    """H-inf output-feedback synthesis by LMIs (Gahinet & Apkarian 1994; Scherer, Gahinet &
    Chilali 1997), see :mod:`acstudy.synthesis.design` for the stages.

    Minimizes gamma, then re-solves just below ``backoff * gamma_opt`` minimizing trace(X + Y)
    with ``[Y tau I; tau I X] >= 0``, tau > 1, for a well-conditioned controller, reconstructed
    from X, Y by the change of variables. ``pole_region`` (see
    :func:`acstudy.synthesis.pole_region`) constrains every closed-loop pole (plant modes the
    controller cannot move must lie in it too) and needs the full change-of-variables LMIs;
    ``strictly_proper`` forces DK = 0 (idem). The plant is balanced and u, y normalized first.

    Singular and degenerate problems (rank-deficient D12 or D21, an optimum of 0): an
    ill-conditioned optimum is re-solved in balanced state coordinates; an optimum below 1e-5 x
    the plant scale is backed off from that floor (then 1e-4, 1e-3, 1e-2); where the closed-form
    reconstruction fails, the controller variables come from an LMI with X, Y fixed; and every
    controller is checked a posteriori (closed-loop :func:`acstudy.synthesis.hinf_norm` <=
    gamma (1 + 1e-3)), a failed check retrying at the next back-off (details in
    :mod:`acstudy.synthesis.design`).

    Raises InfeasibleError when no stabilizing controller (in the region) exists (a mode with
    Re >= 0 that u cannot move or y cannot see is reported by name), SolverError when no solver
    succeeds, ValueError for bad dimensions.
    """
    plant = Partition.from_statespace(P, nmeas, ncon)
    scaling = Scaling.fit([plant])
    sol = design([scaling.apply(plant.without_d22())],
                 controller=ControllerConstraints(pole_region, strictly_proper),
                 backoff=backoff, solvers=solvers, what="LTI H-inf synthesis")
    K = control.StateSpace(*shift_d22(*scaling.controller(*sol.controllers[0]), plant.D22))
    cl = closed_loop(plant, K)
    return HinfResult(gamma=sol.gamma, gamma_opt=sol.gamma_opt, controller=K,
                      achieved=hinf_norm(cl), closed_loop_poles=np.linalg.eigvals(cl.A),
                      diagnostics=sol.diagnostics())
