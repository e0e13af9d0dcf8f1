"""The boundary case from the exact second-order term (rgocp.reach.boundary_curvature).

Against motions propagated by scipy's solve_ivp (tests/reference.py, nothing of rgocp): the
exact term ``G_2`` against finite differences along great circles of the orientation sphere,
the remainder constant ``G_3`` against the measured Taylor remainder (its cube law, and a too
small constant caught), and the paper's tube against dense realisations at every time.
"""

import numpy as np
import pytest
from reference import grasp_realisations, hat, propagate_attitude, support_miss
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from rgocp import InvalidInputError
from rgocp.dynamics import RigidBody
from rgocp.geometry.covers import sphere_cover
from rgocp.geometry.geodesic_ball import GeodesicBall
from rgocp.reach.attitude_bounds import variation_bounds
from rgocp.reach.boundary_curvature import (
    _arc_remainder,
    boundary_curvature_miss,
    model_remainder,
    third_variation_bound,
)
from rgocp.reach.lifted import lifted_tube

INERTIA = np.array([29.2, 30.0, 38.4])
GRASP = np.array([1.0, 0.0, 0.0])
PAPER_RATE = np.array([0.0, 0.0698, 0.0])
RHO = 0.17

#: The fields of step 7's ArcTerms that are per sample, (K, T).
_PER_SAMPLE_TERMS = (
    "k_2", "x_k", "p_k", "bilinear", "mixed", "df_tangent", "df_radial", "df_norm"
)  # fmt: skip


def _paper_body():
    return RigidBody(np.diag(INERTIA), PAPER_RATE)


def _grasps(xi, times):
    """Grasp points (n, T, 3) of the world-rate motions from ``exp(hat(xi))``, by solve_ivp."""
    R0 = Rotation.from_rotvec(xi).as_matrix()
    R, _ = propagate_attitude(INERTIA, R0, np.einsum("kji,j->ki", R0, PAPER_RATE), times)
    return R @ GRASP


def _miss(tangents, times, chord):
    """The module's boundary case on ``tangents`` with the Gronwall constants (as lifted)."""
    body = _paper_body()
    omega = float(np.linalg.norm(PAPER_RATE))
    l_1, k_1 = variation_bounds(INERTIA, omega, times, "world")
    k_2 = third_variation_bound(INERTIA, omega, RHO, times, l_1, k_1)
    return boundary_curvature_miss(
        body,
        np.eye(3),
        tangents,
        times,
        GRASP,
        rho=RHO,
        chord=chord,
        jacobian=l_1,
        second_variation=k_1,
        third_variation=k_2,
        hessian=np.linalg.norm(GRASP) * (k_1 + l_1**2),
    )


def _circle(x, u, s):
    """Points at arc ``s`` (n,) from ``x`` (n, 3) along the tangents ``u`` on the sphere."""
    return RHO * (np.cos(s / RHO)[:, None] * x + np.sin(s / RHO)[:, None] * u)


def _tangents(x, count):
    """Each unit point of ``x`` (K, 3) repeated ``count`` times, with ``count`` unit tangents
    evenly over the half circle of its tangent plane: (K count, 3) each."""
    e1 = np.cross(x, [0.3, 0.5, 0.8])
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(x, e1)
    theta = np.pi * np.arange(count) / count
    U = np.cos(theta)[None, :, None] * e1[:, None] + np.sin(theta)[None, :, None] * e2[:, None]
    return np.repeat(x, count, 0), U.reshape(-1, 3)


def test_exact_term_and_remainder_hold_against_independent_motions():
    rng = np.random.default_rng(3)
    times = np.array([0.0, 10.0, 20.0, 30.0])
    x = rng.normal(size=(10, 3))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    chord = float(2 * RHO * np.sin(sphere_cover(250)[1] / 2))
    out = _miss(RHO * x, times, chord)
    ell = out.arc
    # 12 tangents per point, evenly over the half circle (Q(u) is even in u).
    X, U = _tangents(x, 12)
    h = 1e-3
    arcs = [-2 * h, -h, 0.0, h, 2 * h, ell / 4, ell / 2, ell]
    g = np.stack([_grasps(_circle(X, U, np.full(len(X), s)), times) for s in arcs])  # (8, n, T, 3)
    # Fifth-order stencils (error h^4): the first and second derivatives along the circle.
    d1 = (-g[4] + 8 * g[3] - 8 * g[1] + g[0]) / (12 * h)
    d2 = (-g[4] + 16 * g[3] - 30 * g[2] + 16 * g[1] - g[0]) / (12 * h**2)
    curvature = np.repeat(out.curvature, 12, 0)  # (n, T)
    third = np.repeat(out.third, 12, 0)
    measured = np.linalg.norm(d2, axis=-1)
    # The exact term bounds every direction's and is attained (max over the 12 tangents).
    assert np.all(measured <= curvature), (measured / curvature).max()
    attained = measured.reshape(10, 12, -1).max(axis=1) / out.curvature
    assert attained.min() > 0.9, attained.min()
    ratios = []
    for j, s in enumerate([ell / 4, ell / 2, ell]):
        remainder = np.linalg.norm(g[5 + j] - g[2] - s * d1 - s**2 / 2 * d2, axis=-1)
        bound = third * s**3 / 6  # |g''(s) - g''(0)| <= G_3 s, integrated twice
        assert np.all(remainder <= bound), (remainder / bound).max()
        ratios.append(remainder / s**3)
    # The cube law: remainder / s^3 nearly constant over a factor 4 in s.
    for a, b in ((ratios[0], ratios[1]), (ratios[1], ratios[2])):
        change = np.median(b / a)
        assert 0.8 < change < 1.25, change
    # The test can fail: the remainder constant at half is caught (measured: 0.53 of it at
    # t = 0, where the circle's own terms dominate G_3; at 30 s the Gronwall bound of the third
    # variation makes G_3 about five times the measured third derivative).
    remainder = np.linalg.norm(g[7] - g[2] - ell * d1 - ell**2 / 2 * d2, axis=-1)
    assert np.any(remainder > third * ell**3 / 6 / 2)
    assert np.all(out.miss >= out.second_order) and np.all(out.remainder > 0)
    # Step 6 from the constants just checked: the integral of s (G_2 + s G_3) over the arc at
    # the worst sample bounds the miss; step 7 (tested below) is used where it is smaller.
    step_6 = (out.curvature * ell**2 / 2 + out.third * ell**3 / 3).max(axis=0)
    assert np.all(out.miss <= step_6 * (1 + 1e-12))
    assert np.all(out.miss >= out.curvature.max(axis=0) * out.cell_arcs.min() ** 2 / 2)


def _curvature_case(rate, rho, times, points, seed):
    """The setting of the step 4, 7 and 8 tests: the paper's body turning at ``rate`` rad/s
    about the world's y axis, ``points`` samples on the sphere of radius ``rho`` (a seeded
    draw), their boundary curvature on ``times``, and the generator (for the test's
    further draws)."""
    world_rate = np.array([0.0, rate, 0.0])
    body = RigidBody(np.diag(INERTIA), world_rate)
    l_1, k_1 = variation_bounds(INERTIA, rate, times, "world")
    k_2 = third_variation_bound(INERTIA, rate, rho, times, l_1, k_1)
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(points, 3))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    chord = float(2 * rho * np.sin(sphere_cover(250)[1] / 2))
    kw = dict(rho=rho, chord=chord, jacobian=l_1, second_variation=k_1, third_variation=k_2)
    out = boundary_curvature_miss(
        body, np.eye(3), rho * x, times, GRASP, hessian=k_1 + l_1**2, **kw
    )
    return world_rate, x, out, rng


def test_the_exact_term_bounds_dense_tangents_at_a_fast_rate():
    """Step 4's ``G_2,k`` against ``|g''(0)| = |Q(u)|`` by fifth-order differences of
    solve_ivp motions at 10 points along 36 tangents each (over the half circle: ``Q`` is
    even) at 0.3 rad/s, where ``|Q|`` varies most with the tangent (mutB37: ``|Q|^2`` with one
    term's sign flipped survived the paper's 12 tangents; 2 to 9 % below the true maximum)."""
    rate = 0.3
    times = np.array([0.0, 10.0, 20.0, 30.0])
    world_rate, x, out, _ = _curvature_case(rate, RHO, times, 10, 3)
    X, U = _tangents(x, 36)
    h = 1e-3
    s = (np.arange(-2, 3) * h).reshape(-1, 1, 1)
    xi = RHO * (np.cos(s / RHO) * X + np.sin(s / RHO) * U)  # (5, n, 3): one solve_ivp call
    R0 = Rotation.from_rotvec(xi.reshape(-1, 3)).as_matrix()
    R, _ = propagate_attitude(INERTIA, R0, np.einsum("kji,j->ki", R0, world_rate), times)
    g = (R @ GRASP).reshape(5, len(X), len(times), 3)
    d2 = (-g[4] + 16 * g[3] - 30 * g[2] + 16 * g[1] - g[0]) / (12 * h**2)
    measured = np.linalg.norm(d2, axis=-1).reshape(len(x), 36, -1).max(axis=1)  # (K, T)
    ratio = measured / out.curvature
    assert np.all(ratio <= 1), ratio.max()
    assert ratio.min() > 0.9, ratio.min()  # attained: the grid's allowance is a few %


@pytest.mark.parametrize(
    "rate, rho, caught",
    [(0.0698, RHO, 2), (0.0698, 0.5, 3), (0.3, RHO, 2)],
    ids=["paper", "rho 0.5", "0.3 rad/s"],
)
def test_step_7_bounds_the_change_of_the_second_derivative_along_circles(rate, rho, caught):
    """Step 7's ``E_k(s)`` against ``|g''(s) - g''(0)|`` measured by fifth-order differences
    of solve_ivp motions along great circles (5 sphere points, 4 tangents each, arcs at a
    quarter, half and all of ``ell``, at 0, 10, 20 and 30 s), on the paper's body at its
    rate (rho 0.17 and 0.5) and at 0.3 rad/s: within it everywhere, the Taylor remainder
    within ``int_0^s sigma E(sigma)`` (the miss of step 7d), and ``E / caught`` exceeded
    (measured with 8 x 8 directions: at most 0.76, 0.52 and 0.76 of ``E``, at 0 s; at 30 s
    0.49, 0.19 and 0.027: the cell's ``K_2`` and norm products grow faster than the truth)."""
    from rgocp.reach.boundary_curvature import arc_deviation

    times = np.array([0.0, 10.0, 20.0, 30.0])
    world_rate, x, out, _ = _curvature_case(rate, rho, times, 5, 11)
    ell = out.arc
    assert np.all(out.cell_arcs == ell)  # 5 points: their own cells are wider than ell
    count = 4
    X, U = _tangents(x, count)

    h = 1e-3
    arcs = np.array([ell / 4, ell / 2, ell])
    s = (np.array([0.0, *arcs])[:, None] + np.array([-2, -1, 0, 1, 2]) * h).reshape(-1, 1, 1)
    xi = rho * (np.cos(s / rho) * X + np.sin(s / rho) * U)  # (20, n, 3): one solve_ivp call
    R0 = Rotation.from_rotvec(xi.reshape(-1, 3)).as_matrix()
    R, _ = propagate_attitude(INERTIA, R0, np.einsum("kji,j->ki", R0, world_rate), times)
    g = (R @ GRASP).reshape(4, 5, len(X), len(times), 3)
    d2 = (-g[:, 4] + 16 * g[:, 3] - 30 * g[:, 2] + 16 * g[:, 1] - g[:, 0]) / (12 * h**2)
    d1 = (-g[0, 4] + 8 * g[0, 3] - 8 * g[0, 1] + g[0, 0]) / (12 * h)
    measured = np.linalg.norm(d2[1:] - d2[0], axis=-1)  # (3 arcs, n, T)
    tau, bound = arc_deviation(out.arc_terms, np.full(len(x), ell))
    parts = tau.shape[-1]
    at = [parts // 4 - 1, parts // 2 - 1, parts - 1]  # right ends at ell / 4, ell / 2, ell
    np.testing.assert_allclose(tau[0, 0, at], arcs, rtol=1e-12)
    bound = np.repeat(bound[:, :, at], count, 0).transpose(2, 0, 1)  # (3 arcs, n, T)
    ratio = measured / bound
    assert np.all(ratio <= 1), ratio.max()
    assert ratio.max() > 1 / caught, ratio.max()  # a bound `caught` times too small is caught
    # The Taylor remainder at each arc within step 7d's integral (s - sigma <= sigma in weight
    # for the increasing E), from the same constants.
    for j, s in enumerate(arcs):
        taylor = np.linalg.norm(g[1 + j, 2] - g[0, 2] - s * d1 - s**2 / 2 * d2[0], axis=-1)
        integral = np.repeat(_arc_remainder(out.arc_terms, np.full(len(x), s)), count, 0)
        assert np.all(taylor <= integral), (taylor / integral).max()
    # E_k is at least step 7c's four terms as written there, on the I_3 and J_3 the step 7b
    # test checks (mutB37: the turn's 2 / B_k and a^3, the gradient's - J_3 / rho, - 1.5 B_k
    # a^2 and 1.5 / B_k survived: the motions use at most 0.76 of E_k).
    from rgocp.reach.boundary_curvature import _arc_parts

    c = out.arc_terms
    s, _, i_3, j_3, _, _, _ = _arc_parts(c, np.full(len(x), ell))
    a, b, mixed = s / rho, c.bilinear[..., None], c.mixed[..., None]
    turn = 2 * b * a**2 + 2 * mixed * a
    gradient = np.minimum(
        c.hessian[:, None] * a,
        np.minimum(b * a + j_3 / rho, mixed * a + 1.5 * b * a**2 + j_3 / rho),
    )
    tangent, radial, norm = (v[..., None] for v in (c.df_tangent, c.df_radial, c.df_norm))
    chord = np.minimum(norm * s, tangent * s + radial * s * a / 2) / rho**2
    _, deviation = arc_deviation(c, np.full(len(x), ell))
    terms = i_3 + turn + gradient + chord
    assert np.all(deviation >= terms * (1 - 1e-12)), float(np.min(deviation / terms))


@pytest.mark.parametrize(
    "rate, rho, caught",
    [(0.0698, RHO, 4), (0.0698, 0.5, 4), (0.3, RHO, 4)],
    ids=["paper", "rho 0.5", "0.3 rad/s"],
)
def test_step_8_model_and_its_remainder_hold_against_independent_motions(rate, rho, caught):
    """Step 8 on 5 sphere points of the three cases of step 7's test: the sample's quadratic
    model ``f_2`` from second differences of solve_ivp motions (step ``1e-3``), its
    ``int_0^ell s |g_2''(s; u_0)| ds`` on 360 tangents by a trapezoid rule on 161 arcs within
    the module's ``model_integral`` and above 0.93 of it (the grid's slack, measured 3.3 % on
    the paper, 5.2 % at rho 0.5; a model integral 7 % too small is caught), and the measured
    ``|g''(s) - g_2''(s)|`` along 4 tangents per point at a quarter, half and all of ``ell``
    within step 8b's remainder, a remainder ``caught`` times too small caught (measured: at
    most 0.34, 0.31 and 0.34 of it, at 0 s; at 30 s 0.093, 0.068 and 0.0085: the norm bounds
    of ``D^3 f`` on the cell decide there)."""
    from rgocp.reach.boundary_curvature import _arc_parts

    times = np.array([0.0, 10.0, 20.0, 30.0])
    world_rate, x, out, _ = _curvature_case(rate, rho, times, 5, 12)
    ell = out.arc
    X, U = _tangents(x, 4)
    h = 1e-3
    arcs = np.array([ell / 4, ell / 2, ell])
    s = (np.array([0.0, *arcs])[:, None] + np.array([-2, -1, 0, 1, 2]) * h).reshape(-1, 1, 1)
    on_circles = rho * (np.cos(s / rho) * X + np.sin(s / rho) * U)  # (20, 20, 3)
    eye = np.eye(3)
    offsets = np.concatenate(
        [[np.zeros(3)], h * eye, -h * eye]
        + [h * (eye[i] + sign * eye[j])[None] for i in range(3) for j in range(3) if i < j
           for sign in (1, -1)]
        + [-h * (eye[i] + sign * eye[j])[None] for i in range(3) for j in range(3) if i < j
           for sign in (1, -1)]
    )  # fmt: skip
    near = rho * x[:, None] + offsets  # (5, 19, 3) around each sample
    xi = np.concatenate([on_circles.reshape(-1, 3), near.reshape(-1, 3)])
    R0 = Rotation.from_rotvec(xi).as_matrix()
    R, _ = propagate_attitude(INERTIA, R0, np.einsum("kji,j->ki", R0, world_rate), times)
    grasps = R @ GRASP
    g = grasps[: 20 * len(X)].reshape(4, 5, len(X), len(times), 3)
    f = grasps[20 * len(X) :].reshape(5, len(offsets), len(times), 3)
    # The quadratic model by central and mixed second differences (error h^2, about 1e-6 here).
    f0 = f[:, 0]
    D = (f[:, 1:4] - f[:, 4:7]) / (2 * h)  # (5, 3 directions, T, 3)
    S = np.zeros((5, 3, 3, len(times), 3))
    pairs = [(i, j) for i in range(3) for j in range(3) if i < j]
    for i in range(3):
        S[:, i, i] = (f[:, 1 + i] - 2 * f0 + f[:, 4 + i]) / h**2
    for n, (i, j) in enumerate(pairs):
        plus_plus, plus_minus = f[:, 7 + 2 * n], f[:, 8 + 2 * n]
        minus_minus, minus_plus = f[:, 13 + 2 * n], f[:, 14 + 2 * n]
        S[:, i, j] = S[:, j, i] = (plus_plus - plus_minus - minus_plus + minus_minus) / (4 * h**2)

    def model_second(point, u, arc):
        """g_2'' of the test's model at arcs ``arc`` (A,) along unit tangents ``u`` (n, 3) from
        sample ``point``: -D gamma / rho^2 + S[u_s, u_s] - S[w, gamma] / rho^2, (A, n, T, 3)."""
        a = (arc / rho)[:, None, None]
        gamma = rho * (np.cos(a) * x[point] + np.sin(a) * u)  # (A, n, 3)
        u_s = np.cos(a) * u - np.sin(a) * x[point]
        w = gamma - rho * x[point]
        lin = np.einsum("itc,ani->antc", D[point], gamma)
        quad = np.einsum("ijtc,ani,anj->antc", S[point], u_s, u_s)
        cross = np.einsum("ijtc,ani,anj->antc", S[point], w, gamma)
        return -lin / rho**2 + quad - cross / rho**2

    # Model integral: max over 360 tangents of a trapezoid in s, per sample and time.
    theta = 2 * np.pi * np.arange(360) / 360
    grid = np.linspace(0.0, ell, 161)
    for k in range(5):
        e1 = np.cross(x[k], [0.3, 0.5, 0.8])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(x[k], e1)
        u = np.cos(theta)[:, None] * e1 + np.sin(theta)[:, None] * e2
        values = grid[:, None, None] * np.linalg.norm(model_second(k, u, grid), axis=-1)
        dense = np.trapezoid(values, grid, axis=0).max(axis=0)  # (T,)
        ratio = dense / out.model_integral[k]
        assert np.all(ratio <= 1 + 1e-3), ratio  # 1e-3: the differences' error in S
        assert np.all(ratio > 0.93), ratio
    # The remainder of 8b at the three arcs, against the measured second derivative.
    d2 = (-g[:, 4] + 16 * g[:, 3] - 30 * g[:, 2] + 16 * g[:, 1] - g[:, 0]) / (12 * h**2)
    tau, _, i_3, j_3, a, *_ = _arc_parts(out.arc_terms, np.full(5, ell))
    c = out.arc_terms
    bound = i_3 + np.minimum(j_3 / rho, (c.hessian[:, None] + c.bilinear[..., None]) * a)
    parts = tau.shape[-1]
    at = [parts // 4 - 1, parts // 2 - 1, parts - 1]
    np.testing.assert_allclose(tau[0, 0, at], arcs, rtol=1e-12)
    ratios = []
    for j, arc in enumerate(arcs):
        model = np.concatenate([model_second(k, U[4 * k : 4 * k + 4], np.array([arc]))[0]
                                for k in range(5)])  # fmt: skip
        measured = np.linalg.norm(d2[1 + j] - model, axis=-1)  # (20, T)
        ratios.append(measured / np.repeat(bound[:, :, at[j]], 4, 0))
    ratios = np.array(ratios)
    assert np.all(ratios <= 1), ratios.max()
    assert ratios.max() > 1 / caught, ratios.max()
    # model_remainder is the upper sum of that integrand (checked above against the motions):
    # s times it at each part's right end, times the part (mut36: its own J_3 / rho, M_2 + B_k,
    # a and s weights survived, this test computing the integrand itself).
    for arc in (ell, 1.4 * rho):  # and on an arc past rho (a > 1), as a coarse cover has
        tau, step, i_3, j_3, a, *_ = _arc_parts(c, np.full(5, arc))
        bound = i_3 + np.minimum(j_3 / rho, (c.hessian[:, None] + c.bilinear[..., None]) * a)
        upper = (tau * bound).sum(-1) * step[..., 0]
        assert np.all(model_remainder(c, np.full(5, arc)) >= upper * (1 - 1e-12))


def test_each_samples_cell_arc_bounds_its_nearest_points():
    """Step 7a: 5e4 random sphere points, each within its nearest sample's cell arc (the
    largest over the samples is the cover's own arc), the arcs nearly attained (arcs a
    twentieth too small are caught in most cells), and no claim (inf) from three points or
    a hemisphere."""
    from rgocp.reach.boundary_curvature import cell_arcs

    units, angle = sphere_cover(250)
    arcs = cell_arcs(units, RHO)
    np.testing.assert_allclose(arcs.max(), RHO * angle, rtol=1e-8)
    y = np.random.default_rng(5).normal(size=(50_000, 3))
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    cosines = y @ units.T
    nearest = np.argmax(cosines, axis=1)
    distance = RHO * np.arccos(np.clip(cosines[np.arange(len(y)), nearest], -1, 1))
    assert np.all(distance <= arcs[nearest]), (distance / arcs[nearest]).max()
    farthest = np.zeros(len(units))
    np.maximum.at(farthest, nearest, distance)
    assert np.mean(farthest > 0.95 * arcs) > 0.5, np.median(farthest / arcs)
    # Each cell's farthest points, its Voronoi vertices (the outward normals of the hull's
    # facets, from the facets' own edges here), are within its arc with no slack: the arcs'
    # relative margin 1e-9 covers the rounding (mutB37: the margin dropped survived).
    index = ConvexHull(units).simplices  # (F, 3)
    triangles = units[index]
    normal = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    normal *= np.sign(np.einsum("fi,fi->f", normal, triangles[:, 0]))[:, None]  # outward
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    sines = np.linalg.norm(np.cross(normal[:, None], triangles), axis=-1)
    vertex = RHO * np.arctan2(sines, np.einsum("fi,fji->fj", normal, triangles))  # (F, 3)
    assert np.all(vertex <= arcs[index]), float(np.max(vertex / arcs[index]))
    assert np.all(np.isinf(cell_arcs(units[:3], RHO)))
    assert np.all(np.isinf(cell_arcs(units[units[:, 2] > 0.1], RHO)))


def test_the_integration_error_is_within_the_allowance():
    """The variations at ``RTOL`` against a ``solve_ivp`` of the motion and against the same
    equations at ``rtol = 1e-12`` (self-convergence): entries within a hundredth of the
    allowance (which bounds norms: at most five times the largest entry here)."""
    from rgocp.reach import boundary_curvature
    from rgocp.reach.local_bounds import _world_inputs, sample_variations

    times = np.arange(0.0, 31.0, 5.0)
    xi = RHO * sphere_cover(30)[0]
    inputs = _world_inputs(_paper_body(), np.eye(3), xi, np.zeros((1, 3)), False)
    coarse, fine = (
        sample_variations(np.diag(INERTIA), *inputs, times, rtol=tol)
        for tol in (boundary_curvature.RTOL, 1e-12)
    )
    allowance = boundary_curvature.ALLOWANCE
    assert np.abs(coarse.R @ GRASP - _grasps(xi, times)).max() < allowance / 100
    assert np.abs(coarse.P - fine.P).max() < allowance / 100
    assert np.abs(coarse.X - fine.X).max() < allowance / 100


def _vee(W):
    """The vector of the skew part of ``W`` (..., 3, 3)."""
    A = (W - np.swapaxes(W, -1, -2)) / 2
    return np.stack([A[..., 2, 1], A[..., 0, 2], A[..., 1, 0]], axis=-1)


def _differenced_variations(points, world_rate, times):
    """``R``, ``P v = vee(d_v R R^T)`` and ``X[u, v]`` (``hat(X[u, v]) = d_u d_v R R^T -
    hat(P v) hat(P u)``) at the rotation vectors ``points`` (K, 3) by central differences of
    solve_ivp motions (rtol 1e-12, one call, so the differences share its steps; error about
    1e-8 for ``P``, 1e-6 for ``X``): (K, T, 3, 3), (K, T, 3, v), (K, T, component, u, v)."""
    h_p, h_x = 1e-4, 1e-3
    e = np.eye(3)
    offsets = [np.zeros(3)]
    offsets += [sign * h_p * e[j] for j in range(3) for sign in (1, -1)]
    pairs = [(i, j) for i in range(3) for j in range(i, 3)]
    signs = [(1, 1), (1, -1), (-1, 1), (-1, -1)]
    offsets += [h_x * (a * e[i] + b * e[j]) for i, j in pairs for a, b in signs]
    xi = (points[:, None] + np.array(offsets)[None]).reshape(-1, 3)
    R0 = Rotation.from_rotvec(xi).as_matrix()
    R, _ = propagate_attitude(INERTIA, R0, np.einsum("kji,j->ki", R0, world_rate), times)
    R = R.reshape(len(points), len(offsets), len(times), 3, 3)
    centre = np.swapaxes(R[:, 0], -1, -2)  # R^T, (K, T, 3, 3)
    P = np.stack(
        [_vee((R[:, 1 + 2 * j] - R[:, 2 + 2 * j]) / (2 * h_p) @ centre) for j in range(3)],
        axis=-1,
    )  # (K, T, 3, v)
    second = np.zeros((len(points), len(times), 3, 3, 3, 3))  # d_u d_v R
    for n, (i, j) in enumerate(pairs):
        corners = R[:, 7 + 4 * n : 11 + 4 * n]
        mixed = (corners[:, 0] - corners[:, 1] - corners[:, 2] + corners[:, 3]) / (4 * h_x**2)
        second[:, :, i, j] = second[:, :, j, i] = mixed
    X = np.zeros((len(points), len(times), 3, 3, 3))  # component, u, v
    for u in range(3):
        for v in range(3):
            hats = second[:, :, u, v] @ centre - hat(P[..., v]) @ hat(P[..., u])
            X[..., :, u, v] = _vee(hats)
    return R[:, 0], P, X


def test_each_samples_norms_bound_its_variations_by_finite_differences():
    """Steps 4 and 5 take ``|P_k|`` and ``|X_k|`` (``sqrt(sum_i |X_k,i|^2)``, the bilinear
    bound) as computed plus :data:`ALLOWANCE`: against ``P v = vee(d_v R R^T)`` and ``X[u, v]``
    (``hat(X[u, v]) = d_u d_v R R^T - hat(P v) hat(P u)``) by central differences of
    solve_ivp motions (rtol 1e-12, one call, so the differences share its steps; error about
    1e-8 for ``P``, 1e-6 for ``X``), ``ArcTerms.p_k`` and ``x_k`` bound them and exceed them
    by at most twice the allowance (mut35: the allowance subtracted survived every test, the
    tubes' margins are millimetres)."""
    from rgocp.reach.boundary_curvature import ALLOWANCE

    rng = np.random.default_rng(17)
    x = rng.normal(size=(4, 3))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    times = np.array([0.0, 15.0, 30.0])
    chord = float(2 * RHO * np.sin(sphere_cover(250)[1] / 2))
    terms = _miss(RHO * x, times, chord).arc_terms
    R, P, X = _differenced_variations(RHO * x, PAPER_RATE, times)
    p_true = np.linalg.norm(P, ord=2, axis=(-2, -1))
    x_true = np.sqrt((np.linalg.norm(X, ord=2, axis=(-2, -1)) ** 2).sum(axis=-1))
    assert np.all(terms.p_k >= p_true), float(np.min(terms.p_k - p_true))
    assert np.all(terms.p_k <= p_true + 2 * ALLOWANCE), float(np.max(terms.p_k - p_true))
    assert np.all(terms.x_k >= x_true), float(np.min(terms.x_k - x_true))
    assert np.all(terms.x_k <= x_true + 2 * ALLOWANCE), float(np.max(terms.x_k - x_true))
    # Step 7c's norms of Df_k v = P v x f on the tangent plane and along x_hat (the same
    # allowance, |r| eps (1 + |P|)), from the same differences.
    f = R @ GRASP  # (K, T, 3)
    Df = np.cross(np.swapaxes(P, -1, -2), f[:, :, None])  # rows Df e_v, (K, T, v, 3)
    frame = np.stack([np.cross(point, rng.normal(size=3)) for point in x])
    frame = np.stack([frame, np.cross(x, frame)], axis=1)
    frame /= np.linalg.norm(frame, axis=-1, keepdims=True)  # (K, 2, 3): e_1, e_2 at each x
    tangent = np.linalg.norm(np.einsum("kmv,ktvj->ktmj", frame, Df), ord=2, axis=(-2, -1))
    radial = np.linalg.norm(np.einsum("kv,ktvj->ktj", x, Df), axis=-1)
    slack = 2 * ALLOWANCE * np.linalg.norm(GRASP) * (1 + p_true)
    for bound, truth in ((terms.df_tangent, tangent), (terms.df_radial, radial)):
        assert np.all(bound >= truth), float(np.min(bound - truth))
        assert np.all(bound <= truth + slack), float(np.max(bound - truth - slack))


def _bilinear_norm_from_below(X, rng, starts=8, iterations=50):
    """``max |X[u, v]|`` over unit ``u``, ``v`` from below: the best of alternating
    maximisations of ``e.X[u, v]`` from random starts, (...) for ``X`` (..., 3, 3, 3)."""
    best = np.zeros(X.shape[:-3])
    for _ in range(starts):
        u, v = rng.normal(size=(2, *X.shape[:-3], 3))
        for _ in range(iterations):
            e = np.einsum("...cij,...i,...j->...c", X, u, v)
            e /= np.linalg.norm(e, axis=-1, keepdims=True)
            u = np.einsum("...cij,...c,...j->...i", X, e, v)
            u /= np.linalg.norm(u, axis=-1, keepdims=True)
            v = np.einsum("...cij,...c,...i->...j", X, e, u)
            v /= np.linalg.norm(v, axis=-1, keepdims=True)
        value = np.linalg.norm(np.einsum("...cij,...i,...j->...c", X, u, v), axis=-1)
        best = np.maximum(best, value)
    return best


def test_step_7bs_bounds_at_a_distance_hold_along_the_arcs_and_integrate_to_i_3():
    """Step 7b's ``x(tau)``, ``p(tau)`` against ``|X(y)|`` (the bilinear norm, from below by
    alternating maximisation) and ``|P(y)|`` at points ``y`` along great circles from 3
    samples (3 tangents each) at arcs of 1, 2, 4, ..., 64 parts (``|y - x_k| <= tau``), by
    differences of solve_ivp motions at 0.3 rad/s; and ``I_3``, ``J_3`` at every right end
    at least a lower (left) Riemann sum of step 7b's ``int_0^tau M_3`` and ``int_0^tau I_3``
    on 16 points per part. mut36: ``x(tau)`` and ``p(tau)`` lowered (``x_k - tau K_2``,
    ``p_k - tau x``, ``p_k + tau / x`` fail the motions; ``x_k + tau / K_2`` is not seen by
    them, ``x_k`` exceeding ``|X_k|`` by up to 1.7 times), the first part left out of the
    sums and ``3 x / p`` in ``M_3`` survived every test."""
    from rgocp.reach.boundary_curvature import _ARC_PARTS, _arc_parts

    rate, rho = 0.3, RHO
    times = np.array([0.0, 10.0, 20.0, 30.0])
    world_rate, x, out, rng = _curvature_case(rate, rho, times, 3, 12)
    c, ell, n = out.arc_terms, out.arc, _ARC_PARTS
    tau, step, i_3, j_3, a, x_tau, p_tau = _arc_parts(c, np.full(len(x), ell))
    ends = ell * np.arange(1, n + 1) / n  # the documented right ends
    np.testing.assert_allclose(tau, np.broadcast_to(ends, (len(x), 1, n)), rtol=1e-12)
    np.testing.assert_allclose(step, ell / n, rtol=1e-12)
    np.testing.assert_allclose(a, tau / rho, rtol=1e-12)
    assert x_tau.shape == p_tau.shape == i_3.shape == j_3.shape == (len(x), len(times), n)
    # The motions at arc tau_i along each tangent: the chord |y - x_k| is below tau_i.
    at = 2 ** np.arange(7) - 1  # parts 1, 2, 4, ..., 64
    s = ends[at]
    e1 = np.cross(x, [0.3, 0.5, 0.8])
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    tangents = np.stack([e1, np.cross(x, e1), -e1], axis=1)  # (K, 3, 3)
    cos, sin = np.cos(s / rho)[:, None], np.sin(s / rho)[:, None]
    y = rho * (cos * x[:, None, None] + sin * tangents[:, :, None])  # (K, 3, A, 3)
    _, P, X = _differenced_variations(y.reshape(-1, 3), world_rate, times)
    shape = (len(x), 3, len(at), len(times))
    p_true = np.linalg.norm(P, ord=2, axis=(-2, -1)).reshape(shape).max(axis=1)  # (K, A, T)
    x_true = _bilinear_norm_from_below(X, rng).reshape(shape).max(axis=1)
    x_bound, p_bound = (np.swapaxes(b[..., at], -1, -2) for b in (x_tau, p_tau))
    # 1e-7, 1e-5: the differences' errors (P's norm at 0 s is 1, L_P there)
    assert np.all(p_true <= p_bound + 1e-7), float(np.max(p_true - p_bound))
    assert np.all(x_true <= x_bound + 1e-5), float(np.max(x_true - x_bound))
    # I_3 and J_3: upper sums of non-decreasing integrands, above their left sums on a finer
    # grid, with M_3 from step 7b's x(t), p(t) on the sample's own terms; and on terms with
    # |P_k| = 0.9 (below 1, as on other bodies at rho 1, 0.96 measured; mutB37: p^4 for p^3
    # survived where every |P_k| >= 1).
    fine = 16
    dt = ell / (n * fine)
    t = dt * np.arange(n * fine)  # left ends of the fine parts
    for terms in (c, c._replace(p_k=np.full_like(c.p_k, 0.9))):
        _, _, i_3, j_3, *_ = _arc_parts(terms, np.full(len(x), ell))
        k2, xk, pk = (v[..., None] for v in (terms.k_2, terms.x_k, terms.p_k))
        x_t = np.minimum(terms.k_1[:, None], xk + t * k2)
        p_t = np.minimum(terms.l_p[:, None], pk + t * x_t)
        m_3 = terms.size * (k2 + 3 * x_t * p_t + p_t**3)
        cap = (terms.hessian + terms.bilinear)[..., None]
        below = np.minimum(np.cumsum(m_3, axis=-1) * dt, cap)  # I_3 from below at t + dt
        i_lower = below[..., fine - 1 :: fine]  # at tau_i: fine i parts
        assert np.all(i_3 >= i_lower * (1 - 1e-12)), float(np.min(i_3 / i_lower))
        i_left = np.concatenate([np.zeros_like(below[..., :1]), below[..., :-1]], axis=-1)
        j_lower = (np.cumsum(i_left, axis=-1) * dt)[..., fine - 1 :: fine]
        assert np.all(j_3 >= j_lower * (1 - 1e-12)), float(np.min(j_3 / j_lower))


def test_the_remainder_shrinks_like_the_cube_of_the_arc():
    times = np.array([0.0, 30.0])
    tangents = RHO * sphere_cover(40)[0]
    parts = [_miss(tangents, times, 2 * RHO * np.sin(a / 2)) for a in (0.1, 0.05)]
    np.testing.assert_allclose(parts[0].second_order / parts[1].second_order, 4, rtol=0.01)
    # At least the cube (the cell's constants shrink with the arc too, to first order).
    ratio = parts[0].remainder / parts[1].remainder
    assert np.all((ratio >= 8) & (ratio < 9)), ratio


def test_the_paper_target_takes_the_curved_boundary_case_where_it_is_smaller_if_asked():
    body = _paper_body()
    ball = GeodesicBall(np.eye(3), RHO)
    times = np.arange(0.0, 31.0, 3.0)
    auto = lifted_tube(
        body, ball, times, GRASP, samples=250, bound="gronwall", orientation_term="curvature"
    )
    gronwall = lifted_tube(
        body, ball, times, GRASP, samples=250, bound="gronwall", orientation_term="gronwall"
    )
    assert auto.orientation_bound == "boundary_curvature"
    assert gronwall.orientation_bound == "gronwall"
    assert np.all(auto.boundary_miss <= gronwall.boundary_miss)
    assert auto.boundary_miss[-1] < 0.6 * gronwall.boundary_miss[-1]
    assert np.all(auto.pad <= gronwall.pad) and auto.pad[-1] < gronwall.pad[-1]
    # The interior case is untouched: where it is the larger the pad is its value.
    np.testing.assert_array_equal(auto.interior_miss, gronwall.interior_miss)


def test_bad_input_names_the_argument():
    times = np.array([0.0, 1.0])
    body = RigidBody(np.diag(INERTIA), PAPER_RATE, omega_frame="body")
    kw = dict(rho=RHO, jacobian=np.ones(2), second_variation=np.ones(2), third_variation=np.ones(2))
    with pytest.raises(InvalidInputError, match="omega_frame"):
        boundary_curvature_miss(
            body, np.eye(3), RHO * np.eye(3), times, GRASP, chord=0.03, hessian=np.ones(2), **kw
        )
    # The chord must lie in (0, 2 rho): both ends and beyond are refused (mut34).
    for chord in (1.0, 0.0, 2 * RHO, 2.5 * RHO):
        with pytest.raises(InvalidInputError, match="chord"):
            boundary_curvature_miss(
                _paper_body(), np.eye(3), RHO * np.eye(3), times, GRASP, chord=chord,
                hessian=np.ones(2), **kw,
            )  # fmt: skip


def test_a_chord_past_the_arc_expansions_takes_no_per_sample_arc():
    """Step 7's expansions need the cell's arc below a quarter turn (``ell < pi rho / 2``):
    with a chord of 1.5 rho (``ell = 1.70 rho``) no per-sample arc, model or forms are
    claimed, and the boundary case is the cell's Taylor bound alone (mut34: the arc route
    taken beyond it survived every test, whose chords are far shorter)."""
    times = np.array([0.0, 1.0])
    kw = dict(rho=RHO, jacobian=np.ones(2), second_variation=np.ones(2), third_variation=np.ones(2))
    tangents = RHO * np.eye(3)
    out = boundary_curvature_miss(
        _paper_body(), np.eye(3), tangents, times, GRASP, chord=1.5 * RHO, hessian=np.ones(2), **kw
    )
    assert out.cell_arcs is None and out.model_integral is None and out.forms is None
    ell = 2 * RHO * np.arcsin(0.75)
    assert ell > np.pi / 2 * RHO  # the case
    np.testing.assert_allclose(
        out.sample_miss, out.curvature * ell**2 / 2 + out.third * ell**3 / 3, rtol=1e-12
    )


def _step_2b_inputs(times, rho=RHO, rate=0.3):
    from rgocp.reach import boundary_curvature as bc

    l_1, k_1 = variation_bounds(INERTIA, rate, times, "world")
    k_2 = third_variation_bound(INERTIA, rate, rho, times, l_1, k_1)
    c = bc._constants(INERTIA, rate, rho, None)
    # A sample's |P_k| and |X_k|, below the global L_1 and K_1 and growing slower, as on the
    # fast tumble's samples.
    p = np.minimum(l_1, 1.0 + 0.08 * times)[None]
    x = np.minimum(k_1, 0.5 + 0.15 * times)[None]
    return bc, c, k_1, k_2, p, x


def test_the_cell_envelope_bounds_its_comparison_equation():
    """Step 2b against the worst motion its assumptions allow, integrated by solve_ivp: the
    sample's ``|P_k|``, ``|X_k|`` at their largest between the grid values (``p(s) =
    min(e^{beta s} (a + s c), e^{beta (dt - s)} (b + (dt - s) c))``, ``s`` from the
    interval's start, the same for ``x`` with the interval's forcing ``g``) and ``z' = beta z
    + g_3(L, K)``, ``K = min(K_1, x + ell z)``, ``L = p + ell K``, ``z(0) = e^rho / 3``. The
    global ``K_2`` is left out (infinite) so that nothing but step 2b holds the envelope
    down. It bounds ``z`` at every grid time and at half it is caught; with the global
    ``K_2`` the envelope is below it and below step 2a's."""
    from scipy.integrate import solve_ivp

    times = np.arange(0.0, 31.0, 1.0)
    ell = 0.028
    bc, c, k_1, k_2, p, x = _step_2b_inputs(times)
    unbounded = np.full(len(times), np.inf)
    envelope = bc._cell_third_variation(c, RHO, times, ell, p, x, k_1, unbounded)[0]
    dts = np.diff(times)
    grow = np.exp(c.beta * dts)
    rate_p = c.k_1 / c.j_min
    p_m = grow * np.minimum(p[0, :-1] + dts * rate_p, (p[0, :-1] + p[0, 1:] + dts * rate_p) / 2)
    g = c.delta_j * p_m * (c.h * p_m + c.k_1) + (c.k_1 * p_m + 2.5 * c.k_1) / c.j_min

    def both_ends(a, b, rate, s, dt):
        return min(
            np.exp(c.beta * s) * (a + s * rate), np.exp(c.beta * (dt - s)) * (b + (dt - s) * rate)
        )

    z = [np.exp(RHO) / 3.0]
    for m in range(len(dts)):

        def field(t, y, m=m):
            s, dt = t - times[m], dts[m]
            p_s = both_ends(p[0, m], p[0, m + 1], rate_p, s, dt)
            x_s = both_ends(x[0, m], x[0, m + 1], g[m], s, dt)
            K = np.minimum(k_1[m + 1], x_s + ell * y)
            return c.beta * y + bc._third_forcing(p_s + ell * K, K, c)

        sol = solve_ivp(field, (times[m], times[m + 1]), [z[-1]], rtol=1e-10, atol=1e-12)
        z.append(float(sol.y[0, -1]))
    z = np.array(z)
    assert np.all(z <= envelope), (z / envelope).max()
    # The test can fail: the envelope at half is below the comparison solution.
    assert np.all(z[1:] > envelope[1:] / 2), (z / envelope).min()
    # With the global K_2: below it and below step 2a (the global K_2 on the cell).
    capped = bc._cell_third_variation(c, RHO, times, ell, p, x, k_1, k_2)[0]
    x_m = grow * np.minimum(x[0, :-1] + dts * g, (x[0, :-1] + x[0, 1:] + dts * g) / 2)
    k_a = np.minimum(k_1[1:], x_m + ell * k_2[1:])
    l_a = p_m + ell * k_1[1:]
    step_2a = bc._upper_sum(times, c, np.exp(RHO) / 3.0, bc._third_forcing(l_a, k_a, c))
    assert np.all(capped <= np.minimum(step_2a, k_2) * (1 + 1e-9))
    assert capped[-1] < 0.6 * step_2a[-1], capped[-1] / step_2a[-1]


def test_the_forcing_polynomial_is_the_forcing():
    from rgocp.reach import boundary_curvature as bc

    c = bc._constants(INERTIA, 0.3, RHO, None)
    L, K = np.random.default_rng(2).uniform(0.0, 50.0, size=(2, 100))
    c_lk, c_k, c_l3, c_l2, c_l, c_0 = bc._third_forcing_polynomial(c)
    poly = K * (c_lk * L + c_k) + L * (L * (c_l3 * L + c_l2) + c_l) + c_0
    np.testing.assert_allclose(poly, bc._third_forcing(L, K, c), rtol=1e-12)


def test_the_cell_envelope_falls_back_where_its_check_fails(monkeypatch):
    """An iteration that stops short (one step) leaves a U that fails the check: the
    envelope is then step 2a's forcing, never below the comparison argument's."""
    times = np.arange(0.0, 31.0, 1.0)
    bc, c, k_1, k_2, p, x = _step_2b_inputs(times)
    full = bc._cell_third_variation(c, RHO, times, 0.028, p, x, k_1, k_2)
    monkeypatch.setattr(bc, "_MAX_ITERATIONS", 0)
    monkeypatch.setattr(bc, "_SETTLED", 0.0)
    short = bc._cell_third_variation(c, RHO, times, 0.028, p, x, k_1, k_2)
    assert np.all(short >= full * (1 - 1e-9))


def test_the_remainder_holds_on_a_fast_world_rate():
    """The fast tumble (world rate 0.3 rad/s, 30 s, on a 1 s grid, where step 2b decides):
    the measured Taylor remainder along great circles (4 tangents) from 6 sphere points
    within ``G_3 s^3 / 6`` at every time and arc (measured: at most 0.65 of it at 0 s, 0.31
    at 10 s, 0.11 at 30 s, where the bound without step 2b was 5.1 times this one)."""
    times = np.arange(0.0, 31.0, 1.0)
    rate, x, out, _ = _curvature_case(0.3, RHO, times, 6, 4)
    ell = out.arc
    X, U = _tangents(x, 4)

    def grasps(xi):
        R0 = Rotation.from_rotvec(xi).as_matrix()
        R, _ = propagate_attitude(INERTIA, R0, np.einsum("kji,j->ki", R0, rate), times)
        return R @ GRASP

    h = 1e-3
    arcs = [-2 * h, -h, 0.0, h, 2 * h, ell / 2, ell]
    g = np.stack([grasps(_circle(X, U, np.full(len(X), s))) for s in arcs])
    d1 = (-g[4] + 8 * g[3] - 8 * g[1] + g[0]) / (12 * h)
    d2 = (-g[4] + 16 * g[3] - 30 * g[2] + 16 * g[1] - g[0]) / (12 * h**2)
    third = np.repeat(out.third, 4, 0)
    for j, s in enumerate([ell / 2, ell]):
        remainder = np.linalg.norm(g[5 + j] - g[2] - s * d1 - s**2 / 2 * d2, axis=-1)
        assert np.all(remainder <= third * s**3 / 6), (remainder / (third * s**3 / 6)).max()
    # Half the constant is caught (at t = 0, where the circle's own terms dominate it).
    assert np.any(remainder > third * ell**3 / 6 / 2)


@pytest.mark.slow
def test_paper_tube_holds_dense_realisations_and_each_cells_claim():
    """1e4 realisations (half on the sphere) at every time inside hull + pad, and the boundary
    claim of step 6 per realisation: for ``y`` on the sphere and ``a`` normal to the image of
    its tangent plane (so ``y`` is critical for ``a.f`` on the sphere), ``a.(f(y) - f(x_k)) <=
    G_2,k s^2 / 2 + G_3,k s^3 / 3`` with ``x_k`` the nearest boundary sample at arc ``s``."""
    body = _paper_body()
    ball = GeodesicBall(np.eye(3), RHO)
    times = np.arange(0.0, 31.0, 1.0)
    tube = lifted_tube(body, ball, times, GRASP, samples=250, orientation_term="curvature")
    assert tube.orientation_bound == "boundary_curvature"
    points = grasp_realisations(body, ball, GRASP, 10_000, 5, times)
    miss = support_miss(tube, points)
    assert np.all(miss <= tube.pad), (miss, tube.pad)
    assert miss[-1] > tube.pad[-1] / 3  # a pad three times too small is caught
    # The deepest holes between the boundary samples (the circumcentres of their spherical
    # Delaunay triangles, where an independent search found the worst points): inside too,
    # and where the curved boundary case decides the pad, half that pad is caught there.
    cover = sphere_cover(250)[0]
    at_start = _grasps(RHO * cover, times[:2])[:, 0]
    assert np.abs(at_start[:, None] - tube.points[None, :, 0]).max(-1).min(1).max() < 1e-9
    triangles = cover[ConvexHull(cover).simplices]
    centres = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    centres *= np.sign(np.sum(centres * triangles[:, 0], axis=1))[:, None]
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    holes = support_miss(tube, _grasps(RHO * centres, times))
    assert np.all(holes <= tube.pad), (holes, tube.pad)
    curved = tube.boundary_miss > tube.interior_miss
    assert curved.sum() >= 5
    assert np.all(holes[curved] > tube.pad[curved] / 2), (holes / tube.pad)[curved]

    # The per-cell claim at three times, on 3000 points of the sphere.
    rng = np.random.default_rng(6)
    y = rng.normal(size=(3000, 3))
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    e1 = np.cross(y, [0.3, 0.5, 0.8])
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(y, e1)
    at = np.array([0.0, 15.0, 30.0])
    h = 1e-4
    f = _grasps(RHO * y, at)
    t1, t2 = (
        (
            _grasps(_circle(y, e, np.full(3000, h)), at)
            - _grasps(_circle(y, e, np.full(3000, -h)), at)
        )
        / (2 * h)
        for e in (e1, e2)
    )
    normal = np.cross(t1, t2)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    unit = sphere_cover(250)[0]
    out = _miss(RHO * unit, at, tube.boundary_chord)
    nearest = np.argmax(y @ unit.T, axis=1)
    arc = RHO * np.arccos(np.clip(np.sum(y * unit[nearest], axis=1), -1, 1))
    assert arc.max() <= out.arc
    samples = _grasps(RHO * unit, at)[nearest]
    gap = np.abs(np.sum(normal * (f - samples), axis=-1))  # both signs of a
    claim = out.curvature[nearest] * arc[:, None] ** 2 / 2 + out.third[nearest] * (
        arc[:, None] ** 3 / 3
    )
    assert np.all(gap <= claim), (gap / claim).max()
    # Step 7's claim, each point at its own arc from its sample's constants (at most step 6's).
    terms = out.arc_terms
    per_point = terms._replace(
        **{name: getattr(terms, name)[nearest] for name in _PER_SAMPLE_TERMS}
    )
    claim_7 = out.curvature[nearest] * arc[:, None] ** 2 / 2 + _arc_remainder(per_point, arc)
    assert np.all(claim_7 <= claim * (1 + 1e-12))
    assert np.all(gap <= claim_7), (gap / claim_7).max()
    # Step 8's: the sample's model integral (over its whole cell arc) plus the remainder at
    # the point's own arc.
    claim_8 = out.model_integral[nearest] + model_remainder(per_point, arc)
    assert np.all(gap <= claim_8), (gap / claim_8).max()
    assert np.all(gap.max(axis=0) <= out.miss)
    # The test can fail: the exact term alone at half its value is caught.
    assert np.any(gap > out.curvature[nearest] * arc[:, None] ** 2 / 4)


@pytest.mark.slow
@pytest.mark.parametrize("rho", [0.5, 0.35])
def test_a_wide_orientation_ball_holds_dense_realisations_and_its_deepest_holes(rho):
    """The hard cases ``world, rho 0.35`` (route ``refined_cover``, which sets the pad at 30
    s: 5.68 mm, the scenario's own; there the 1e4 realisations miss the bare hull by 0.66 of
    it, the holes by 0.72, and by 0.61 or more at the 9 times where the curved case is the
    larger) and ``world, rho 0.5`` (the paper's body and world rate, orientation radius
    0.5 rad; the curved boundary case with step 2b decides at 30 s): 1e4 realisations (half on
    the sphere) and the grasps from the circumcentres of the boundary samples' spherical
    Delaunay triangles inside hull + pad at every time; where the curved boundary case
    decides (every time here), a pad five times too small is caught at those holes (measured
    with step 6's pad, 24.4 mm at 30 s: they miss the bare hull by 0.26 of the pad at 30 s,
    0.54 at 0 s; the 1e4 realisations by 0.25 to 0.50; 38 s under load; steps 7 and 8 make
    the pad 18.6 mm, 57 s at load 20)."""
    body = _paper_body()
    ball = GeodesicBall(np.eye(3), rho)
    times = np.arange(0.0, 31.0, 1.0)
    tube = lifted_tube(body, ball, times, GRASP, samples=250)
    # Since the refined cover (rgocp.reach.refined_cover) it may set the pad at the end.
    assert tube.orientation_bound in ("boundary_curvature", "refined_cover")
    points = grasp_realisations(body, ball, GRASP, 10_000, 7, times)
    miss = support_miss(tube, points)
    assert np.all(miss <= tube.pad), (miss, tube.pad)
    cover = sphere_cover(250)[0]
    triangles = cover[ConvexHull(cover).simplices]
    centres = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    centres *= np.sign(np.sum(centres * triangles[:, 0], axis=1))[:, None]
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    holes = support_miss(tube, _grasps(rho * centres, times))
    assert np.all(holes <= tube.pad), (holes, tube.pad)
    curved = tube.boundary_miss > tube.interior_miss
    assert np.any(curved)  # on main after stop 33 the interior case is the larger at 30 s
    assert np.all(holes[curved] > tube.pad[curved] / 5), (holes / tube.pad)[curved]
