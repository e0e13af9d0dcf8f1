"""A target measurement made at or before the start is stale, not a crash (found by a red team).

A late target measurement made at or before the plan's start (t <= 0, delivered at the first cycle)
must not abort the loop in flight: it is a legitimate measurement of the target (the body
tumbles before t = 0 too), older than the prior's information. ``run`` documents only one
raise (an uncertified initial plan); this one raised
``InvalidInputError`` from ``RigidBody.propagate`` (``times`` [0, -0.5], or [0, 0] for a
measurement stamped t = 0) at the first cycle, leaving the chaser without controls for the
remaining 29 steps. (The scenario path cannot send one: ``online.delay < online.period``.)
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from rgocp.online import Measurement, online_from_scenario
from rgocp.scenario import load


def _hat(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def _target_at(t, R0, w_world, inertia):
    """Orientation and world rate of the torque-free body at ``t`` (solve_ivp, either way)."""
    J = np.diag(inertia)
    J_inv = np.linalg.inv(J)

    def rhs(_, y):
        R, w = y[:9].reshape(3, 3), y[9:]
        return np.concatenate([(R @ _hat(w)).ravel(), -J_inv @ np.cross(w, J @ w)])

    y0 = np.concatenate([R0.ravel(), R0.T @ w_world])
    if t == 0:
        y = y0
    else:
        y = solve_ivp(rhs, (0.0, t), y0, method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
    U, _, Vt = np.linalg.svd(y[:9].reshape(3, 3))
    R = U @ Vt
    return R, R @ y[9:]


class _ExactPlant:
    """The undisturbed chaser, exactly measured (expm of the continuous model)."""

    def __init__(self, A, B, dt, x0):
        n, m = B.shape
        block = np.zeros((n + m, n + m))
        block[:n, :n], block[:n, n:] = A, B
        F = expm(block * dt)
        self.Ad, self.Bd, self.state = F[:n, :n], F[:n, n:], np.array(x0, float)

    def measure(self):
        return self.state.copy()

    def apply(self, u):
        self.state = self.Ad @ self.state + self.Bd @ np.asarray(u, float)


@pytest.mark.parametrize("early", [-0.5, 0.0], ids=["before-start", "at-start"])
def test_a_measurement_made_before_the_start_does_not_abort_the_loop(early):
    scenario = load({"online": {"late_fraction": 0.0}})
    online = online_from_scenario(scenario)
    t = scenario["target"]
    R0 = Rotation.from_rotvec([0.0, 0.0, 0.05]).as_matrix()  # inside the 0.17 rad prior
    w_world = np.array(t["omega"], float)
    # Made 1.5 s (or 1 s: at t = 0 itself) before it arrives at the first cycle (t = 1 s).
    R_early, w_early = _target_at(early, R0, w_world, t["inertia"])

    def sensor(time):
        if abs(time - online.period) < 1e-9:
            return Measurement(early, R_early, w_early)  # late, from before t = 0
        R, w = _target_at(time, R0, w_world, t["inertia"])
        return Measurement(time, R, w)

    p = online.problem
    plant = _ExactPlant(p.dynamics.A, p.dynamics.B, p.dt, p.x0)
    run = online.run(sensor, plant)  # raised InvalidInputError at the first cycle
    assert len(run.controls) == p.N
    assert any(step.source.startswith("stale (t = ") for step in run.steps)  # said, not used
    R_final, _ = _target_at(p.N * p.dt, R0, w_world, t["inertia"])
    y = np.array(t["center"], float) + R_final @ np.array(t["grasp_point"], float)
    assert np.linalg.norm(plant.state[online.pos] - y) <= run.tolerance_m
