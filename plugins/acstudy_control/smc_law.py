"""The switching terms of controller "smc" and their gains, per sliding variable s_i.

With the equivalent control cancelling the model, ds/dt = v + Delta with |Delta| <= D (the
stated bound: model error plus the disturbances' effect). Two chattering-free terms v:

- boundary layer (Slotine & Li 1991, ch. 7): v = -K sat(s / phi), K = D + eta. Outside the
  layer s ds/dt <= -eta |s|, so |s| reaches phi within (|s(0)| - phi) / eta; inside it
  ds/dt = -s / tau + Delta with tau = phi / K, so |s| stays below tau D < phi.
- super-twisting (Levant 1993): v = -k1 |s|^1/2 sign(s) + nu, dnu/dt = -k2 sign(s), which for
  |dDelta/dt| <= L drives s and ds/dt to zero in finite time; gains k2 = 2 L and
  k1^2 = 4 L (k2 + L) / (k2 - L) = 12 L, Levant's sufficient condition.

Sampled at h (the law is evaluated once per sample and held): the layer needs h <= tau / 2
(inside it s_{k+1} = (1 - h / tau) s_k, no sign alternation); the super-twisting sliding set
shrinks to |s| = O(h^2).

The terms are CasADi expressions (``term``, ``advance``) of the compiled law
(:mod:`acstudy_control.smc`); ``start`` gives the bumpless initial state in numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class SurfaceGains:
    """Per sliding variable: pole lambda (1/s), bound D and margin eta (unit/s), switching
    gain K = D + eta, layer phi = K tau (unit); rate bound L (unit/s^2, NaN without), k1, k2."""

    pole: np.ndarray
    bound: np.ndarray
    margin: np.ndarray
    gain: np.ndarray
    layer: np.ndarray
    rate_bound: np.ndarray
    k1: np.ndarray
    k2: np.ndarray


def surface_gains(pole, bound, margin, layer_time, rate_bound=None) -> SurfaceGains:
    """The gains from the stated bounds (see the module docstring)."""
    pole, bound, margin, layer_time = (np.asarray(v, dtype=float)
                                       for v in (pole, bound, margin, layer_time))
    gain = bound + margin
    L = np.full(len(pole), np.nan) if rate_bound is None else np.asarray(rate_bound, float)
    k2 = 2.0 * L
    k1 = np.sqrt(4.0 * L * (k2 + L) / (k2 - L))
    return SurfaceGains(pole, bound, margin, gain, gain * layer_time, L, k1, k2)


class BoundaryLayer:
    """v = -K sat(s / phi)."""

    def __init__(self, gains: SurfaceGains):
        self.gain, self.layer = gains.gain, gains.layer

    def start(self, v0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(s, nu) at which v = v0 (inside the layer; no nu), for a bumpless start."""
        return -np.asarray(v0) * self.layer / self.gain, np.zeros(len(self.gain))

    def constants(self) -> np.ndarray:
        """The gains the compiled law takes: (K, phi) per surface."""
        return np.concatenate([self.gain, self.layer])

    @staticmethod
    def term(s: ca.SX, nu: ca.SX, constants: ca.SX) -> ca.SX:
        q = s.numel()
        gain, layer = constants[:q], constants[q:]
        return -gain * ca.fmin(ca.fmax(s / layer, -1.0), 1.0)

    @staticmethod
    def advance(nu: ca.SX, s: ca.SX, h: ca.SX, constants: ca.SX) -> ca.SX:
        """Memoryless: nothing to integrate."""
        return nu

    @staticmethod
    def on_surface(sigma: ca.SX, nu: ca.SX, e: ca.SX, pole: ca.SX,
                   constants: ca.SX) -> tuple[ca.SX, ca.SX]:
        """(sigma, nu) after a bumpless start that also takes up the error e: v must grow by
        lambda e, so s moves by -lambda e phi / K (inside the layer) and sigma by that less e,
        over lambda."""
        q = e.numel()
        gain, layer = constants[:q], constants[q:]
        return sigma - e / pole - e * layer / gain, nu


class SuperTwisting:
    """v = -k1 |s|^1/2 sign(s) + nu, nu_{k+1} = nu_k - h k2 sign(s_k)."""

    def __init__(self, gains: SurfaceGains):
        if not np.all(np.isfinite(gains.k1)):
            raise ValueError("super-twisting needs model_error_rate for every surface")
        self.k1, self.k2 = gains.k1, gains.k2

    def start(self, v0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Starts with nu = v0 and s = 0 (bumpless)."""
        return np.zeros(len(self.k1)), np.array(v0, dtype=float)

    def constants(self) -> np.ndarray:
        """The gains the compiled law takes: (k1, k2) per surface."""
        return np.concatenate([self.k1, self.k2])

    @staticmethod
    def term(s: ca.SX, nu: ca.SX, constants: ca.SX) -> ca.SX:
        k1 = constants[:s.numel()]
        return -k1 * ca.sqrt(ca.fabs(s)) * ca.sign(s) + nu

    @staticmethod
    def advance(nu: ca.SX, s: ca.SX, h: ca.SX, constants: ca.SX) -> ca.SX:
        k2 = constants[s.numel():]
        return nu - h * k2 * ca.sign(s)

    @staticmethod
    def on_surface(sigma: ca.SX, nu: ca.SX, e: ca.SX, pole: ca.SX,
                   constants: ca.SX) -> tuple[ca.SX, ca.SX]:
        """(sigma, nu) after a bumpless start that also takes up the error e: s stays 0
        (sigma less e / lambda) and nu grows by lambda e."""
        return sigma - e / pole, nu + pole * e
