"""Vectorised extreme singular values of batches of 3x3 matrices."""

from __future__ import annotations

import numpy as np

__all__ = ["singular_extremes"]


def singular_extremes(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Largest and smallest singular values of 3x3 matrices, shape (..., 3, 3) -> (...) twice.

    Closed-form eigenvalues of ``M^T M`` (the trigonometric solution of the characteristic
    cubic), vectorised: ``numpy.linalg.svd`` loops over the batch in LAPACK and costs more than
    the rest of the pad. The rounding error, about 1e-15 relative to ``|M|^2``, is far below
    ``rgocp.reach.lifted.SENSITIVITY_ALLOWANCE``. For the smallest value the error is about
    ``1e-7 |M|`` when it is small (the square root of a rounding error of its square).
    """
    A = np.swapaxes(M, -1, -2) @ M
    q = np.trace(A, axis1=-2, axis2=-1) / 3.0
    off = A[..., 0, 1] ** 2 + A[..., 0, 2] ** 2 + A[..., 1, 2] ** 2
    diag = (A[..., 0, 0] - q) ** 2 + (A[..., 1, 1] - q) ** 2 + (A[..., 2, 2] - q) ** 2
    p = np.sqrt((diag + 2.0 * off) / 6.0)
    safe = np.where(p > 0, p, 1.0)[..., None, None]
    B = (A - q[..., None, None] * np.eye(3)) / safe
    det = (
        B[..., 0, 0] * (B[..., 1, 1] * B[..., 2, 2] - B[..., 1, 2] * B[..., 2, 1])
        - B[..., 0, 1] * (B[..., 1, 0] * B[..., 2, 2] - B[..., 1, 2] * B[..., 2, 0])
        + B[..., 0, 2] * (B[..., 1, 0] * B[..., 2, 1] - B[..., 1, 1] * B[..., 2, 0])
    )
    half_det = np.clip(det / 2.0, -1.0, 1.0)
    phi = np.arccos(half_det) / 3.0
    largest = q + 2.0 * p * np.cos(phi)
    smallest = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    return np.sqrt(np.maximum(largest, 0.0)), np.sqrt(np.maximum(smallest, 0.0))
