"""Vectorised extreme singular values of batches of 3x3 matrices."""

from __future__ import annotations

import numpy as np

__all__ = ["singular_extremes", "singular_extremes_of_components"]


def singular_extremes(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Largest and smallest singular values of 3x3 matrices, shape (..., 3, 3) -> (...) twice.

    Closed-form eigenvalues of ``M^T M`` (the trigonometric solution of the characteristic
    cubic), vectorised: ``numpy.linalg.svd`` loops over the batch in LAPACK and costs more than
    the rest of the pad. The rounding error, about 1e-15 relative to ``|M|^2``, is far below
    ``rgocp.reach.lifted.SENSITIVITY_ALLOWANCE``. For the smallest value the error is about
    ``1e-7 |M|`` when it is small (the square root of a rounding error of its square).
    """
    # The six entries of the symmetric A = M^T M, each a long vector over the batch (entry by
    # entry rather than batched 3x3 products: several times faster on large batches).
    return singular_extremes_of_components(np.ascontiguousarray(np.moveaxis(M, (-2, -1), (0, 1))))


def singular_extremes_of_components(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`singular_extremes` of matrices laid out components first, ``m[i, j, ...]``
    shape (3, 3, ...) -> (...) twice (no transposed copy of a large batch)."""

    def gram(a: int, b: int) -> np.ndarray:
        return m[0, a] * m[0, b] + m[1, a] * m[1, b] + m[2, a] * m[2, b]

    a00, a11, a22 = gram(0, 0), gram(1, 1), gram(2, 2)
    a01, a02, a12 = gram(0, 1), gram(0, 2), gram(1, 2)
    q = (a00 + a11 + a22) / 3.0
    a00, a11, a22 = a00 - q, a11 - q, a22 - q
    p = np.sqrt(
        (a00 * a00 + a11 * a11 + a22 * a22 + 2.0 * (a01 * a01 + a02 * a02 + a12 * a12)) / 6.0
    )
    safe = np.where(p > 0, p, 1.0)
    # The symmetric B = (A - q I) / p and its determinant.
    b00, b11, b22, b01, b02, b12 = (x / safe for x in (a00, a11, a22, a01, a02, a12))
    det = (
        b00 * (b11 * b22 - b12 * b12)
        - b01 * (b01 * b22 - b12 * b02)
        + b02 * (b01 * b12 - b11 * b02)
    )
    half_det = np.clip(det / 2.0, -1.0, 1.0)
    phi = np.arccos(half_det) / 3.0
    largest = q + 2.0 * p * np.cos(phi)
    smallest = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    return np.sqrt(np.maximum(largest, 0.0)), np.sqrt(np.maximum(smallest, 0.0))
