"""Independent reference computations for the tests: scipy's solve_ivp, nothing of rgocp."""

import numpy as np
from scipy.integrate import solve_ivp
from scipy.spatial import ConvexHull


def hat(v):
    """The skew matrices (..., 3, 3) of vectors ``v`` (..., 3), in ``v``'s dtype (longdouble
    references keep their precision): ``hat(a) @ b == cross(a, b)``."""
    out = np.zeros((*v.shape, 3), dtype=v.dtype)
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    return out - np.swapaxes(out, -1, -2)


def propagate_attitude(inertia, R0, w0_body, times, rtol=1e-12, atol=1e-13):
    """Torque-free motion of K bodies by one solve_ivp call (DOP853) on the stacked state.

    Parameters: inertia (3,) principal moments, R0 (K, 3, 3), w0_body (K, 3), times (T,).
    Returns R (K, T, 3, 3) and w (K, T, 3).
    """
    J = np.asarray(inertia, dtype=float)
    K = len(R0)

    def rhs(_, y):
        R = y[: 9 * K].reshape(K, 3, 3)
        w = y[9 * K :].reshape(K, 3)
        W = np.zeros((K, 3, 3))
        W[:, 0, 1], W[:, 0, 2], W[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
        W[:, 1, 0], W[:, 2, 0], W[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
        dR = R @ W
        dw = -np.cross(w, w * J) / J
        return np.concatenate([dR.ravel(), dw.ravel()])

    y0 = np.concatenate([np.asarray(R0, float).ravel(), np.asarray(w0_body, float).ravel()])
    sol = solve_ivp(
        rhs, (times[0], times[-1]), y0, method="DOP853", t_eval=times, rtol=rtol, atol=atol
    )
    assert sol.success, sol.message
    R = sol.y[: 9 * K].T.reshape(len(times), K, 3, 3).transpose(1, 0, 2, 3)
    w = sol.y[9 * K :].T.reshape(len(times), K, 3).transpose(1, 0, 2)
    return R, w


def random_tangent_ball(n, radius, rng, boundary_fraction=0.5):
    """Rotation vectors: uniform in the ball of ``radius``, a fraction of them on its boundary."""
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    r = radius * rng.random(n) ** (1 / 3)
    r[: int(boundary_fraction * n)] = radius
    return v * r[:, None]


def ball_rotations(rng, center, radius, count):
    """Rotations (count, 3, 3) in the geodesic ball B(center, radius), uniform in its tangent
    ball, a third of them on the boundary."""
    from scipy.spatial.transform import Rotation

    d = rng.normal(size=(count, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = radius * rng.random(count) ** (1 / 3)
    r[: count // 3] = radius
    return center @ Rotation.from_rotvec(d * r[:, None]).as_matrix()


def grasp_realisations(body, ball, grasp, n, seed, times):
    """Grasp positions (n, T, 3) of realisations of ``body`` (a RigidBody: its inertia, rate and
    rate ball are read, nothing of its propagation used) from ``ball``: half the orientations
    and half the rate offsets on their spheres (independently), the rest uniform in the balls;
    non-principal inertia is propagated in the principal frame."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    R0 = ball.center @ Rotation.from_rotvec(random_tangent_ball(n, ball.radius, rng)).as_matrix()
    rates = np.broadcast_to(body.omega, (n, 3)).copy()
    if body.omega_radius > 0:
        rates += random_tangent_ball(n, body.omega_radius, rng)[rng.permutation(n)]
    w0 = np.einsum("kji,kj->ki", R0, rates) if body.omega_frame == "world" else rates
    axes = body.principal_axes
    R, _ = propagate_attitude(body.principal_moments, R0 @ axes, w0 @ axes, times)
    return R @ (axes.T @ np.asarray(grasp, float))


def body_frame_extremes(body, ball, grasp, n, seed, times, directions):
    """Realisations at the true set's extremes for a rate known in the body frame, (m, T, 3).

    ``R(t) = Ro exp(hat(xi)) Psi(t; d)``: every rate's orientations trace the exact geodesic cap
    of radius ``rho`` around ``u = Psi(t; d) r`` (a turn by at most ``rho`` moves ``u`` by at
    most that angle and reaches every point so close). For each direction ``a`` (per time, a
    list of (m_i, 3) arrays) and ``b = Ro^T a``: the rate with the largest ``b.u`` (of ``n``
    solve_ivp motions from the identity, half of the offsets on the rate sphere), turned towards
    ``b`` by ``min(angle, rho)`` with scipy's Rotation. Shorter lists repeat their last point."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    rates = body.omega + random_tangent_ball(n, body.omega_radius, rng)
    axes = body.principal_axes
    R, _ = propagate_attitude(
        body.principal_moments, np.broadcast_to(axes, (n, 3, 3)), rates @ axes, times
    )
    U = R @ (axes.T @ np.asarray(grasp, float))  # (n, T, 3)
    out = []
    for i, a in enumerate(directions):
        b = a @ ball.center
        # In blocks of directions: (directions x n) at once needs gigabytes with a dense hull.
        best = np.concatenate(
            [
                np.argmax(block @ U[:, i].T, axis=1)
                for block in np.array_split(b, -(-len(b) // 4096))
            ]
        )
        u = U[best, i]
        axis = np.cross(u, b)
        sine = np.linalg.norm(axis, axis=1)
        angle = np.arctan2(sine, np.sum(u * b, axis=1))
        turn = np.where(sine > 1e-12, np.minimum(angle, ball.radius) / np.maximum(sine, 1e-300), 0)
        out.append(Rotation.from_rotvec(axis * turn[:, None]).apply(u) @ ball.center.T)
    m = max(len(x) for x in out)
    return np.stack([np.concatenate([x, np.repeat(x[-1:], m - len(x), 0)]) for x in out], 1)


def support_miss(tube, truth):
    """Per time, max over directions of ``h_truth(a) - max_k a.p_k``: how far the bare hull of
    the tube's sample points misses ``truth`` (K, T, 3), m. The directions are a 1500-point
    sphere cover and every facet normal of the samples' hull, whose support is the facet's own
    offset (flat point sets, t = 0 with few samples, have no facets and need none)."""
    from scipy.spatial import ConvexHull

    from rgocp.geometry.covers import sphere_cover

    def extreme(points):  # a set's hull vertices: the same support in every direction
        try:
            return points[ConvexHull(points).vertices]
        except Exception:  # flat or too few
            return points

    cover, _ = sphere_cover(1500)

    def support(points):  # max over the points per cover direction, in blocks kept in cache
        h = np.full(len(cover), -np.inf)
        for k in range(0, len(points), 1024):
            h = np.maximum(h, (points[k : k + 1024] @ cover.T).max(axis=0))
        return h

    miss = np.empty(len(tube.times))
    for i in range(len(tube.times)):
        pts, y = tube.points[:, i], extreme(truth[:, i])
        miss[i] = np.max(support(y) - support(pts))
        try:
            facets = ConvexHull(pts).equations  # unit normal a and offset: a.p + offset <= 0
        except Exception:
            continue
        # a.y + offset for every pair as products of [y, 1] with [a; offset] in blocks of 1024
        # points by 64 facets (half a MB, in cache: 3x faster than whole products of up to 2e6
        # pairs, which went to memory three times over), the same maximum over every pair.
        rows = np.column_stack([y, np.ones(len(y))])
        planes = np.ascontiguousarray(facets.T)
        for j in range(0, planes.shape[1], 64):
            for k in range(0, len(rows), 1024):
                block = rows[k : k + 1024] @ planes[:, j : j + 64]
                miss[i] = max(miss[i], float(block.max()))
    return miss


def padded_hull_contains(target_set, points, atol):
    """``target_set.contains(points, atol)`` for a TargetSet ``hull(P) (+) B(pad)`` and points
    (K, 3), with the exact projection (one NNLS per point outside the hull) only where it can
    decide anything: a point within ``pad + atol`` of one of the set's own points ``P`` lies in
    the set by its definition (that point is in the hull), so it is inside without one. The
    others go to ``contains`` as they are; a point the projection puts outside is outside here
    too, so the answer is the same (to rounding) at a fraction of the projections."""
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=float)
    nearest, _ = cKDTree(target_set.points).query(points)
    inside = nearest <= target_set.pad + atol
    if not np.all(inside):
        inside[~inside] = target_set.contains(points[~inside], atol)
    return inside


def attained_support(dynamics, c, tau, uncertainty, sign=1.0):
    """``sign * x_c(tau)`` of a linear chaser under the initial error and the disturbance that
    attain the support of its deviation (rgocp.online.uncertainty, step 2): each error block
    along its row of ``expm(A tau)``, the disturbance bang-bang along ``expm(A (tau - s))``'s
    row, integrated by ``solve_ivp``."""
    from scipy.linalg import expm

    def unit(v):
        norm = np.linalg.norm(v)
        return v / norm if norm > 0 else v

    u = uncertainty
    A, pos, vel = dynamics.A, dynamics.position_indices, dynamics.velocity_indices
    row = expm(A * tau)[c]
    e = np.zeros(A.shape[0])
    e[pos] = sign * u.eps_position * unit(row[pos])
    e[vel] = sign * u.eps_velocity * unit(row[vel])

    def rhs(s, x):
        dx = A @ x
        dx[vel] += sign * u.w_max * unit(expm(A * (tau - s))[c, vel])
        return dx

    sol = solve_ivp(rhs, (0.0, tau), e, method="DOP853", rtol=1e-10, atol=1e-14)
    return sign * sol.y[c, -1]


def deepest_hole(cover):
    """The unit direction farthest (in angle) from every point of a sphere ``cover`` (K, 3), and
    a unit grasp point perpendicular to it and to z: a cover's facet normals are the centres of
    its empty caps, and the deepest is the one whose nearest point is farthest."""
    holes = ConvexHull(cover).equations[:, :3]
    holes /= np.linalg.norm(holes, axis=1, keepdims=True)
    v = holes[np.argmax(np.arccos(np.clip((holes @ cover.T).max(axis=1), -1.0, 1.0)))]
    grasp = np.cross(v, [0.0, 0.0, 1.0])
    return v, grasp / np.linalg.norm(grasp)
