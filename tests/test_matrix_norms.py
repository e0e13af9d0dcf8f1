"""Closed-form extreme singular values (rgocp.reach.matrix_norms) against numpy's SVD."""

import numpy as np
from scipy.spatial.transform import Rotation

from rgocp.reach.matrix_norms import (
    LARGEST_ALLOWANCE,
    largest_of_components,
    largest_singular_value,
    singular_extremes,
    singular_extremes_of_components,
)


def _designed(sigmas: np.ndarray, seed: int) -> np.ndarray:
    """U diag(sigma) V^T with random rotations U, V, shape (n, 3, 3)."""
    n = len(sigmas)
    U = Rotation.random(n, random_state=seed).as_matrix()
    V = Rotation.random(n, random_state=seed + 1).as_matrix()
    return U @ (sigmas[:, :, None] * np.swapaxes(V, 1, 2))


def test_extremes_match_the_svd_in_both_layouts():
    rng = np.random.default_rng(0)
    M = rng.normal(size=(4, 500, 3, 3))
    M[0, :100] = 2.0 * np.eye(3)  # repeated singular values: p = 0 in the closed form
    M[0, 100:200] = 0.0
    M[1] = M[1] @ np.diag([1.0, 1.0, 1e-3])  # one small singular value
    M[2, :100] = np.outer([1.0, 2.0, 3.0], [0.5, -1.0, 2.0])  # rank one: sigma_min = 0
    exact = np.linalg.svd(M, compute_uv=False)
    big, small = singular_extremes(M)
    scale = np.maximum(exact[..., 0], 1.0)
    # Bounds within their allowance (LARGEST_ALLOWANCE), to the SVD's own rounding.
    assert np.all(big >= exact[..., 0] * (1 - 1e-14))
    assert np.all(big - exact[..., 0] <= 1.1 * LARGEST_ALLOWANCE * exact[..., 0])
    assert np.all(small <= exact[..., 2] + 1e-14 * scale)
    assert np.all(exact[..., 2] - small <= 2.1 * LARGEST_ALLOWANCE * exact[..., 2] + 1e-13 * scale)
    np.testing.assert_array_equal(largest_singular_value(M), big)
    components = np.moveaxis(M, (-2, -1), (0, 1))
    again = singular_extremes_of_components(components)
    np.testing.assert_array_equal(again[0], big)
    np.testing.assert_array_equal(again[1], small)
    np.testing.assert_array_equal(largest_of_components(components), big)


def test_two_tiny_singular_values_keep_the_smallest_a_lower_bound():
    # The cubic's smallest root lost half its digits here: sigma = (0.24, 3e-5, 4.5e-8) came out
    # as 2.1e-5, above the middle value's order (a rank-two floor claimed for a nearly
    # rank-one sensitivity). The adjugate identity keeps it within rounding of |M|.
    rng = np.random.default_rng(1)
    n = 20000
    sigmas = np.column_stack(
        [
            rng.uniform(0.1, 10.0, n),
            10.0 ** rng.uniform(-9, -2, n),
            10.0 ** rng.uniform(-12, -5, n),
        ]
    )
    sigmas[:, 1:] *= sigmas[:, :1]
    sigmas = -np.sort(-sigmas, axis=1)
    sigmas[0] = [0.24, 3e-5, 4.5e-8]
    M = _designed(sigmas, seed=2)
    exact = np.linalg.svd(M, compute_uv=False)
    _, small = singular_extremes(M)
    # numpy's SVD is accurate to a few rounding units of sigma_max. The bound is never above
    # the exact value, and below it by at most its allowance plus the cofactors' cancellation,
    # about u sigma_max^2 / sigma_mid (u the unit roundoff; then 0, never a false floor).
    assert np.all(small <= exact[:, 2] + 1e-14 * exact[:, 0])
    u = np.finfo(float).eps / 2.0
    room = 64 * u * exact[:, 0] ** 2 / exact[:, 1] + 2.1 * LARGEST_ALLOWANCE * exact[:, 2]
    assert np.all(exact[:, 2] - small <= room + 1e-14 * exact[:, 0])
    assert 4.5e-8 * (1 - 3 * LARGEST_ALLOWANCE) <= small[0] <= 4.5e-8


def test_near_pairs_and_extreme_scales_keep_both_bounds():
    # Found by an independent review with exact rational arithmetic: where the two largest
    # eigenvalues of M^T M nearly coincide the cubic's largest root loses half its digits
    # (arccos at -1), which the old 1e-12 allowance did not cover (sigma_max 5e-10 low on the
    # first, sigma_min 5e-10 high on the second through its denominator); without scaling,
    # squares underflowed at 1e-41 (sigma_min 73 % high) and 1e-82 (sigma_max 35 % low).
    # Diagonal matrices: the exact singular values are their entries.
    cases = [
        (1.0, 0.999999999, 0.5),
        (1.0, 0.5000000005, 0.5),
        (1e-41, 1e-41, 1e-44),
        (1e-82, 5e-83, 1e-85),
        (1e150, 1e150 * (1 - 1e-9), 1e147),
    ]
    exact = np.array(cases)
    M = np.stack([np.diag(c) for c in cases])
    big, small = singular_extremes(M)
    assert np.all(big >= exact[:, 0]) and np.all(small <= exact[:, 2])
    assert np.all(big <= exact[:, 0] * (1 + 1.1 * LARGEST_ALLOWANCE))
    assert np.all(small >= exact[:, 2] * (1 - 2.1 * LARGEST_ALLOWANCE))
    # The same splits rotated, against numpy's SVD (accurate to rounding here).
    rng = np.random.default_rng(4)
    n = 4000
    split = 10.0 ** rng.uniform(-10, -6, n)
    s = np.column_stack([np.ones(n), 1 - split, np.full(n, 0.3)])
    s[n // 2 :] = np.column_stack(
        [np.ones(n // 2), 0.3 * (1 + split[n // 2 :]), np.full(n // 2, 0.3)]
    )
    R = _designed(s, seed=5)
    truth = np.linalg.svd(R, compute_uv=False)
    big, small = singular_extremes(R)
    assert np.all(big >= truth[:, 0] * (1 - 1e-14))
    assert np.all(small <= truth[:, 2] * (1 + 1e-14))
