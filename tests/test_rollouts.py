"""Rollouts of a sampled control set and the padding that makes their hull conservative.

References are independent of rgocp: scipy's expm for the linear systems, solve_ivp for the
nonlinear one, NNLS for distances to convex hulls.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.optimize import nnls

from rgocp import InvalidInputError
from rgocp.dynamics import HCW, DoubleIntegrator, Dynamics
from rgocp.geometry.covers import sphere_cover
from rgocp.reach.rollouts import ball_covering_radius, rollouts

MASS = 32.0
MEAN_MOTION = 0.0011  # rad/s, a low Earth orbit
DIRECTIONS = 30


def continuous_matrices(system):
    """(A, B) written out here from the textbook equations, not read from rgocp."""
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    if system == "hcw":
        n = MEAN_MOTION
        A[3, 0], A[3, 4], A[4, 3], A[5, 2] = 3 * n**2, 2 * n, -2 * n, -(n**2)
    B = np.vstack([np.zeros((3, 3)), np.eye(3) / MASS])
    return A, B


def exact_rollout(system, x0, controls, dt):
    """States (K, N+1, 6) under controls (K, N, 3) held over each interval, by expm."""
    A, B = continuous_matrices(system)
    block = np.zeros((9, 9))
    block[:6, :6], block[:6, 6:] = A, B
    E = expm(block * dt)
    Ad, Bd = E[:6, :6], E[:6, 6:]
    K, N = controls.shape[:2]
    X = np.empty((K, N + 1, 6))
    X[:, 0] = x0
    for k in range(N):
        X[:, k + 1] = X[:, k] @ Ad.T + controls[:, k] @ Bd.T
    return X


def make_system(system):
    return DoubleIntegrator(MASS) if system == "double_integrator" else HCW(MEAN_MOTION, MASS)


def random_offsets(n, rng):
    """Unit-ball offsets: the first half on the sphere, the rest uniform in the ball."""
    s = rng.normal(size=(n, 3))
    s /= np.linalg.norm(s, axis=1, keepdims=True)
    r = rng.random(n) ** (1 / 3)
    r[: n // 2] = 1.0
    return s * r[:, None]


def hull_distance_bounds(points, queries):
    """Lower and upper bounds of the distance from each query to the convex hull of ``points``.

    NNLS on the system augmented by a heavily weighted row of ones gives weights lambda >= 0;
    normalised to sum 1 they give a point z of the hull, so |y - z| bounds the distance from
    above. The hyperplane through y normal to y - z bounds it from below:
    n.y - max_j n.x_j (zero if negative).
    """
    weight = 1e4 * max(1.0, float(np.abs(points).max()))
    A = np.vstack([points.T, np.full(len(points), weight)])
    lower = np.empty(len(queries))
    upper = np.empty(len(queries))
    for i, y in enumerate(queries):
        lam, _ = nnls(A, np.append(y, weight))
        z = (lam / lam.sum()) @ points
        gap = y - z
        upper[i] = np.linalg.norm(gap)
        if upper[i] == 0:
            lower[i] = 0.0
            continue
        normal = gap / upper[i]
        lower[i] = max(0.0, normal @ y - np.max(points @ normal))
    return lower, upper


@pytest.fixture(params=["double_integrator", "hcw"])
def linear_case(request):
    system = request.param
    rng = np.random.default_rng(7)
    N, dt = 12, 1.0 if system == "double_integrator" else 60.0
    x0 = rng.normal(size=6) * np.array([1, 1, 1, 0.01, 0.01, 0.01])
    u_nominal = 0.1 * rng.normal(size=(N, 3))
    radius = 0.2
    s, theta = sphere_cover(DIRECTIONS)
    result = rollouts(make_system(system), x0, u_nominal, radius, s, dt)
    return system, x0, u_nominal, radius, s, theta, dt, result


def test_linear_rollouts_match_an_expm_recursion(linear_case):
    system, x0, u, radius, s, theta, dt, result = linear_case
    controls = np.concatenate([u[None], u[None] + radius * s[:, None, :]])
    X = exact_rollout(system, x0, controls, dt)
    scale = np.abs(X).max()
    np.testing.assert_allclose(result.nominal, X[0], rtol=0, atol=1e-12 * max(1.0, scale))
    np.testing.assert_allclose(result.states, X[1:], rtol=0, atol=1e-12 * max(1.0, scale))
    assert result.certified
    assert result.covering_angle == pytest.approx(theta, abs=1e-12)
    assert result.pad.shape == (len(u) + 1,) and result.pad[0] == 0


def test_linear_padding_is_conservative_and_not_vacuous(linear_case):
    system, x0, u, radius, _, _, dt, result = linear_case
    rng = np.random.default_rng(11)
    offsets = random_offsets(10_000, rng)
    truth = exact_rollout(system, x0, u[None] + radius * offsets[:, None, :], dt)
    worst_fraction = 0.0
    for k in (1, len(u) // 2, len(u)):
        lower, upper = hull_distance_bounds(result.states[:, k], truth[:, k])
        # The hull distance is at most `upper`: this is the guarantee, with no tolerance.
        assert np.all(upper <= result.pad[k]), (k, upper.max(), result.pad[k])
        assert np.all(lower <= upper + 1e-12 * max(1.0, np.abs(truth[:, k]).max()))
        worst_fraction = max(worst_fraction, lower.max() / result.pad[k])
    # Some reachable states need most of the padding: the bound is not absurdly loose (the tight
    # constant is R |G| (1 - cos theta) against the padding's R |G| (1/cos theta - 1)).
    assert worst_fraction > 0.75


def test_directions_that_do_not_surround_the_origin_are_rejected():
    s, _ = sphere_cover(40)
    upper = s[s[:, 2] > 0.05]  # all in an open hemisphere
    system = DoubleIntegrator(MASS)
    u = np.zeros((3, 3))
    with pytest.raises(InvalidInputError, match="origin"):
        rollouts(system, np.zeros(6), u, 0.1, upper, 1.0)
    with pytest.raises(InvalidInputError, match="covering_angle"):
        rollouts(system, np.zeros(6), u, 0.1, upper, 1.0, covering_angle=np.pi / 2)
    with pytest.raises(InvalidInputError, match="unit"):
        rollouts(system, np.zeros(6), u, 0.1, 2 * s, 1.0)


def test_non_3d_controls_need_a_covering_angle():
    system = DoubleIntegrator(1.0, dim=2)
    angle = 2 * np.pi * np.arange(8) / 8
    s = np.column_stack([np.cos(angle), np.sin(angle)])
    with pytest.raises(InvalidInputError, match="covering_angle"):
        rollouts(system, np.zeros(4), np.zeros((3, 2)), 0.1, s, 1.0)
    result = rollouts(system, np.zeros(4), np.zeros((3, 2)), 0.1, s, 1.0, covering_angle=np.pi / 8)
    assert result.states.shape == (8, 4, 4) and result.certified


@pytest.mark.parametrize("m", [4, 6, 12, 30, 100])
def test_ball_covering_radius_bounds_brute_force(m):
    s, theta = sphere_cover(m)
    cover = np.vstack([np.zeros(3), s])
    rng = np.random.default_rng(m)
    x = random_offsets(60_000, rng)
    # The worst points lie on the rays through the Voronoi vertices, which sit at angle theta
    # from their nearest cover direction: add dense points on the rays of the farthest ones.
    directions = rng.normal(size=(200_000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    nearest = np.max(directions @ s.T, axis=1)
    far = directions[np.argsort(nearest)[:50]]
    radii = np.linspace(0.0, 1.0, 401)
    x = np.vstack([x, (far[:, None, :] * radii[None, :, None]).reshape(-1, 3)])
    brute = np.sqrt(np.min(np.sum((x[:, None, :] - cover[None]) ** 2, axis=-1), axis=1)).max()
    bound = ball_covering_radius(theta)
    assert brute <= bound + 1e-12  # rounding of the brute-force norms
    # Tight: the sampled worst case reaches the bound (capped at 1, the distance to the origin).
    assert brute > bound - 5e-3


# A double integrator with quadratic drag, m v' = u - m c |v| v, for the Lipschitz padding.
DRAG_MASS, DRAG = 2.0, 0.1


def drag_field(x, u):
    v = x[..., 3:]
    speed = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.concatenate([v, u / DRAG_MASS - DRAG * speed * v], axis=-1)


def drag_flow(x0, controls, dt):
    """Exact-to-1e-12 flow (K, N+1, 6) by solve_ivp, controls (K, N, 3) held per interval."""
    K, N = controls.shape[:2]
    X = np.empty((K, N + 1, 6))
    X[:, 0] = x0
    for k in range(N):
        u = controls[:, k]

        def rhs(_, y, u=u):
            return drag_field(y.reshape(K, 6), u).ravel()

        sol = solve_ivp(rhs, (0.0, dt), X[:, k].ravel(), method="DOP853", rtol=1e-12, atol=1e-12)
        assert sol.success, sol.message
        X[:, k + 1] = sol.y[:, -1].reshape(K, 6)
    return X


def test_nonlinear_lipschitz_padding_covers_every_offset():
    rng = np.random.default_rng(3)
    N, dt, radius = 10, 0.2, 0.2
    x0 = np.array([0.0, 0.0, 0.0, 1.0, 0.5, 0.0])
    u = 0.3 * rng.uniform(-1, 1, size=(N, 3)) / np.sqrt(3)  # |u*| <= 0.3 N
    T = N * dt
    # Lipschitz constants over the region the trajectories visit. Along any trajectory
    # d|v|/dt = v.u / (m |v|) - c |v|^2 <= |u| / m <= (0.3 + R) / m = 0.25 m/s^2, so
    # |v| <= |v0| + 0.25 T = 1.62 m/s < v_max = 2 m/s; the set {|v| <= v_max} is convex, which
    # Gronwall's argument needs (it bounds f between two trajectories by the mean-value theorem).
    # df/dx = [[0, I], [0, D]] with D = -c (|v| I + v v^T / |v|), |D| = 2 c |v|, so
    # |df/dx (a, b)|^2 = |b|^2 + |D b|^2 <= (1 + 4 c^2 v_max^2) |(a, b)|^2; df/du = [0; I/m].
    v_max = 2.0
    assert np.linalg.norm(x0[3:]) + (0.3 + radius) / DRAG_MASS * T < v_max
    l_x = np.sqrt(1 + (2 * DRAG * v_max) ** 2)
    l_u = 1 / DRAG_MASS
    system = Dynamics(drag_field, 6, 3, vectorized=True)
    s, _ = sphere_cover(DIRECTIONS)
    certified = rollouts(system, x0, u, radius, s, dt, lipschitz=(l_x, l_u))
    estimated = rollouts(system, x0, u, radius, s, dt)
    assert certified.certified and not estimated.certified
    np.testing.assert_array_equal(certified.states, estimated.states)

    offsets = random_offsets(2000, rng)
    truth = drag_flow(x0, u[None] + radius * offsets[:, None, :], dt)
    assert np.linalg.norm(truth[..., 3:], axis=-1).max() < v_max
    # rgocp's RK4 samples are accurate far beyond the padding's scale.
    reference = drag_flow(x0, np.concatenate([u[None], u[None] + radius * s[:, None, :]]), dt)
    assert np.abs(certified.nominal - reference[0]).max() < 1e-7
    assert np.abs(certified.states - reference[1:]).max() < 1e-7

    samples = np.concatenate([certified.nominal[None], certified.states])  # (M+1, N+1, 6)
    gaps = np.linalg.norm(truth[:, None] - samples[None], axis=-1).min(axis=1)  # (K, N+1)
    assert np.all(gaps <= certified.pad[None])
    assert gaps[:, 1:].max() > 0  # the test states are not the samples themselves
    assert np.all(estimated.pad <= certified.pad)
    assert np.all(np.isfinite(estimated.pad)) and estimated.pad[-1] > 0


def test_directions_off_the_unit_sphere_are_rejected():
    angle = 2 * np.pi * np.arange(8) / 8
    s = (1 - 5e-6) * np.column_stack([np.cos(angle), np.sin(angle)])
    with pytest.raises(InvalidInputError, match="unit"):
        rollouts(
            DoubleIntegrator(1.0, dim=2),
            np.zeros(4),
            np.zeros((3, 2)),
            0.1,
            s,
            1.0,
            covering_angle=np.pi / 8,
        )
