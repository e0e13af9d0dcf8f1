"""Karcher means and enclosing geodesic balls: invariance, optimality conditions, known answers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import nnls
from scipy.spatial.transform import Rotation

from rgocp.errors import InvalidInputError, SolverError
from rgocp.geometry import so3
from rgocp.geometry.geodesic_ball import GeodesicBall
from rgocp.geometry.means import enclosing_ball, enclosing_ball_gain, karcher_mean


def cluster(seed: int, m: int, spread: float) -> np.ndarray:
    """``m`` rotations within ``spread`` rad of a random centre, unevenly placed."""
    rng = np.random.default_rng(seed)
    center = Rotation.random(random_state=rng).as_matrix()
    xi = rng.normal(size=(m, 3)) + np.array([0.8, 0.0, 0.0])  # skewed so the centres differ
    norms = np.linalg.norm(xi, axis=1, keepdims=True)
    return center @ so3.exp(xi / norms * spread * rng.random((m, 1)) ** 0.5)


def geodesic(R1: np.ndarray, R2: np.ndarray) -> np.ndarray:
    """Rotation angle by scipy, independent of rgocp.geometry.so3."""
    return (Rotation.from_matrix(R1).inv() * Rotation.from_matrix(R2)).magnitude()


clusters = st.tuples(st.integers(0, 2**32 - 1), st.integers(1, 25), st.floats(0.01, 1.3)).map(
    lambda args: cluster(*args)
)
# Clusters whose Karcher mean is surely within pi/2 of every sample.
tight_clusters = st.tuples(st.integers(0, 2**32 - 1), st.integers(1, 25), st.floats(0.01, 1.1)).map(
    lambda args: cluster(*args)
)


# Karcher mean --------------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(Rs=clusters, seed=st.integers(0, 2**32 - 1))
def test_karcher_mean_is_bi_invariant(Rs: np.ndarray, seed: int) -> None:
    Q = Rotation.random(random_state=seed).as_matrix()
    mean = karcher_mean(Rs)
    assert so3.distance(karcher_mean(Q @ Rs), Q @ mean) < 1e-9
    assert so3.distance(karcher_mean(Rs @ Q), mean @ Q) < 1e-9


@settings(max_examples=40, deadline=None)
@given(Rs=clusters, seed=st.integers(0, 2**32 - 1))
def test_karcher_mean_zeroes_the_gradient(Rs: np.ndarray, seed: int) -> None:
    w = np.random.default_rng(seed).random(len(Rs)) + 0.05
    for weights in (None, w):
        mean = karcher_mean(Rs, weights=weights)
        normalised = np.full(len(Rs), 1 / len(Rs)) if weights is None else w / w.sum()
        assert np.linalg.norm(normalised @ so3.log(mean.T @ Rs)) < 1e-11
        np.testing.assert_allclose(mean.T @ mean, np.eye(3), atol=1e-14)
        assert np.linalg.det(mean) > 0


def test_karcher_mean_is_the_weighted_minimiser() -> None:
    Rs = cluster(3, 12, 1.0)
    w = np.linspace(1.0, 3.0, 12)
    mean = karcher_mean(Rs, weights=w)
    cost = w @ so3.distance(mean, Rs) ** 2
    u = np.random.default_rng(0).normal(size=(2000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    for eps in (1e-4, 1e-2, 1e-1):
        moved = mean @ so3.exp(eps * u)
        assert np.all(so3.distance(moved[:, None], Rs[None]) ** 2 @ w > cost)


def test_karcher_mean_known_answers() -> None:
    C = Rotation.random(random_state=4).as_matrix()
    a = np.array([0.4, -0.9, 0.2])
    pair = np.stack([C @ so3.exp(a), C @ so3.exp(-a)])
    assert so3.distance(karcher_mean(pair), C) < 1e-14
    # Weights 1 and 3 on the geodesic through C: the mean sits at 1/4 of the way from the end.
    ends = np.stack([C, C @ so3.exp(a)])
    assert so3.distance(karcher_mean(ends, weights=[1, 3]), C @ so3.exp(0.75 * a)) < 1e-13
    assert so3.distance(karcher_mean(C[None]), C) < 1e-14
    assert so3.distance(karcher_mean(Rotation.from_matrix(pair)), C) < 1e-14
    # A different start converges to the same (unique) mean.
    Rs = cluster(9, 20, 1.2)
    start = Rs[0]
    assert so3.distance(karcher_mean(Rs, initial=start), karcher_mean(Rs)) < 1e-11


def test_karcher_mean_reports_non_convergence() -> None:
    Rs = cluster(1, 20, 1.3)
    with pytest.raises(SolverError, match="did not converge in 1 iterations"):
        karcher_mean(Rs, max_iter=1, tol=1e-15)


def test_karcher_mean_rejects_spread_beyond_pi_over_2() -> None:
    # Diameter pi: no ball of radius < pi/2 holds both.
    with pytest.raises(InvalidInputError, match=r"`Rs`.*pi/2"):
        karcher_mean(np.stack([np.eye(3), so3.exp([np.pi, 0.0, 0.0])]))
    # Diameter below pi, but the symmetric mean I is 1.7 rad from every sample.
    star = so3.exp(np.vstack([1.7 * np.eye(3), -1.7 * np.eye(3)]))
    with pytest.raises(InvalidInputError, match=r"`Rs`.*pi/2"):
        karcher_mean(star)
    with pytest.raises(InvalidInputError, match=r"`Rs`.*pi/2"):
        enclosing_ball(Rotation.random(50, random_state=0), "minimax")


def test_samples_far_from_their_karcher_mean_but_in_a_small_ball() -> None:
    # Fits in a ball of radius 1.3 (< pi/2), yet one sample is 1.65 rad from the Karcher mean:
    # the mean is still certified unique through the minimax ball, but a Karcher-centred ball
    # would not be convex.
    Rs = cluster(104466125, 20, 1.2975070191855846)
    mean = karcher_mean(Rs)
    assert np.max(so3.distance(mean, Rs)) > np.pi / 2
    assert np.linalg.norm(so3.log(mean.T @ Rs).mean(axis=0)) < 1e-11
    assert enclosing_ball(Rs, "minimax").radius < 1.3
    with pytest.raises(InvalidInputError, match=r"`Rs`.*minimax"):
        enclosing_ball(Rs)


def test_karcher_mean_rejects_malformed_input() -> None:
    Rs = cluster(2, 5, 0.5)
    with pytest.raises(InvalidInputError, match=r"`Rs`.*orthonormal"):
        karcher_mean(1.001 * Rs)
    with pytest.raises(InvalidInputError, match=r"`Rs`.*determinant"):
        karcher_mean(-Rs)
    with pytest.raises(InvalidInputError, match=r"`Rs`.*shape \(m, 3, 3\)"):
        karcher_mean(Rs[0])
    with pytest.raises(InvalidInputError, match=r"`Rs`.*shape"):
        karcher_mean(Rs[:, :, :2])
    with pytest.raises(InvalidInputError, match=r"`Rs`.*shape"):
        karcher_mean(np.zeros((0, 3, 3)))
    bad = Rs.copy()
    bad[1, 0, 0] = np.nan
    with pytest.raises(InvalidInputError, match=r"`Rs`.*finite"):
        karcher_mean(bad)
    with pytest.raises(InvalidInputError, match=r"`weights`.*shape"):
        karcher_mean(Rs, weights=[1, 2])
    with pytest.raises(InvalidInputError, match=r"`weights`.*non-negative"):
        karcher_mean(Rs, weights=[1, -1, 1, 1, 1])
    with pytest.raises(InvalidInputError, match=r"`weights`.*non-negative"):
        karcher_mean(Rs, weights=np.zeros(5))
    with pytest.raises(InvalidInputError, match="`tol`"):
        karcher_mean(Rs, tol=-1.0)
    with pytest.raises(InvalidInputError, match="`max_iter`"):
        karcher_mean(Rs, max_iter=0)
    with pytest.raises(InvalidInputError, match="`initial`"):
        karcher_mean(Rs, initial=Rs)


# Enclosing balls -----------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(Rs=tight_clusters)
def test_enclosing_balls_contain_the_samples_tightly(Rs: np.ndarray) -> None:
    karcher = enclosing_ball(Rs)
    minimax = enclosing_ball(Rs, "minimax")
    for ball in (karcher, minimax):
        assert isinstance(ball, GeodesicBall)
        assert np.all(ball.contains(Rs))
        d = geodesic(np.broadcast_to(ball.center, Rs.shape), Rs)
        assert np.all(d <= ball.radius + 1e-12)
        assert np.max(d) >= ball.radius - 1e-12  # the radius is the largest distance
    assert so3.distance(karcher.center, karcher_mean(Rs)) == 0.0
    assert minimax.radius <= karcher.radius
    assert enclosing_ball_gain(Rs) == karcher.radius - minimax.radius


def max_distance_around(center: np.ndarray, Rs: np.ndarray, eps: float, n: int = 3000):
    u = np.random.default_rng(int(eps * 1e9) % 2**32).normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    moved = center @ so3.exp(eps * u)
    return np.max(so3.distance(moved[:, None], Rs[None]), axis=1)


@settings(max_examples=25, deadline=None)
@given(Rs=clusters)
def test_minimax_centre_is_a_local_minimax(Rs: np.ndarray) -> None:
    ball = enclosing_ball(Rs, "minimax")
    for eps in (1e-7, 1e-5, 1e-3, 1e-1):
        assert np.min(max_distance_around(ball.center, Rs, eps)) >= ball.radius - 1e-10


@settings(max_examples=25, deadline=None)
@given(Rs=clusters)
def test_minimax_centre_satisfies_the_optimality_condition(Rs: np.ndarray) -> None:
    # At the minimax centre, 0 is a convex combination of the logs of the farthest samples.
    ball = enclosing_ball(Rs, "minimax")
    logs = so3.log(ball.center.T @ Rs)
    active = np.abs(np.linalg.norm(logs, axis=1) - ball.radius) <= 1e-8
    system = np.vstack([logs[active].T, 1e3 * np.ones(np.sum(active))])
    _, residual = nnls(system, np.array([0.0, 0.0, 0.0, 1e3]))
    assert residual <= 1e-7


def test_minimax_of_two_rotations_is_the_geodesic_midpoint() -> None:
    C = Rotation.random(random_state=8).as_matrix()
    a = np.array([0.5, 1.1, -0.7])
    ends = np.stack([C, C @ so3.exp(a)])
    for Rs in (ends, ends[[0, 1, 1, 1, 1]]):  # repeats move the Karcher mean, not the MEGB
        ball = enclosing_ball(Rs, "minimax")
        assert so3.distance(ball.center, C @ so3.exp(a / 2)) < 1e-10
        assert ball.radius == pytest.approx(np.linalg.norm(a) / 2, abs=1e-12)
    assert enclosing_ball_gain(ends[[0, 1, 1, 1, 1]]) > 0.2


def test_minimax_recovers_a_ball_from_its_boundary_and_interior() -> None:
    rng = np.random.default_rng(12)
    truth = GeodesicBall(Rotation.random(random_state=rng).as_matrix(), 1.1)
    Rs = np.concatenate([truth.sample_boundary(30, rng), truth.sample(300, rng)])
    Rs = Rs[np.argsort(rng.random(len(Rs)))]
    ball = enclosing_ball(Rs, "minimax")
    assert so3.distance(ball.center, truth.center) < 1e-9
    assert ball.radius == pytest.approx(truth.radius, abs=1e-12)
    assert enclosing_ball(Rs).radius > truth.radius + 0.01  # the Karcher centre is off


def test_minimax_gain_on_a_cluster_with_an_outlier() -> None:
    Rs = cluster(5, 40, 0.2)
    outlier = Rs[0] @ so3.exp([1.0, 0.0, 0.0])
    Rs = np.concatenate([Rs, outlier[None]])
    karcher = enclosing_ball(Rs)
    minimax = enclosing_ball(Rs, "minimax")
    assert karcher.radius - minimax.radius > 0.3


def test_enclosing_ball_of_one_rotation_and_bad_centre() -> None:
    C = Rotation.random(random_state=1).as_matrix()
    ball = enclosing_ball(C[None], "minimax")
    assert ball.radius < 1e-14 and so3.distance(ball.center, C) < 1e-14
    with pytest.raises(InvalidInputError, match="`center`"):
        enclosing_ball(C[None], "chordal")  # type: ignore[arg-type]
