"""Tests of rgocp.dynamics: rigid-body attitude, exact linear discretisations, RK4 models."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad_vec, solve_ivp
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from rgocp.dynamics import HCW, DoubleIntegrator, Dynamics, LinearDynamics, RigidBody
from rgocp.errors import InvalidInputError
from rgocp.geometry import so3
from rgocp.geometry.geodesic_ball import GeodesicBall

PAPER_INERTIA = [29.2, 30.0, 38.4]
PAPER_OMEGA = [0.0, 0.0698, 0.0]
PAPER_TIMES = np.linspace(0.0, 30.0, 31)


def random_inertia(rng: np.random.Generator, rotate: bool) -> np.ndarray:
    """A physical inertia matrix (triangle inequalities hold), optionally with rotated axes."""
    while True:
        moments = rng.uniform(1.0, 3.0, 3)
        if np.all(moments <= moments.sum() - moments):
            break
    axes = Rotation.random(random_state=rng).as_matrix() if rotate else np.eye(3)
    return axes @ np.diag(moments) @ axes.T


def reference_motion(J, R0, w0, times):
    """Independent reference: R and w integrated together as 12 states by DOP853."""

    def rhs(_t, y):
        R, w = y[:9].reshape(3, 3), y[9:]
        return np.concatenate([(R @ so3.hat(w)).ravel(), np.linalg.solve(J, -np.cross(w, J @ w))])

    y0 = np.concatenate([R0.ravel(), w0])
    sol = solve_ivp(rhs, (0, times[-1]), y0, "DOP853", t_eval=times, rtol=1e-12, atol=1e-14)
    assert sol.success
    return sol.y[:9].T.reshape(-1, 3, 3), sol.y[9:].T


def relative_norm_change(values: np.ndarray) -> float:
    """Largest ``|v(t) - v(0)| / |v(0)|`` over a (K, T, ...) array."""
    first = values[:, :1]
    axes = tuple(range(2, values.ndim))
    change = np.sqrt(np.sum((values - first) ** 2, axis=axes)) if axes else np.abs(values - first)
    size = np.sqrt(np.sum(first**2, axis=axes)) if axes else np.abs(first)
    return float(np.max(change / size))


# Rigid body.


@pytest.mark.parametrize("frame", ["world", "body"])
def test_rigid_body_conserves_energy_and_world_momentum(frame):
    rng = np.random.default_rng(1)
    body = RigidBody(PAPER_INERTIA, PAPER_OMEGA, frame, omega_radius=0.01)
    R0 = GeodesicBall(np.eye(3), 0.17).sample(40, rng)
    offsets = rng.normal(size=(40, 3))
    offsets *= 0.01 * rng.random((40, 1)) / np.linalg.norm(offsets, axis=1, keepdims=True)
    R, w = body.propagate(R0, body.initial_body_rates(R0, offsets), PAPER_TIMES)
    assert R.shape == (40, 31, 3, 3) and w.shape == (40, 31, 3)
    assert relative_norm_change(body.kinetic_energy(w)) < 1e-9
    assert relative_norm_change(body.angular_momentum(R, w)) < 1e-9
    gram = np.swapaxes(R, -1, -2) @ R
    assert np.abs(gram - np.eye(3)).max() < 1e-13
    assert np.all(np.linalg.det(R) > 0)
    np.testing.assert_allclose(R[:, 0], R0, atol=1e-15)


@pytest.mark.parametrize("rotate_axes", [False, True])
def test_rigid_body_matches_solve_ivp(rotate_axes):
    rng = np.random.default_rng(2 + rotate_axes)
    J = random_inertia(rng, rotate_axes)
    body = RigidBody(J, rng.normal(size=3), "world")
    R0 = Rotation.random(4, random_state=rng).as_matrix()
    w0 = body.initial_body_rates(R0)
    times = np.concatenate([[0.0], np.sort(rng.uniform(0.0, 12.0, 6))])
    R, w = body.propagate(R0, w0, times)
    for k in range(len(R0)):
        R_ref, w_ref = reference_motion(J, R0[k], w0[k], times)
        R_ref = Rotation.from_matrix(R_ref).as_matrix()  # orthonormalise the reference
        assert so3.distance(R_ref, R[k]).max() < 1e-9
        rate_error = np.linalg.norm(w_ref - w[k], axis=1) / np.linalg.norm(w_ref, axis=1)
        assert rate_error.max() < 1e-9


def test_rigid_body_paper_case_matches_solve_ivp():
    body = RigidBody(PAPER_INERTIA, PAPER_OMEGA, "world")
    R0 = GeodesicBall(np.eye(3), 0.17).sample_boundary(3, rng=3)
    w0 = body.initial_body_rates(R0)
    R, w = body.propagate(R0, w0, PAPER_TIMES)
    for k in range(3):
        R_ref, w_ref = reference_motion(np.diag(PAPER_INERTIA), R0[k], w0[k], PAPER_TIMES)
        R_ref = Rotation.from_matrix(R_ref).as_matrix()
        assert so3.distance(R_ref, R[k]).max() < 1e-9
        assert np.abs(w_ref - w[k]).max() < 1e-9 * np.linalg.norm(PAPER_OMEGA)


def test_axisymmetric_body_rates_precess_as_in_closed_form():
    # J_1 = J_2: w_3 is constant and (w_1, w_2) turns at rate (J_3 - J_1) / J_1 * w_3, the
    # Euler row of w_3 being empty (c_3 = 0).
    J1, J3, w0 = 2.0, 3.5, np.array([0.3, -0.1, 0.8])
    body = RigidBody([J1, J1, J3], [0.0, 0.0, 0.0], "body")
    times = np.linspace(0.0, 25.0, 11)
    _, w = body.propagate(np.eye(3)[None], w0[None], times)
    angle = (J3 - J1) / J1 * w0[2] * times
    c, s = np.cos(angle), np.sin(angle)
    expected = np.stack([c * w0[0] - s * w0[1], s * w0[0] + c * w0[1], np.full_like(c, w0[2])], 1)
    np.testing.assert_allclose(w[0], expected, rtol=0, atol=1e-13)


def test_rigid_body_edge_cases():
    body = RigidBody(PAPER_INERTIA, PAPER_OMEGA)
    R0 = Rotation.random(2, random_state=0).as_matrix()
    R, w = body.propagate(R0, np.zeros((2, 3)), PAPER_TIMES)  # at rest
    np.testing.assert_allclose(R, np.broadcast_to(R0[:, None], R.shape), atol=1e-15)
    assert np.all(w == 0)
    R, w = body.propagate(R0, body.initial_body_rates(R0), [0.0])
    assert R.shape == (2, 1, 3, 3) and w.shape == (2, 1, 3)
    np.testing.assert_allclose(R[:, 0], R0, atol=1e-15)


def pairwise_distances(R: np.ndarray) -> np.ndarray:
    """(K, T, 3, 3) -> (T, K, K) geodesic distances between samples at each time."""
    Rt = np.swapaxes(R, 0, 1)
    return so3.distance(Rt[:, :, None], Rt[:, None, :])


def test_body_frame_samples_move_rigidly_and_world_frame_samples_spread():
    R0 = GeodesicBall(np.eye(3), 0.17).sample(30, rng=4)
    spread = {}
    for frame in ("body", "world"):
        body = RigidBody(PAPER_INERTIA, PAPER_OMEGA, frame)
        R, _ = body.propagate(R0, body.initial_body_rates(R0), PAPER_TIMES)
        distances = pairwise_distances(R)
        spread[frame] = distances.max(axis=(1, 2))
        if frame == "body":
            assert np.abs(distances - distances[0]).max() < 1e-9
    # The intermediate-axis instability grows the set when the rate is fixed in the world frame.
    assert spread["world"][-1] > 1.2 * spread["world"][0]
    assert np.abs(spread["body"] - spread["body"][0]).max() < 1e-9


def test_shared_rate_shortcut_equals_batch_integration():
    body = RigidBody(random_inertia(np.random.default_rng(5), True), [0.1, -0.3, 0.2], "body")
    R0 = Rotation.random(6, random_state=6).as_matrix()
    w0 = body.initial_body_rates(R0)
    R_shared, w_shared = body.propagate(R0, w0, PAPER_TIMES)
    # One extra sample with another rate forces the per-sample integration of all of them.
    R_all, w_all = body.propagate(
        np.concatenate([R0, R0[:1]]), np.concatenate([w0, [[0.3, 0.0, 0.1]]]), PAPER_TIMES
    )
    assert so3.distance(R_shared, R_all[:6]).max() < 1e-12
    np.testing.assert_allclose(w_shared, w_all[:6], rtol=0, atol=1e-14)


def test_initial_body_rates_follow_the_frame():
    R0 = Rotation.random(5, random_state=7).as_matrix()
    offsets = 0.02 * np.eye(3)[[0, 1, 2, 0, 1]]
    world = RigidBody(PAPER_INERTIA, PAPER_OMEGA, "world", omega_radius=0.02)
    expected = np.einsum("kji,kj->ki", R0, np.asarray(PAPER_OMEGA) + offsets)
    np.testing.assert_allclose(world.initial_body_rates(R0, offsets), expected, atol=1e-16)
    body = RigidBody(PAPER_INERTIA, PAPER_OMEGA, "body", omega_radius=0.02)
    np.testing.assert_allclose(body.initial_body_rates(R0, offsets), PAPER_OMEGA + offsets)
    with pytest.raises(InvalidInputError, match="omega_offsets"):
        body.initial_body_rates(R0, 1.5 * offsets)


@pytest.mark.parametrize("frame", ["world", "body"])
def test_sensitivity_matches_finite_differences(frame):
    body = RigidBody(random_inertia(np.random.default_rng(8), True), [0.05, 0.3, -0.1], frame)
    R0 = Rotation.random(3, random_state=9).as_matrix()
    times = np.linspace(0.0, 20.0, 5)
    R, w, S, D = body.propagate_with_sensitivity(R0, body.initial_body_rates(R0), times)
    R_plain, w_plain = body.propagate(R0, body.initial_body_rates(R0), times)
    assert so3.distance(R, R_plain).max() < 1e-12
    np.testing.assert_allclose(w, w_plain, atol=1e-14)
    step = 1e-6
    for j in range(3):
        xi = np.zeros(3)
        xi[j] = step
        plus, minus = R0 @ so3.exp(xi), R0 @ so3.exp(-xi)
        R_p, w_p = body.propagate(plus, body.initial_body_rates(plus), times)
        R_m, w_m = body.propagate(minus, body.initial_body_rates(minus), times)
        eta_p = so3.log(np.swapaxes(R, -1, -2) @ R_p)
        eta_m = so3.log(np.swapaxes(R, -1, -2) @ R_m)
        np.testing.assert_allclose((eta_p - eta_m) / (2 * step), S[..., j], atol=1e-7)
        np.testing.assert_allclose((w_p - w_m) / (2 * step), D[..., j], atol=1e-7)
    np.testing.assert_allclose(S[:, 0], np.broadcast_to(np.eye(3), (3, 3, 3)), atol=1e-15)
    if frame == "body":
        assert np.abs(D).max() == 0.0


@pytest.mark.parametrize(
    "inertia",
    [
        [1.0, 1.0, 2.5],  # violates J_3 <= J_1 + J_2
        [1.0, -1.0, 1.0],
        [[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],  # not symmetric
        [[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]],  # indefinite
        [1.0, 2.0],
        [1.0, np.nan, 1.0],
    ],
)
def test_rigid_body_rejects_bad_inertia(inertia):
    with pytest.raises(InvalidInputError, match="inertia"):
        RigidBody(inertia, PAPER_OMEGA)


def test_rigid_body_accepts_a_flat_plate():
    RigidBody([1.0, 2.0, 3.0], PAPER_OMEGA)  # J_3 = J_1 + J_2 is a physical limit


def test_rigid_body_rejects_bad_arguments():
    with pytest.raises(InvalidInputError, match="omega_frame"):
        RigidBody(PAPER_INERTIA, PAPER_OMEGA, "inertial")
    with pytest.raises(InvalidInputError, match="omega_radius"):
        RigidBody(PAPER_INERTIA, PAPER_OMEGA, omega_radius=-0.1)
    with pytest.raises(InvalidInputError, match="omega"):
        RigidBody(PAPER_INERTIA, [0.0, 1.0])
    body = RigidBody(PAPER_INERTIA, PAPER_OMEGA)
    R0 = np.broadcast_to(np.eye(3), (2, 3, 3))
    w0 = np.zeros((2, 3))
    for times in ([1.0, 2.0], [0.0, 2.0, 2.0], [0.0, -1.0], []):
        with pytest.raises(InvalidInputError, match="times"):
            body.propagate(R0, w0, times)
    with pytest.raises(InvalidInputError, match="w0_body"):
        body.propagate(R0, np.zeros((3, 3)), PAPER_TIMES)
    with pytest.raises(InvalidInputError, match="R0"):
        body.propagate(np.eye(3), w0, PAPER_TIMES)
    with pytest.raises(InvalidInputError, match="R0"):
        body.propagate(2 * R0, w0, PAPER_TIMES)


# Linear models.


def zoh_reference(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = A, B
    E = expm(block * dt)
    return E[:n, :n], E[:n, n:]


def hcw_transition(n: float, t: float) -> np.ndarray:
    """Closed-form HCW state-transition matrix (x radial, y along-track, z cross-track)."""
    s, c = np.sin(n * t), np.cos(n * t)
    return np.array(
        [
            [4 - 3 * c, 0, 0, s / n, 2 * (1 - c) / n, 0],
            [6 * (s - n * t), 1, 0, -2 * (1 - c) / n, (4 * s - 3 * n * t) / n, 0],
            [0, 0, c, 0, 0, s / n],
            [3 * n * s, 0, 0, c, 2 * s, 0],
            [-6 * n * (1 - c), 0, 0, -2 * s, 4 * c - 3, 0],
            [0, 0, -n * s, 0, 0, c],
        ]
    )


@pytest.mark.parametrize(("mass", "dim", "dt"), [(32.0, 3, 1.0), (0.5, 2, 0.1), (7.0, 1, 3.0)])
def test_double_integrator_closed_form_matches_expm(mass, dim, dt):
    model = DoubleIntegrator(mass, dim)
    Ad, Bd = model.discretize(dt)
    Ad_ref, Bd_ref = zoh_reference(model.A, model.B, dt)
    np.testing.assert_allclose(Ad, Ad_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(Bd, Bd_ref, rtol=0, atol=1e-12)
    assert model.n_state == 2 * dim and model.n_control == dim
    np.testing.assert_array_equal(model.position_indices, np.arange(dim))
    np.testing.assert_array_equal(model.velocity_indices, np.arange(dim, 2 * dim))


@pytest.mark.parametrize(("n", "dt"), [(0.0011, 10.0), (0.001, 600.0), (0.5, 1.3)])
def test_hcw_matches_closed_form_transition(n, dt):
    model = HCW(n, mass=4.0)
    Ad, Bd = model.discretize(dt)
    np.testing.assert_allclose(Ad, hcw_transition(n, dt), rtol=1e-12, atol=1e-12)
    # B_d = int_0^dt Phi(tau) B dtau, integrated from the closed form.
    Bd_ref, _ = quad_vec(lambda tau: hcw_transition(n, tau) @ model.B, 0.0, dt, epsabs=1e-14)
    np.testing.assert_allclose(Bd, Bd_ref, rtol=1e-10, atol=1e-12 * dt**2)
    np.testing.assert_allclose(Bd, zoh_reference(model.A, model.B, dt)[1], rtol=1e-12, atol=1e-14)


def linear_models():
    rng = np.random.default_rng(10)
    return [
        DoubleIntegrator(32.0),
        HCW(0.0011, 10.0),
        LinearDynamics(rng.normal(size=(4, 4)), rng.normal(size=(4, 2))),
    ]


@pytest.mark.parametrize("model", linear_models())
def test_linear_rollout_matches_recursion(model):
    rng = np.random.default_rng(11)
    n, m, N, dt = model.n_state, model.n_control, 12, 0.7
    Ad, Bd = zoh_reference(model.A, model.B, dt)
    x0 = rng.normal(size=n)
    u = rng.normal(size=(5, N, m))
    X = model.rollout(x0, u, dt)
    assert X.shape == (5, N + 1, n)
    for b in range(5):
        x = x0.copy()
        for k in range(N):
            x = Ad @ x + Bd @ u[b, k]
            scale = max(1.0, np.abs(x).max())
            np.testing.assert_allclose(X[b, k + 1], x, rtol=0, atol=1e-12 * scale)
    single = model.rollout(x0, u[2], dt)
    assert single.shape == (N + 1, n)
    np.testing.assert_allclose(single, X[2], rtol=0, atol=1e-12 * np.abs(X).max())
    several = model.rollout(np.broadcast_to(x0, (5, n)), u, dt)
    np.testing.assert_array_equal(several, X)


@pytest.mark.parametrize("model", linear_models())
def test_input_to_state_and_linearization_are_exact(model):
    rng = np.random.default_rng(12)
    n, m, N, dt = model.n_state, model.n_control, 9, 0.4
    x0, u, s = rng.normal(size=n), rng.normal(size=(N, m)), rng.normal(size=m)
    G = model.input_to_state(N, dt)
    assert G.shape == (N + 1, n, m)
    assert np.all(G[0] == 0)
    shifted = model.rollout(x0, u + s, dt) - model.rollout(x0, u, dt)
    np.testing.assert_allclose(shifted, G @ s, rtol=0, atol=1e-12 * max(1.0, np.abs(G).max()))
    X, D = model.linearize_rollout(x0, u, dt)
    assert D.shape == (N + 1, n, N, m)
    np.testing.assert_array_equal(X, model.rollout(x0, u, dt))
    k, j = np.meshgrid(np.arange(N + 1), np.arange(N), indexing="ij")
    assert np.all(np.moveaxis(D, 2, 1)[j >= k] == 0)
    np.testing.assert_allclose(D.sum(axis=2), G, rtol=0, atol=1e-12 * max(1.0, np.abs(G).max()))
    # The rollout is linear in u: a unit perturbation of u_j moves x exactly by D[:, :, j, i].
    unit = np.zeros((N, m))
    unit[3, 1] = 1.0
    moved = model.rollout(x0, u + unit, dt) - X
    np.testing.assert_allclose(moved, D[:, :, 3, 1], rtol=0, atol=1e-10 * max(1, np.abs(X).max()))
    assert model.is_linear


def test_linear_models_reject_bad_inputs():
    with pytest.raises(InvalidInputError, match="mass"):
        DoubleIntegrator(0.0)
    with pytest.raises(InvalidInputError, match="mass"):
        HCW(0.001, mass=-1.0)
    with pytest.raises(InvalidInputError, match="mean_motion"):
        HCW(np.nan)
    with pytest.raises(InvalidInputError, match="dim"):
        DoubleIntegrator(1.0, dim=0)
    with pytest.raises(InvalidInputError, match="`A`"):
        LinearDynamics(np.ones((2, 3)), np.ones((2, 1)))
    with pytest.raises(InvalidInputError, match="`B`"):
        LinearDynamics(np.eye(2), np.ones((3, 1)))
    model = DoubleIntegrator(1.0)
    with pytest.raises(InvalidInputError, match="dt"):
        model.discretize(0.0)
    with pytest.raises(InvalidInputError, match="dt"):
        model.rollout(np.zeros(6), np.zeros((3, 3)), -1.0)
    with pytest.raises(InvalidInputError, match="`u`"):
        model.rollout(np.zeros(6), np.zeros((0, 3)), 1.0)
    with pytest.raises(InvalidInputError, match="`u`"):
        model.rollout(np.zeros(6), np.zeros((3, 2)), 1.0)
    with pytest.raises(InvalidInputError, match="`u`"):
        model.rollout(np.zeros(6), np.full((3, 3), np.inf), 1.0)
    with pytest.raises(InvalidInputError, match="x0"):
        model.rollout(np.zeros(5), np.zeros((3, 3)), 1.0)
    with pytest.raises(InvalidInputError, match="x0"):
        model.rollout(np.zeros((2, 6)), np.zeros((4, 3, 3)), 1.0)
    with pytest.raises(InvalidInputError, match="N"):
        model.input_to_state(0, 1.0)


# Generic dynamics.


def pendulum_cart(x, u):
    """A forced pendulum with a second, linearly driven state; vectorised."""
    theta, omega, p = x[..., 0], x[..., 1], x[..., 2]
    return np.stack([omega, -np.sin(theta) - 0.1 * omega + u[..., 0], p * omega + u[..., 1]], -1)


def pendulum_cart_jacobian(x, u):
    theta, omega, p = x[..., 0], x[..., 1], x[..., 2]
    Fx = np.zeros((*x.shape[:-1], 3, 3))
    Fx[..., 0, 1] = 1.0
    Fx[..., 1, 0] = -np.cos(theta)
    Fx[..., 1, 1] = -0.1
    Fx[..., 2, 1] = p
    Fx[..., 2, 2] = omega
    Fu = np.zeros((*x.shape[:-1], 3, 2))
    Fu[..., 1, 0] = 1.0
    Fu[..., 2, 1] = 1.0
    return Fx, Fu


def test_generic_rollout_of_linear_field_converges_to_exact_rollout():
    rng = np.random.default_rng(13)
    A = rng.normal(size=(4, 4))
    B = rng.normal(size=(4, 2))
    exact = LinearDynamics(A, B)
    x0, u, dt = rng.normal(size=4), rng.normal(size=(3, 10, 2)), 0.2
    reference = exact.rollout(x0, u, dt)
    errors = []
    for substeps in (4, 8):
        model = Dynamics(lambda x, v: x @ A.T + v @ B.T, 4, 2, substeps=substeps, vectorized=True)
        X = model.rollout(x0, u, dt)
        errors.append(np.abs(X - reference).max() / np.abs(reference).max())
    assert errors[1] < 1e-7
    assert 12 < errors[0] / errors[1] < 20  # fourth order: halving the step divides by ~16
    # On a linear field one RK4 step is the degree-4 Taylor polynomial of the exact step.
    h = dt / 8
    P = sum(np.linalg.matrix_power(h * A, i) / np.prod(np.arange(1, i + 1)) for i in range(5))
    Q = sum(np.linalg.matrix_power(h * A, i) / np.prod(np.arange(1, i + 2)) for i in range(4))
    x = np.broadcast_to(x0, (3, 4)).copy()
    for k in range(10):
        for _ in range(8):
            x = x @ P.T + h * u[:, k] @ (Q @ B).T
        np.testing.assert_allclose(X[:, k + 1], x, rtol=0, atol=1e-13 * np.abs(x).max())
    looped = Dynamics(lambda x, v: A @ x + B @ v, 4, 2, substeps=8)
    np.testing.assert_allclose(looped.rollout(x0, u, dt), X, rtol=0, atol=1e-13)
    assert not model.is_linear


@pytest.mark.parametrize("analytic", [True, False])
def test_linearize_rollout_matches_finite_differences(analytic):
    rng = np.random.default_rng(14)
    jacobian = pendulum_cart_jacobian if analytic else None
    model = Dynamics(pendulum_cart, 3, 2, jacobian, substeps=3, vectorized=True)
    x0, u, dt, N = np.array([0.4, -0.2, 0.3]), rng.normal(size=(2, 8, 2)), 0.25, 8
    X, D = model.linearize_rollout(x0, u, dt)
    assert X.shape == (2, N + 1, 3) and D.shape == (2, N + 1, 3, N, 2)
    np.testing.assert_array_equal(X, model.rollout(x0, u, dt))
    step = 1e-6
    fd = np.zeros_like(D)
    for j in range(N):
        for i in range(2):
            du = np.zeros_like(u)
            du[:, j, i] = step
            fd[:, :, :, j, i] = (model.rollout(x0, u + du, dt) - model.rollout(x0, u - du, dt)) / (
                2 * step
            )
    np.testing.assert_allclose(D, fd, rtol=0, atol=1e-7 * np.abs(D).max())
    k, j = np.meshgrid(np.arange(N + 1), np.arange(N), indexing="ij")
    assert np.all(np.moveaxis(D, 3, 2)[:, j >= k] == 0)


def test_finite_difference_jacobian_agrees_with_analytic_one():
    rng = np.random.default_rng(15)
    x0, u = np.array([1.0, 0.5, -2.0]), rng.normal(size=(6, 2))
    analytic = Dynamics(pendulum_cart, 3, 2, pendulum_cart_jacobian, vectorized=True)
    numeric = Dynamics(lambda x, v: pendulum_cart(x, v), 3, 2)  # scalar calls, looped
    _, D_analytic = analytic.linearize_rollout(x0, u, 0.3)
    _, D_numeric = numeric.linearize_rollout(x0, u, 0.3)
    np.testing.assert_allclose(D_numeric, D_analytic, rtol=0, atol=1e-8 * np.abs(D_analytic).max())


def test_linear_model_linearization_equals_generic_one_with_exact_jacobian():
    model = HCW(0.05, 2.0)
    generic = Dynamics(
        lambda x, v: x @ model.A.T + v @ model.B.T,
        6,
        3,
        lambda x, v: (
            np.broadcast_to(model.A, (len(x), 6, 6)),
            np.broadcast_to(model.B, (len(x), 6, 3)),
        ),
        substeps=20,
        vectorized=True,
    )
    u = np.random.default_rng(16).normal(size=(5, 3))
    _, D_exact = model.linearize_rollout(np.ones(6), u, 1.0)
    _, D_rk4 = generic.linearize_rollout(np.ones(6), u, 1.0)
    np.testing.assert_allclose(D_rk4, D_exact, rtol=0, atol=1e-10 * np.abs(D_exact).max())


def test_generic_dynamics_rejects_bad_inputs():
    with pytest.raises(InvalidInputError, match="`f`"):
        Dynamics("not callable", 2, 1)
    with pytest.raises(InvalidInputError, match="n_state"):
        Dynamics(pendulum_cart, 0, 2)
    with pytest.raises(InvalidInputError, match="substeps"):
        Dynamics(pendulum_cart, 3, 2, substeps=0)
    with pytest.raises(InvalidInputError, match="velocity_indices"):
        Dynamics(pendulum_cart, 3, 2, velocity_indices=[1, 3])
    with pytest.raises(InvalidInputError, match=r"f\(x, u\).*shape \(1, 3\), got \(1, 2\)"):
        Dynamics(lambda x, v: x[..., :2], 3, 2, vectorized=True)  # found by the probe call
    diverging = Dynamics(lambda x, v: np.full_like(x, np.nan), 3, 2, vectorized=True)
    with pytest.raises(InvalidInputError, match=r"f\(x, u\)"):
        diverging.rollout(np.zeros(3), np.zeros((2, 2)), 0.1)
    model = Dynamics(pendulum_cart, 3, 2, vectorized=True, position_indices=[0])
    np.testing.assert_array_equal(model.position_indices, [0])
    assert model.velocity_indices is None
    with pytest.raises(InvalidInputError, match="dt"):
        model.linearize_rollout(np.zeros(3), np.zeros((2, 2)), 0.0)


def _drag(x, u):
    return np.concatenate([x[3:], u / 32.0 - 0.01 * x[3:] * np.abs(x[3:])])


def test_dynamics_written_the_scipy_way_is_the_same_model():
    plain = Dynamics(_drag, 6, 3)
    scipy_order = Dynamics(lambda t, x, u: _drag(x, u), 6, 3)  # three parameters: (t, x, u)
    u = np.random.default_rng(3).normal(size=(4, 3))
    x0 = np.array([0.0, 0.1, 0.0, 0.2, 0.0, -0.1])
    np.testing.assert_array_equal(scipy_order.rollout(x0, u, 1.0), plain.rollout(x0, u, 1.0))
    with pytest.raises(InvalidInputError, match="depend on t"):
        Dynamics(lambda t, x, u: _drag(x, u) * (1.0 + t), 6, 3)
    with pytest.raises(InvalidInputError, match=r"\(x, u\), or \(t, x, u\)"):
        Dynamics(lambda x: x, 6, 3)


def test_dynamics_infers_the_state_size_and_names_wrong_shapes():
    inferred = Dynamics(_drag, n_control=3, position_indices=[0, 1, 2], velocity_indices=[3, 4, 5])
    assert inferred.n_state == 6
    with pytest.raises(InvalidInputError, match="n_state"):
        Dynamics(_drag, n_control=3, position_indices=[0, 1, 2])
    with pytest.raises(
        InvalidInputError, match=r"return the state derivative, shape \(6,\), got a scalar"
    ):
        Dynamics(lambda x, u: float(x[0]), 6, 3)
    with pytest.raises(
        InvalidInputError, match=r"x of shape \(6,\), u of shape \(2,\).*IndexError"
    ):
        Dynamics(lambda x, u: np.concatenate([x[3:], [u[0], u[1], u[2]]]), 6, 2)
    with pytest.raises(InvalidInputError, match="n_control"):
        Dynamics(_drag, 6)


def _model(N, varying, n=4, m=2):
    """A random discrete model over ``N`` steps: one ``(A, B)`` repeated, or changed at two."""
    rng = np.random.default_rng(N)
    A = np.broadcast_to(0.4 * rng.normal(size=(n, n)), (N, n, n)).copy()
    B = np.broadcast_to(rng.normal(size=(n, m)), (N, n, m)).copy()
    if varying:
        A[N // 2] += 0.1 * rng.normal(size=(n, n))
        B[2] *= 1.5
    return A, B


def _explicit_step_responses(A, B, start):
    """``H[k, j] = A_{k-1} ... A_{j+1} B_j`` for ``start <= j < k``, zero otherwise, by loops."""
    N, n, m = B.shape
    H = np.zeros((N + 1, N, n, m))
    for k in range(N + 1):
        for j in range(start, k):
            H[k, j] = B[j]
            for i in range(j + 1, k):
                H[k, j] = A[i] @ H[k, j]
    return H


@pytest.mark.parametrize("varying", [False, True])
def test_step_responses_are_the_products_of_the_transitions(varying):
    """``H[k, j] = A_{k-1} ... A_{j+1} B_j`` (zero for ``j >= k``), by explicit products.

    The time-invariant case takes a shortcut (powers of one ``A``); a model that changes at one
    step must not take it.
    """
    from rgocp.dynamics import step_responses

    A, B = _model(9, varying)
    N, n, m = B.shape
    H = step_responses(A, B)
    assert H.shape == (N + 1, N, n, m)
    assert np.allclose(H, _explicit_step_responses(A, B, 0), rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("varying", [False, True])
@pytest.mark.parametrize("start", [0, 3])
def test_offset_response_sums_equal_the_explicit_step_responses(varying, start):
    """The control set's reach (``constant`` and both ``spread`` kinds) from explicit products.

    A time-invariant model takes cumulative sums of ``A^i B`` instead of the tensor of step
    responses; both must equal ``sum_{start <= j < k}`` of the explicit ``H[k, j]``.
    """
    from rgocp.ocp.control_set import OffsetResponse

    A, B = _model(8, varying)
    H = _explicit_step_responses(A, B, start)
    per_step = OffsetResponse(A, B, "per_step", start)
    constant = OffsetResponse(A, B, "constant", start)
    assert np.allclose(per_step.constant, H.sum(axis=1), rtol=1e-12, atol=1e-13)
    assert np.allclose(per_step.steps, H, rtol=1e-12, atol=1e-13)
    want = np.linalg.norm(H, axis=3).sum(axis=1)
    assert np.allclose(per_step.spread(), want, rtol=1e-12, atol=1e-13)
    want = np.linalg.norm(H.sum(axis=1), axis=2)
    assert np.allclose(constant.spread(), want, rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("model", ["hcw", "user"])
def test_held_field_is_the_field_to_the_bit_and_refuses_a_non_finite_one(model):
    """The verification integrates ``held_field``: it must be ``field`` under the held controls,
    bit for bit (the linear one forms ``B u`` once, in the same order of operations), and a
    field that turns NaN must raise as ``field`` does, not feed NaN to the integrator."""
    rng = np.random.default_rng(3)
    if model == "hcw":
        dynamics = HCW(mean_motion=0.0011, mass=32.0)
    else:
        dynamics = Dynamics(
            lambda x, u: np.concatenate([x[:, 1:], u - x[:, :1] ** 3], axis=1),
            2,
            1,
            vectorized=True,
        )
    n, m = dynamics.n_state, dynamics.n_control
    x, u = rng.normal(size=(7, n)), rng.normal(size=(7, m))
    fun = dynamics.held_field(u)
    assert np.array_equal(fun(0.0, x.reshape(-1)), dynamics.field(x, u).reshape(-1))
    with pytest.raises(InvalidInputError, match="`u`"):
        dynamics.held_field(np.full((7, m), np.nan))
    if model == "user":
        x[3, 0] = np.inf
        with pytest.raises(InvalidInputError, match="finite"):
            fun(0.0, x.reshape(-1))


def test_a_diverging_rk4_rollout_says_where_and_what_to_change():
    """RK4 with one 5 s step on strong drag (c = 1, m = 1) is unstable: the rollout overflows.
    The error names the interval, the step length and the keys to change (rtflow37: the SCP
    raised only "Expected `f(x, u)` to be finite", naming no argument of the user's)."""
    from rgocp.dynamics import QuadraticDrag

    drag = QuadraticDrag(1.0, 1.0, substeps=1)
    with pytest.raises(InvalidInputError, match=r"dt / substeps = 5 s .* raise `substeps`"):
        drag.rollout(np.array([0.0, 0, 0, 3.0, 0, 0]), np.zeros((8, 3)), 5.0)
    # a stable step keeps the same rollout without a word
    assert np.isfinite(QuadraticDrag(1.0, 1.0).rollout(np.zeros(6), np.ones((8, 3)), 0.5)).all()
