"""Reachable temporal coverage: speed-bounded paths between two samples stay in its ellipsoids.

The paths are built here (random polylines traversed at constant speed, simulated double
integrators); membership of the focal locus is checked by rgocp's sets and, independently, by the
focal-sum definition.
"""

import numpy as np
import pytest

from rgocp import InvalidInputError
from rgocp.reach.coverage import speed_bound, temporal_coverage

DT = 2.0
SPEED = 0.5  # L dt = 1 m, a = 0.5 m


def polyline_length(vertices):
    return np.linalg.norm(np.diff(vertices, axis=-2), axis=-1).sum(axis=-1)


def speed_bounded_path(start, end, budget, rng, waypoints, full):
    """Vertices (q+2, d) of a polyline from start to end of length <= budget (== if ``full``).

    Random waypoints are pulled towards or pushed away from the chord by a factor alpha: the
    length is convex in alpha and at most ``budget`` at alpha = 0, so bisection finds the alpha
    that uses exactly the budget (or a random fraction of it).
    """
    t = np.sort(rng.random(waypoints))
    base = start + t[:, None] * (end - start)
    deviation = rng.normal(size=(waypoints, len(start)))
    chord = np.linalg.norm(end - start)
    target = budget if full else chord + rng.random() * (budget - chord)

    def vertices(alpha):
        return np.vstack([start, base + alpha * deviation, end])

    low, high = 0.0, 1.0
    while polyline_length(vertices(high)) < target:
        high *= 2.0
    for _ in range(100):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if polyline_length(vertices(mid)) < target else (low, mid)
    return vertices(low)


def sample_path(vertices, count):
    """``count`` points at equal times along the polyline, traversed at constant speed."""
    lengths = np.linalg.norm(np.diff(vertices, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(lengths)])
    s = np.linspace(0.0, arc[-1], count)
    return np.column_stack([np.interp(s, arc, vertices[:, j]) for j in range(vertices.shape[1])])


def focal_excess(points, f1, f2, semi_major):
    """``|x - f1| + |x - f2| - 2a``: <= 0 exactly inside the spheroid."""
    return (
        np.linalg.norm(points - f1, axis=-1) + np.linalg.norm(points - f2, axis=-1) - 2 * semi_major
    )


def off_foci(points, f1, f2):
    """Mask of the points away from both foci, where the focal sum is differentiable."""
    return (np.linalg.norm(points - f1, axis=1) > 1e-9) & (
        np.linalg.norm(points - f2, axis=1) > 1e-9
    )


def outward_normals(points, f1, f2):
    """Unit gradients of the focal sum ``|x - f1| + |x - f2|`` (points off the foci)."""
    gradient = sum(
        (points - f) / np.linalg.norm(points - f, axis=1, keepdims=True) for f in (f1, f2)
    )
    return gradient / np.linalg.norm(gradient, axis=1, keepdims=True)


@pytest.mark.parametrize("dim", [2, 3])
def test_speed_bounded_paths_stay_in_the_ellipsoid(dim):
    rng = np.random.default_rng(dim)
    x_i = rng.normal(size=dim)
    x_next = x_i + 0.6 * SPEED * DT * np.eye(dim)[0]
    coverage = temporal_coverage(np.stack([x_i, x_next]), DT, SPEED)
    ellipsoid = coverage.ellipsoid(0, 0)
    points = []
    for j in range(1000):
        vertices = speed_bounded_path(
            x_i, x_next, SPEED * DT, rng, waypoints=1 + j % 4, full=j % 2 == 0
        )
        assert polyline_length(vertices) <= SPEED * DT * (1 + 1e-12)
        points.append(sample_path(vertices, 100))
    points = np.concatenate(points)
    assert np.all(ellipsoid.contains(points, atol=1e-12))
    # Extreme paths reach the boundary, so the check could fail with a smaller ellipsoid.
    # A point whose step of 1e-3 along the outward normal (the focal-sum gradient) leaves the
    # ellipsoid is within 1e-3 of its boundary.
    points = points[off_foci(points, x_i, x_next)]
    near = ~ellipsoid.contains(points + 1e-3 * outward_normals(points, x_i, x_next))
    assert near.sum() > 10
    # And a path only 1 % too fast escapes it.
    too_fast = [
        sample_path(speed_bounded_path(x_i, x_next, 1.01 * SPEED * DT, rng, 1, True), 100)
        for _ in range(20)
    ]
    assert not np.all(ellipsoid.contains(np.concatenate(too_fast)))


def test_padded_ellipsoid_contains_points_near_the_paths():
    rng = np.random.default_rng(5)
    x = np.array([[0.0, 0.0, 0.0], [0.3, 0.4, 0.0]])
    eps = 0.05
    coverage = temporal_coverage(x, DT, SPEED, pad=eps)
    ellipsoid = coverage.ellipsoid(0, 0)
    path = np.concatenate(
        [
            sample_path(speed_bounded_path(x[0], x[1], SPEED * DT, rng, 1, True), 100)
            for _ in range(200)
        ]
    )
    offset = rng.normal(size=path.shape)
    offset *= eps / np.linalg.norm(offset, axis=1, keepdims=True)
    assert np.all(ellipsoid.contains(path + offset, atol=1e-12))
    # Pushed a little further outwards, points of the extreme paths leave it.
    path = path[off_foci(path, x[0], x[1])]
    assert not np.all(ellipsoid.contains(path + 1.05 * eps * outward_normals(path, x[0], x[1])))


def spheroid_boundary(f1, f2, a, count, rng):
    """Random points on the spheroid with foci f1, f2 and semi-major a, and the unit normals."""
    c_vec = 0.5 * (f2 - f1)
    c = np.linalg.norm(c_vec)
    b = np.sqrt(a * a - c * c)
    e = c_vec / c
    basis = np.linalg.svd(e[None])[2]  # rows: e (up to sign) and two normals
    u = rng.normal(size=(count, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    local = u * np.array([a, b, b])
    points = 0.5 * (f1 + f2) + local @ basis
    # Gradient of the quadratic form, in the frame of (e, n1, n2).
    normals = (local / np.array([a, b, b]) ** 2) @ basis
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    assert np.abs(basis[0] @ e) == pytest.approx(1.0)
    return points, normals


@pytest.fixture
def random_coverage():
    rng = np.random.default_rng(12)
    M, N = 4, 3
    steps = rng.normal(size=(M, N, 3))
    steps *= (SPEED * DT * rng.uniform(0.2, 0.95, size=(M, N)))[..., None] / np.linalg.norm(
        steps, axis=-1, keepdims=True
    )
    x = np.concatenate([np.zeros((M, 1, 3)), np.cumsum(steps, axis=1)], axis=1)
    pad = np.array([0.0, 0.02, 0.05, 0.03])
    return x, pad, temporal_coverage(x, DT, SPEED, pad=pad)


def test_support_is_attained_by_the_padded_ellipsoids(random_coverage):
    x, pad, coverage = random_coverage
    rng = np.random.default_rng(13)
    p = rng.normal(size=(200, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    h = coverage.support(p)  # (N, D)
    a = coverage.semi_major
    N = x.shape[1] - 1
    assert h.shape == (N, len(p))
    np.testing.assert_allclose(coverage.support(3 * p), h, rtol=0, atol=1e-15)  # normalised
    np.testing.assert_allclose(coverage.pad, np.maximum(pad[:-1], pad[1:]))
    for i in range(N):
        eps = coverage.pad[i]
        best = np.full(len(p), -np.inf)
        for k in range(len(x)):
            f1, f2 = x[k, i], x[k, i + 1]
            points, normals = spheroid_boundary(f1, f2, a, 20_000, rng)
            boundary = points + eps * normals
            # Upper side: no boundary point of any padded ellipsoid exceeds the support.
            assert np.all(boundary @ p.T <= h[i][None] + 1e-12)
            # Attained side: the maximiser x_c + Q p / sqrt(p.Q p) + eps p, a boundary point
            # (checked by the focal sum), gives the support.
            c_vec = 0.5 * (f2 - f1)
            e = c_vec / np.linalg.norm(c_vec)
            Q = (a * a - c_vec @ c_vec) * np.eye(3) + (c_vec @ c_vec) * np.outer(e, e)
            Qp = p @ Q
            top = 0.5 * (f1 + f2) + Qp / np.sqrt(np.sum(p * Qp, axis=1))[:, None]
            assert np.all(np.abs(focal_excess(top, f1, f2, a)) < 1e-12)
            best = np.maximum(
                best, np.maximum((boundary @ p.T).max(axis=0), np.sum((top + eps * p) * p, axis=1))
            )
        np.testing.assert_allclose(h[i], best, rtol=0, atol=1e-6)


def test_hull_contains_every_padded_ellipsoid(random_coverage):
    x, _, coverage = random_coverage
    rng = np.random.default_rng(14)
    for i in range(x.shape[1] - 1):
        hull = coverage.hull(i, directions=64)
        eps = coverage.pad[i]
        for k in range(len(x)):
            points, normals = spheroid_boundary(
                x[k, i], x[k, i + 1], coverage.semi_major, 5000, rng
            )
            assert np.all(hull.contains(points + eps * normals, atol=1e-9))
        # Not the whole space: the hull is bounded by the support in each of its normals.
        assert hull.volume < (2 * coverage.semi_major + 2 * eps + np.ptp(x[:, i : i + 2])) ** 3


def test_degenerate_ellipsoid_is_the_segment():
    x = np.array([[0.0, 0.0, 0.0], [SPEED * DT, 0.0, 0.0]])
    coverage = temporal_coverage(x, DT, SPEED)
    p = np.array([[1.0, 0, 0], [0, 1.0, 0], [1.0, 1.0, 0]]) / np.array([[1], [1], [np.sqrt(2)]])
    np.testing.assert_allclose(coverage.support(p)[0], [1.0, 0.0, 1 / np.sqrt(2)], atol=1e-15)
    ellipsoid = coverage.ellipsoid(0, 0)
    assert np.all(ellipsoid.contains(np.linspace(x[0], x[1], 50)))
    assert not np.any(ellipsoid.contains(np.linspace(x[0], x[1], 50) + np.array([0, 1e-6, 0])))


def test_speed_bound_formula():
    assert speed_bound(0.25, 0.5 / 32, 1.0) == pytest.approx(0.25 + 0.5 / 64, abs=1e-16)
    assert speed_bound(1.0, 0.0, 3.0) == 1.0
    assert speed_bound(0.0, 2.0, 3.0) == pytest.approx(3.0)
    with pytest.raises(InvalidInputError, match="v_sup"):
        speed_bound(-1.0, 1.0, 1.0)
    with pytest.raises(InvalidInputError, match="dt"):
        speed_bound(1.0, 1.0, 0.0)


def test_samples_too_far_apart_are_named():
    x = np.zeros((3, 5, 3))
    x[:, :, 0] = np.arange(5) * 0.9 * SPEED * DT
    x[1, 3, 0] = x[1, 2, 0] + 1.5 * SPEED * DT  # trajectory 1, samples 2 -> 3
    x[1, 4, 0] = x[1, 3, 0]
    with pytest.raises(InvalidInputError, match=r"Samples 2 and 3 of trajectory 1"):
        temporal_coverage(x, DT, SPEED)
    with pytest.raises(InvalidInputError, match="pad"):
        temporal_coverage(x[:1, :2], DT, SPEED, pad=-1.0)
    with pytest.raises(InvalidInputError, match="positions"):
        temporal_coverage(np.zeros((3, 1, 3)), DT, SPEED)


def double_integrator_paths(count, v_sup, a_sup, dt, rng, pieces=8, fine=20):
    """Random trajectories (count, pieces * fine + 1, 3) with |v| <= v_sup at both ends and
    |a| <= a_sup (piecewise constant) in between, integrated exactly on a fine grid."""
    paths = []
    h = dt / pieces
    tau = np.linspace(0.0, h, fine + 1)[1:]
    while len(paths) < count:
        v = rng.normal(size=3)
        v *= v_sup * rng.random() ** (1 / 3) / np.linalg.norm(v)
        acc = rng.normal(size=(pieces, 3))
        acc *= (
            a_sup
            * rng.uniform(0.5, 1.0, size=(pieces, 1))
            / np.linalg.norm(acc, axis=1, keepdims=True)
        )
        if len(paths) % 4 == 0:
            # Extreme: leave at full speed, speed up along the motion, then slow back to v_sup.
            v = v_sup * acc[0] / np.linalg.norm(acc[0])
            acc = a_sup * np.vstack([np.tile(v, (pieces // 2, 1)), -np.tile(v, (pieces // 2, 1))])
            acc /= v_sup
        x = rng.normal(size=3)
        points = [x]
        for a in acc:
            points.append(x + np.outer(tau, v) + 0.5 * np.outer(tau**2, a))
            x, v = x + h * v + 0.5 * h * h * a, v + h * a
        if np.linalg.norm(v) <= v_sup * (1 + 1e-12):
            paths.append(np.vstack(points))
    return np.stack(paths)


def test_double_integrator_stays_in_the_rtc_of_its_speed_bound():
    rng = np.random.default_rng(21)
    v_sup, a_sup, dt = 0.25, 0.5 / 32, 1.0
    L = speed_bound(v_sup, a_sup, dt)
    paths = double_integrator_paths(1000, v_sup, a_sup, dt, rng)
    ends = paths[:, [0, -1]]
    coverage = temporal_coverage(ends, dt, L)
    excess = []
    for k, path in enumerate(paths):
        assert np.all(coverage.ellipsoid(k, 0).contains(path, atol=1e-12))
        excess.append(focal_excess(path, ends[k, 0], ends[k, 1], coverage.semi_major).max())
    assert max(excess) <= 1e-12
    # The bound L is reached: the extreme paths peak at speed v_sup + a_sup dt / 2.
    speeds = np.linalg.norm(np.diff(paths, axis=1), axis=-1) / (dt / (paths.shape[1] - 1))
    assert speeds.max() == pytest.approx(L, rel=1e-3)
    assert speeds.max() <= L * (1 + 1e-12)


def test_samples_accepted_within_rtol_are_covered():
    x = np.array([[0.0, 0.0, 0.0], [SPEED * DT * (1 + 1e-10), 0.0, 0.0]])
    coverage = temporal_coverage(x, DT, SPEED)
    assert coverage.support(np.array([[1.0, 0.0, 0.0]]))[0, 0] >= x[1, 0]
    assert np.all(coverage.ellipsoid(0, 0).contains(x))
