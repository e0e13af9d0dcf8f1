"""The world-frame rate pad (rgocp.reach.world_rates) against solve_ivp.

Reference motions come from scipy's solve_ivp (tests/reference.py), nothing of rgocp's
integrator; many rate offsets lie on the rate ball's sphere, where the maximisers are.
"""

import numpy as np
import pytest
from reference import (
    deepest_hole,
    grasp_realisations,
    padded_hull_contains,
    propagate_attitude,
    random_tangent_ball,
    support_miss,
)
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from rgocp import InvalidInputError
from rgocp.dynamics import RigidBody
from rgocp.geometry.covers import ball_cover, sphere_cover
from rgocp.geometry.geodesic_ball import GeodesicBall
from rgocp.reach import world_rates
from rgocp.reach.lifted import GRONWALL_ENOUGH, lifted_tube
from rgocp.reach.world_rates import body_rate_grid, world_rate_pad

INERTIA = np.array([29.2, 30.0, 38.4])
GRASP = np.array([1.0, 0.0, 0.0])
PAPER_RATE = np.array([0.0, 0.0698, 0.0])


class _Points:
    """The fields of a tube that :func:`reference.support_miss` reads."""

    def __init__(self, points, times):
        self.points, self.times = points, times


def _cover(omega_radius, shells, points):
    unit, radius = ball_cover(shells, points)
    chord = float(2.0 * omega_radius * np.sin(sphere_cover(points)[1] / 2.0))
    return unit, chord, omega_radius * radius


def test_the_grid_covers_every_body_rate_of_the_realisations():
    # Step 2: nu = R0(xi)^T (w0 + d) for xi and d on and inside their balls, each within
    # delta_V of a grid point; and every kept point is within delta_V of V (cap + rate ball).
    rng = np.random.default_rng(0)
    Ro = Rotation.from_rotvec([0.2, -0.1, 0.3]).as_matrix()
    w0, rho, wr, delta = np.array([0.05, 0.12, -0.08]), 0.4, 0.01, 0.004
    grid = cKDTree(body_rate_grid(Ro.T @ w0, rho, wr, delta))
    R0 = Ro @ Rotation.from_rotvec(random_tangent_ball(20_000, rho, rng)).as_matrix()
    nu = np.einsum("kji,kj->ki", R0, w0 + random_tangent_ball(20_000, wr, rng)[::-1])
    assert grid.query(nu)[0].max() <= delta
    # The cap C sampled densely (its gaps below 1e-3 rad/s): dist(g, C) <= wr + delta.
    cap = np.einsum("kji,j->ki", R0, w0)
    assert cKDTree(cap).query(grid.data)[0].max() <= wr + delta + 1e-3
    # A refined cell: every point of the cube about a grid point is within delta / 2 of one of
    # its eight children.
    spacing = 2 * delta / np.sqrt(3)
    centre = grid.data[0]
    children = centre + spacing * world_rates._CHILDREN
    cube = centre + spacing * (rng.random((5000, 3)) - 0.5)
    corners = centre + spacing * 0.5 * world_rates._CHILDREN * 4  # the cube's corners
    points = np.vstack([cube, corners])
    assert cKDTree(children).query(points)[0].max() <= delta / 2 * (1 + 1e-12)


def _rate_misses(body, Ro, rho, times, unit, n_orientations, n_rates, seed):
    """Per time, the largest miss over orientations xi on the ball's sphere of the rate cover's
    grasp points at that xi against ``n_rates`` solve_ivp realisations (xi, d)."""
    rng = np.random.default_rng(seed)
    worst = np.zeros(len(times))
    for xi in random_tangent_ball(n_orientations, rho, rng, 1.0):
        R0 = Ro @ Rotation.from_rotvec(xi).as_matrix()
        d = random_tangent_ball(n_rates, body.omega_radius, rng, 0.7)
        # Body rates R0^T (w0 + d) of the rate cover's points and of the realisations.
        cover = (body.omega + body.omega_radius * unit) @ R0
        Rc, _ = propagate_attitude(INERTIA, np.repeat(R0[None], len(unit), 0), cover, times)
        Rt, _ = propagate_attitude(
            INERTIA, np.repeat(R0[None], len(d), 0), (body.omega + d) @ R0, times
        )
        worst = np.maximum(worst, support_miss(_Points(Rc @ GRASP, times), Rt @ GRASP))
    return worst


def test_rate_pad_bounds_the_measured_rate_miss_and_shrinks_like_the_square_of_the_chord():
    # Step 4 alone: at a fixed orientation the rate cover's grasp points padded by eps_d hold
    # every rate of the ball (measured on 4 x 400 solve_ivp realisations, 70 % on the sphere),
    # and eps_d is of second order in the rate cover's chord.
    body = RigidBody(np.diag(INERTIA), PAPER_RATE, omega_frame="world", omega_radius=0.01)
    times, rho = np.arange(0.0, 31.0, 5.0), 0.35
    pads, chords = [], []
    for points in (24, 96):
        unit, chord, covering = _cover(0.01, 2, points)
        pad = world_rate_pad(
            body, np.eye(3), rho, times, GRASP, chord=chord, covering=covering, refine=False
        )
        miss = _rate_misses(body, np.eye(3), rho, times, unit, 4, 400, points)
        assert np.all(miss <= pad.second), (miss, pad.second)
        assert np.all(pad.second <= pad.first)
        pads.append(pad.second[-1])
        chords.append(chord)
    law = (pads[1] / pads[0]) / (chords[1] / chords[0]) ** 2
    assert 0.7 < law < 1.3, law


def test_on_a_coarse_output_grid_the_rate_pad_follows_the_fine_grid_s_and_holds(monkeypatch):
    # Step 8: asked for at 0, 15 and 30 s only, the rate pad at 15 and 30 s is within 1.1x of
    # the 1 s grid's (the same grid of 1 s steps here; on the output times alone 1.8x and
    # 3.6x, 2026-12-25), and it holds
    # 4 x 400 solve_ivp realisations (70 % on the rate sphere) at those times. A reader that
    # takes the grid's first times instead of the output times (13.7 against a measured 29.7 mm
    # at 30 s) is caught by the same check.
    body = RigidBody(np.diag(INERTIA), PAPER_RATE, omega_frame="world", omega_radius=0.01)
    rho, times = 0.35, np.array([0.0, 15.0, 30.0])
    unit, chord, covering = _cover(0.01, 2, 24)
    args = (body, np.eye(3), rho)
    kw = {"chord": chord, "covering": covering, "refine": False}
    fine = world_rate_pad(*args, np.arange(0.0, 31.0), GRASP, **kw)
    coarse = world_rate_pad(*args, times, GRASP, **kw)
    assert np.all(coarse.second[1:] <= 1.1 * fine.second[[15, 30]]), (coarse.second, fine.second)
    miss = _rate_misses(body, np.eye(3), rho, times, unit, 4, 400, 24)
    assert np.all(miss <= coarse.second), (miss, coarse.second)
    grid = world_rates.cap_times
    monkeypatch.setattr(
        world_rates, "cap_times", lambda t, s, a: (grid(t, s, a)[0], np.arange(len(t)))
    )
    wrong = world_rate_pad(*args, times, GRASP, **kw)
    assert not np.all(miss <= wrong.second), (miss, wrong.second)


def test_rate_pad_is_within_five_percent_at_the_rate_cover_s_deepest_hole():
    """The sharp case of step 4: nominal rate zero (every orientation then has the same body
    rate ball ``V = B(0, omega_radius)``) and a grasp point perpendicular to the deepest hole
    ``v`` of the rate cover's sphere. For a short time the grasp map is nearly ``r + t d x r``,
    whose support along ``v x r`` misses the cover by ``t |r|^2 omega_radius (1 - cos theta)``,
    which is the pad's boundary term ``Lambda c_d^2 / (2 omega_radius)``: the realisations on
    the hole's axis and around it must stay inside and come within 5 % of the pad, so a pad
    5 % too small is caught here."""
    omega_radius, points = 0.005, 120
    cover = sphere_cover(points)[0]
    v, grasp = deepest_hole(cover)
    times = np.arange(0.0, 2.0 + 1e-9, 0.5)
    body = RigidBody(np.diag(INERTIA), np.zeros(3), omega_frame="world", omega_radius=omega_radius)
    unit, chord, covering = _cover(omega_radius, 2, points)
    pad = world_rate_pad(body, np.eye(3), 0.1, times, grasp, chord=chord, covering=covering)
    rng = np.random.default_rng(0)
    fan = np.vstack([v, v + 0.02 * rng.normal(size=(30, 3))])
    fan /= np.linalg.norm(fan, axis=1, keepdims=True)
    eye = np.broadcast_to(np.eye(3), (len(unit), 3, 3))
    Rc, _ = propagate_attitude(INERTIA, eye, omega_radius * unit, times)
    Rt, _ = propagate_attitude(INERTIA, eye[: len(fan)], omega_radius * fan, times)
    miss = support_miss(_Points(Rc @ grasp, times), Rt @ grasp)
    assert np.all(miss <= pad.second), miss / pad.second
    # Along the hole's own direction v x r (support_miss's directions need not contain it).
    n = np.cross(v, grasp)
    along = (Rt @ grasp @ n).max(axis=0) - (Rc @ grasp @ n).max(axis=0)
    assert np.all(along <= pad.second)
    assert along[-1] >= 0.95 * pad.second[-1], along / pad.second


def test_orientation_floor_bounds_the_smallest_singular_value_of_the_orientation_jacobian():
    # Step 6: sigma_min(P_xi) at fixed world rate, by central differences of independent
    # solve_ivp motions at orientations and rates on and inside their balls, is at least the
    # certified floor at every time.
    body = RigidBody(np.diag(INERTIA), PAPER_RATE, omega_frame="world", omega_radius=0.01)
    rho, times = 0.35, np.arange(0.0, 21.0, 2.0)
    _, chord, covering = _cover(0.01, 2, 24)
    pad = world_rate_pad(body, np.eye(3), rho, times, GRASP, chord=chord, covering=covering)
    assert np.all(pad.orientation_floor > 0)
    rng = np.random.default_rng(4)
    xi = random_tangent_ball(16, rho - 1e-3, rng)
    d = random_tangent_ball(16, 0.01, rng)[::-1]
    eps = 1e-5
    steps = np.concatenate([np.zeros((1, 3)), eps * np.eye(3), -eps * np.eye(3)])
    R0 = Rotation.from_rotvec((xi[:, None] + steps[None]).reshape(-1, 3)).as_matrix()
    rates = np.einsum("kji,kj->ki", R0, PAPER_RATE + np.repeat(d, len(steps), 0))
    R, _ = propagate_attitude(INERTIA, R0, rates, times)
    R = R.reshape(len(xi), len(steps), len(times), 3, 3)

    def vee(M):  # the rotation vectors of a batch of rotations
        return Rotation.from_matrix(M.reshape(-1, 3, 3)).as_rotvec().reshape(M.shape[:-1])

    for i in range(len(times)):
        plus = R[:, 1:4, i] @ np.swapaxes(R[:, None, 0, i], -1, -2)
        minus = R[:, 4:7, i] @ np.swapaxes(R[:, None, 0, i], -1, -2)
        P = np.swapaxes((vee(plus) - vee(minus)) / (2 * eps), -1, -2)  # columns P e_u
        smallest = np.linalg.svd(P, compute_uv=False)[:, -1]
        assert smallest.min() >= pad.orientation_floor[i], (i, smallest.min())


@pytest.mark.slow
@pytest.mark.parametrize(
    "center, omega, rho, omega_radius, inertia",
    [
        (np.eye(3), PAPER_RATE, 0.35, 0.01, np.diag(INERTIA)),
        (
            Rotation.from_rotvec([0.1, -0.2, 0.05]).as_matrix(),
            np.array([0.05, 0.12, -0.08]),
            0.17,
            0.005,
            Rotation.from_rotvec([0.3, 0.1, -0.2]).as_matrix()
            @ np.diag(INERTIA)
            @ Rotation.from_rotvec([0.3, 0.1, -0.2]).as_matrix().T,
        ),
    ],
    ids=["paper rho 0.35 + rate 0.01", "tilted axes, rate 0.005"],
)
def test_world_rate_tube_holds_dense_independent_realisations(
    center, omega, rho, omega_radius, inertia
):
    # The whole tube (Gronwall orientation pad at each rate cover point plus the world-frame
    # rate pad): 10^4 solve_ivp realisations, half of the orientations and half of the rates
    # on their spheres, never outside at any time.
    body = RigidBody(inertia, omega, omega_frame="world", omega_radius=omega_radius)
    ball = GeodesicBall(center, rho)
    times = np.arange(0.0, 31.0, 3.0)
    tube = lifted_tube(body, ball, times, GRASP, samples=60, omega_cover=(2, 24), bound="gronwall")
    assert tube.rate_bound == "world_rates"
    points = grasp_realisations(body, ball, GRASP, 10_000, 11, times)
    miss = support_miss(tube, points)
    assert np.all(miss <= tube.pad), (miss, tube.pad)
    assert np.all(padded_hull_contains(tube.target_set(-1), points[:, -1], 1e-12))


def test_a_refusal_names_both_rate_terms_and_the_key_to_change():
    # A rate radius of 0.03 rad/s for 30 s, a coarse rate cover: both rate terms exceed |r|;
    # the refusal quotes Gronwall's and the world-frame rate pad and names `omega_radius`.
    body = RigidBody(np.diag(INERTIA), PAPER_RATE, omega_frame="world", omega_radius=0.03)
    with pytest.raises(InvalidInputError) as info:
        lifted_tube(
            body,
            GeodesicBall(np.eye(3), 0.17),
            np.arange(0.0, 31.0, 5.0),
            GRASP,
            samples=20,
            omega_cover=(1, 12),
        )
    message = str(info.value)
    assert "Gronwall gain L_omega" in message and "world-frame rate pad (" in message
    assert "shrink `omega_radius`" in message


def test_rate_term_gronwall_keeps_the_first_order_term_and_a_small_pad_skips_the_grid():
    body = RigidBody(np.diag(INERTIA), PAPER_RATE, omega_frame="world", omega_radius=0.002)
    ball, times = GeodesicBall(np.eye(3), 0.02), np.arange(0.0, 21.0, 2.0)
    auto = lifted_tube(body, ball, times, GRASP, samples=50, omega_cover=(1, 8))
    kept = lifted_tube(
        body, ball, times, GRASP, samples=50, omega_cover=(1, 8), rate_term="gronwall"
    )
    assert auto.rate_bound == "world_rates" and kept.rate_bound == "gronwall"
    assert auto.pad[-1] < kept.pad[-1]
    assert auto.certificate()["rate_bound"] == "world_rates"
    # Over 5 s the Gronwall pad stays within GRONWALL_ENOUGH of |r|: the grid is not tried.
    short = lifted_tube(body, ball, times[:3], GRASP, samples=50, omega_cover=(1, 8))
    assert short.rate_bound == "gronwall"
    assert np.all(short.pad - short.center_radius <= GRONWALL_ENOUGH * 1.0 + 1e-9)
    with pytest.raises(InvalidInputError, match="`rate_term`"):
        lifted_tube(body, ball, times, GRASP, samples=50, rate_term="world")
