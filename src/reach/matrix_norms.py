"""Vectorised extreme singular values of batches of 3x3 matrices."""

from __future__ import annotations

import numpy as np

__all__ = [
    "LARGEST_ALLOWANCE",
    "largest_of_components",
    "largest_singular_value",
    "singular_extremes",
    "singular_extremes_of_components",
]

#: Relative allowance that makes the closed-form largest singular value an upper bound
#: (:func:`largest_of_components`: its error is at most about 2e-7 relative, the square root of
#: a rounding error where the two largest eigenvalues of ``M^T M`` nearly coincide).
LARGEST_ALLOWANCE = 1e-6


def singular_extremes(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An upper bound of the largest and a lower bound of the smallest singular value of 3x3
    matrices, shape (..., 3, 3) -> (...) twice.

    Vectorised closed forms (``numpy.linalg.svd`` loops over the batch in LAPACK and costs more
    than the rest of a pad); see :func:`singular_extremes_of_components` for the method and its
    rounding.
    """
    # Entry by entry rather than batched 3x3 products: several times faster on large batches.
    return singular_extremes_of_components(np.ascontiguousarray(np.moveaxis(M, (-2, -1), (0, 1))))


def largest_singular_value(M: np.ndarray) -> np.ndarray:
    """An upper bound of the spectral norm of 3x3 matrices, shape (..., 3, 3) -> (...)
    (:func:`largest_of_components`, without the smallest value's cofactors)."""
    return largest_of_components(np.ascontiguousarray(np.moveaxis(M, (-2, -1), (0, 1))))


def largest_of_components(m: np.ndarray) -> np.ndarray:
    """An upper bound of the largest singular value of matrices laid out components first,
    ``m[i, j, ...]``, shape (3, 3, ...) -> (...), within :data:`LARGEST_ALLOWANCE` of it.

    Derivation (``u`` the unit roundoff; first order in ``u``):

    1. Each matrix is scaled by a power of two (exact) so that its largest entry lies in
       ``[1/2, 1)``: no square or product below underflows or overflows. The result is scaled
       back.
    2. ``A = M^T M`` is formed entry by entry, within ``3 u |M|^T |M|`` per entry, so its
       largest eigenvalue ``lambda`` moves by at most ``3 u |M|_F^2 <= 9 u lambda`` (Weyl).
    3. With ``q = tr(A) / 3``, ``p = |A - q I|_F / sqrt(6)`` and ``B = (A - q I) / p``, the
       largest eigenvalue is ``q + 2 p cos(arccos(x) / 3)``, ``x = det(B) / 2``. The rounding of
       ``x`` is ``dx <= c u (1 + lambda / p)`` with a modest ``c`` (the entries of ``B`` are at
       most ``sqrt(6)`` in size; forming ``a_ii - q`` loses ``u lambda / p``). ``arccos`` has
       the modulus of continuity ``arccos(1 - h) <= pi sqrt(h / 2)``, the worst case at
       ``x = -1``, where the two largest eigenvalues coincide (the smallest root's at ``x = 1``
       is why the smallest value is not taken from the cubic). So the root moves by at most
       ``2 p (pi / 3) sqrt(dx / 2)``, with ``p <= lambda`` at most ``2.1 sqrt(c u) sqrt(2)
       lambda``: with ``c = 100``, ``3.2e-7`` of ``lambda``, ``1.6e-7`` of the singular value.
       The other roundings (``q``, ``p``, ``cos``) are a few ``u``.
    4. So ``sqrt(lambda_computed) (1 + LARGEST_ALLOWANCE)`` is an upper bound with a margin of
       about 6 over step 3's estimate. Against exact rational arithmetic (the characteristic
       polynomial of ``M^T M`` in fractions, adversarial families with the two largest
       singular values split by ``1e-10`` to ``1e-6``) the worst error measured was
       ``4.4e-9``. Non-finite entries give NaN.
    """
    scale = _exponent(m)
    sigma = np.sqrt(np.maximum(_largest_eigenvalue(_gram(np.ldexp(m, -scale))), 0.0))
    return np.ldexp(sigma * (1.0 + LARGEST_ALLOWANCE), scale)


def _exponent(m: np.ndarray) -> np.ndarray:
    """The power of two that brings each matrix's largest entry into ``[1/2, 1)`` (0 for a zero
    or non-finite matrix), shape (...) of ``m[i, j, ...]``."""
    largest = np.abs(m).max(axis=(0, 1))
    _, exponent = np.frexp(np.where(np.isfinite(largest), largest, 0.0))
    return exponent


def singular_extremes_of_components(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`singular_extremes` of matrices laid out components first, ``m[i, j, ...]``, shape
    (3, 3, ...) -> (...) twice (no transposed copy of a large batch).

    Method:

    1. ``sigma_max``: the upper bound of :func:`largest_of_components`. The matrices are scaled
       by a power of two as there, which changes no ratio below.
    2. ``sigma_min`` without the cubic's smallest root: the singular values of the adjugate
       ``adj M`` are the pairwise products ``sigma_i sigma_j`` (``adj M = det(M) M^-1`` where
       ``M`` is invertible, and by continuity), so its largest is ``sigma_max sigma_mid`` and
       ``sigma_min = |det M| / sigma_max(adj M)`` exactly (0 where ``adj M = 0``, that is rank
       at most one).
    3. Rounding: ``det M = sum_j m_0j C_0j`` from the cofactors ``C``; each cofactor is a
       difference of two products ``a d - b c``, so each rounded cofactor is within
       ``2 u (|a d| + |b c|)`` and ``|fl(det) - det| <= 5 u sum_j |m_0j| (|a d| + |b c|)_0j``
       with ``u`` the unit roundoff (first order; :data:`_DET_ROUNDING` takes 16 ``u``). That
       error is taken off ``|det|``, and the denominator is the upper bound of step 1 for the
       rounded cofactors plus their rounding (Weyl: ``|dC|_2 <= |dC|_F``). So the returned
       ``sigma_min`` is never above the exact value, and below it by at most
       :data:`LARGEST_ALLOWANCE` of it plus the cancellation in the cofactors, about
       ``u sigma_max^2 / sigma_mid``; where that exceeds ``sigma_min`` the value is 0. The
       small end errs low, which every caller (a rank-two floor, a lower bound) takes the safe
       way.
    """
    scale = _exponent(m)
    m = np.ldexp(m, -scale)
    big = largest_of_components(m)
    # Cofactors C_ij (components first), adj M = C^T: its Gram matrix has the same eigenvalues
    # as C^T C, so the layout of C is the one _gram reads.
    c = np.empty_like(m)
    magnitude = np.empty_like(m)  # |a d| + |b c| of each cofactor, for its rounding
    for i in range(3):
        i1, i2 = (i + 1) % 3, (i + 2) % 3
        for j in range(3):
            j1, j2 = (j + 1) % 3, (j + 2) % 3
            first, second = m[i1, j1] * m[i2, j2], m[i1, j2] * m[i2, j1]
            c[i, j] = first - second  # the cyclic order carries the sign (-1)^(i+j)
            magnitude[i, j] = np.abs(first) + np.abs(second)
    det = m[0, 0] * c[0, 0] + m[0, 1] * c[0, 1] + m[0, 2] * c[0, 2]
    det_error = _DET_ROUNDING * (np.abs(m[0]) * magnitude[0]).sum(axis=0)
    # sigma_max(C) of the rounded cofactors, raised by their rounding (Weyl: |dC|_2 <= |dC|_F).
    adj_big = largest_of_components(c) + _DET_ROUNDING * np.sqrt((magnitude**2).sum(axis=(0, 1)))
    numerator = np.maximum(np.abs(det) - det_error, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        small = np.where(adj_big > 0, numerator / adj_big, 0.0)
    return np.ldexp(big, scale), np.ldexp(np.minimum(small, big), scale)


#: Relative rounding allowance of a cofactor expansion, 16 unit roundoffs (step 3 above needs 5).
_DET_ROUNDING = 16.0 * np.finfo(float).eps / 2.0


def _gram(m: np.ndarray) -> tuple[np.ndarray, ...]:
    """The six entries ``A_00, A_11, A_22, A_01, A_02, A_12`` of ``A = M^T M``."""

    def entry(a: int, b: int) -> np.ndarray:
        return m[0, a] * m[0, b] + m[1, a] * m[1, b] + m[2, a] * m[2, b]

    return entry(0, 0), entry(1, 1), entry(2, 2), entry(0, 1), entry(0, 2), entry(1, 2)


def _largest_eigenvalue(a: tuple[np.ndarray, ...]) -> np.ndarray:
    """Largest eigenvalue of symmetric 3x3 matrices given by their six entries (the
    trigonometric solution of the characteristic cubic)."""
    a00, a11, a22, a01, a02, a12 = a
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
    phi = np.arccos(np.clip(det / 2.0, -1.0, 1.0)) / 3.0
    return q + 2.0 * p * np.cos(phi)
