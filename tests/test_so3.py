"""SO(3) maps: round trips, accuracy near 0 and pi, metric axioms, validation."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from rgocp import InvalidInputError
from rgocp.geometry import so3

unit = st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda v: 0.1 < np.linalg.norm(v))
angles = st.floats(0.0, np.pi)


def rotvec(direction, angle):
    direction = np.asarray(direction, dtype=float)
    return angle * direction / np.linalg.norm(direction)


@given(unit, angles)
def test_log_inverts_exp_on_the_closed_ball(direction, angle):
    w = rotvec(direction, angle)
    back = so3.log(so3.exp(w))
    if angle < np.pi - 1e-9:
        np.testing.assert_allclose(back, w, atol=1e-9)
    else:  # at angle pi, w and -w are both logarithms
        assert min(np.abs(back - w).max(), np.abs(back + w).max()) < 1e-9


@given(unit, angles)
def test_exp_matches_scipy_and_is_a_rotation(direction, angle):
    w = rotvec(direction, angle)
    R = so3.exp(w)
    np.testing.assert_allclose(R, Rotation.from_rotvec(w).as_matrix(), atol=1e-14)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)


@pytest.mark.parametrize(
    "angle", [0.0, 1e-15, 1e-9, 1e-6, 1e-3, 1.0, np.pi - 1e-3, np.pi - 1e-6, np.pi - 1e-9, np.pi]
)
def test_log_accurate_near_zero_and_pi(angle):
    rng = np.random.default_rng(3)
    directions = rng.normal(size=(200, 3))
    w = angle * directions / np.linalg.norm(directions, axis=1, keepdims=True)
    # Matrices from scipy, independently of our exp.
    back = so3.log(Rotation.from_rotvec(w).as_matrix())
    error = np.minimum(np.abs(back - w).max(axis=1), np.abs(back + w).max(axis=1))
    if angle < np.pi - 1e-6:
        error = np.abs(back - w).max(axis=1)
    assert error.max() < 1e-9
    np.testing.assert_allclose(np.linalg.norm(back, axis=1), angle, atol=1e-12)


def test_batched_shapes_and_hat_vee():
    w = np.random.default_rng(0).normal(size=(4, 5, 3))
    W = so3.hat(w)
    assert W.shape == (4, 5, 3, 3)
    np.testing.assert_allclose(W, -np.swapaxes(W, -1, -2))
    v = np.random.default_rng(1).normal(size=(4, 5, 3))
    np.testing.assert_allclose((W @ v[..., None])[..., 0], np.cross(w, v), atol=1e-14)
    np.testing.assert_allclose(so3.vee(W), w)
    assert so3.exp(w).shape == (4, 5, 3, 3)
    assert so3.log(so3.exp(w)).shape == (4, 5, 3)
    assert so3.distance(so3.exp(w), np.eye(3)).shape == (4, 5)


def test_accepts_scipy_rotation():
    R = Rotation.from_rotvec([[0.1, 0.2, 0.3], [0.0, -1.0, 0.5]])
    np.testing.assert_allclose(so3.log(R), R.as_rotvec(), atol=1e-14)
    relative_angle = np.linalg.norm((R[0].inv() * R[1]).as_rotvec())
    np.testing.assert_allclose(so3.distance(R[0], R[1]), relative_angle, atol=1e-14)


rotations = st.integers(0, 2**32 - 1).map(lambda s: Rotation.random(random_state=s).as_matrix())


@settings(max_examples=60)
@given(rotations, rotations, rotations)
def test_distance_is_a_bi_invariant_metric(A, B, C):
    dab, dba = so3.distance(A, B), so3.distance(B, A)
    assert so3.distance(A, A) < 1e-7  # arccos-free, but trace rounding still costs ~1e-8
    assert dab == pytest.approx(dba, abs=1e-12)
    assert so3.distance(A, C) <= dab + so3.distance(B, C) + 1e-12
    assert 0.0 <= dab <= np.pi
    # the rotation angle of A^T B, independently through scipy
    assert dab == pytest.approx(np.linalg.norm(Rotation.from_matrix(A.T @ B).as_rotvec()), abs=1e-9)
    assert so3.distance(C @ A, C @ B) == pytest.approx(dab, abs=1e-12)
    assert so3.distance(A @ C, B @ C) == pytest.approx(dab, abs=1e-12)


@pytest.mark.parametrize(
    ("call", "fragment"),
    [
        (lambda: so3.hat([1.0, 2.0]), "`w` to have shape (..., 3,), got (2,)"),
        (lambda: so3.vee(np.zeros((3, 2))), "`W` to have shape (..., 3, 3), got (3, 2)"),
        (lambda: so3.exp([np.nan, 0.0, 0.0]), "`w` to be finite"),
        (lambda: so3.log(2 * np.eye(3)), "`R` to be orthonormal"),
        (lambda: so3.log(np.diag([1.0, 1.0, -1.0])), "`R` to be a rotation"),
        (lambda: so3.distance(np.eye(3), np.ones((3, 3))), "`R2` to be orthonormal"),
        (lambda: so3.log("identity"), "`R` to be a numeric array"),
    ],
)
def test_bad_input_names_the_argument(call, fragment):
    with pytest.raises(InvalidInputError) as info:
        call()
    assert fragment in str(info.value)


@pytest.mark.parametrize("angle", [0.0, 3e-5, 1e-3, 0.7, 2.5, 3.1])
def test_right_jacobian_is_the_derivative_of_exp(angle):
    """exp(w + e) = exp(w) exp(J_r(w) e) + O(e^2), on both sides of the series threshold;
    the left Jacobian J_r(-w) is its transpose."""
    from rgocp.geometry import so3

    rng = np.random.default_rng(4)
    axis = rng.normal(size=3)
    w = angle * axis / np.linalg.norm(axis)
    Jr = so3.right_jacobian(w)
    for _ in range(5):
        e = 1e-6 * rng.normal(size=3)
        moved = so3.exp(w).T @ so3.exp(w + e)
        assert np.allclose(so3.log(moved), Jr @ e, atol=1e-11)
    assert np.allclose(so3.right_jacobian(-w), Jr.T, atol=1e-14)
    batch = so3.right_jacobian(np.stack([w, -w]))
    assert batch.shape == (2, 3, 3) and np.allclose(batch[0], Jr)
