"""Lifted caps: every lifted rotation of the ball lies in the enclosures, which are not loose."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rgocp.errors import InvalidInputError
from rgocp.geometry.caps import cap_hull_volume, cap_polytope, cap_prism, conservatism
from rgocp.geometry.geodesic_ball import GeodesicBall
from rgocp.geometry.sets import Polytope

RADII = [0.05, 0.17, 0.8, 1.5]
POINTS = [np.array([1.0, 0.0, 0.0]), np.array([0.3, -2.0, 0.7])]


def lifted(ball: GeodesicBall, point: np.ndarray, center: np.ndarray, seed: int) -> np.ndarray:
    """World points c + R r: 5e4 rotations uniform in the tangent ball, 5e4 on its boundary."""
    rotations = np.concatenate([ball.sample(50_000, seed), ball.sample_boundary(50_000, seed + 1)])
    return center + rotations @ point


def check_encloses_tightly(polytope: Polytope, points: np.ndarray, size: float) -> None:
    A, b = polytope.halfspaces
    slack = b - points @ A.T  # (points, facets)
    # Every lifted point inside, up to rounding of the vertex and facet arithmetic.
    assert slack.min() >= -1e-12 * size
    assert np.all(polytope.contains(points, atol=1e-12 * size))
    # Every facet touched: pushing any facet out by 1 % of its distance from the centroid (or by
    # 1e-3 |r|), as scaling the polytope up by 1 % would, breaks this.
    depth = b - A @ polytope.vertices.mean(axis=0)
    assert np.all(slack.min(axis=0) <= np.minimum(1e-2 * depth, 1e-3 * size))


@pytest.fixture(scope="module", params=[(rho, i) for rho in RADII for i in range(len(POINTS))])
def case(request):
    rho, i = request.param
    rng = np.random.default_rng(int(1000 * rho) + i)
    ball = GeodesicBall(Rotation.random(random_state=rng.integers(1 << 31)), rho)
    center = rng.normal(size=3) * 3
    point = POINTS[i]
    return ball, point, center, lifted(ball, point, center, seed=i)


@pytest.mark.parametrize("sides", [3, 4, 7])
def test_prism_encloses_every_lifted_rotation(case, sides: int) -> None:
    ball, point, center, world = case
    prism = cap_prism(ball, point, sides, center=center)
    assert len(prism.vertices) == 2 * sides
    check_encloses_tightly(prism, world, np.linalg.norm(point))


@pytest.mark.parametrize(("sides", "rings"), [(3, 1), (8, 2), (5, 4)])
def test_cap_polytope_encloses_every_lifted_rotation(case, sides: int, rings: int) -> None:
    ball, point, center, world = case
    polytope = cap_polytope(ball, point, sides, rings, center=center)
    assert len(polytope.vertices) == sides * (rings + 1)
    check_encloses_tightly(polytope, world, np.linalg.norm(point))


def test_lifted_cap_is_the_spherical_cap(case) -> None:
    ball, point, center, world = case
    radius = np.linalg.norm(point)
    axis = ball.center @ point / radius
    rel = world - center
    assert np.allclose(np.linalg.norm(rel, axis=1), radius)
    angle = np.arccos(np.clip(rel @ axis / radius, -1, 1))
    assert angle.max() <= ball.radius + 1e-7
    assert angle.max() >= ball.radius - 1e-3  # the boundary samples reach the rim


@pytest.mark.parametrize("rho", RADII)
@pytest.mark.parametrize("sides", [3, 4, 6, 8])
def test_conservatism_of_the_prism_is_the_formula(rho: float, sides: int) -> None:
    ball = GeodesicBall(np.eye(3), rho)
    point = POINTS[1]
    r = np.linalg.norm(point)
    circumradius = r * np.sin(rho) / np.cos(np.pi / sides)
    volume = sides * circumradius**2 * np.sin(2 * np.pi / sides) / 2 * r * (1 - np.cos(rho))
    prism = cap_prism(ball, point, sides)
    assert prism.volume == pytest.approx(volume, rel=1e-10)
    ratio = conservatism(prism, ball, point)
    assert ratio == pytest.approx(volume / cap_hull_volume(ball, point), rel=1e-12)
    assert ratio >= 1
    tighter = conservatism(cap_polytope(ball, point, sides, rings=1), ball, point)
    assert 1 <= tighter < ratio


@pytest.mark.parametrize("rho", RADII)
def test_cap_hull_volume_against_a_dense_hull(rho: float) -> None:
    ball = GeodesicBall(Rotation.from_rotvec([0.3, -0.2, 0.5]), rho)
    point = POINTS[1]
    world = lifted(ball, point, np.zeros(3), seed=3)
    sampled = Polytope.from_vertices(world).volume
    exact = cap_hull_volume(ball, point)
    assert sampled <= exact * (1 + 1e-12)
    assert sampled >= 0.995 * exact


@pytest.mark.parametrize(("sides", "rings"), [(4, 1), (8, 2), (6, 5)])
def test_cap_polytope_is_the_stated_intersection_of_tangent_planes(sides: int, rings: int) -> None:
    rho = 0.4
    ball = GeodesicBall(Rotation.from_rotvec([0.1, 0.7, -0.2]), rho)
    point = np.array([0.5, 1.0, -0.5])
    r = np.linalg.norm(point)
    polytope = cap_polytope(ball, point, sides, rings)
    axis = ball.center @ point / r
    # Every tangent normal at polar angle <= rho, the pole included, and the base plane.
    A, b = polytope.halfspaces
    normals = A[b > 0]
    assert np.allclose(b[b > 0], r)
    assert np.all(normals @ axis >= np.cos(rho) - 1e-12)
    base = A[b <= 0]
    assert len(base) == 1 and np.allclose(base[0], -axis)
    assert len(A) == 2 + sides * rings
    # Rebuilding from those planes by halfspace intersection gives the same body.
    again = Polytope.from_halfspaces(A, b)
    assert again.volume == pytest.approx(polytope.volume, rel=1e-10)
    # More rings or sides never hurt.
    ratio = conservatism(polytope, ball, point)
    assert conservatism(cap_polytope(ball, point, sides, rings + 1), ball, point) < ratio
    assert conservatism(cap_polytope(ball, point, 2 * sides, rings), ball, point) < ratio


def test_paper_case_prism_is_the_bounding_box() -> None:
    rho = 0.17
    ball = GeodesicBall(np.eye(3), rho)
    prism = cap_prism(ball, [1.0, 0.0, 0.0], 4, center=[5.5, 0.0, 0.0])
    box = np.array(
        [[5.5 + x, y, z] for x in (np.cos(rho), 1.0) for y in (-1, 1) for z in (-1, 1)]
    ) * [1, np.sin(rho), np.sin(rho)]
    assert np.allclose(np.sort(prism.vertices, axis=0), np.sort(box, axis=0))
    assert conservatism(prism, ball, [1.0, 0.0, 0.0]) == pytest.approx(2.5403, abs=1e-4)


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: GeodesicBall(np.eye(3), np.pi / 2), "radius"),
        (lambda: GeodesicBall(np.eye(3), 2.0), "radius"),
        (lambda: cap_prism(GeodesicBall(np.eye(3), 0.0), [1.0, 0, 0]), "ball"),
        (lambda: cap_prism(np.eye(3), [1.0, 0, 0]), "ball"),
        (lambda: cap_prism(GeodesicBall(np.eye(3), 1e-7), [1.0, 0, 0]), "ball"),
        (lambda: cap_prism(GeodesicBall(np.eye(3), 0.2), [1.0, 0, 0], sides=2), "sides"),
        (lambda: cap_prism(GeodesicBall(np.eye(3), 0.2), [1.0, 0, 0], sides=4.0), "sides"),
        (lambda: cap_polytope(GeodesicBall(np.eye(3), 0.2), [1.0, 0, 0], sides=2), "sides"),
        (lambda: cap_polytope(GeodesicBall(np.eye(3), 0.2), [1.0, 0, 0], rings=0), "rings"),
        (lambda: cap_prism(GeodesicBall(np.eye(3), 0.2), [0.0, 0, 0]), "point"),
        (lambda: cap_polytope(GeodesicBall(np.eye(3), 0.2), [0.0, 0, 0]), "point"),
        (lambda: cap_prism(GeodesicBall(np.eye(3), 0.2), [np.nan, 0, 0]), "point"),
        (lambda: cap_prism(GeodesicBall(np.eye(3), 0.2), [1.0, 0]), "point"),
        (lambda: cap_prism(GeodesicBall(np.eye(3), 0.2), [1.0, 0, 0], center=[1.0]), "center"),
        (lambda: cap_hull_volume(GeodesicBall(np.eye(3), 0.2), [0.0, 0, 0]), "point"),
        (lambda: conservatism("box", GeodesicBall(np.eye(3), 0.2), [1.0, 0, 0]), "polytope"),
    ],
)
def test_bad_input_names_the_argument(call, name: str) -> None:
    with pytest.raises(InvalidInputError, match=name):
        call()
