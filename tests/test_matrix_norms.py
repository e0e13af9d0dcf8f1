"""Closed-form extreme singular values (rgocp.reach.matrix_norms) against numpy's SVD."""

import numpy as np
from scipy.spatial.transform import Rotation

from rgocp.reach.matrix_norms import (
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
    assert np.all(np.abs(big - exact[..., 0]) <= 1e-12 * scale)
    # A lower bound within 1e-12 of its value (the denominator's allowance), to rounding.
    assert np.all(small <= exact[..., 2] + 1e-14 * scale)
    assert np.all(exact[..., 2] - small <= 1e-11 * exact[..., 2] + 1e-13 * scale)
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
    # the exact value, and below it by at most the cofactors' cancellation, about
    # u sigma_max^2 / sigma_mid (u the unit roundoff; then 0, never a false floor).
    assert np.all(small <= exact[:, 2] + 1e-14 * exact[:, 0])
    u = np.finfo(float).eps / 2.0
    assert np.all(
        exact[:, 2] - small <= 64 * u * exact[:, 0] ** 2 / exact[:, 1] + 1e-14 * exact[:, 0]
    )
    assert abs(small[0] - 4.5e-8) <= 1e-12
