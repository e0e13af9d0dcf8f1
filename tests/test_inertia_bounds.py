"""The inertia cell drift (rgocp.reach.inertia_bounds) against solve_ivp.

Reference motions come from scipy's solve_ivp (tests/reference.py), independent of rgocp: the
corners of each cell (where the drift is largest) and random inertias inside it.
"""

import numpy as np
import pytest
from reference import propagate_attitude, random_tangent_ball
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from rgocp.reach.inertia_bounds import cell_drift, drift_parts, euler_parameters

INERTIA = np.array([29.2, 30.0, 38.4])
OMEGA = np.array([0.0, 0.0698, 0.0])
GRASP = np.array([1.0, 0.0, 0.0])
TIMES = np.arange(0.0, 31.0, 1.0)


def _moves(cell, R0, w0, rng, extra=6):
    """Largest grasp move (K, T) from the cell's centre over its corners and random points."""
    lo, hi = cell
    R_g, _ = propagate_attitude((lo + hi) / 2, R0, w0, TIMES)
    corners = [np.array([a, b, c]) for a in (0, 1) for b in (0, 1) for c in (0, 1)]
    worst = np.zeros((len(R0), len(TIMES)))
    for fraction in corners + [rng.random(3) for _ in range(extra)]:
        R, _ = propagate_attitude(lo + fraction * (hi - lo), R0, w0, TIMES)
        worst = np.maximum(worst, np.linalg.norm((R - R_g) @ GRASP, axis=-1))
    return worst


def test_euler_parameters_are_the_euler_equation():
    J = np.array([3.0, 5.0, 7.0])
    w = np.array([0.3, -0.2, 0.5])
    np.testing.assert_allclose(
        euler_parameters(J) * np.array([w[1] * w[2], w[2] * w[0], w[0] * w[1]]),
        -np.cross(w, J * w) / J,
    )


@pytest.mark.parametrize("frame", ["world", "body"])
def test_cell_drift_bounds_the_move_and_is_tight(frame):
    rng = np.random.default_rng(11)
    R0 = Rotation.from_rotvec(random_tangent_ball(30, 0.17, rng, 1.0)).as_matrix()
    w0 = np.einsum("kji,j->ki", R0, OMEGA) if frame == "world" else np.tile(OMEGA, (30, 1))
    w0 = w0 + (0.0 if frame == "world" else random_tangent_ball(30, 0.005, rng))
    lo, hi = INERTIA * 0.95, INERTIA * (0.95 + 0.1 / 3)  # a corner cell of a +-5 %, 3-grid
    bound = cell_drift((lo + hi) / 2, (lo, hi), np.eye(3), R0, w0, TIMES, GRASP)
    moved = _moves((lo, hi), R0, w0, rng)
    assert np.all(moved <= bound), np.max(moved - bound)
    # The test can fail: the bound is within 1.5x of the largest measured move, so a bound
    # two thirds as large is exceeded.
    assert np.any(moved[:, -1] > 0.67 * bound[:, -1]), (moved[:, -1].max(), bound[:, -1].max())


def test_cell_drift_is_first_order_in_the_cell():
    rng = np.random.default_rng(12)
    R0 = Rotation.from_rotvec(random_tangent_ball(10, 0.17, rng, 1.0)).as_matrix()
    w0 = np.einsum("kji,j->ki", R0, OMEGA)
    sizes = []
    for width in (0.04, 0.02):
        lo, hi = INERTIA * (1 - width / 2), INERTIA * (1 + width / 2)
        sizes.append(cell_drift(INERTIA, (lo, hi), np.eye(3), R0, w0, TIMES, GRASP)[:, -1].max())
    # Halving the cell halves the first-order term; the second-order rest makes it a bit more.
    assert 1.8 < sizes[0] / sizes[1] < 2.6, sizes


def test_cell_drift_takes_the_principal_axes():
    # A body whose principal axes are rotated: the same motion seen in another body frame.
    rng = np.random.default_rng(13)
    A = Rotation.from_rotvec([0.3, -0.4, 0.2]).as_matrix()
    R0 = Rotation.from_rotvec(random_tangent_ball(5, 0.17, rng, 1.0)).as_matrix()
    w0 = np.einsum("kji,j->ki", R0, OMEGA)
    lo, hi = INERTIA * 0.98, INERTIA * 1.02
    plain = cell_drift(INERTIA, (lo, hi), np.eye(3), R0, w0, TIMES, GRASP)
    rotated = cell_drift(INERTIA, (lo, hi), A, R0 @ A.T, w0 @ A.T, TIMES, A @ GRASP)
    np.testing.assert_allclose(rotated, plain, rtol=1e-6)


def _grasps_of_k(k, R0, w0, times):
    """Grasp positions (K, T, 3) of ``w' = k o pi(w)``, ``R' = R hat(w)`` (principal axes =
    body axes), by solve_ivp: the Euler equation with the parameters ``k`` of its own."""
    count = len(R0)

    def rhs(_, y):
        R, w = y[: 9 * count].reshape(count, 3, 3), y[9 * count :].reshape(count, 3)
        W = np.zeros((count, 3, 3))
        W[:, 0, 1], W[:, 0, 2], W[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
        W[:, 1, 0], W[:, 2, 0], W[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
        pi = np.stack([w[:, 1] * w[:, 2], w[:, 2] * w[:, 0], w[:, 0] * w[:, 1]], -1)
        return np.concatenate([(R @ W).ravel(), (k * pi).ravel()])

    y0 = np.concatenate([R0.ravel(), w0.ravel()])
    sol = solve_ivp(rhs, (0.0, times[-1]), y0, "DOP853", t_eval=times, rtol=1e-12, atol=1e-14)
    assert sol.success
    return sol.y[: 9 * count].T.reshape(len(times), count, 3, 3).transpose(1, 0, 2, 3) @ GRASP


def test_drift_remainder_bounds_the_measured_remainder():
    """Step 5's remainder ``|r| (int rho + tau^2)`` (with the computed kernel of step 4b) bounds
    ``|f(J) - f(J_g) - L Delta k|`` of solve_ivp motions, ``L`` the exact first-order term
    (central differences in ``k``), at the cell's corners and random inertias in it. The test can
    fail: an eighth of the bound is exceeded. It is no tighter: the measured remainder reaches
    0.16 of the bound at 30 s (the norms of the Volterra forcing, ``c_1 |e| + c_2 |e|^2``, add
    up where the true second-order term partly cancels), so half of it would pass here; the
    whole drift is within 1.5x of the measured move (``test_cell_drift_bounds_the_move``).
    """
    rng = np.random.default_rng(21)
    R0 = Rotation.from_rotvec(random_tangent_ball(8, 0.17, rng, 1.0)).as_matrix()
    w0 = np.einsum("kji,j->ki", R0, OMEGA)
    lo, hi = INERTIA * 0.95, INERTIA * (0.95 + 0.1 / 3)  # a corner cell of a +-5 %, 3-grid
    J_g = (lo + hi) / 2
    parts = drift_parts(J_g, (lo, hi), np.eye(3), R0, w0, TIMES, GRASP)
    k_g = euler_parameters(J_g)
    f_g = _grasps_of_k(k_g, R0, w0, TIMES)
    step = 1e-4
    L = np.stack(
        [
            (
                _grasps_of_k(k_g + step * np.eye(3)[i], R0, w0, TIMES)
                - _grasps_of_k(k_g - step * np.eye(3)[i], R0, w0, TIMES)
            )
            / (2 * step)
            for i in range(3)
        ],
        -1,
    )  # (K, T, 3, 3): d f / d k
    corners = [np.array([a, b, c], float) for a in (0, 1) for b in (0, 1) for c in (0, 1)]
    worst = np.zeros(parts.remainder.shape)
    for fraction in corners + [rng.random(3) for _ in range(4)]:
        dk = euler_parameters(lo + fraction * (hi - lo)) - k_g
        f = _grasps_of_k(k_g + dk, R0, w0, TIMES)
        worst = np.maximum(worst, np.linalg.norm(f - f_g - L @ dk, axis=-1))
    assert np.all(worst <= parts.remainder), np.max(worst - parts.remainder)
    ratio = worst[:, -1] / parts.remainder[:, -1]
    print(f"measured remainder / bound at 30 s: {ratio.min():.2f} to {ratio.max():.2f}")
    assert np.any(worst[:, 1:] > parts.remainder[:, 1:] / 8), ratio.max()


def _own_sensitivities(k, R0, w0, times):
    """``G``, ``M``, ``Phi`` (T, 3, 3) of step 2 and 5 along one motion (principal frame =
    body frame here), integrated here at ``rtol = 1e-13``."""

    def field(_t, y):
        w, R = y[:3], y[3:12].reshape(3, 3)
        G, P = y[12:21].reshape(3, 3), y[30:39].reshape(3, 3)
        pi = np.array([w[1] * w[2], w[2] * w[0], w[0] * w[1]])
        A = np.diag(k) @ np.array([[0, w[2], w[1]], [w[2], 0, w[0]], [w[1], w[0], 0]])
        hat = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        dG = A @ G + np.diag(pi)
        return np.concatenate(
            [k * pi, (R @ hat).ravel(), dG.ravel(), (R @ G).ravel(), (A @ P).ravel()]
        )

    y0 = np.concatenate([w0, R0.ravel(), np.zeros(18), np.eye(3).ravel()])
    sol = solve_ivp(field, (0, times[-1]), y0, "DOP853", t_eval=times, rtol=1e-13, atol=1e-16)
    assert sol.success
    Y = sol.y.T
    return (Y[:, s].reshape(-1, 3, 3) for s in (slice(12, 21), slice(21, 30), slice(30, 39)))


_HARD_MOTIONS = {  # moments, world rate, horizon s, cell half-width (relative)
    "fast 1 rad/s, 100 s": ([29.2, 30.0, 38.4], [0.2, 1.0, 0.1], 100.0, 0.05),
    "world 0.3 rad/s, 60 s": ([29.2, 30.0, 38.4], [0.0, 0.3, 0.0], 60.0, 0.05),
    "intermediate axis 3 rad/s, 30 s": (
        [1.0, 2.0, 2.5],
        (3 * np.array([1e-6, 1, 1e-6]) / np.linalg.norm([1e-6, 1, 1e-6])),
        30.0,
        0.02,
    ),
}


@pytest.mark.parametrize("name", _HARD_MOTIONS)
def test_integrated_sensitivities_are_within_the_relative_allowance(name, monkeypatch):
    """The assumption of the module docstring on hard motions: the integrated ``G`` and ``M``
    within ``RELATIVE_ALLOWANCE`` (rad per unit ``k``, absolute, which makes the applied
    ``RELATIVE_ALLOWANCE (1 + |dk|)`` hold ``|dG dk|``), and every kernel norm of step 4b at
    least the exact one. The measured ``|dM|`` on the fast spin is above 1e-8: an allowance a
    hundred times smaller would be caught here."""
    import rgocp.reach.inertia_bounds as ib

    moments, omega, horizon, width = _HARD_MOTIONS[name]
    J = np.array(moments, float)
    times = np.linspace(0.0, horizon, 26)
    R0 = Rotation.from_rotvec(0.3 * np.random.default_rng(3).normal(size=(2, 3))).as_matrix()
    w0 = np.einsum("kji,j->ki", R0, np.asarray(omega, float))
    seen = {}

    def spy(*args, **kwargs):
        seen["sol"] = solve_ivp(*args, **kwargs)
        return seen["sol"]

    monkeypatch.setattr(ib, "solve_ivp", spy)
    drift_parts(J, (J * (1 - width), J * (1 + width)), np.eye(3), R0, w0, times, GRASP)
    Y = seen["sol"].y.reshape(39, len(R0), len(times))
    worst_M = 0.0
    for i in range(len(R0)):
        G, M, P = (
            np.moveaxis(Y[rows, i].reshape(3, 3, -1), 2, 0)
            for rows in (slice(12, 21), slice(21, 30), slice(30, 39))
        )
        Gr, Mr, Pr = _own_sensitivities(euler_parameters(J), R0[i], w0[i], times)
        assert np.linalg.norm(G - Gr, 2, axis=(1, 2)).max() <= ib.RELATIVE_ALLOWANCE
        error_M = np.linalg.norm(M - Mr, 2, axis=(1, 2)).max()
        assert error_M <= ib.RELATIVE_ALLOWANCE
        worst_M = max(worst_M, error_M)
        exact = np.linalg.norm(Pr[:, None] @ np.linalg.inv(Pr)[None], 2, axis=(2, 3))
        allowed = ib._kernel_norms(P[None])[0]
        assert np.all(np.tril(exact - allowed) <= 0)
    if name == "fast 1 rad/s, 100 s":
        assert worst_M > ib.RELATIVE_ALLOWANCE / 100  # a measurable error, not rounding
