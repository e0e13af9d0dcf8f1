"""Convex sets: support functions, membership and exact padding against brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog, minimize

from rgocp.errors import InvalidInputError
from rgocp.geometry.sets import Ball, ConvexSet, Ellipsoid, PaddedSet, Polytope


def unit_vectors(rng: np.random.Generator, m: int, n: int) -> np.ndarray:
    v = rng.normal(size=(m, n))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def random_foci_ellipsoid(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, float]:
    f1 = rng.normal(size=n)
    f2 = f1 + rng.normal(size=n) * rng.uniform(0.1, 2.0)
    c = np.linalg.norm(f2 - f1) / 2
    return f1, f2, c * rng.uniform(1.001, 3.0)


def ellipse_boundary(ellipsoid: Ellipsoid, count: int) -> np.ndarray:
    """Evenly spaced points on the boundary of a 2-D ellipse (dense, for brute force)."""
    t = np.linspace(0.0, 2 * np.pi, count, endpoint=False)
    circle = np.column_stack([np.cos(t), np.sin(t)])
    return ellipsoid.center + (circle * ellipsoid.semi_axes) @ ellipsoid.axes.T


def brute_distance(points: np.ndarray, boundary: np.ndarray, inside: np.ndarray) -> np.ndarray:
    out = np.zeros(len(points))
    for i, x in enumerate(points):
        if not inside[i]:
            out[i] = np.sqrt(((boundary - x) ** 2).sum(axis=1).min())
    return out


# --- ellipsoids ------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(4))
def test_ellipse_support_matches_dense_boundary_max(seed: int) -> None:
    rng = np.random.default_rng(seed)
    ellipsoid = Ellipsoid.from_foci(*random_foci_ellipsoid(rng, 2))
    boundary = ellipse_boundary(ellipsoid, 100_000)
    directions = rng.normal(size=(16, 2)) * rng.uniform(0.2, 5.0, size=(16, 1))
    brute = (directions @ boundary.T).max(axis=1)
    h = ellipsoid.support(directions)
    assert np.all(h >= brute - 1e-12)
    assert np.allclose(h, brute, atol=1e-6, rtol=0)


@pytest.mark.parametrize("seed", range(4))
def test_spheroid_support_formula_and_maximiser(seed: int) -> None:
    rng = np.random.default_rng(10 + seed)
    f1, f2, a = random_foci_ellipsoid(rng, 3)
    ellipsoid = Ellipsoid.from_foci(f1, f2, a)
    p = unit_vectors(rng, 64, 3)
    d = (f2 - f1) / 2
    d_perp = d - (p @ d)[:, None] * p
    formula = p @ ellipsoid.center + np.sqrt(a**2 - (d_perp**2).sum(axis=1))
    h = ellipsoid.support(p)
    assert np.allclose(h, formula, atol=1e-12)
    # The maximiser c + Q p / sqrt(p^T Q p) is on the locus (focal sum 2a) and attains h.
    Q = ellipsoid.shape
    x = ellipsoid.center + (p @ Q) / np.sqrt(np.einsum("ij,jk,ik->i", p, Q, p))[:, None]
    focal = np.linalg.norm(x - f1, axis=1) + np.linalg.norm(x - f2, axis=1)
    assert np.allclose(focal, 2 * a, atol=1e-9)
    assert np.allclose((p * x).sum(axis=1), h, atol=1e-12)
    # And no boundary point, among 1e5, does better.
    z = unit_vectors(rng, 100_000, 3)
    boundary = ellipsoid.center + (z * ellipsoid.semi_axes) @ ellipsoid.axes.T
    brute = (p @ boundary.T).max(axis=1)
    assert np.all(h >= brute - 1e-12)
    assert np.all(h - brute <= 1e-3 * a)


@pytest.mark.parametrize("n", [2, 3])
def test_from_foci_membership_is_the_focal_sum(n: int) -> None:
    rng = np.random.default_rng(n)
    for _ in range(5):
        f1, f2, a = random_foci_ellipsoid(rng, n)
        ellipsoid = Ellipsoid.from_foci(f1, f2, a)
        x = ellipsoid.center + rng.uniform(-1.2 * a, 1.2 * a, size=(20_000, n))
        focal = np.linalg.norm(x - f1, axis=1) + np.linalg.norm(x - f2, axis=1)
        clear = np.abs(focal - 2 * a) > 1e-9
        inside = ellipsoid.contains(x)
        assert 0.01 < inside.mean() < 0.99
        assert np.array_equal(inside[clear], focal[clear] <= 2 * a)


def test_general_ellipsoid_membership_and_support() -> None:
    rng = np.random.default_rng(5)
    M = rng.normal(size=(3, 3))
    Q = M @ M.T + 0.1 * np.eye(3)
    c = rng.normal(size=3)
    ellipsoid = Ellipsoid(c, Q)
    x = c + rng.normal(size=(5000, 3)) * 2
    form = np.einsum("ij,jk,ik->i", x - c, np.linalg.inv(Q), x - c)
    clear = np.abs(form - 1) > 1e-9
    assert np.array_equal(ellipsoid.contains(x)[clear], form[clear] <= 1)
    d = rng.normal(size=(7, 3))
    assert np.allclose(ellipsoid.support(d), d @ c + np.sqrt(np.einsum("ij,jk,ik->i", d, Q, d)))


@pytest.mark.parametrize("seed", range(3))
def test_padded_ellipse_matches_brute_force(seed: int) -> None:
    rng = np.random.default_rng(20 + seed)
    ellipsoid = Ellipsoid.from_foci(*random_foci_ellipsoid(rng, 2))
    eps = rng.uniform(0.05, 0.5)
    padded = ellipsoid.padded(eps)
    directions = rng.normal(size=(32, 2))
    assert np.allclose(
        padded.support(directions),
        ellipsoid.support(directions) + eps * np.linalg.norm(directions, axis=1),
        atol=1e-14,
    )
    # Points in a band around the padded boundary: boundary points pushed out along the normal.
    boundary = ellipse_boundary(ellipsoid, 100_000)
    base = boundary[rng.integers(len(boundary), size=1500)]
    x = base + rng.normal(size=base.shape) * 2 * eps
    brute = brute_distance(x, boundary, ellipsoid.contains(x))
    exact = ellipsoid.distance(x)
    # The sampled distance is an upper bound, too large by at most the sample spacing (triangle
    # inequality from the true foot point to its nearest sample).
    spacing = np.linalg.norm(np.diff(boundary, axis=0, append=boundary[:1]), axis=1).max()
    assert spacing < 1e-2 * eps
    assert np.all(exact <= brute + 1e-12)
    assert np.all(brute - exact <= spacing)
    assert np.median(brute - exact) < 1e-8
    clear = np.abs(brute - eps) > spacing
    inside = padded.contains(x)
    assert 0.1 < inside.mean() < 0.9
    assert np.array_equal(inside[clear], brute[clear] <= eps)


def test_ellipsoid_distance_is_a_projection_in_3d() -> None:
    rng = np.random.default_rng(7)
    ellipsoid = Ellipsoid.from_foci(*random_foci_ellipsoid(rng, 3))
    x = ellipsoid.center + rng.normal(size=(12, 3)) * 3
    L = np.linalg.cholesky(ellipsoid.shape)
    exact = ellipsoid.distance(x)
    for point, value in zip(x, exact, strict=True):
        if ellipsoid.contains(point):
            assert value == 0
            continue

        def gap(z: np.ndarray, point: np.ndarray = point) -> float:
            return float(((ellipsoid.center + L @ z / np.linalg.norm(z) - point) ** 2).sum())

        best = min(minimize(gap, rng.normal(size=3), method="BFGS").fun for _ in range(4))
        assert value == pytest.approx(np.sqrt(best), abs=1e-6)


@pytest.mark.parametrize("scale", [1e-150, 1e-3, 1e3, 1e150])
def test_ellipsoid_distance_scales(scale: float) -> None:
    rng = np.random.default_rng(6)
    f1, f2, a = random_foci_ellipsoid(rng, 3)
    x = rng.normal(size=(50, 3)) * 3
    unit = Ellipsoid.from_foci(f1, f2, a).distance(x)
    scaled = Ellipsoid.from_foci(scale * f1, scale * f2, scale * a).distance(scale * x)
    assert np.allclose(scaled / scale, unit, rtol=1e-10, atol=0)
    assert np.all(unit[~Ellipsoid.from_foci(f1, f2, a).contains(x)] > 0)


def test_degenerate_ellipsoid_is_the_segment() -> None:
    rng = np.random.default_rng(8)
    f1, f2 = rng.normal(size=3), rng.normal(size=3)
    segment = Ellipsoid.from_foci(f1, f2, np.linalg.norm(f2 - f1) / 2)
    assert np.allclose(segment.semi_axes[1:], 0)
    x = rng.normal(size=(2000, 3)) * 2
    t = np.clip((x - f1) @ (f2 - f1) / np.sum((f2 - f1) ** 2), 0, 1)
    truth = np.linalg.norm(x - (f1 + t[:, None] * (f2 - f1)), axis=1)
    assert np.allclose(segment.distance(x), truth, atol=1e-12)
    on = f1 + np.array([0.0, 0.25, 0.5, 1.0])[:, None] * (f2 - f1)
    assert np.all(segment.contains(on, atol=1e-12))
    assert not np.any(segment.contains(on + 1e-6 * np.cross(f2 - f1, [1.0, 0, 0]), atol=1e-9))
    # A singular shape given directly behaves the same (eigh rounding included).
    e = (f2 - f1) / np.linalg.norm(f2 - f1)
    same = Ellipsoid((f1 + f2) / 2, np.sum((f2 - f1) ** 2) / 4 * np.outer(e, e))
    assert np.allclose(same.distance(x), truth, atol=1e-7)
    assert np.all(same.contains(on, atol=1e-9))


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(-10, 10), min_size=2, max_size=2),
    st.floats(0.0, 5.0),
    st.floats(0.0, 3.0),
)
@example(
    [0.0, 1.5400275197330214e-155], 0.0, 0.0
)  # the squares are subnormal (found by hypothesis)
def test_focal_semi_major_rule(focus: list[float], extra: float, eps: float) -> None:
    f1 = np.zeros(2)
    f2 = np.array(focus)
    c = math.hypot(*f2) / 2  # accurate down to the smallest floats, as is the rule's own
    ellipsoid = Ellipsoid.from_foci(f1, f2, c + extra)
    # Both foci are always inside; the padded support dominates the plain one by exactly eps.
    assert np.all(ellipsoid.contains(np.stack([f1, f2]), atol=1e-9))
    d = np.array([[1.0, 0.0], [0.3, -2.0]])
    gain = ellipsoid.padded(eps).support(d) - ellipsoid.support(d)
    assert np.allclose(gain, eps * np.linalg.norm(d, axis=1))
    if c > 1e-6:
        with pytest.raises(InvalidInputError, match="semi_major"):
            Ellipsoid.from_foci(f1, f2, c * (1 - 1e-6))


# --- balls and padded sets --------------------------------------------------------------------


def test_ball_and_generic_padding() -> None:
    rng = np.random.default_rng(9)
    ball = Ball([1.0, 2.0, 3.0], 0.5)
    x = rng.normal(size=(1000, 3)) + ball.center
    r = np.linalg.norm(x - ball.center, axis=1)
    assert np.array_equal(ball.contains(x), r <= 0.5)
    assert isinstance(ball.padded(0.25), Ball) and ball.padded(0.25).radius == 0.75
    generic = PaddedSet(ball, 0.25)
    assert np.array_equal(generic.contains(x), r <= 0.75)
    twice = PaddedSet(generic, 0.5)
    assert twice.base is ball and twice.pad == 0.75
    d = rng.normal(size=(5, 3))
    assert np.allclose(twice.support(d), ball.support(d) + 0.75 * np.linalg.norm(d, axis=1))
    assert isinstance(ball, ConvexSet)


# --- polytopes -------------------------------------------------------------------------------


def in_hull_lp(vertices: np.ndarray, x: np.ndarray) -> bool:
    """Whether x is a convex combination of the vertices, by a feasibility LP."""
    k = len(vertices)
    result = linprog(
        np.zeros(k),
        A_eq=np.vstack([vertices.T, np.ones(k)]),
        b_eq=np.append(x, 1.0),
        bounds=[(0, None)] * k,
        method="highs",
    )
    return result.status == 0


@pytest.mark.parametrize("seed", range(3))
def test_polytope_round_trip_and_membership(seed: int) -> None:
    rng = np.random.default_rng(30 + seed)
    cloud = rng.normal(size=(40, 3))
    P = Polytope.from_vertices(cloud)
    A, b = P.halfspaces
    assert np.allclose(np.linalg.norm(A, axis=1), 1)
    assert np.all(cloud @ A.T <= b + 1e-12)
    Q = Polytope.from_halfspaces(A, b)
    assert len(Q.vertices) == len(P.vertices)
    assert np.allclose(np.sort(Q.vertices, axis=0), np.sort(P.vertices, axis=0), atol=1e-10)
    assert Q.volume == pytest.approx(P.volume, rel=1e-12)
    # Support: max over the whole cloud, not only the kept vertices.
    d = rng.normal(size=(50, 3))
    assert np.allclose(P.support(d), (d @ cloud.T).max(axis=1))
    x = rng.normal(size=(400, 3)) * 1.2
    margin = (x @ A.T - b).max(axis=1)
    clear = np.abs(margin) > 1e-9
    inside = P.contains(x)
    assert 0.1 < inside.mean() < 0.9
    assert np.array_equal(inside[clear], margin[clear] <= 0)
    lp = np.array([in_hull_lp(cloud, point) for point in x[clear][:150]])
    assert np.array_equal(inside[clear][:150], lp)


def test_halfspaces_with_redundant_and_unnormalised_rows() -> None:
    A = np.vstack([np.eye(3), -np.eye(3), [[1.0, 1.0, 1.0]], [[5.0, 0.0, 0.0]]]) * 3.0
    b = np.array([1, 1, 1, 1, 1, 1, 10, 5]) * 3.0
    P = Polytope.from_halfspaces(A, b)
    assert len(P.vertices) == 8 and len(P.halfspaces[1]) == 6
    assert P.volume == pytest.approx(8.0, rel=1e-12)


def test_volumes_are_exact() -> None:
    cube = Polytope.from_vertices(np.array(np.meshgrid(*[[0.0, 2.0]] * 3)).reshape(3, -1).T)
    assert cube.volume == pytest.approx(8.0, rel=1e-14)
    simplex = Polytope.from_vertices(np.vstack([np.zeros(4), np.eye(4)]))
    assert simplex.volume == pytest.approx(1 / 24, rel=1e-14)
    assert len(simplex.halfspaces[1]) == 5


def test_padded_polytope_is_exact() -> None:
    rng = np.random.default_rng(40)
    cube = Polytope.from_halfspaces(np.vstack([np.eye(3), -np.eye(3)]), np.ones(6))
    x = rng.uniform(-1.6, 1.6, size=(3000, 3))
    truth = np.linalg.norm(np.maximum(np.abs(x) - 1, 0), axis=1)
    assert np.allclose(cube.distance(x), truth, atol=1e-12)
    eps = 0.3
    padded = cube.padded(eps)
    clear = np.abs(truth - eps) > 1e-9
    inside = padded.contains(x)
    assert 0.1 < inside[~(truth == 0)].mean() < 0.9
    assert np.array_equal(inside[clear], truth[clear] <= eps)
    # contains(atol) on the polytope itself uses the same exact distance.
    assert np.array_equal(cube.contains(x, atol=eps)[clear], truth[clear] <= eps)
    d = rng.normal(size=(20, 3))
    assert np.allclose(padded.support(d), np.abs(d).sum(axis=1) + eps * np.linalg.norm(d, axis=1))


def test_polytope_distance_against_a_generic_solver() -> None:
    rng = np.random.default_rng(41)
    P = Polytope.from_vertices(rng.normal(size=(25, 3)))
    A, b = P.halfspaces
    x = rng.normal(size=(15, 3)) * 3
    for point, value in zip(x, P.distance(x), strict=True):
        result = minimize(
            lambda z, point=point: 0.5 * np.sum((z - point) ** 2),
            P.vertices.mean(axis=0),
            jac=lambda z, point=point: z - point,
            constraints=[{"type": "ineq", "fun": lambda z: b - A @ z, "jac": lambda z: -A}],
            method="SLSQP",
            options={"ftol": 1e-14, "maxiter": 500},
        )
        assert value == pytest.approx(np.linalg.norm(result.x - point), abs=1e-6)


# --- bad input -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("build", "name"),
    [
        (lambda: Ball([0.0, np.nan], 1.0), "center"),
        (lambda: Ball([0.0, 0.0], -1.0), "radius"),
        (lambda: Ellipsoid([0.0, 0.0], np.eye(3)), "shape"),
        (lambda: Ellipsoid([0.0, 0.0], [[1.0, 0.5], [0.0, 1.0]]), "shape"),
        (lambda: Ellipsoid([0.0, 0.0], -np.eye(2)), "shape"),
        (lambda: Ellipsoid.from_foci([0.0, 0.0], [2.0, 0.0], 0.99), "semi_major"),
        (lambda: Ellipsoid.from_foci([0.0, 0.0], [2.0, 0.0, 0.0], 3.0), "focus2"),
        (lambda: Ellipsoid.from_foci([0.0, 0.0], [2.0, 0.0], np.nan), "semi_major"),
        (lambda: Polytope.from_vertices(np.zeros((5, 3))), "points"),
        (lambda: Polytope.from_vertices([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]), "points"),
        (lambda: Polytope.from_vertices([[0.0], [1.0]]), "points"),
        (lambda: Polytope.from_halfspaces(np.eye(2), [1.0, 1.0]), "bounded"),
        (
            lambda: Polytope.from_halfspaces([[1.0, 0], [-1, 0], [0, 1], [0, -1]], [1, -2, 1, 1]),
            "A",
        ),
        (lambda: Polytope.from_halfspaces(np.eye(2), [1.0]), "b"),
        (lambda: Polytope.from_halfspaces([[1.0, np.inf]], [1.0]), "A"),
    ],
)
def test_bad_input_names_the_argument(build, name: str) -> None:
    with pytest.raises(InvalidInputError, match=name):
        build()


def test_bad_query_shapes_and_values() -> None:
    ellipsoid = Ellipsoid.from_foci([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 1.0)
    with pytest.raises(InvalidInputError, match="points"):
        ellipsoid.contains(np.zeros((4, 2)))
    with pytest.raises(InvalidInputError, match="directions"):
        ellipsoid.support([1.0, np.nan, 0.0])
    with pytest.raises(InvalidInputError, match="atol"):
        ellipsoid.contains(np.zeros(3), atol=-1.0)
    with pytest.raises(InvalidInputError, match="eps"):
        ellipsoid.padded(-0.1)
    assert ellipsoid.contains(np.zeros((2, 5, 3))).shape == (2, 5)
    assert ellipsoid.support(np.ones((4, 1, 3))).shape == (4, 1)
