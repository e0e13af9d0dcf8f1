"""The body-frame rate ball's boundary case (rgocp.reach.rate_curvature) against solve_ivp.

``Gamma(y, tau)``, the second derivative of the grasp point along the great circle of the rate
sphere through ``y`` with tangent ``tau``, is measured by central differences of solve_ivp
motions (tests/reference.py), nothing of rgocp's integrator.
"""

import numpy as np
import pytest
from reference import propagate_attitude

from rgocp import InvalidInputError
from rgocp.dynamics import RigidBody
from rgocp.geometry.covers import sphere_cover
from rgocp.reach.rate_curvature import rate_boundary_miss

INERTIA = np.array([29.2, 30.0, 38.4])
OMEGA = np.array([0.0, 0.0698, 0.0])
GRASP = np.array([1.0, 0.0, 0.0])
TIMES = np.arange(0.0, 31.0, 5.0)
RADIUS = 0.02


def _measured_curvature(y, tau, step=2e-4):
    """``Gamma(y_i, tau_i)`` per point and time (n, T, 3) by the 5-point central difference
    along the great circle ``gamma(s) = cos(s / w) y + sin(s / w) w tau`` of the rate sphere."""
    n = len(y)
    s = step * np.array([-2.0, -1.0, 0.0, 1.0, 2.0])
    angle = s[:, None, None] / RADIUS
    points = np.cos(angle) * y[None] + np.sin(angle) * RADIUS * tau[None]  # (5, n, 3)
    rates = OMEGA + points.reshape(-1, 3)
    R0 = np.broadcast_to(np.eye(3), (len(rates), 3, 3))
    R, _ = propagate_attitude(INERTIA, R0, rates, TIMES, 1e-13, 1e-15)
    u = (R @ GRASP).reshape(5, n, len(TIMES), 3)
    weights = np.array([-1.0, 16.0, -30.0, 16.0, -1.0]) / 12.0
    return np.einsum("s,snti->nti", weights, u) / step**2


def _sphere_points(rng, n):
    y = rng.normal(size=(n, 3))
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    tau = np.cross(y, rng.normal(size=(n, 3)))
    tau /= np.linalg.norm(tau, axis=1, keepdims=True)
    return RADIUS * y, tau


def test_the_bound_holds_on_measured_curvature_and_needs_its_deviation_term():
    """Step 3: ``|Gamma(y, tau)| <= G_2,e + T_1 + T_2 + T_3`` for the nearest evaluation point
    ``e`` at random points ``y`` of the sphere and tangents, at every time, hence ``<= G*``.
    The test can fail: the exact term of the nearest evaluation point alone (the deviation
    dropped) is exceeded, and at an evaluation point itself the exact term is attained to
    within 3 % over 24 random tangents (it is the computed value, not a bound of it)."""
    body = RigidBody(np.diag(INERTIA), OMEGA, omega_frame="body", omega_radius=RADIUS)
    chord = 2 * RADIUS * np.sin(sphere_cover(40)[1] / 2)
    out = rate_boundary_miss(body, TIMES, GRASP, chord=chord, points=120)
    cover = sphere_cover(120)[0]
    rng = np.random.default_rng(3)
    y, tau = _sphere_points(rng, 40)
    gamma = np.linalg.norm(_measured_curvature(y, tau), axis=-1)  # (n, T)
    nearest = np.argmax(y @ cover.T, axis=1)
    per_point = out.exact[nearest] + out.deviation[nearest]
    assert np.all(gamma <= per_point), np.max(gamma - per_point)
    assert np.all(gamma <= out.bound), np.max(gamma - out.bound)
    assert np.any(gamma[:, 1:] > out.exact[nearest, 1:]), np.max(gamma / out.exact[nearest])
    # At the evaluation points: the largest over 24 random tangents comes within 3 % of G_2,e.
    e = RADIUS * cover[:6]
    fan = np.cross(cover[:6, None], rng.normal(size=(6, 24, 3)))
    fan /= np.linalg.norm(fan, axis=-1, keepdims=True)
    at_e = _measured_curvature(np.repeat(e, 24, 0), fan.reshape(-1, 3))
    at_e = np.linalg.norm(at_e, axis=-1).reshape(6, 24, -1).max(axis=1)
    ratio = at_e[:, 1:] / out.exact[:6, 1:]
    assert np.all(ratio <= 1.0) and np.all(ratio > 0.97), (ratio.min(), ratio.max())
    print(
        f"measured |Gamma| / bound: {np.max(gamma / per_point):.2f} (nearest point), "
        f"{np.max(gamma / out.bound):.2f} (G*); over the exact term alone "
        f"{np.max(gamma / out.exact[nearest]):.3f}"
    )


def test_the_boundary_case_is_of_second_order_in_the_chord():
    body = RigidBody(np.diag(INERTIA), OMEGA, omega_frame="body", omega_radius=RADIUS)
    misses = []
    for count in (40, 160):
        chord = 2 * RADIUS * np.sin(sphere_cover(count)[1] / 2)
        misses.append(rate_boundary_miss(body, TIMES, GRASP, chord=chord, points=8 * count))
    law = (misses[1].miss[-1] / misses[0].miss[-1]) / (misses[1].arc / misses[0].arc) ** 2
    # G* falls too (its deviation term is of first order in the evaluation cell).
    assert 0.5 < law < 1.0, law


def test_bad_input_names_the_argument():
    world = RigidBody(np.diag(INERTIA), OMEGA, omega_radius=RADIUS)
    with pytest.raises(InvalidInputError, match="body-frame rate ball"):
        rate_boundary_miss(world, TIMES, GRASP, chord=0.001, points=10)
    body = RigidBody(np.diag(INERTIA), OMEGA, omega_frame="body", omega_radius=RADIUS)
    with pytest.raises(InvalidInputError, match="`chord`"):
        rate_boundary_miss(body, TIMES, GRASP, chord=1.0, points=10)


def test_evaluation_rows_of_a_larger_batch_are_the_evaluation_rates_and_still_bound():
    """The fine rate cover's outer shell as evaluation points (refined_rates' ``sphere``, the
    rows of a batch that integrated its inner shells too): those rows are the motions at
    ``omega_radius sphere_cover(points) + omega`` (their momenta bit for bit), and the bound
    from them holds on measured curvature at random points of the sphere, as from a batch of
    its own. Fails if the rows were another shell's (the momenta) or the subset lost a
    sample's own allowance or norms (the bound)."""
    from rgocp.geometry.covers import ball_cover
    from rgocp.reach.refined_rates import refined_rate_pad

    body = RigidBody(np.diag(INERTIA), OMEGA, omega_frame="body", omega_radius=RADIUS)
    coarse = RADIUS * ball_cover(1, 40)[0]
    fine = refined_rate_pad(body, coarse, TIMES, GRASP, cover=(2, 120))
    points, (var, c, norms) = fine.sphere
    cover = sphere_cover(points)[0]
    assert points == 120 and np.array_equal(var.h, (RADIUS * cover + OMEGA) @ np.diag(INERTIA))
    chord = 2 * RADIUS * np.sin(sphere_cover(40)[1] / 2)
    shared = rate_boundary_miss(
        body, TIMES, GRASP, chord=chord, points=points, variations=(var, c, norms)
    )
    own = rate_boundary_miss(body, TIMES, GRASP, chord=chord, points=points)
    rng = np.random.default_rng(5)
    y, tau = _sphere_points(rng, 40)
    gamma = np.linalg.norm(_measured_curvature(y, tau), axis=-1)
    nearest = np.argmax(y @ cover.T, axis=1)
    assert np.all(gamma <= shared.exact[nearest] + shared.deviation[nearest])
    assert np.all(gamma <= shared.bound), np.max(gamma - shared.bound)
    # Two integrations of the same motions: the same bound to integration accuracy.
    assert np.allclose(shared.miss, own.miss, rtol=1e-6, atol=0), np.max(shared.miss / own.miss)
    with pytest.raises(InvalidInputError, match="`variations`"):
        rate_boundary_miss(body, TIMES, GRASP, chord=chord, points=60, variations=(var, c, norms))
