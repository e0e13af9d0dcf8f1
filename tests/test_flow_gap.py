"""The ODE-to-RK4 distance bound of the quadratic-drag chaser, against the ODE itself.

The reference integrates ``p' = v, v' = u/m - c|v|v`` and its variational equation
``W' = a'(v) W + I/m`` with solve_ivp (DOP853, rtol 1e-12): nothing of rgocp's integrator or
bounds is reused. Cases are chosen with gaps far above the reference's own error (long
substeps, strong drag), including trajectories through ``v = 0``, where the field is only
C^{1,1}.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rgocp.dynamics import QuadraticDrag
from rgocp.errors import InvalidInputError
from rgocp.ocp.brouwer import offset_jacobians
from rgocp.reach.flow_gap import drag_flow_gap


def drag_jacobian(v, w, c):
    s = np.linalg.norm(v)
    return -c * (s * w + np.outer(v, v @ w) / s) if s > 0 else 0.0 * w


def reference(mass, c, x0, u, dt):
    """States (N+1, 6) and offset Jacobians (N+1, 6, 3) of the ODE, at the sample times."""
    y = np.concatenate([x0, np.zeros(18)])
    out = [y]
    for uk in u:

        def f(t, y, uk=uk):
            v, W = y[3:6], y[15:].reshape(3, 3)
            dv = uk / mass - c * np.linalg.norm(v) * v
            dW = drag_jacobian(v, W, c) + np.eye(3) / mass
            return np.concatenate([v, dv, W.ravel(), dW.ravel()])

        y = solve_ivp(f, (0.0, dt), y, method="DOP853", rtol=1e-12, atol=1e-15).y[:, -1]
        out.append(y)
    Y = np.array(out)
    G = np.concatenate([Y[:, 6:15].reshape(-1, 3, 3), Y[:, 15:].reshape(-1, 3, 3)], axis=1)
    return Y[:, :6], G


def cases():
    rng = np.random.default_rng(37)
    out = []
    for i in range(6):
        c = (0.02, 0.05, 0.2)[i % 3]
        dt = (2.0, 1.0)[i % 2]
        v0 = rng.uniform(-0.1, 0.1, 3)
        u = rng.uniform(-0.3, 0.3, (4, 3))
        out.append((f"random{i}", c, dt, v0, u))
    # through v = 0: decelerated to rest and beyond, along a line and almost through 0 in 3-D
    out.append(
        ("line through 0", 0.05, 2.0, np.array([0.2, 0.0, 0.0]), np.tile([-0.2, 0, 0], (4, 1)))
    )
    out.append(
        ("near 0 in 3-D", 0.2, 2.0, np.array([0.15, 0.01, 0.0]), np.tile([-0.1, 0, 0.001], (4, 1)))
    )
    out.append(("from rest", 0.05, 1.0, np.zeros(3), np.tile([0.3, -0.2, 0.1], (4, 1))))
    return out


@pytest.mark.parametrize("case", cases(), ids=lambda c: c[0])
def test_bound_holds_and_is_tight_on_the_ode(case):
    _, c, dt, v0, u = case
    mass = 1.0
    dyn = QuadraticDrag(mass, c)
    x0 = np.concatenate([np.zeros(3), v0])
    X, G = offset_jacobians(dyn, x0, u[None], dt)
    gap = drag_flow_gap(dyn, x0, u, dt, states=X[0], jacobians=G[0])
    Xo, Go = reference(mass, c, x0, u, dt)
    true = [
        np.linalg.norm(X[0, :, :3] - Xo[:, :3], axis=1),
        np.linalg.norm(X[0, :, 3:] - Xo[:, 3:], axis=1),
        np.linalg.norm(G[0, :, :3] - Go[:, :3], ord=2, axis=(1, 2)),
        np.linalg.norm(G[0, :, 3:] - Go[:, 3:], ord=2, axis=(1, 2)),
    ]
    bounds = [gap.position, gap.velocity, gap.jacobian_position, gap.jacobian_velocity]
    names = ("position", "velocity", "G position", "G velocity")
    for name, b, t in zip(names, bounds, true, strict=True):
        assert np.all(b >= t), (name, b, t)
        # the cases' gaps are far above the reference's error, so a loose bound shows here
        assert t[-1] > 1e-9, (name, t)
        # loose by at most 22x (positions, velocities) and 62x (G) where the path crosses v = 0
        # (the defect's norm is integrated, its cancellation lost), under 15x elsewhere
        limit = 25.0 if name in ("position", "velocity") else 100.0
        assert np.all(b[1:] <= limit * t[1:]), (name, b[1:] / t[1:])


def test_samples_only_tighten():
    dyn = QuadraticDrag(1.0, 0.05)
    x0 = np.array([0, 0, 0, 0.05, 0, 0])
    u = np.tile([-0.1, 0.0, 0.0], (3, 1))
    coarse = drag_flow_gap(dyn, x0, u, 2.0, samples=4, max_samples=4)
    fine = drag_flow_gap(dyn, x0, u, 2.0)
    Xo, _ = reference(1.0, 0.05, x0, u, 2.0)
    X = dyn.rollout(x0, u, 2.0)
    assert np.all(coarse.velocity >= np.linalg.norm(X[:, 3:] - Xo[:, 3:], axis=1))
    assert coarse.velocity[-1] > fine.velocity[-1]


def test_bad_input_names_the_argument():
    dyn = QuadraticDrag(1.0, 0.05)
    with pytest.raises(InvalidInputError, match="controls"):
        drag_flow_gap(dyn, np.zeros(6), np.zeros((3, 2)), 1.0)
    with pytest.raises(InvalidInputError, match="dynamics"):
        drag_flow_gap(object(), np.zeros(6), np.zeros((3, 3)), 1.0)


def test_model_constants_cover_the_odes_second_variation():
    """The ODE's own K (|y|' <= g, |z|' <= H |y|^2: H g^2 t^3 / 3 and H g^2 t^4 / 12) is the
    mechanical bound at L = 0, so at most the model's K at any L >= 0 (module docstring)."""
    from rgocp.reach.nonlinear_bounds import mechanical_bound

    g, H, dt, N = 0.5, 0.1, 2.0, 5
    t = dt * np.arange(N + 1)
    ode = mechanical_bound(g, 0.0, H, dt, N, 4)
    np.testing.assert_allclose(ode.velocity, H * g**2 * t**3 / 3, rtol=1e-12)
    np.testing.assert_allclose(ode.position, H * g**2 * t**4 / 12, rtol=1e-12)
    model = mechanical_bound(g, 0.04, H, dt, N, 4)
    assert np.all(model.position >= ode.position) and np.all(model.velocity >= ode.velocity)
