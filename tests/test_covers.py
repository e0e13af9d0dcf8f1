"""Covers of the sphere, the ball and SO(3) balls: certified radii against dense random sampling."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rgocp.errors import InvalidInputError
from rgocp.geometry import so3
from rgocp.geometry.covers import (
    SO3Cover,
    ball_cover,
    covering_angle,
    so3_ball_cover,
    so3_sphere_cover,
    sphere_cover,
)
from rgocp.geometry.geodesic_ball import GeodesicBall

DENSE = 1_000_000
CHUNK = 20_000


def random_unit(n: int, rng: np.random.Generator) -> np.ndarray:
    x = rng.normal(size=(n, 3))
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def max_nearest(samples: np.ndarray, cover: np.ndarray, closeness) -> float:
    """``max_i min_k dist(samples_i, cover_k)`` where ``closeness`` maps the largest similarity
    ``max_k sim`` (inner products) to the distance; computed in chunks to bound memory."""
    worst = 0.0
    for start in range(0, len(samples), CHUNK):
        block = samples[start : start + CHUNK]
        worst = max(worst, float(np.max(closeness(block, cover))))
    return worst


def nearest_angle(block: np.ndarray, cover: np.ndarray) -> np.ndarray:
    return np.arccos(np.clip(np.max(block @ cover.T, axis=1), -1.0, 1.0))


def nearest_euclidean(block: np.ndarray, cover: np.ndarray) -> np.ndarray:
    squared = np.sum(block**2, axis=1)[:, None] - 2.0 * block @ cover.T + np.sum(cover**2, axis=1)
    return np.sqrt(np.maximum(np.min(squared, axis=1), 0.0))


def nearest_geodesic(block: np.ndarray, cover: np.ndarray) -> np.ndarray:
    # Unit quaternions: the rotation angle between q1 and q2 is 2 arccos |q1 . q2|.
    return 2.0 * np.arccos(np.clip(np.max(np.abs(block @ cover.T), axis=1), 0.0, 1.0))


# Sphere covers -------------------------------------------------------------------------------


@pytest.mark.parametrize("m", [4, 12, 50, 200])
def test_sphere_cover_angle_is_exact_against_dense_sampling(m: int) -> None:
    points, theta = sphere_cover(m)
    samples = random_unit(DENSE, np.random.default_rng(m))
    sampled = max_nearest(samples, points, nearest_angle)
    assert sampled <= theta + 1e-12
    # Close to the reported value: the number is the exact covering angle, not a loose bound.
    assert sampled >= 0.99 * theta


@pytest.mark.parametrize("m", [4, 7, 100, 1000])
def test_sphere_cover_shape_unit_norm_and_determinism(m: int) -> None:
    points, theta = sphere_cover(m)
    again, theta_again = sphere_cover(m)
    assert points.shape == (m, 3)
    np.testing.assert_allclose(np.linalg.norm(points, axis=1), 1.0, atol=1e-15)
    assert np.array_equal(points, again) and theta == theta_again
    assert 0.0 < theta < np.pi / 2
    # Well spread: within 15 % of the 2.2 / sqrt(m) of the best known (hexagonal-like) covers.
    assert theta * np.sqrt(m) < 1.3 * 2.2


def test_covering_angle_of_regular_polyhedra() -> None:
    octahedron = np.vstack([np.eye(3), -np.eye(3)])
    # Farthest points are the cube vertices (+-1, +-1, +-1)/sqrt(3).
    assert covering_angle(octahedron) == pytest.approx(np.arccos(1 / np.sqrt(3)), abs=1e-14)
    cube = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) / np.sqrt(3)
    # Farthest points are the face centres, the octahedron's vertices.
    assert covering_angle(cube) == pytest.approx(np.arccos(1 / np.sqrt(3)), abs=1e-14)
    tetrahedron = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(3)
    # Farthest points are the antipodes of the vertices, at arccos(1/3) from the other three.
    assert covering_angle(tetrahedron) == pytest.approx(np.arccos(1 / 3), abs=1e-14)


def test_covering_angle_is_rotation_invariant() -> None:
    points, theta = sphere_cover(60)
    Q = Rotation.random(5, random_state=2).as_matrix()
    for q in Q:
        assert covering_angle(points @ q.T) == pytest.approx(theta, abs=1e-13)


def test_sphere_cover_rejects_bad_m() -> None:
    for bad in (3, 0, -5, 4.0, True, "10"):
        with pytest.raises(InvalidInputError, match="`m`"):
            sphere_cover(bad)  # type: ignore[arg-type]


def test_covering_angle_rejects_bad_points() -> None:
    good = sphere_cover(20)[0]
    with pytest.raises(InvalidInputError, match=r"`points`.*shape"):
        covering_angle(good[:, :2])
    with pytest.raises(InvalidInputError, match=r"`points`.*at least 4"):
        covering_angle(good[:3])
    with pytest.raises(InvalidInputError, match=r"`points`.*unit"):
        covering_angle(1.01 * good)
    nan = good.copy()
    nan[3, 1] = np.nan
    with pytest.raises(InvalidInputError, match=r"`points`.*finite"):
        covering_angle(nan)
    with pytest.raises(InvalidInputError, match=r"`points`.*hemisphere"):
        covering_angle(good[good[:, 2] > 0.1])
    with pytest.raises(InvalidInputError, match="`points`"):
        covering_angle(np.vstack([good, good[:1]]))
    equator = np.stack([np.cos(np.arange(8)), np.sin(np.arange(8)), np.zeros(8)], axis=1)
    with pytest.raises(InvalidInputError, match="`points`"):
        covering_angle(equator)


# Ball covers ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("shells", "points", "radii"),
    [(1, 12, None), (2, 40, None), (3, [10, 30, 80], None), (4, 120, [0.3, 0.55, 0.8, 0.97])],
)
def test_ball_cover_radius_is_certified_by_dense_sampling(shells, points, radii) -> None:
    cover, radius = ball_cover(shells, points, radii=radii)
    rng = np.random.default_rng(shells)
    inside = random_unit(DENSE, rng) * rng.random(DENSE)[:, None] ** (1 / 3)
    boundary = random_unit(DENSE // 5, rng)  # the farthest points often lie on the sphere
    sampled = max(
        max_nearest(inside, cover, nearest_euclidean),
        max_nearest(boundary, cover, nearest_euclidean),
    )
    assert sampled <= radius
    # Conservative only through the per-shell worst angle: far from a loose bound.
    assert sampled >= 0.85 * radius


def test_ball_cover_layout() -> None:
    cover, _ = ball_cover(3, 90)
    assert np.array_equal(cover[0], np.zeros(3))
    norms = np.linalg.norm(cover[1:], axis=1)
    assert set(np.round(norms, 12)) == {round(1 / 3, 12), round(2 / 3, 12), 1.0}
    # Area-proportional counts on the inner shells: 90 * (1/3)^2 = 10, 90 * (2/3)^2 = 40.
    assert np.sum(np.isclose(norms, 1 / 3)) == 10
    assert np.sum(np.isclose(norms, 2 / 3)) == 40
    assert np.sum(np.isclose(norms, 1.0)) == 90


def test_ball_cover_bound_is_maximised_exactly_over_the_radius() -> None:
    # Recompute the bound D(r) of the docstring on a fine grid of r, by brute force.
    shells, counts = 3, [8, 20, 60]
    radii = np.array([0.25, 0.6, 1.0])
    _, radius = ball_cover(shells, counts, radii=radii)
    thetas = np.array([sphere_cover(m)[1] for m in counts])
    r = np.linspace(0.0, 1.0, 200_001)
    to_shells = r[:, None] ** 2 + radii**2 - 2 * r[:, None] * radii * np.cos(thetas)
    D = np.minimum(r**2, np.min(to_shells, axis=1))
    grid_max = float(np.sqrt(np.max(D)))
    assert grid_max <= radius + 1e-12
    assert grid_max >= radius - 1e-5


def test_ball_cover_rejects_bad_input() -> None:
    with pytest.raises(InvalidInputError, match="`shells`"):
        ball_cover(0, 10)
    with pytest.raises(InvalidInputError, match="`points`"):
        ball_cover(2, 3)
    with pytest.raises(InvalidInputError, match="`points`"):
        ball_cover(2, [10, 20, 30])
    with pytest.raises(InvalidInputError, match="`points`"):
        ball_cover(2, [10, 2])
    with pytest.raises(InvalidInputError, match="`radii`"):
        ball_cover(2, 10, radii=[0.6, 0.5])
    with pytest.raises(InvalidInputError, match="`radii`"):
        ball_cover(2, 10, radii=[0.5, 1.2])
    with pytest.raises(InvalidInputError, match="`radii`"):
        ball_cover(2, 10, radii=[1.0])


# SO(3) covers --------------------------------------------------------------------------------


def test_exp_is_one_lipschitz() -> None:
    rng = np.random.default_rng(7)
    a = random_unit(200_000, rng) * np.pi * rng.random(200_000)[:, None]
    b = a + random_unit(200_000, rng) * rng.random(200_000)[:, None] ** 3 * 2.0
    d = so3.distance(so3.exp(a), so3.exp(b))
    assert np.all(d <= np.linalg.norm(a - b, axis=1) + 1e-12)


@pytest.mark.parametrize(("rho", "shells", "points"), [(0.3, 2, 40), (1.2, 3, 60)])
def test_so3_ball_cover_radius_is_certified_by_dense_sampling(rho, shells, points) -> None:
    ball = GeodesicBall(Rotation.random(random_state=11).as_matrix(), rho)
    cover = so3_ball_cover(ball, shells, points)
    assert isinstance(cover, SO3Cover) and cover.covering_angle is None
    n = len(cover.tangents)
    assert cover.rotations.shape == (n, 3, 3) and cover.tangents.shape == (n, 3)
    np.testing.assert_allclose(cover.rotations, ball.from_tangent(cover.tangents), atol=1e-15)
    assert np.all(np.linalg.norm(cover.tangents, axis=1) <= rho * (1 + 1e-15))
    assert cover.covering_radius == pytest.approx(rho * ball_cover(shells, points)[1], rel=1e-15)

    rng = np.random.default_rng(int(10 * rho))
    samples = np.concatenate([ball.sample(DENSE, rng), ball.sample_boundary(DENSE // 5, rng)])
    q_samples = Rotation.from_matrix(samples).as_quat()
    q_cover = Rotation.from_matrix(cover.rotations).as_quat()
    sampled = max_nearest(q_samples, q_cover, nearest_geodesic)
    assert sampled <= cover.covering_radius
    assert sampled >= 0.8 * cover.covering_radius


@pytest.mark.parametrize(("rho", "m"), [(0.17, 30), (0.8, 300)])
def test_so3_sphere_cover_radius_is_certified_by_dense_sampling(rho, m) -> None:
    ball = GeodesicBall(Rotation.random(random_state=5).as_matrix(), rho)
    cover = so3_sphere_cover(ball, m)
    theta = sphere_cover(m)[1]
    assert cover.covering_angle == theta
    assert cover.covering_radius == pytest.approx(2 * rho * np.sin(theta / 2), rel=1e-15)
    assert cover.covering_arc == pytest.approx(rho * theta, rel=1e-15)
    np.testing.assert_allclose(np.linalg.norm(cover.tangents, axis=1), rho, rtol=1e-15)

    rng = np.random.default_rng(m)
    directions = random_unit(DENSE, rng)
    # In the tangent space: chord to the nearest xi_k, and angle seen from the origin.
    chord = max_nearest(rho * directions, cover.tangents, nearest_euclidean)
    assert cover.covering_radius * 0.97 <= chord <= cover.covering_radius + 1e-14
    # On SO(3): geodesic distance to the nearest cover rotation, bounded by the chord.
    q_samples = Rotation.from_matrix(ball.from_tangent(rho * directions[:200_000])).as_quat()
    q_cover = Rotation.from_matrix(cover.rotations).as_quat()
    assert max_nearest(q_samples, q_cover, nearest_geodesic) <= cover.covering_radius


def test_so3_cover_is_read_only_and_checks_ball() -> None:
    cover = so3_sphere_cover(GeodesicBall(np.eye(3), 0.5), 10)
    with pytest.raises(ValueError):
        cover.tangents[0, 0] = 1.0
    with pytest.raises(InvalidInputError, match="`ball`"):
        so3_sphere_cover(np.eye(3), 10)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="`ball`"):
        so3_ball_cover((np.eye(3), 0.5), 2, 10)  # type: ignore[arg-type]
