"""LPV models: grid LPV, tensor-product (TP) model transformation, convex polytopes.

- :class:`GridLPV`: system matrices sampled on a rectangular scheduling grid, interpolated
  (linear or cubic) inside the box, frozen LTI systems, resampling, npz + json storage.
- :func:`tp_transform` -> :class:`TPModel`: HOSVD per scheduling dimension, convex hull
  manipulation (:mod:`acstudy.lpv.hulls`), vertex systems and 1-D weighting functions.
- :class:`SystemMatrices`: one LTI system's matrices (unpacks as A, B, C, D).
- :func:`product_weights`: tensor-product weights at one point (TP weights; multilinear
  interpolation weights with identity weight matrices).
- :func:`reduce_grid`: pointwise balanced reduction into output coordinates (the same state
  coordinates at every grid point).
- :func:`simulate` -> :class:`LPVResponse`: time response of any of them along a scheduling
  trajectory (exact matrix exponential per sample, stiff-safe).
- :mod:`acstudy.lpv.storage`: atomic npz + json files (never pickle).
"""

from acstudy.lpv.grid import GridLPV
from acstudy.lpv.hulls import HULLS
from acstudy.lpv.interpolation import METHODS, product_weights
from acstudy.lpv.matrices import Dimensions, SystemMatrices
from acstudy.lpv.reduction import ReductionError, reduce_grid, reduce_system
from acstudy.lpv.simulate import LPVResponse, LPVSystem, simulate
from acstudy.lpv.tpmodel import TPError, TPModel, tp_transform

__all__ = ["Dimensions", "GridLPV", "HULLS", "LPVResponse", "LPVSystem", "METHODS",
           "ReductionError", "SystemMatrices", "TPError", "TPModel", "product_weights", "reduce_grid",
           "reduce_system", "simulate", "tp_transform"]
