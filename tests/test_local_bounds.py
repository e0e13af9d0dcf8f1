"""The local second-order bound (rgocp.reach.local_bounds) against solve_ivp.

Reference motions come from scipy's solve_ivp (tests/reference.py), independent of rgocp; many
realisations lie on the boundaries of both uncertainty balls, where the maximisers are.
"""

import numpy as np
import pytest
from reference import (
    body_frame_extremes,
    deepest_hole,
    grasp_realisations,
    padded_hull_contains,
    propagate_attitude,
    support_miss,
)
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from rgocp import InvalidInputError
from rgocp.dynamics import RigidBody
from rgocp.geometry import so3
from rgocp.geometry.covers import sphere_cover
from rgocp.geometry.geodesic_ball import GeodesicBall
from rgocp.reach import local_bounds
from rgocp.reach.lifted import GRONWALL_ENOUGH, lifted_tube

INERTIA = np.array([29.2, 30.0, 38.4])
GRASP = np.array([1.0, 0.0, 0.0])
PAPER_RATE = np.array([0.0, 0.0698, 0.0])


def truth(body, ball, n, seed, times):
    """:func:`reference.grasp_realisations` of this file's grasp point."""
    return grasp_realisations(body, ball, GRASP, n, seed, times)


def test_initial_second_variation_is_the_derivative_of_the_left_jacobian():
    rng = np.random.default_rng(3)
    Ro = Rotation.random(random_state=4).as_matrix()
    xi = rng.normal(size=(5, 3)) * 0.3
    X0 = local_bounds._initial_second_variation(Ro, xi)
    eps = 1e-6
    for u in range(3):
        step = np.zeros(3)
        step[u] = eps
        # d_u (Ro J_l(xi) v) for every v at once: the columns of Ro J_l.
        plus = Ro @ so3.right_jacobian(-(xi + step))
        minus = Ro @ so3.right_jacobian(-(xi - step))
        np.testing.assert_allclose(X0[:, :, u, :], (plus - minus) / (2 * eps), atol=1e-8)


@pytest.mark.parametrize("frame", ["world", "body"])
def test_variations_are_the_derivatives_of_the_flow(frame):
    # First and second derivatives of the grasp map along random input directions, from the
    # integrated P and X, against central differences of independent solve_ivp motions.
    body = RigidBody(np.diag(INERTIA), [0.05, 0.12, -0.08], omega_frame=frame, omega_radius=0.01)
    rng = np.random.default_rng(5)
    tangents = rng.normal(size=(2, 3)) * 0.1
    offsets = rng.normal(size=(1, 3)) * 0.005
    times = np.array([0.0, 10.0, 25.0])
    Ro = np.eye(3)
    if frame == "world":
        R0, h, K, P0, X0, DK = local_bounds._world_inputs(body, Ro, tangents, offsets, True)
        var = local_bounds.sample_variations(body.inertia, R0, h, K, P0, X0, DK, times)
        P, X = var.P, var.X
    else:
        # Step 8: the d-only motion from the identity, composed with R0 = exp(hat(xi)).
        w = offsets + body.omega
        var = local_bounds.sample_variations(
            body.inertia,
            np.eye(3)[None],
            w @ body.inertia.T,
            body.inertia[None],
            np.zeros((1, 3, 3)),
            np.zeros((1, 3, 3, 3)),
            np.zeros((1, 3, 3, 3)),
            times,
        )
        R0 = so3._exp(tangents)
        P = np.zeros((2, 3, 3, 6))
        P[..., :3] = so3.right_jacobian(-tangents)[:, None]
        P[..., 3:] = R0[:, None] @ var.P
    # Rate parts scaled so that |P v| is about 1 (P_d is about t rad per rad/s): the central
    # differences' truncation (|P v| eps)^2 then stays far below the tolerance.
    directions = rng.normal(size=(3, 6)) * np.array([1, 1, 1, 0.03, 0.03, 0.03])
    eps = 2e-3

    def grasp(x):
        R0x = so3._exp(x[:, :3])
        rates = body.omega + x[:, 3:]
        w0 = np.einsum("kji,kj->ki", R0x, rates) if frame == "world" else rates
        R, _ = propagate_attitude(INERTIA, R0x, w0, times)
        return R @ GRASP

    x0 = np.concatenate([tangents, np.repeat(offsets, 2, 0)], axis=1)
    f0 = grasp(x0)
    for v in directions:
        Pv = np.einsum("ktij,j->kti", P, v)
        small = 1e-4
        first = (grasp(x0 + small * v) - grasp(x0 - small * v)) / (2 * small)
        np.testing.assert_allclose(first, np.cross(Pv, f0), atol=1e-6)
        fp, fm = grasp(x0 + eps * v), grasp(x0 - eps * v)
        if frame == "world":
            Xvv = np.einsum("ktiuv,u,v->kti", X, v, v)
            second = np.cross(Xvv, f0) + np.cross(Pv, np.cross(Pv, f0))
            scale = max(1.0, float(np.abs(second).max()))
            np.testing.assert_allclose((fp - 2 * f0 + fm) / eps**2, second, atol=2e-4 * scale)


def _tube(body, radius, times, samples, **kw):
    return lifted_tube(
        body, GeodesicBall(np.eye(3), radius), times, GRASP, samples=samples, bound="local", **kw
    )


@pytest.mark.parametrize(
    "frame, omega_radius, caught",
    [("world", 0.0, 10), ("body", 0.005, 10), ("world", 0.004, 20)],
)
def test_local_tube_holds_independent_realisations(frame, omega_radius, caught):
    body = RigidBody(np.diag(INERTIA), PAPER_RATE, omega_frame=frame, omega_radius=omega_radius)
    times = np.arange(0.0, 31.0, 5.0)
    tube = _tube(body, 0.17, times, 30, omega_cover=(1, 12))
    assert tube.bound == "local" and np.all(tube.rate_pad == 0)
    points = truth(body, GeodesicBall(np.eye(3), 0.17), 3000, 1, times)
    miss = support_miss(tube, points)
    assert np.all(miss <= tube.pad), (miss, tube.pad)
    # The test can fail: a pad `caught` times too small is caught at the end (the world-frame
    # rate ball is the loosest case, pad about 10x the bare hull's miss).
    assert miss[-1] > tube.pad[-1] / caught


def test_second_order_pad_shrinks_like_the_square_of_the_chord():
    body = RigidBody(np.diag(INERTIA), PAPER_RATE)
    times = np.arange(0.0, 31.0, 3.0)
    coarse, fine = _tube(body, 0.17, times, 60), _tube(body, 0.17, times, 240)
    law = (fine.pad_second[-1] / coarse.pad_second[-1]) / (
        fine.boundary_chord / coarse.boundary_chord
    ) ** 2
    assert 0.5 < law < 1.5, law


def test_auto_takes_the_smaller_pad_and_records_its_bound():
    times = np.arange(0.0, 31.0, 5.0)
    ball = GeodesicBall(np.eye(3), 0.17)
    # A body-frame rate ball: Gronwall pays a first-order rate term, the local bound does not.
    body = RigidBody(np.diag(INERTIA), PAPER_RATE, omega_frame="body", omega_radius=0.005)
    auto = lifted_tube(body, ball, times, GRASP, samples=40, omega_cover=(1, 12))
    gronwall = lifted_tube(
        body, ball, times, GRASP, samples=40, omega_cover=(1, 12), bound="gronwall"
    )
    assert auto.bound == "local" and auto.certificate()["bound"] == "local"
    assert auto.pad[-1] < gronwall.pad[-1]
    # The paper's target at 210 samples: a Gronwall pad of 1 % of |r| is kept as it is.
    paper = RigidBody(np.diag(INERTIA), PAPER_RATE)
    kept = lifted_tube(paper, ball, times, GRASP, samples=210)
    assert kept.bound == "gronwall" and kept.pad[-1] < GRONWALL_ENOUGH * 1.0


def test_local_bound_is_refused_where_the_motion_is_exact():
    body = RigidBody(np.diag(INERTIA), PAPER_RATE, omega_frame="body")
    with pytest.raises(InvalidInputError, match="`bound='local'`"):
        _tube(body, 0.17, [0.0, 1.0], 20)


def test_a_refusal_names_both_bounds_and_the_key_to_change():
    # 0.15 rad/s in the world frame, rho 0.35, 10 samples: refused until the refined cover
    # (rgocp.reach.refined_cover, tube33w) certified it (148 mm at 30 s against a bare-hull
    # miss of 140 mm); with a rate ball of 0.01 rad/s it has no body-rate grid, and the
    # refusal names the largest term and the keys that shrink it.
    body = RigidBody(np.diag(INERTIA), [0.0, 0.15, 0.0], omega_radius=0.01)
    ball = GeodesicBall(np.eye(3), 0.35)
    times = np.arange(0.0, 31.0, 3.0)
    with pytest.raises(
        InvalidInputError, match=r"largest term: the first-order orientation pad"
    ) as info:
        lifted_tube(body, ball, times, GRASP, samples=10)
    assert "`samples` (now 10" in str(info.value) and "`orientation_radius`" in str(info.value)
    # A fast tumble (more than LOCAL_MAX_TURN turned): "auto" does not try the local bound;
    # over 70 s (21 rad, beyond CAP_MAX_TURN) not the body-rate grid either (60 s it certifies).
    fast = RigidBody(np.diag(INERTIA), [0.0, 0.3, 0.0])
    with pytest.raises(InvalidInputError, match="Gronwall gain") as info:
        lifted_tube(fast, GeodesicBall(np.eye(3), 0.17), np.arange(0.0, 71.0, 4.0), GRASP)
    assert "local" not in str(info.value)


def test_a_body_frame_refusal_names_the_ball_whose_pad_fails():
    # Rate radius 0.05 rad/s for 60 s: the orientation cap's pad is millimetres, the rate pad
    # metres (1.1 m); the message used to send the user to `samples` (the red team's case, at
    # 0.02, which the envelopes on the grid cut to LOCAL_GRID_ANGLE now certify: 0.85 m; 0.03,
    # refused here before, the finer rate cover of rgocp.reach.refined_rates certifies: 143 mm).
    body = RigidBody(np.diag(INERTIA), PAPER_RATE, omega_frame="body", omega_radius=0.05)
    ball = GeodesicBall(Rotation.from_rotvec([0.1, -0.2, 0.05]).as_matrix(), 0.17)
    with pytest.raises(InvalidInputError, match=r"local rate pad is [\d.]+ m: shrink `omega_r"):
        lifted_tube(body, ball, np.arange(0.0, 61.0, 3.0), GRASP, samples=300)


@pytest.mark.slow
@pytest.mark.parametrize(
    "frame, radius, omega_radius, samples, cover",
    [
        ("world", 0.17, 0.0, 210, (2, 24)),
        ("world", 0.35, 0.0, 210, (2, 24)),
        ("body", 0.17, 0.005, 210, (2, 24)),
        ("body", 0.17, 0.02, 210, (2, 24)),
        ("world", 0.17, 0.01, 100, (1, 12)),
    ],
)
def test_hard_cases_hold_dense_independent_realisations(
    frame, radius, omega_radius, samples, cover
):
    body = RigidBody(np.diag(INERTIA), PAPER_RATE, omega_frame=frame, omega_radius=omega_radius)
    times = np.arange(0.0, 31.0, 3.0)
    tube = _tube(body, radius, times, samples, omega_cover=cover)
    points = truth(body, GeodesicBall(np.eye(3), radius), 12_000, 2, times)
    miss = support_miss(tube, points)
    assert np.all(miss <= tube.pad), (miss, tube.pad)


def _axisymmetric_body_rates():
    return RigidBody(
        np.diag([30.0, 30.0, 50.0]), [0.05, 0.1, 0.2], omega_frame="body", omega_radius=0.005
    )


@pytest.mark.slow
@pytest.mark.parametrize(
    "body, caught",
    [
        (RigidBody(np.diag(INERTIA), PAPER_RATE, omega_frame="body", omega_radius=0.02), 1.5),
        (_axisymmetric_body_rates(), 2.0),
        (RigidBody(np.diag(INERTIA), PAPER_RATE, omega_frame="body", omega_radius=0.005), 1.7),
    ],
    ids=["triaxial 0.02", "axisymmetric 0.005", "triaxial 0.005"],
)
def test_body_frame_pad_holds_the_true_sets_extremes(body, caught):
    # Step 8: the rate pad of the d-only motions plus the exact cap's pad. Random (orientation,
    # rate) pairs rarely sit where both balls' worst points meet (this test replaces one with
    # 10^4 such pairs on the same tubes); the exact cap of each of 10^4 solve_ivp rates (half
    # on the rate sphere) turned to every direction's extreme does
    # (reference.body_frame_extremes): 3000 directions and every facet normal of the samples'
    # hull, per time.
    ball = GeodesicBall(Rotation.from_rotvec([0.1, -0.2, 0.05]).as_matrix(), 0.17)
    times = np.arange(0.0, 31.0, 3.0)
    tube = lifted_tube(body, ball, times, GRASP, samples=60, omega_cover=(2, 40))
    assert tube.bound == "local" and np.all(tube.rate_pad == 0)
    cover = sphere_cover(3000)[0]
    directions = [
        np.concatenate([cover, ConvexHull(tube.points[:, i]).equations[:, :3]])
        for i in range(len(times))
    ]
    extremes = body_frame_extremes(body, ball, GRASP, 10_000, 9, times, directions)
    miss = support_miss(tube, extremes)
    assert np.all(miss <= tube.pad), (miss, tube.pad)
    # Exact membership (a projection, 13 ms, per point farther than the pad from every sample):
    # every tenth extreme at the end.
    assert np.all(padded_hull_contains(tube.target_set(-1), extremes[::10, -1], 1e-12))
    # The test can fail: the same pad `caught` times too small is caught (measured pad / miss
    # at 30 s: 1.31 triaxial 0.02, 1.65 axisymmetric, 1.48 triaxial 0.005 with the rate pad of
    # rgocp.reach.refined_rates, branch rate36; 5.1, 3.5, 2.0 before it).
    assert miss[-1] > tube.pad[-1] / caught, (miss[-1], tube.pad[-1])
    print(f"pad / miss at the end {tube.pad[-1] / miss[-1]:.2f}")


@pytest.mark.slow
def test_default_body_frame_tube_at_rate_radius_0_02_holds_the_true_sets_extremes():
    """The bench row "body, rate radius 0.02" at its defaults (250 samples, rate cover (2, [80,
    120]), the rate ball's boundary case from rgocp.reach.rate_curvature): the exact caps of
    1e4 solve_ivp rates (half on the rate sphere) turned to the extreme of 3000 directions and
    every facet normal of the samples' hull, per time, stay inside. The test can fail: a third
    of the pad is exceeded (measured pad 37.0 mm, miss 13.3 mm at 30 s; 18.7 mm with the rate
    pad of rgocp.reach.refined_rates, branch rate36). The extremes are
    sought along every other facet normal of the 64521-point hull at 30 s, where the pad is
    largest, and along the 3000 directions alone before (all normals at all 11 times took 9
    minutes of CPU); the miss is measured along every normal at every time."""
    body = RigidBody(np.diag(INERTIA), PAPER_RATE, omega_frame="body", omega_radius=0.02)
    ball = GeodesicBall(np.eye(3), 0.17)
    times = np.arange(0.0, 31.0, 3.0)
    tube = lifted_tube(body, ball, times, GRASP, samples=250)
    assert tube.bound == "local" and len(tube.points) == 321 * 201
    cover = sphere_cover(3000)[0]
    directions = [cover] * (len(times) - 1)
    directions.append(np.concatenate([cover, ConvexHull(tube.points[:, -1]).equations[::2, :3]]))
    extremes = body_frame_extremes(body, ball, GRASP, 10_000, 10, times, directions)
    miss = support_miss(tube, extremes)
    assert np.all(miss <= tube.pad), (miss, tube.pad)
    assert miss[-1] > tube.pad[-1] / 3, (miss[-1], tube.pad[-1])
    print(f"rate radius 0.02, defaults: pad {tube.pad[-1]:.4f} m, miss {miss[-1]:.4f} m")


def test_body_frame_rate_pad_shrinks_like_the_square_of_the_rate_chord():
    # pad = eps_xi + eps_d (step 8): eps_xi is the exact case's pad on the same orientation
    # cover, so what is left is the rate pad, of second order in the rate ball's chord.
    body = _axisymmetric_body_rates()
    ball = GeodesicBall(np.eye(3), 0.17)
    times = np.arange(0.0, 31.0, 3.0)
    exact = RigidBody(body.inertia, body.omega, omega_frame="body")
    eps_xi = lifted_tube(exact, ball, times, GRASP, samples=40).pad_second[-1]
    rate_pads, chords = [], []
    for points in (60, 240):
        tube = lifted_tube(body, ball, times, GRASP, samples=40, omega_cover=(2, points))
        assert tube.bound == "local"
        rate_pads.append(tube.pad_second[-1] - eps_xi)
        chords.append(np.sin(sphere_cover(points)[1] / 2))
    assert rate_pads[1] > 0
    law = (rate_pads[1] / rate_pads[0]) / (chords[1] / chords[0]) ** 2
    assert 0.5 < law < 1.5, law


def test_body_frame_pad_is_within_four_percent_where_both_covers_share_their_deepest_hole():
    """The sharpest case for step 8 (found by an independent red-team session): nominal rate
    zero, and orientation and rate covers built from the same 120-point sphere cover, so both
    have their deepest hole along one axis ``v``; a grasp point perpendicular to ``v`` is then
    turned by the realisation ``xi = rho v``, ``d = omega_radius v`` further from every sample
    than anywhere else. Near the identity the motion is almost linear in ``(xi, t d)``, so the
    bare hull's miss there is the gradient term of the pad nearly exactly: the realisations
    must stay inside and come within 5 % of it at 2 s (measured 0.836 against 0.866 mm), so a
    pad 5 % too small is caught here, and a bound that became loose where it was tight too."""
    rho, omega_radius, samples = 0.02, 0.005, 120
    cover = sphere_cover(samples)[0]
    v, grasp = deepest_hole(cover)
    times = np.arange(0.0, 2.0 + 1e-9, 0.5)
    body = RigidBody(np.diag(INERTIA), np.zeros(3), omega_frame="body", omega_radius=omega_radius)
    tube = lifted_tube(
        body, GeodesicBall(np.eye(3), rho), times, grasp, samples=samples, bound="local"
    )
    rng = np.random.default_rng(0)
    fan = np.vstack([v, v + 0.02 * rng.normal(size=(30, 3))])  # the hole's axis and around it
    fan /= np.linalg.norm(fan, axis=1, keepdims=True)
    xi = np.vstack([rho * fan, rho * fan])
    rates = np.vstack([omega_radius * fan, -omega_radius * fan])
    R, _ = propagate_attitude(INERTIA, Rotation.from_rotvec(xi).as_matrix(), rates, times)
    miss = support_miss(tube, R @ grasp)
    assert np.all(miss <= tube.pad), miss / tube.pad
    assert miss[-1] >= 0.95 * tube.pad[-1], miss / tube.pad


def test_the_pad_at_the_last_time_does_not_grow_with_coarser_output_times():
    """The Volterra envelopes of step 6 step on the output times cut to LOCAL_GRID_ANGLE of
    turn (lifted._local_grid), not on the output times alone, which with 4 output times over
    30 s gave the body-frame rate ball of 0.02 rad/s 579.7 mm at 30 s against 156.2 with 31
    (these samples; 137.7 against 34.9 mm at the bench's defaults). Now the tube at 4 output
    times is the tube whose outputs are its grid, to the bit at the shared times; its pad at
    30 s is within 2 % of the 1 s grid's (measured 1.0 %); and it holds the true set's extremes
    at its times (the exact caps of 2000 solve_ivp rates turned to 1000 directions and every
    hull facet normal; a pad 4 times too small is caught: measured pad / miss 3.1)."""
    from rgocp.reach.lifted import LOCAL_GRID_ANGLE, _local_grid

    body = RigidBody(np.diag(INERTIA), PAPER_RATE, omega_frame="body", omega_radius=0.02)
    ball = GeodesicBall(Rotation.from_rotvec([0.1, -0.2, 0.05]).as_matrix(), 0.17)
    options = {"samples": 20, "omega_cover": (2, [20, 40])}
    coarse = np.array([0.0, 10.0, 20.0, 30.0])
    grid, at = _local_grid(coarse, np.linalg.norm(PAPER_RATE) + 0.02)
    assert np.all(np.diff(grid) * (np.linalg.norm(PAPER_RATE) + 0.02) <= LOCAL_GRID_ANGLE)
    tube = lifted_tube(body, ball, coarse, GRASP, **options)
    assert tube.bound == "local"
    # every pair of the product cover is a hull point: 25 orientations x (1 + 20 + 40) rates
    # (mutant _product_ball_tube 99 of docs/mutation.md dropped the first pair's motion)
    assert tube.points.shape == (tube.samples * (1 + 20 + 40), len(coarse), 3)
    on_grid = lifted_tube(body, ball, grid, GRASP, **options)
    assert np.array_equal(tube.pad, on_grid.pad[at])
    fine = lifted_tube(body, ball, np.arange(31.0), GRASP, **options)
    assert tube.pad[-1] <= 1.02 * fine.pad[-1], (tube.pad[-1], fine.pad[-1])
    # The pad at 0 s is the cover's alone, whatever the grid after it (mutant _local_grid 43
    # of docs/mutation.md read it at the grid's second time: 0.91 s here, 0.5 s on `fine`).
    assert tube.pad[0] == fine.pad[0] == on_grid.pad[0], (tube.pad[0], fine.pad[0])
    cover = sphere_cover(1000)[0]
    directions = [
        np.concatenate([cover, ConvexHull(tube.points[:, i]).equations[:, :3]])
        for i in range(len(coarse))
    ]
    extremes = body_frame_extremes(body, ball, GRASP, 2000, 11, coarse, directions)
    miss = support_miss(tube, extremes)
    assert np.all(miss <= tube.pad), (miss, tube.pad)
    assert miss[-1] > tube.pad[-1] / 4, (miss[-1], tube.pad[-1])
