"""The inertia cell drift (rgocp.reach.inertia_bounds) against solve_ivp.

Reference motions come from scipy's solve_ivp (tests/reference.py), independent of rgocp: the
corners of each cell (where the drift is largest) and random inertias inside it.
"""

import numpy as np
import pytest
from reference import propagate_attitude, random_tangent_ball
from scipy.spatial.transform import Rotation

from rgocp.reach.inertia_bounds import cell_drift, euler_parameters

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
