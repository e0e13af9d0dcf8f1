"""Closed-form extreme singular values (rgocp.reach.matrix_norms) against numpy's SVD."""

import numpy as np

from rgocp.reach.matrix_norms import singular_extremes, singular_extremes_of_components


def test_extremes_match_the_svd_in_both_layouts():
    rng = np.random.default_rng(0)
    M = rng.normal(size=(4, 500, 3, 3))
    M[0, :100] = 2.0 * np.eye(3)  # repeated singular values: p = 0 in the closed form
    M[0, 100:200] = 0.0
    M[1] = M[1] @ np.diag([1.0, 1.0, 1e-3])  # one small singular value
    exact = np.linalg.svd(M, compute_uv=False)
    big, small = singular_extremes(M)
    scale = exact[..., 0]
    assert np.all(np.abs(big - exact[..., 0]) <= 1e-12 * np.maximum(scale, 1.0))
    assert np.all(np.abs(small - exact[..., 2]) <= 1e-7 * np.maximum(scale, 1.0))
    again = singular_extremes_of_components(np.moveaxis(M, (-2, -1), (0, 1)))
    np.testing.assert_array_equal(again[0], big)
    np.testing.assert_array_equal(again[1], small)
