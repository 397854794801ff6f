"""Input/output filters that make B2, C2, D12, D21 parameter-independent (Apkarian & Gahinet 1995).

Each filtered control input j gets an actuator filter ``u_j = w/(s + w) uc_j`` and each filtered
measurement i a sensor filter ``yf_i = w/(s + w) y_i``. The filters are part of the implemented
controller: the synthesis sees the augmented plant (inputs [w; uc], outputs [z; yhat], states
[x; xf; yf]) in which the parameter-dependent blocks sit behind the filters, and the controller
that runs on the real plant (y -> u) is ``F_u(s) K(s) F_y(s)`` (:meth:`IOFilter.wrap`), with
states [xk; xf; yf]. Unfiltered channels pass straight through. The realization of the wrapped
controller is affine in (AK, BK, CK, DK), so blending wrapped vertex controllers equals wrapping
the blended core controller.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from acstudy.synthesis.plant import Partition


@dataclass(frozen=True)
class IOFilter:
    """First-order filters of bandwidth ``bandwidth`` (rad/s) on control ``inputs`` and on
    measurement ``outputs`` (indices into u and y)."""

    bandwidth: float
    inputs: tuple[int, ...]
    outputs: tuple[int, ...]
    nu: int
    ny: int

    def _selectors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        Ef = np.eye(self.nu)[:, list(self.inputs)]
        Sf = np.eye(self.ny)[:, list(self.outputs)]
        return Ef, np.eye(self.nu) - Ef @ Ef.T, Sf, np.eye(self.ny) - Sf @ Sf.T

    def augment(self, p: Partition) -> Partition:
        """The plant seen by the synthesis: filtered paths moved behind the filter states."""
        Ef, Pn, Sf, Qn = self._selectors()
        w, a, b = self.bandwidth, Ef.shape[1], Sf.shape[1]
        n = p.n
        A = np.block([[p.A, p.B2 @ Ef, np.zeros((n, b))],
                      [np.zeros((a, n)), -w * np.eye(a), np.zeros((a, b))],
                      [w * Sf.T @ p.C2, w * Sf.T @ p.D22 @ Ef, -w * np.eye(b)]])
        return Partition(
            A=A,
            B1=np.vstack([p.B1, np.zeros((a, p.nw)), w * Sf.T @ p.D21]),
            B2=np.vstack([p.B2 @ Pn, w * Ef.T, w * Sf.T @ p.D22 @ Pn]),
            C1=np.hstack([p.C1, p.D12 @ Ef, np.zeros((p.nz, b))]),
            C2=np.hstack([Qn @ p.C2, Qn @ p.D22 @ Ef, Sf]),
            D11=p.D11, D12=p.D12 @ Pn, D21=Qn @ p.D21, D22=Qn @ p.D22 @ Pn)

    def wrap(self, K: control.StateSpace) -> control.StateSpace:
        """Implemented controller y -> u from a core controller yhat -> uc (augmented plant)."""
        Ef, Pn, Sf, Qn = self._selectors()
        w, a, b = self.bandwidth, Ef.shape[1], Sf.shape[1]
        AK, BK, CK, DK = (np.asarray(M, dtype=float) for M in (K.A, K.B, K.C, K.D))
        k = AK.shape[0]
        A = np.block([[AK, np.zeros((k, a)), BK @ Sf],
                      [w * Ef.T @ CK, -w * np.eye(a), w * Ef.T @ DK @ Sf],
                      [np.zeros((b, k)), np.zeros((b, a)), -w * np.eye(b)]])
        B = np.vstack([BK @ Qn, w * Ef.T @ DK @ Qn, w * Sf.T])
        C = np.hstack([Pn @ CK, Ef, Pn @ DK @ Sf])
        return control.StateSpace(A, B, C, Pn @ DK @ Qn)
