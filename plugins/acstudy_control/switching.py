"""The partition of a scheduling box into overlapping subsets along one signal, its hysteresis
switching surfaces, and the run-time selector.

Subsets i = 0..S-1 are boxes equal to the whole box except along signal k, where subset i is
[a_i, b_i] with a_0 = box lower, b_{S-1} = box upper and a_{i+1} < b_i (neighbours overlap,
nothing else does). In the overlap (a_{i+1}, b_i) with middle m_i the controller switches up,
i -> i+1, when p_k rises above m_i + h (b_i - a_{i+1}) / 2, and down, i+1 -> i, when p_k falls
below m_i - h (b_i - a_{i+1}) / 2 (hysteresis fraction h in [0, 1]). Subset i is thus active on
its switching interval [down_i, up_i], inside [a_i, b_i].
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np


class SubsetChain:
    """Subsets along signal ``signal`` of the box ``bounds`` (name -> (lower, upper)); raises
    ValueError with what is wrong."""

    def __init__(self, bounds: Mapping[str, tuple[float, float]],
                 subsets: Sequence[Mapping[str, tuple[float, float]]], hysteresis: float):
        self.names = tuple(bounds)
        varying = {name for s in subsets for name, iv in s.items()
                   if name not in bounds or tuple(iv) != tuple(bounds[name])}
        unknown = sorted(n for s in subsets for n in s if n not in bounds)
        if unknown:
            raise ValueError(f"subsets name {unknown}, which are not scheduling signals "
                             f"({', '.join(self.names)})")
        if len(varying) > 1:
            raise ValueError(f"subsets must differ along one scheduling signal, they differ "
                             f"along {sorted(varying)}")
        self.signal = varying.pop() if varying else self.names[0]
        self.index = self.names.index(self.signal)
        lo, hi = bounds[self.signal]
        iv = [tuple(float(v) for v in s.get(self.signal, (lo, hi))) for s in subsets]
        for a, b in iv:
            if not lo <= a < b <= hi:
                raise ValueError(f"subset interval [{a:g}, {b:g}] of {self.signal} must be "
                                 f"increasing and inside the box [{lo:g}, {hi:g}]")
        if iv[0][0] != lo or iv[-1][1] != hi:
            raise ValueError(f"the subsets must cover {self.signal} [{lo:g}, {hi:g}], they "
                             f"cover [{iv[0][0]:g}, {iv[-1][1]:g}]")
        for i in range(len(iv) - 1):
            if not (iv[i][0] < iv[i + 1][0] < iv[i][1] < iv[i + 1][1]):
                raise ValueError(f"subsets {i + 1} and {i + 2} ({self.signal} {list(iv[i])} "
                                 f"and {list(iv[i + 1])}) must overlap and be in order")
            if i + 2 < len(iv) and iv[i + 2][0] < iv[i][1]:
                raise ValueError(f"subset {i + 3} overlaps subset {i + 1}: only neighbours "
                                 "may overlap")
        self.intervals = iv
        self.boxes = [{**{n: tuple(map(float, bounds[n])) for n in self.names},
                       self.signal: v} for v in iv]
        up, down = [hi] * len(iv), [lo] * len(iv)
        for i in range(len(iv) - 1):
            middle, half = (iv[i + 1][0] + iv[i][1]) / 2, hysteresis * (iv[i][1] - iv[i + 1][0]) / 2
            up[i], down[i + 1] = middle + half, middle - half
        self.up, self.down = np.array(up), np.array(down)

    def surfaces(self) -> list[tuple[int, int, np.ndarray, np.ndarray]]:
        """(source, target, lower, upper) of every switching surface (boxes with lower =
        upper along the switching signal)."""
        out = []
        for i in range(len(self.intervals) - 1):
            for source, target, at in ((i, i + 1, self.up[i]), (i + 1, i, self.down[i + 1])):
                lower = np.array([self.boxes[i][n][0] for n in self.names])
                upper = np.array([self.boxes[i][n][1] for n in self.names])
                lower[self.index] = upper[self.index] = at
                out.append((source, target, lower, upper))
        return out


class HysteresisSelector:
    """The active subset of a ``SubsetChain``: leaves subset i up when p_k > up_i and down when
    p_k < down_i, one neighbour per switch, at most one switch per ``dwell_steps`` samples."""

    def __init__(self, chain: SubsetChain, dwell_steps: int):
        self.chain, self.dwell = chain, int(dwell_steps)
        self.active, self.switch, self._since = 0, 0, 0
        # plain floats: update runs at every sample
        self._index, self._up, self._down = chain.index, chain.up.tolist(), chain.down.tolist()

    def reset(self, p: Sequence[float]) -> int:
        """The subset whose switching interval contains p_k (the lower one where two do)."""
        value = float(p[self._index])
        inside = [i for i, (lo, hi) in enumerate(zip(self._down, self._up)) if lo <= value <= hi]
        self.active = inside[0] if inside else (0 if value < self._down[0]
                                                else len(self._up) - 1)
        self.switch, self._since = 0, self.dwell
        return self.active

    def update(self, p: Sequence[float]) -> int:
        """The active subset at p; ``switch`` is +1 (up), -1 (down) or 0 for this sample."""
        value, i = float(p[self._index]), self.active
        self._since += 1
        self.switch = 0
        if self._since >= self.dwell:
            if value > self._up[i] and i + 1 < len(self._up):
                self.switch = 1
            elif value < self._down[i] and i > 0:
                self.switch = -1
        if self.switch:
            self.active, self._since = i + self.switch, 0
        return self.active
