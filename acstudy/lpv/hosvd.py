"""Higher-order SVD pieces: mode-n unfolding, n-mode products, truncated mode bases."""

from __future__ import annotations

import numpy as np


def unfold(tensor: np.ndarray, mode: int) -> np.ndarray:
    """Mode-``mode`` unfolding: (I_mode, product of the other dimensions)."""
    return np.moveaxis(tensor, mode, 0).reshape(tensor.shape[mode], -1)


def mode_product(tensor: np.ndarray, matrix: np.ndarray, mode: int) -> np.ndarray:
    """``tensor x_mode matrix``: contracts dimension ``mode`` (size I) with ``matrix`` (J, I)."""
    return np.moveaxis(np.tensordot(matrix, tensor, axes=(1, mode)), 0, mode)


def mode_svd(tensor: np.ndarray, mode: int) -> tuple[np.ndarray, np.ndarray]:
    """Left singular vectors (I_mode, k) and raw singular values (k,) of the unfolding; each
    vector's sign makes its largest-magnitude entry positive (an SVD's signs are arbitrary and
    differ between LAPACK builds)."""
    U, s, _ = np.linalg.svd(unfold(tensor, mode), full_matrices=False)
    return U * np.sign(U[np.abs(U).argmax(axis=0), np.arange(U.shape[1])]), s


def truncation_rank(singular_values: np.ndarray, tol: float) -> int:
    """Number of singular values above ``tol`` times the largest (at least 1)."""
    if singular_values.size == 0 or singular_values[0] == 0.0:
        return 1
    return max(1, int(np.sum(singular_values > tol * singular_values[0])))


def ones_constrained_basis(tensor: np.ndarray, mode: int, rank: int) -> np.ndarray:
    """Orthonormal (I_mode, rank) basis containing the constant vector that best fits the
    unfolding: the normalized ones vector plus the ``rank - 1`` leading left singular vectors
    of the unfolding with its mean over the mode removed."""
    X = unfold(tensor, mode)
    size = X.shape[0]
    ones = np.full((size, 1), 1.0 / np.sqrt(size))
    if rank == 1:
        return ones
    U, _, _ = np.linalg.svd(X - ones @ (ones.T @ X), full_matrices=False)
    return np.hstack([ones, U[:, :rank - 1]])
