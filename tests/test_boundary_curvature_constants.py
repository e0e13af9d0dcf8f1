"""The constants behind the curved boundary case (rgocp.reach.boundary_curvature, step 2) against
quantities measured on motions propagated by scipy's solve_ivp (tests/reference.py) and on the
momentum map from scipy's Rotation, nothing of rgocp's integration.

Each test measures where the bound is tight enough that a factor of two (or a dropped term) in
it is caught: the third variation ``Y`` at ``t = 0`` (0.84 of ``K_2``), the sample's ``|P_k|``
between grid times (0.995 of its two-ended bound) and the derivatives of the momentum ``h``.
"""

from typing import NamedTuple

import numpy as np
import pytest
from reference import propagate_attitude
from scipy.spatial.transform import Rotation

from rgocp.dynamics import RigidBody
from rgocp.geometry.covers import sphere_cover
from rgocp.reach import boundary_curvature as bc
from rgocp.reach.attitude_bounds import variation_bounds

INERTIA = np.array([29.2, 30.0, 38.4])
GRASP = np.array([1.0, 0.0, 0.0])
RHO = 0.17
FAST = np.array([0.0, 0.3, 0.0])  # world rate, rad/s: where step 2b decides


def _vee(M):
    return np.stack([M[..., 2, 1], M[..., 0, 2], M[..., 1, 0]], -1)


def _rotations(xi, times, rate=FAST):
    """``R(t)`` (..., T, 3, 3) of the world-rate motions from ``exp(hat(xi))`` (..., 3)."""
    R0 = Rotation.from_rotvec(xi.reshape(-1, 3)).as_matrix()
    R, _ = propagate_attitude(INERTIA, R0, np.einsum("kji,j->ki", R0, rate), times)
    return R.reshape(*xi.shape[:-1], len(times), 3, 3)


def _first_variation(xi, times, h=2e-4):
    """``P`` (n, T, 3, 3), ``P e_j = vee(d_j R R^T)``, by central differences along ``e_j``."""
    steps = np.concatenate([np.zeros((1, 3)), h * np.eye(3), -h * np.eye(3)])
    R = _rotations(xi[:, None] + steps[None], times)  # (n, 7, T, 3, 3)
    P = _vee((R[:, 1:4] - R[:, 4:7]) / (2 * h) @ np.swapaxes(R[:, :1], -1, -2))  # (n, j, T, a)
    return np.moveaxis(P, 1, -1)


def _third_variation(xi, times, h=1e-2):
    """``Y[a, i, k, j] = d_i d_k (P e_j)_a`` (n, T, 3, 3, 3, 3): second central differences
    (step ``h``) of :func:`_first_variation` on the 27 points of a cube around each point."""
    cube = np.stack(np.meshgrid(*[[-1, 0, 1]] * 3, indexing="ij"), -1).reshape(27, 3)
    n, T = len(xi), len(times)
    P = _first_variation((xi[:, None] + h * cube[None]).reshape(-1, 3), times, h=1e-3)
    P = P.reshape(n, 3, 3, 3, T, 3, 3)  # (n, cube index i0 i1 i2, T, a, j)

    def at(shift):
        return P[(slice(None), *(1 + np.asarray(shift)))]  # (n, T, a, j)

    Y = np.empty((n, T, 3, 3, 3, 3))
    eye = np.eye(3, dtype=int)
    for i in range(3):
        for k in range(3):
            if i == k:
                d = (at(eye[i]) - 2 * at(0 * eye[i]) + at(-eye[i])) / h**2
            else:
                a, b = eye[i], eye[k]
                d = (at(a + b) - at(a - b) - at(b - a) + at(-a - b)) / (4 * h**2)
            Y[:, :, :, i, k, :] = d
    return Y


def _trilinear_norm(Y, directions=200):
    """``max |Y[w, w, v]|`` over a sphere cover of ``w`` and ``v``: ``Y`` is symmetric in its
    first two slots (mixed partials), so this is the norm up to the cover's mesh (from below)."""
    d = sphere_cover(directions)[0]
    Yww = np.einsum("ntailj,wi,wl->ntwaj", Y, d, d)
    return np.linalg.norm(np.einsum("ntwaj,vj->ntwva", Yww, d), axis=-1).max(axis=(-1, -2))


class _EarlyCells(NamedTuple):
    x: np.ndarray  # (2, 3) unit directions of the two samples
    times: np.ndarray  # (T,) s
    l_1: np.ndarray  # (T,) the global L_P, K_1, K_2 and M_2 given to the module
    k_1: np.ndarray
    k_2: np.ndarray
    hessian: np.ndarray
    out: bc.BoundaryCurvature


@pytest.fixture(scope="module")
def early_cells():
    """The module's boundary case on two samples of the fast tumble at 0, 0.5 and 1 s, with
    ``lifted_tube``'s 250-sample chord and the Gronwall constants (as in lifted)."""
    times = np.array([0.0, 0.5, 1.0])
    rng = np.random.default_rng(0)
    x = rng.normal(size=(2, 3))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    chord = float(2 * RHO * np.sin(sphere_cover(250)[1] / 2))
    l_1, k_1 = variation_bounds(INERTIA, 0.3, times, "world")
    k_2 = bc.third_variation_bound(INERTIA, 0.3, RHO, times, l_1, k_1)
    hessian = np.linalg.norm(GRASP) * (k_1 + l_1**2)
    body = RigidBody(np.diag(INERTIA), FAST)
    out = bc.boundary_curvature_miss(
        body, np.eye(3), RHO * x, times, GRASP, rho=RHO, chord=chord, jacobian=l_1,
        second_variation=k_1, third_variation=k_2, hessian=hessian,
    )  # fmt: skip
    return _EarlyCells(x, times, l_1, k_1, k_2, hessian, out)


def test_the_third_variation_bounds_hold_the_measured_one_where_they_are_tight(early_cells):
    """``|Y|`` measured at three points of each of two boundary cells (the sample, a point of
    the sphere at arc ``ell``, a point inside at distance ``ell``) at 0, 0.5 and 1 s, by
    differences of solve_ivp motions, within the global ``K_2`` and the cell's ``K_2`` that step
    5 uses, and above half of both at ``t = 0`` (measured 0.843 of them: ``|Y(0)| = 1/3``
    against ``e^rho / 3``; 0.26 at 0.5 s, 0.15 at 1 s), so a halved ``K_2`` is caught."""
    x, times, k_2, out = early_cells.x, early_cells.times, early_cells.k_2, early_cells.out
    ell = out.arc
    e1 = np.cross(x, [0.3, 0.5, 0.8])
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    on_sphere = RHO * (np.cos(ell / RHO) * x + np.sin(ell / RHO) * e1)
    points = np.stack([RHO * x, on_sphere, RHO * x - ell * x], axis=1)  # (2 cells, 3, 3)
    assert np.all(np.linalg.norm(points - RHO * x[:, None], axis=-1) <= ell * (1 + 1e-12))
    measured = _trilinear_norm(_third_variation(points.reshape(-1, 3), times)).reshape(2, 3, -1)
    # The difference scheme against the exact |Y(0)| = |d_w d_u J_l(x) v| = 1/3 at x = 0.
    at_zero = _trilinear_norm(_third_variation(np.zeros((1, 3)), times[:2]))[0, 0]
    assert abs(at_zero - 1 / 3) < 1e-4, at_zero
    cell = out.cell_third_variation  # (2, T)
    assert np.all(measured <= k_2), (measured / k_2).max()
    assert np.all(measured.max(axis=1) <= cell), (measured.max(axis=1) / cell).max()
    # The test can fail: either K_2 at half is below the measured |Y| at t = 0.
    assert np.all(measured[:, :, 0] > k_2[0] / 2), (measured[:, :, 0] / k_2[0]).min()
    assert np.all(measured.max(axis=1)[:, 0] > cell[:, 0] / 2)


def test_the_two_ended_sample_bounds_hold_the_true_first_variation_between_grid_times():
    """Step 2's ``|P_k| <= min(e^{beta s} (a + s c), e^{beta (dt - s)} (b + (dt - s) c))`` on each
    part of every 1 s interval (:func:`_sample_between_grid_times`), ``a``, ``b`` the true
    ``|P_k|`` at the grid times, against the true ``|P_k|`` at 24 times per interval (20 samples,
    0.3 rad/s, 30 s). The claim needs only ``|d|P|/dt| <= beta |P| + c``, which the
    time-reversed profile satisfies too (``-A`` has the same bound ``beta``): it is checked on
    both, the reversed one decreasing where the forward one grows (measured: 0.995 of the
    bound at most; with ``beta`` halved 1.0013, with the backward bound taken from each part's
    end 1.02 on the reversed profile)."""
    grid = np.arange(0.0, 30.5, 1.0)
    n, per = bc._SUBSTEPS, 6
    dense = np.unique(np.linspace(grid[:-1], grid[1:], n * per + 1).ravel())
    xi = RHO * sphere_cover(20)[0]
    norm = np.linalg.norm(_first_variation(xi, dense), ord=2, axis=(-2, -1))  # (20, T)
    at_grid = np.searchsorted(dense, grid)
    assert np.allclose(dense[at_grid], grid)
    interval = np.clip(np.searchsorted(grid, dense, side="right") - 1, 0, len(grid) - 2)
    fraction = np.clip(np.floor((dense - grid[interval]) * n).astype(int), 0, n - 1)
    part = interval * n + fraction  # the part holding each dense time (left one at its ends)
    c = bc._constants(INERTIA, 0.3, RHO, None)
    assert np.allclose(dense[::-1], dense[-1] - dense)  # the reversed times are the same grid
    for profile in (norm, norm[:, ::-1]):
        p_sup, _, p_part, _ = bc._sample_between_grid_times(
            c, grid, profile[:, at_grid], profile[:, at_grid]
        )
        ratio = profile / p_part[:, part]
        assert np.all(ratio <= 1.0), ratio.max()
        assert np.all(profile <= p_sup[:, interval]), (profile / p_sup[:, interval]).max()
    # The test can fail: the bound without its last half percent is caught.
    assert ratio.max() > 0.99, ratio.max()


def _momentum(xi, rate=FAST):
    """World momentum ``h = R0 J R0^T omega`` (..., 3) of the orientation ``exp(hat(xi))``."""
    R0 = Rotation.from_rotvec(xi.reshape(-1, 3)).as_matrix()
    h = np.einsum("kij,j,klj,l->ki", R0, INERTIA, R0, rate)
    return h.reshape(xi.shape)


def test_the_derivative_bounds_of_the_momentum_hold():
    """``k_1 >= |Dh|``, ``2.5 k_1 >= |D^2 h|`` and ``k_3 >= |D^3 h|`` (step 2, the third
    derivatives by five-point differences along lines: a symmetric form's norm is its largest
    value on the diagonal) at 200 points of the orientation ball, 0.3 rad/s; ``k_3`` enters
    ``g_3`` alone (``k_3 / J_min``), so a ``k_3`` below the measured third derivative, or 0,
    is caught (measured: 0.91 of ``k_1``, 0.73 of ``2.5 k_1``, 0.49 of ``k_3``)."""
    rng = np.random.default_rng(5)
    x = rng.normal(size=(200, 3))
    x *= RHO * rng.random((200, 1)) ** (1 / 3) / np.linalg.norm(x, axis=1, keepdims=True)
    x[:50] *= RHO / np.linalg.norm(x[:50], axis=1, keepdims=True)
    u = sphere_cover(100)[0]
    h = 1e-2
    # h(x + s u) at s in (-2, -1, 0, 1, 2) h, (5, 200, 100, 3); the ball's bounds hold on the
    # points within h of it too (the constants are those of |x| <= rho only through e^rho).
    line = np.stack([_momentum(x[:, None] + s * h * u[None]) for s in (-2, -1, 0, 1, 2)])
    first = (line[0] - 8 * line[1] + 8 * line[3] - line[4]) / (12 * h)
    second = (-line[0] + 16 * line[1] - 30 * line[2] + 16 * line[3] - line[4]) / (12 * h**2)
    third = (-line[0] + 2 * line[1] - 2 * line[3] + line[4]) / (2 * h**3)
    c = bc._constants(INERTIA, 0.3, RHO, None)
    sizes = [np.linalg.norm(d, axis=-1).max() for d in (first, second, third)]
    assert sizes[0] <= c.k_1, (sizes[0], c.k_1)
    assert sizes[1] <= 2.5 * c.k_1, (sizes[1], c.k_1)
    assert sizes[2] <= c.k_3, (sizes[2], c.k_3)
    # The test can fail: k_1 at 0.85 and k_3 at 0.4 of their values are below the measured.
    assert sizes[0] > 0.85 * c.k_1, sizes[0] / c.k_1
    assert sizes[2] > 0.4 * c.k_3, sizes[2] / c.k_3


def _comm(p, N, y):
    """``[hat(p), N] y = p x N y - N (p x y)`` (..., 3)."""
    return np.cross(p, np.einsum("...ab,...b->...a", N, y)) - np.einsum(
        "...ab,...b->...a", N, np.cross(p, y)
    )


def test_the_third_forcing_bounds_each_of_its_terms_and_is_their_sum():
    """Step 2's forcing ``(d_w A) X[u, v] + d_w g[u, v]`` term by term, each term computed by
    central differences along ``w`` of its own factors (``P``, ``N = R J^-1 R^T`` from
    solve_ivp motions, ``h``, ``k = Dh``, ``d_u (k v)`` from scipy's Rotation), at two sphere
    points, 15 direction triples (the three axes among the ``w``) and 0, 1, 5, 15 s, within
    its bullet of the docstring with ``L = |P|`` and ``K`` an upper bound of ``|X|`` there;
    and :func:`_third_forcing` is the sum of the bullets (a dropped term, or ``k_3 = 0``, is
    caught there; measured: every term at 0.25 to 0.37 of its bullet at its largest over the
    times, 0.11 at least at 15 s, each bullet a norm bound of a product whose factors do not
    align on these directions)."""
    rng = np.random.default_rng(1)
    x = rng.normal(size=(2, 3))
    x *= RHO / np.linalg.norm(x, axis=1, keepdims=True)

    def unit(v):
        return v / np.linalg.norm(v, axis=-1, keepdims=True)

    W = np.concatenate([np.eye(3), unit(rng.normal(size=(12, 3)))])
    U, V = unit(rng.normal(size=(2, 15, 3)))
    times = np.array([0.0, 1.0, 5.0, 15.0])
    step = 1e-3
    offsets = step * np.array([-1.0, 0.0, 1.0])[:, None, None] * W[None]  # (3, 15, 3)
    y = (x[:, None, None] + offsets[None]).reshape(-1, 3)  # (2 * 3 * 15, 3)
    P = _first_variation(y, times)  # (n, T, 3, 3)
    R = _rotations(y, times)
    N = R @ np.diag(1 / INERTIA) @ np.swapaxes(R, -1, -2)
    h = _momentum(y)
    e = np.eye(3)

    def jacobian(z):  # k = Dh (n, 3, 3) by central differences
        return np.stack(
            [(_momentum(z + 1e-4 * e[j]) - _momentum(z - 1e-4 * e[j])) / 2e-4 for j in range(3)],
            -1,
        )

    k = jacobian(y)
    Us, Vs = (np.tile(a, (2 * 3, 1)) for a in (U, V))
    dk_uv = np.einsum("naj,nj->na", (jacobian(y + 1e-4 * Us) - jacobian(y - 1e-4 * Us)) / 2e-4, Vs)

    def d_w(q):  # (n, 3) -> (2, 15, 3): the difference along each w at the two points
        q = q.reshape(2, 3, 15, 3)
        return (q[:, 2] - q[:, 0]) / (2 * step)

    def centre(q):
        return q.reshape(2, 3, 15, *q.shape[1:])[:, 1]

    c = bc._constants(INERTIA, 0.3, RHO, None)
    dj, hm, k_1, j = c.delta_j, c.h, c.k_1, c.j_min
    ratios = {}
    for i in range(len(times)):
        Pt, Nt = P[:, i], N[:, i]
        pu, pv = np.einsum("naj,nj->na", Pt, Us), np.einsum("naj,nj->na", Pt, Vs)
        ku, kv = np.einsum("naj,nj->na", k, Us), np.einsum("naj,nj->na", k, Vs)
        X_wv = d_w(pv)  # X[w, v] = d_w (P v)
        # The full X at each point from the three axes among the w: |X| <= the root sum of
        # squares of its components' spectral norms.
        X = np.stack([d_w(np.einsum("naj,j->na", Pt, e[jj]))[:, :3] for jj in range(3)], -1)
        big_k = np.sqrt((np.linalg.norm(X, ord=2, axis=(-2, -1)) ** 2).sum(-1))  # (2,)
        L = np.linalg.norm(centre(Pt), ord=2, axis=(-2, -1)).max(axis=1)  # (2,)
        wave = np.cross(h, pv) + kv  # h x P v + k v
        cN, cpu = centre(Nt), centre(pu)
        # (d_w A) X[w, v] with A = N hat(h): the difference of N (h x .) on the fixed X[w, v].
        fixed = np.repeat(X_wv[:, None], 3, axis=1).reshape(-1, 3)
        terms = {
            "dA X": d_w(np.einsum("nab,nb->na", Nt, np.cross(h, fixed))),
            "d[hat(Pu), N] W": d_w(
                _comm(pu, Nt, np.repeat(centre(wave)[:, None], 3, 1).reshape(-1, 3))
            ),
            "[hat(Pu), N] dW": _comm(cpu, cN, d_w(wave)),
            "d N (ku x Pv)": d_w(np.einsum("nab,nb->na", Nt, np.cross(ku, pv))),
            "d N dk": d_w(np.einsum("nab,nb->na", Nt, dk_uv)),
        }
        Lc, Kc = L[:, None], big_k[:, None]
        bullets = {
            "dA X": (dj * Lc * hm + k_1 / j) * Kc,
            "d[hat(Pu), N] W": (dj * Kc + 2 * dj * Lc**2) * (hm * Lc + k_1),
            "[hat(Pu), N] dW": dj * Lc * (k_1 * Lc + hm * Kc + 2.5 * k_1),
            "d N (ku x Pv)": dj * Lc**2 * k_1 + (2.5 * k_1 * Lc + k_1 * Kc) / j,
            "d N dk": 2.5 * dj * Lc * k_1 + c.k_3 / j,
        }
        for name, term in terms.items():
            size = np.linalg.norm(term, axis=-1)
            assert np.all(size <= bullets[name]), (times[i], name, (size / bullets[name]).max())
            ratios[name] = max(ratios.get(name, 0.0), (size / bullets[name]).max())
        # The code is the sum of the bullets (dropping one, or k_3 = 0, is caught).
        total = sum(b[:, 0] for b in bullets.values())
        np.testing.assert_allclose(bc._third_forcing(L, big_k, c), total, rtol=1e-12)
    # Every term is there (none could be dropped): a bullet at a fifth of its value is caught.
    assert min(ratios.values()) > 0.2, ratios


def test_step_5_builds_its_remainder_constant_from_the_cell_third_variation(early_cells):
    """``G_3,k`` of step 5 rebuilt from the sample's own ``P_k``, ``X_k`` and ``f_k`` (central
    differences of solve_ivp motions), the cell's ``K_2`` that the module reports (checked
    against the measured ``|Y|`` above) and the global constants it was given: ``|X| <=
    min(K_1, |X_k| + ell K_2)``, ``|P| <= min(L_P, |P_k| + ell |X|)``, ``M_3 = |r| (K_2 +
    3 |X| |P| + |P|^3)`` (step 1), ``M_2 = min(M_2, B_k + ell M_3)``, ``G_3 = M_3 + (2 C_k +
    2 B_k ell / rho + M_2) / rho + |Df_k| / rho^2``, with the module's integration allowance on
    each computed norm. Agreement to 1e-5 relative (measured 1.1e-6, the differences' error):
    ``|r| K_2`` is 0.71 % of ``G_3`` at ``t = 0`` (2.2 % at 0.5 s, 3.6 % at 1 s), so a ``K_2``
    halved or dropped inside step 5 alone is caught, as is any other term of step 5 halved."""
    x, times, out = early_cells.x, early_cells.times, early_cells.out
    xi = RHO * x
    P = _first_variation(xi, times)  # (2, T, a, j)
    h = 1e-3
    X = np.stack(
        [
            (_first_variation(xi + h * e, times) - _first_variation(xi - h * e, times)) / (2 * h)
            for e in np.eye(3)
        ],
        axis=-2,
    )  # (2, T, a, i, j): X[e_i, e_j] = d_i (P e_j)
    f = _rotations(xi, times) @ GRASP  # (2, T, 3)
    size, eps, ell = float(np.linalg.norm(GRASP)), bc.ALLOWANCE, out.arc
    p_k = np.linalg.norm(P, ord=2, axis=(-2, -1)) + eps
    x_k = np.sqrt((np.linalg.norm(X, ord=2, axis=(-2, -1)) ** 2).sum(-1)) + eps
    b_k = size * (x_k + p_k**2)
    df = np.cross(np.swapaxes(P, -1, -2), f[:, :, None])  # rows: Df e_j = P e_j x f
    df_norm = np.linalg.norm(df, ord=2, axis=(-2, -1)) + size * eps * (1 + p_k)
    # The symmetric D^2 f_k[x_hat, u] on the tangent plane (any orthonormal tangent pair).
    t1 = np.cross(x, [0.6, -0.7, 0.2])
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(x, t1)

    def d2f(a, b):  # D^2 f[a, b], symmetrised; a, b (2, 3)
        def one(u, v):
            xuv = np.einsum("ktcij,ki,kj->ktc", X, u, v)
            pu, pv = np.einsum("ktcj,kj->ktc", P, u), np.einsum("ktcj,kj->ktc", P, v)
            return np.cross(xuv, f) + np.cross(pv, np.cross(pu, f))

        return 0.5 * (one(a, b) + one(b, a))

    mixed = np.stack([d2f(x, t1), d2f(x, t2)], -1)  # (2, T, 3, 2)
    c_k = np.linalg.norm(mixed, ord=2, axis=(-2, -1))
    c_k += size * eps * (2.0 + x_k + 2.0 * p_k + p_k**2)
    k_2 = early_cells.out.cell_third_variation
    x_cell = np.minimum(early_cells.k_1, x_k + ell * k_2)
    p_cell = np.minimum(early_cells.l_1, p_k + ell * x_cell)
    m_3 = size * (k_2 + 3 * x_cell * p_cell + p_cell**3)
    m_2 = np.minimum(early_cells.hessian, b_k + ell * m_3)
    g_3 = m_3 + (2 * c_k + 2 * b_k * ell / RHO + m_2) / RHO + df_norm / RHO**2
    np.testing.assert_allclose(out.third, g_3, rtol=1e-5)
    # The test can fail: the K_2 term's share of G_3 is well above the agreement.
    assert np.all(size * k_2 / g_3 > 1e-3), (size * k_2 / g_3).min()
