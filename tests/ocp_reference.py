"""Independent reference computations for the RG-OCP tests: numpy and scipy, nothing of rgocp.

Closed-form double-integrator motion, solve_ivp for nonlinear models, and convex-hull membership
by linear programming, so that the tests check the library's guarantees against code that shares
none of its formulas.
"""

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import linprog
from scipy.spatial import ConvexHull


def unit_ball(n, dim, rng):
    """``n`` points uniform in the unit ball of R^dim, shape (n, dim)."""
    s = unit_sphere(n, dim, rng)
    return s * rng.random(n)[:, None] ** (1.0 / dim)


def unit_sphere(n, dim, rng):
    """``n`` points uniform on the unit sphere of R^dim, shape (n, dim)."""
    s = rng.normal(size=(n, dim))
    return s / np.linalg.norm(s, axis=1, keepdims=True)


def axis_offsets(dim):
    """The ``2 dim`` offsets ``+-e_c``: they maximise a single component of ``G s`` when ``G`` is a
    multiple of the identity (a double integrator), so they are the worst cases of box limits."""
    eye = np.eye(dim)
    return np.vstack([eye, -eye])


def double_integrator_states(x0, u, dt, mass):
    """States at the sample times under piecewise-constant forces, exactly.

    ``v_{k+1} = v_k + u_k dt / m`` and ``p_{k+1} = p_k + v_k dt + u_k dt^2 / (2 m)``.

    Parameters: x0 (2d,), u (K, N, d) in N, dt in s, mass in kg.
    Returns (K, N+1, 2d): position then velocity.
    """
    u = np.asarray(u, dtype=float)
    K, N, d = u.shape
    x0 = np.asarray(x0, dtype=float)
    p = np.empty((K, N + 1, d))
    v = np.empty((K, N + 1, d))
    p[:, 0], v[:, 0] = x0[:d], x0[d:]
    a = u / mass
    for k in range(N):
        p[:, k + 1] = p[:, k] + v[:, k] * dt + 0.5 * a[:, k] * dt**2
        v[:, k + 1] = v[:, k] + a[:, k] * dt
    return np.concatenate([p, v], axis=2)


def double_integrator_along(x0, u, dt, mass, direction, points):
    """``direction . p(t)`` at ``points + 1`` evenly spaced times in each interval (both ends).

    Within interval k, ``p(k dt + tau) = p_k + v_k tau + a_k tau^2 / 2`` exactly.

    Returns (K, N, points + 1).
    """
    d = len(direction)
    X = double_integrator_states(x0, u, dt, mass)
    n = np.asarray(direction, dtype=float)
    p = X[:, :-1, :d] @ n  # (K, N)
    v = X[:, :-1, d:] @ n
    a = (np.asarray(u, dtype=float) / mass) @ n
    tau = np.linspace(0.0, dt, points + 1)
    return p[..., None] + v[..., None] * tau + 0.5 * a[..., None] * tau**2


def offset_gain_velocity(N, dt, mass):
    """``|G_v(t_k)^T e_c|`` of a double integrator, shape (N+1,): a force offset ``s`` held from
    time 0 moves every velocity component by ``k dt s_c / m`` at step k."""
    return np.arange(N + 1) * dt / mass


def nonlinear_states(f, x0, u, dt, rtol=1e-10, atol=1e-12):
    """States at the sample times of ``x' = f(x, u)`` under piecewise-constant controls.

    All K trajectories are stacked into one solve_ivp call (DOP853) per interval.

    Parameters: f(x (K, n), u (K, m)) -> (K, n); x0 (n,); u (K, N, m).
    Returns (K, N+1, n).
    """
    u = np.asarray(u, dtype=float)
    K, N, _ = u.shape
    n = len(x0)
    X = np.empty((K, N + 1, n))
    X[:, 0] = x0
    for k in range(N):
        uk = u[:, k]

        def rhs(_, y, uk=uk):
            return f(y.reshape(K, n), uk).ravel()

        sol = solve_ivp(rhs, (0.0, dt), X[:, k].ravel(), method="DOP853", rtol=rtol, atol=atol)
        assert sol.success, sol.message
        X[:, k + 1] = sol.y[:, -1].reshape(K, n)
    return X


def convex_weights(points, target):
    """Convex weights of ``target`` in the hull of ``points`` with the smallest misfit, by linprog.

    Solves ``min |w @ points - target|_inf`` over ``w >= 0``, ``sum w = 1``.

    Returns ``(w (M,), misfit)``: the misfit is 0 (to the LP's accuracy) exactly when ``target``
    lies in the hull, and otherwise bounds its distance from the hull from below.
    """
    points = np.asarray(points, dtype=float)
    target = np.asarray(target, dtype=float)
    M, d = points.shape
    # Variables [w (M), t]: -t <= points.T w - target <= t.
    A_ub = np.block([[points.T, -np.ones((d, 1))], [-points.T, -np.ones((d, 1))]])
    b_ub = np.concatenate([target, -target])
    A_eq = np.append(np.ones(M), 0.0)[None]
    cost = np.append(np.zeros(M), 1.0)
    res = linprog(cost, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=[1.0], bounds=(0, None),
                  method="highs")  # fmt: skip
    assert res.status == 0, res.message
    w = res.x[:M]
    return w, float(np.max(np.abs(w @ points - target)))


def hull_margin(points, queries):
    """Largest signed facet value of each query for the convex hull of ``points``, shape (Q,).

    Negative inside, zero on the boundary, positive outside (scaled by unit facet normals, so it
    is a distance for points outside near a facet).
    """
    equations = ConvexHull(points).equations  # rows [normal, offset], normal unit
    queries = np.atleast_2d(queries)
    return (queries @ equations[:, :-1].T + equations[:, -1]).max(axis=1)
