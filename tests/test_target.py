"""Target tubes enclose every configuration of the uncertain target (paper section IV).

Reference motions come from scipy's solve_ivp, independent of rgocp's integrator.
"""

import numpy as np
import pytest
from reference import propagate_attitude, random_tangent_ball
from scipy.spatial.transform import Rotation

from rgocp import InvalidInputError
from rgocp.dynamics import RigidBody
from rgocp.geometry import so3
from rgocp.geometry.geodesic_ball import GeodesicBall
from rgocp.reach.target import target_tube

INERTIA = np.array([29.2, 30.0, 38.4])
OMEGA = np.array([0.0, 0.0698, 0.0])
TIMES = np.arange(31.0)
GRASP = np.array([1.0, 0.0, 0.0])
CENTER = np.array([5.5, 0.0, 0.0])


def reference_motions(body, ball, n, seed, omega_radius=0.0):
    rng = np.random.default_rng(seed)
    xi = random_tangent_ball(n, ball.radius, rng)
    R0 = ball.center @ Rotation.from_rotvec(xi).as_matrix()
    omega = np.broadcast_to(OMEGA, (n, 3)).copy()
    if omega_radius > 0:
        omega += random_tangent_ball(n, omega_radius, rng)
    w0 = np.einsum("kji,kj->ki", R0, omega) if body.omega_frame == "world" else omega
    return propagate_attitude(INERTIA, R0, w0, TIMES)


@pytest.mark.parametrize("frame", ["world", "body"])
def test_tube_encloses_every_configuration(frame):
    body = RigidBody(INERTIA, OMEGA, omega_frame=frame)
    ball = GeodesicBall(Rotation.from_rotvec([0.1, -0.2, 0.05]).as_matrix(), 0.17)
    tube = target_tube(body, ball, TIMES, GRASP, center=CENTER, samples=2000)
    R, _ = reference_motions(body, ball, 10_000, seed=1)
    distance = so3.distance(tube.centers[None], R)  # (K, T)
    assert np.all(distance <= tube.radius[None])
    grasp = CENTER + R @ GRASP  # (K, T, 3)
    for i, polytope in enumerate(tube.polytopes):
        assert np.all(polytope.contains(grasp[:, i])), f"escape at t = {TIMES[i]}"
    # Not vacuous: the reference motions reach close to the ball's edge.
    assert np.all(tube.radius - distance.max(axis=0) < 0.05)


def test_samples_alone_are_not_enough_with_world_frame_rates():
    # The padding is needed: the bare ball of a small cover misses true configurations.
    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    ball = GeodesicBall(np.eye(3), 0.17)
    tube = target_tube(body, ball, TIMES, GRASP, samples=30)
    R, _ = reference_motions(body, ball, 10_000, seed=2)
    excess = so3.distance(tube.centers[None], R) - tube.sample_radius[None]
    assert excess.max() > 1e-5
    assert np.all(excess <= tube.pad[None])


def test_tube_with_angular_velocity_uncertainty():
    body = RigidBody(INERTIA, OMEGA, omega_frame="world", omega_radius=0.005)
    ball = GeodesicBall(np.eye(3), 0.1)
    times = TIMES[:11]
    tube = target_tube(body, ball, times, GRASP, samples=300, omega_cover=(2, 16))
    rng_R, _ = reference_motions(body, ball, 3000, seed=3, omega_radius=0.005)
    R = rng_R[:, : len(times)]
    assert np.all(so3.distance(tube.centers[None], R) <= tube.radius[None])
    assert tube.omega_cover_size > 1 and tube.omega_cover_radius > 0


def test_body_frame_tube_is_the_exact_rigidly_moving_ball():
    body = RigidBody(INERTIA, OMEGA, omega_frame="body")
    ball = GeodesicBall(np.eye(3), 0.17)
    tube = target_tube(body, ball, TIMES, GRASP, samples=100)
    assert tube.exact
    np.testing.assert_allclose(tube.sample_radius, 0.17)
    assert np.all(tube.pad < 1e-7)
    R, _ = reference_motions(body, ball, 2000, seed=4)
    # Boundary samples stay exactly on the boundary; interior ones inside.
    distance = so3.distance(tube.centers[None], R)
    assert np.all(distance <= tube.radius[None])
    assert distance.max() > 0.17 - 1e-8


def test_translation_uncertainty_grows_the_polytopes():
    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    ball = GeodesicBall(np.eye(3), 0.17)
    path = CENTER + np.outer(TIMES, [0.01, 0.0, -0.02])
    tube = target_tube(body, ball, TIMES, GRASP, center=path, center_radius=0.05, samples=500)
    R, _ = reference_motions(body, ball, 2000, seed=5)
    rng = np.random.default_rng(6)
    shift = random_tangent_ball(len(R), 0.05, rng)  # position uncertainty, m
    grasp = path[None] + shift[:, None] + R @ GRASP
    for i, polytope in enumerate(tube.polytopes):
        assert np.all(polytope.contains(grasp[:, i]))
    np.testing.assert_allclose(tube.nominal_grasp[0], CENTER + GRASP)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"times": [0.0, 2.0, 1.0]}, "`times` to be increasing"),
        ({"times": [1.0, 2.0]}, "start at 0"),
        ({"grasp_point": [1.0, 0.0]}, "`grasp_point` to have shape (3,)"),
        ({"samples": 3}, "`samples` to be an integer >= 4"),
        ({"center": np.zeros((5, 3))}, "`center` to have shape (3,) or (31, 3)"),
        ({"enclosure": "sphere"}, "`enclosure`"),
        ({"center_radius": -1.0}, "`center_radius`"),
    ],
)
def test_bad_input(kwargs, fragment):
    body = RigidBody(INERTIA, OMEGA)
    args = {"times": TIMES, "grasp_point": GRASP} | kwargs
    with pytest.raises(InvalidInputError) as info:
        target_tube(
            body, GeodesicBall(np.eye(3), 0.17), args.pop("times"), args.pop("grasp_point"), **args
        )
    assert fragment in str(info.value)


def test_spread_beyond_the_convexity_radius_is_an_error():
    body = RigidBody(INERTIA, [0.0, 1.0, 0.0])  # fast tumbling over a long time
    with pytest.raises(InvalidInputError, match="convexity radius"):
        target_tube(
            body, GeodesicBall(np.eye(3), 0.5), np.arange(0.0, 200.0, 10.0), GRASP, samples=30
        )


def test_drift_bounds_hold_on_pairs_of_independent_motions():
    from rgocp.reach.attitude_bounds import drift_gains, separation_gain

    rng = np.random.default_rng(7)
    ball = GeodesicBall(np.eye(3), 0.17)
    xi = random_tangent_ball(400, ball.radius, rng, boundary_fraction=0.0)
    R0 = Rotation.from_rotvec(xi).as_matrix()
    w0 = np.einsum("kji,j->ki", R0, OMEGA)  # world-frame rate
    R, _ = propagate_attitude(INERTIA, R0, w0, TIMES)
    first, second = R[:200], R[200:]
    start = so3.distance(first[:, 0], second[:, 0])
    now = so3.distance(first, second)  # (200, T)
    omega_max = float(np.linalg.norm(OMEGA))
    upper, _ = drift_gains(INERTIA, omega_max, TIMES, "world")
    lower = separation_gain(INERTIA, omega_max, TIMES, "world")
    assert np.all(now <= upper[None] * start[:, None] + 1e-9)
    assert np.all(now >= lower[None] * start[:, None] - 1e-9)
    assert lower[-1] > 0  # the paper's horizon is certified injective


def test_long_horizons_fall_back_to_a_cover_of_the_whole_ball():
    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    ball = GeodesicBall(np.eye(3), 0.05)
    times = np.arange(0.0, 61.0, 5.0)  # beyond the horizon where injectivity is certified
    tube = target_tube(body, ball, times, GRASP, samples=300)
    assert not tube.boundary_cover and tube.cover_size > 300
    rng = np.random.default_rng(8)
    xi = random_tangent_ball(3000, ball.radius, rng)
    R0 = Rotation.from_rotvec(xi).as_matrix()
    R, _ = propagate_attitude(INERTIA, R0, np.einsum("kji,j->ki", R0, OMEGA), times)
    assert np.all(so3.distance(tube.centers[None], R) <= tube.radius[None])
