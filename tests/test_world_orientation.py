"""The orientation constants of an exact world-frame rate (rgocp.reach.world_orientation).

Reference motions come from scipy's solve_ivp (tests/reference.py), nothing of rgocp's
integrator; derivatives of the grasp map are measured by differences of those motions.
"""

import numpy as np
import pytest
from memo import memoised
from reference import (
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
from rgocp.geometry.geodesic_ball import GeodesicBall
from rgocp.reach import world_orientation
from rgocp.reach.attitude_bounds import cap_curvature
from rgocp.reach.lifted import CAP_MAX_SWEEP, CAP_MAX_TURN, GRONWALL_ENOUGH, lifted_tube
from rgocp.reach.world_orientation import (
    CAP_STEP_ANGLE,
    _children,
    _disk_grid,
    cap_grid_points,
    cap_orientation_bounds,
    cap_times,
)

INERTIA = np.array([29.2, 30.0, 38.4])
GRASP = np.array([1.0, 0.0, 0.0])
FAST = np.array([0.0, 0.3, 0.0])  # about the intermediate axis: the hard case's rate


@pytest.fixture(scope="module", autouse=True)
def _shared_cells():
    """The grid's cells once per exact argument set in this module (tests/memo.py): they depend
    on the body, the cap and the cut time grid of step 8, not on the output times nor on the
    boundary samples, so the 60 s tubes on 1, 3, 6 and 12 s output grids (250 and 1000
    samples) and the constants on their output times share one computation, as do the 30 s
    ones. A test that breaks the grid (another cut, another reader) calls with other
    arguments and gets its own. The pads are bit for bit those without the memo."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(world_orientation, "_split_cells", memoised(world_orientation._split_cells))
        yield


def _grasp(w0, xi, times):
    """Grasp positions (K, T, 3) of the motions from ``exp(hat(xi))`` at world rate ``w0``."""
    R0 = Rotation.from_rotvec(xi).as_matrix()
    R, _ = propagate_attitude(INERTIA, R0, np.einsum("kji,j->ki", R0, w0), times)
    return R @ GRASP


def _lines(n, rho, rng):
    """Points ``xi`` and unit directions ``v``: half of the points on the sphere of radius rho,
    the directions tangent to it there (the boundary case's segments), the rest anywhere."""
    xi = random_tangent_ball(n, rho, rng)
    v = rng.normal(size=(n, 3))
    on = np.isclose(np.linalg.norm(xi, axis=1), rho)
    v[on] -= (np.einsum("ki,ki->k", v[on], xi[on]) / rho**2)[:, None] * xi[on]
    return xi, v / np.linalg.norm(v, axis=1, keepdims=True)


def _chord_remainders(xi, v, rho, times, chords, h=1e-5):
    """``|f(x + c v) - f(x) - c Df(x) v|`` (n, T) per chord ``c`` on the lines ``(xi, v)``, ``x``
    stepped back from the sphere so that the far end stays in the ball (the constants hold
    there), ``Df v`` by a central difference of step ``h``: (x (n, 3), remainders, Df v (n, T,
    3))."""
    steps = [h, -h, *chords]
    start = xi - chords[0] * v * (np.einsum("ki,ki->k", xi, v) > 0)[:, None]
    start *= np.minimum(1.0, (rho - chords[0]) / np.linalg.norm(start, axis=1))[:, None]
    ends = np.concatenate([start] + [start + s * v for s in steps])
    f = _grasp(FAST, ends, times).reshape(len(steps) + 1, len(xi), len(times), 3)
    df = (f[1] - f[2]) / (2 * h)
    remainders = [np.linalg.norm(f[3 + j] - f[0] - c * df, axis=-1) for j, c in enumerate(chords)]
    return start, remainders, df


def test_the_remainder_bounds_the_measured_one_and_shrinks_like_the_square_of_the_chord():
    # Step 3: |f(xi + c v) - f(xi) - c Df(xi) v| <= H c^2 / 2 on chords c of the ball, Df by a
    # central difference of step 1e-5; measured on 24 lines (half tangent to the ball's sphere)
    # of a world rate of 0.3 rad/s about the intermediate axis, every 2 s to 20 s. Both sides
    # fall by about 4 when the chord halves.
    rho, times = 0.17, np.arange(0.0, 21.0, 2.0)
    body = RigidBody(np.diag(INERTIA), FAST, omega_frame="world")
    bounds = cap_orientation_bounds(body, np.eye(3), rho, times, GRASP)
    assert np.all(np.isfinite(bounds.hessian))
    chords = (0.04, 0.02, 0.01)
    _, measured, df = _chord_remainders(
        *_lines(24, rho, np.random.default_rng(3)), rho, times, chords
    )
    for c, m in zip(chords, measured, strict=True):
        assert np.all(m.max(axis=0) <= bounds.hessian * c**2 / 2), (c, m.max(0), bounds.hessian)
    late = measured[0][:, -1] > 1e-6
    law = measured[0][late, -1] / measured[2][late, -1]
    assert np.all((law > 12.0) & (law < 20.0)), law  # (0.04 / 0.01)^2 = 16
    # |Df| <= L_f too.
    assert np.all(np.linalg.norm(df, axis=-1).max(axis=0) <= bounds.lipschitz)


def test_the_grid_s_interior_case_is_at_least_taylor_s_bound_of_the_true_curvature():
    # lifted_tube's interior case without rank two (step 6 of rgocp.reach.lifted) from the
    # grid's H: the maximiser xi* is within delta_B of a sample, so the term must be at least
    # sup |D^2 f[v, v]| delta_B^2 / 2 over the ball. The sup is measured by second differences
    # (step 2e-3) of solve_ivp motions at 400 points (half on the sphere, minus the step) in
    # random directions, a lower estimate of it. 0.3 rad/s over 20 s, 50 boundary samples; the
    # grid's floor is replaced by -inf (still a lower bound: rank two then only where the
    # separation gain certifies it, up to 4 s), so the interior case is H's from 8 s on.
    rho, times = 0.17, np.linspace(0.0, 20.0, 6)
    body = RigidBody(np.diag(INERTIA), FAST, omega_frame="world")
    ball = GeodesicBall(np.eye(3), rho)
    h, rng = 2e-3, np.random.default_rng(31)
    xi, v = _lines(400, rho - h, rng)
    f = _grasp(FAST, np.concatenate([xi - h * v, xi, xi + h * v]), times).reshape(3, 400, -1, 3)
    true = np.linalg.norm(f[0] + f[2] - 2 * f[1], axis=-1).max(axis=0) / h**2  # (T,)
    grid = cap_orientation_bounds(body, np.eye(3), rho, times, GRASP)
    no_floor = np.full(len(times), -np.inf)
    # The grid's own H (2.0 to 11.4 times the measured sup here, 2026-12-25; a term
    # H delta_B^3 / 2, delta_B 0.069 rad, falls below the truth's by 2x at 8 s) and, for the
    # formula alone, the measured sup in its place (H delta_B^2 / 3 falls below it wherever
    # the grid's term is taken; the grid's own H is too loose for a third to show).
    for hessian in (grid.hessian, true):
        cap = grid._replace(hessian=hessian, floor=no_floor)
        tube = lifted_tube(body, ball, times, GRASP, samples=50, _cap_bounds=cap)
        without = ~tube.rank_two
        assert np.sum(without) >= 3, tube.rank_two
        taylor = true * tube.covering_radius**2 / 2
        assert np.all(tube.interior_miss[without] >= (1 - 1e-12) * taylor[without]), (
            tube.interior_miss,
            taylor,
        )
        # At most the grid's term (the smaller of it and Gronwall's is taken); with the measured
        # sup it is the grid's (Gronwall's is larger), so that term is the one tested.
        term = hessian * tube.covering_radius**2 / 2
        assert np.all(tube.interior_miss[without] <= term[without] * (1 + 1e-12)), term
    np.testing.assert_allclose(tube.interior_miss[without], term[without], rtol=1e-12)


def test_a_remainder_that_ignores_the_body_rate_s_dependence_is_caught():
    # The exact cap's constant (body-frame rate: f = Ro exp(hat(xi)) u, H = |r| (kappa + 1))
    # drops the terms of the body rate R0(xi)^T w0: measured on the same lines it is exceeded,
    # so the check above can fail; the computed H is not.
    rho, times = 0.17, np.arange(0.0, 21.0, 4.0)
    body = RigidBody(np.diag(INERTIA), FAST, omega_frame="world")
    bounds = cap_orientation_bounds(body, np.eye(3), rho, times, GRASP)
    xi, v = _lines(16, rho - 0.02, np.random.default_rng(5))
    c = 0.02
    f = _grasp(FAST, np.concatenate([xi - c * v, xi, xi + c * v]), times).reshape(3, 16, -1, 3)
    second = np.linalg.norm(f[0] + f[2] - 2 * f[1], axis=-1).max(axis=0) / c**2
    wrong = np.linalg.norm(GRASP) * (cap_curvature(rho) + 1.0)
    assert second.max() > wrong, (second, wrong)
    assert np.all(second <= bounds.hessian), (second, bounds.hessian)


def test_floor_bounds_the_smallest_singular_value_of_the_orientation_jacobian():
    # Step 4 by central differences of solve_ivp motions on and inside the ball (to 12 s,
    # where the floor is positive without splitting; the slow test below splits).
    rho, times = 0.17, np.arange(0.0, 13.0, 2.0)
    body = RigidBody(np.diag(INERTIA), FAST, omega_frame="world")
    bounds = cap_orientation_bounds(body, np.eye(3), rho, times, GRASP)
    assert np.all(bounds.floor > 0)
    xi = random_tangent_ball(12, rho - 1e-3, np.random.default_rng(6))
    eps = 1e-5
    steps = np.concatenate([np.zeros((1, 3)), eps * np.eye(3), -eps * np.eye(3)])
    R0 = Rotation.from_rotvec((xi[:, None] + steps[None]).reshape(-1, 3)).as_matrix()
    R, _ = propagate_attitude(INERTIA, R0, np.einsum("kji,j->ki", R0, FAST), times)
    R = R.reshape(len(xi), len(steps), len(times), 3, 3)

    def vee(M):
        return Rotation.from_matrix(M.reshape(-1, 3, 3)).as_rotvec().reshape(M.shape[:-1])

    for i in range(len(times)):
        plus = R[:, 1:4, i] @ np.swapaxes(R[:, None, 0, i], -1, -2)
        minus = R[:, 4:7, i] @ np.swapaxes(R[:, None, 0, i], -1, -2)
        P = np.swapaxes((vee(plus) - vee(minus)) / (2 * eps), -1, -2)
        values = np.linalg.svd(P, compute_uv=False)
        assert values[:, -1].min() >= bounds.floor[i], (i, values[:, -1].min(), bounds.floor[i])
        assert values[:, 0].max() <= bounds.jacobian[i], (i, values[:, 0].max())


def test_the_constants_at_a_time_do_not_follow_the_output_spacing():
    # Step 8: 0.3 rad/s over 30 s asked for at 0, 15 and 30 s only, against every second. On
    # the output times alone the coarse grid's H at 30 s was 984 against 113 (8.7x) and its M
    # 6.35 against 5.34; on the cut grid both are within 1.1x of the fine grid's at 15 and 30 s.
    rho = 0.17
    body = RigidBody(np.diag(INERTIA), FAST, omega_frame="world")
    fine = cap_orientation_bounds(body, np.eye(3), rho, np.arange(0.0, 31.0), GRASP)
    coarse = cap_orientation_bounds(body, np.eye(3), rho, np.array([0.0, 15.0, 30.0]), GRASP)
    for name in ("jacobian", "hessian"):
        f, c = getattr(fine, name)[[0, 15, 30]], getattr(coarse, name)
        assert np.all(np.isfinite(c)) and np.all(c <= 1.1 * f), (name, c, f)
    assert np.all(coarse.floor[1:] >= fine.floor[[15, 30]] - 0.1 * np.abs(fine.floor[[15, 30]]))


def test_the_grid_cuts_every_interval_to_the_step_angle_and_keeps_the_output_times():
    times = np.array([0.0, 0.5, 6.0, 18.0, 18.25])
    speed = 0.3
    grid, at = cap_times(times, speed)
    assert np.array_equal(grid[at], times)
    assert np.all(np.diff(grid) > 0)
    assert np.all(np.diff(grid) * speed <= CAP_STEP_ANGLE * (1 + 1e-9))
    # The fewest equal parts: one interval fewer would exceed the angle.
    parts = np.diff(at)
    assert np.all((parts == 1) | (np.diff(times) / (parts - 1 + 1e-300) * speed > CAP_STEP_ANGLE))
    fine, _ = cap_times(np.arange(0.0, 31.0), speed)  # 1 s = 0.3 rad: unchanged
    assert np.array_equal(fine, np.arange(0.0, 31.0))
    coarse, _ = cap_times(np.array([0.0, 15.0, 30.0]), speed)  # its multiple: the same grid
    assert np.allclose(coarse, fine, rtol=0, atol=1e-12)


def test_on_a_coarse_output_grid_the_remainder_bounds_the_measured_one(monkeypatch):
    # The constants read at 15 and 30 s from the cut grid bound the measured second-order
    # remainder and |Df| of solve_ivp motions (24 lines, half tangent to the ball's sphere,
    # chords 0.04 and 0.02) at those times. A reader that takes the grid's first times instead
    # of the output times (0, 1, 2 s: H 2.0, 2.6, 3.3 against a measured 3.4 and 8.2 per c^2/2)
    # is caught by the same check.
    rho, times = 0.17, np.array([0.0, 15.0, 30.0])
    body = RigidBody(np.diag(INERTIA), FAST, omega_frame="world")
    chords = (0.04, 0.02)
    _, measured, df = _chord_remainders(
        *_lines(24, rho, np.random.default_rng(3)), rho, times, chords
    )

    def holds(bounds):
        return all(
            np.all(m.max(axis=0) <= bounds.hessian * c**2 / 2)
            for c, m in zip(chords, measured, strict=True)
        ) and np.all(np.linalg.norm(df, axis=-1).max(axis=0) <= bounds.lipschitz)

    assert holds(cap_orientation_bounds(body, np.eye(3), rho, times, GRASP))

    def first_times(t, speed):
        grid, _ = cap_times(t, speed)
        return grid, np.arange(len(t))

    monkeypatch.setattr(world_orientation, "cap_times", first_times)
    assert not holds(cap_orientation_bounds(body, np.eye(3), rho, times, GRASP))


def test_a_coarse_output_grid_s_tube_holds_dense_independent_realisations():
    # 0.3 rad/s over 30 s asked for at 0, 15 and 30 s (the default samples): its pad at 30 s
    # within 1.1x of the 1 s grid's (on the output times alone 7.16 against 5.76 mm, 1.24x;
    # measured 2026-12-25), and 6000 solve_ivp realisations (half on the ball's sphere) plus 2000
    # at the holes between the boundary samples (the facet normals of their cover's hull) never
    # outside (support in 1500 directions and the facet normals, exact membership at 30 s);
    # the bare hull misses them by more than half the pad at 30 s.
    body = RigidBody(np.diag(INERTIA), FAST, omega_frame="world")
    rho = 0.17
    ball = GeodesicBall(np.eye(3), rho)
    times = np.array([0.0, 15.0, 30.0])
    tube = lifted_tube(body, ball, times, GRASP)
    fine = lifted_tube(body, ball, np.arange(0.0, 31.0), GRASP)
    assert tube.pad[-1] <= 1.1 * fine.pad[-1], (tube.pad[-1], fine.pad[-1])
    points = _truths_and_holes(body, ball, tube.boundary_samples, times, 6_000, (43, 47))
    miss = support_miss(tube, points)
    assert np.all(miss <= tube.pad), (miss, tube.pad)
    assert np.all(padded_hull_contains(tube.target_set(-1), points[:, -1], 1e-12))
    # The bare hull misses them by 0.66 of the pad at 30 s (3.8 of 5.8 mm, measured
    # 2026-12-25): half the pad would be caught.
    assert miss[-1] > tube.pad[-1] / 2, (miss, tube.pad)


@pytest.mark.slow
def test_a_fast_tumble_s_tube_holds_dense_independent_realisations():
    # World rate 0.3 rad/s about the intermediate axis over 30 s, rho 0.17, 250 boundary
    # samples (the default): the grid's constants (cells split where rank two is not yet
    # certified) lower Gronwall's pad several times. 10^4 solve_ivp realisations, half on the
    # ball's sphere, never outside at any of the 31 times; the bare hull misses them (a pad of
    # 0 would be caught).
    body = RigidBody(np.diag(INERTIA), FAST, omega_frame="world")
    ball = GeodesicBall(np.eye(3), 0.17)
    times = np.arange(0.0, 31.0, 1.0)
    gronwall = lifted_tube(body, ball, times, GRASP, samples=250, orientation_term="gronwall")
    tube = lifted_tube(body, ball, times, GRASP, samples=250)
    # The grid's constants, and then the boundary case of boundary_curvature where smaller;
    # since the refined cover is tried wherever the grid is (branch tube35b) it sets the pad
    # at 30 s (6.78 mm against 10.4 from the dense re-cover's boundary case, measured on the
    # bench's hard row).
    assert tube.orientation_bound in ("cap_grid", "boundary_curvature", "refined_cover")
    assert np.all(tube.rank_two[1:])
    assert tube.pad[-1] < gronwall.pad[-1] / 3
    points = grasp_realisations(body, ball, GRASP, 10_000, 17, times)
    miss = support_miss(tube, points)
    assert np.all(miss <= tube.pad), (miss, tube.pad)
    assert np.all(padded_hull_contains(tube.target_set(-1), points[:, -1], 1e-12))
    # The bench row "world rate 0.3 rad/s, 30 s (1 N)" (the same pads): pad / miss 1.39 there,
    # 1.43 here at 30 s (miss / pad 0.38 to 0.79 over the times), so a pad a third too small
    # is caught at 30 s and a halved one at 0 s.
    assert miss[-1] > tube.pad[-1] / 1.5, (miss[-1], tube.pad[-1])
    assert miss[0] > tube.pad[0] / 2, (miss[0], tube.pad[0])


@pytest.mark.slow
def test_over_a_long_turn_the_remainder_bounds_the_measured_one():
    # 0.3 rad/s about the intermediate axis over 60 s (18 rad, where the cube cells' envelopes
    # outgrew the motion): on 24 lines (half tangent to the ball's sphere) the measured
    # second-order remainder and |Df| stay within H c^2 / 2 and L_f at every 6 s, and the
    # body-frame cap's constant |r| (kappa + 1) is exceeded by the measured second difference
    # (a bound that ignores the body rate's dependence is caught).
    rho, times = 0.17, np.arange(0.0, 61.0, 6.0)
    body = RigidBody(np.diag(INERTIA), FAST, omega_frame="world")
    bounds = cap_orientation_bounds(body, np.eye(3), rho, times, GRASP)
    assert np.all(np.isfinite(bounds.hessian))
    xi, v = _lines(24, rho, np.random.default_rng(23))
    chords = (0.02, 0.01)
    start, remainders, df = _chord_remainders(xi, v, rho, times, chords)
    for c, m in zip(chords, remainders, strict=True):
        measured = m.max(axis=0)
        assert np.all(measured <= bounds.hessian * c**2 / 2), (c, measured, bounds.hessian)
    assert np.all(np.linalg.norm(df, axis=-1).max(axis=0) <= bounds.lipschitz)
    mid = start + chords[1] * v
    g = _grasp(FAST, np.concatenate([start, mid, mid + chords[1] * v]), times)
    g = g.reshape(3, len(xi), len(times), 3)
    second = np.linalg.norm(g[0] + g[2] - 2 * g[1], axis=-1).max(axis=0) / chords[1] ** 2
    assert second.max() > np.linalg.norm(GRASP) * (cap_curvature(rho) + 1.0)
    assert np.all(second <= bounds.hessian), (second, bounds.hessian)


@pytest.mark.slow
def test_a_long_turn_s_tube_holds_dense_independent_realisations():
    # 0.3 rad/s over 60 s, 250 boundary samples (refused with Gronwall's constants alone):
    # the sphere cells' constants certify it, and with them the finer propagated cover of
    # refined_cover lowers the pad (80 mm with the samples' own chords, measured 2026-12-25;
    # about 2.6x the bare hull's miss with the cover's). 10^4 solve_ivp realisations, half on
    # the ball's sphere, 2000 of those at the holes between the boundary samples (the facet
    # normals of their cover's hull, the points farthest from every sample), never outside at
    # any of the 21 times, every 3 s (support in 1500 directions and the samples' facet normals
    # at every time, exact membership every 15 s); the bare hull misses them (a pad of 0 would
    # be caught). Every 3 s rather than every second: the tube's cost is half (30 against 59 s
    # of CPU), its pad at 60 s 16.9 against 14.9 mm.
    from scipy.spatial import ConvexHull

    from rgocp.geometry.covers import sphere_cover

    body = RigidBody(np.diag(INERTIA), FAST, omega_frame="world")
    rho = 0.17
    ball = GeodesicBall(np.eye(3), rho)
    times = np.arange(0.0, 61.0, 3.0)
    tube = lifted_tube(body, ball, times, GRASP, samples=250)
    assert tube.orientation_bound == "refined_cover"
    assert np.all(tube.pad <= tube.refined_pad + 2e-6)  # its pad plus the allowance
    points = grasp_realisations(body, ball, GRASP, 8_000, 29, times)
    holes = ConvexHull(sphere_cover(250)[0]).equations[:, :3]
    holes = rho * holes / np.linalg.norm(holes, axis=1, keepdims=True)
    holes = holes[np.random.default_rng(31).permutation(len(holes))[:2000]]
    holes = np.concatenate([holes, -holes])[:2000]
    R0 = Rotation.from_rotvec(holes).as_matrix()
    R, _ = propagate_attitude(INERTIA, R0, np.einsum("kji,j->ki", R0, FAST), times)
    points = np.concatenate([points, R @ GRASP])
    miss = support_miss(tube, points)
    assert np.all(miss <= tube.pad), (miss, tube.pad)
    # Exact membership every 15 s (a projection per point farther than the pad from every
    # sample, reference.padded_hull_contains); the support check above at all.
    for i in range(5, len(times), 5):
        assert np.all(padded_hull_contains(tube.target_set(i), points[:, i], 1e-12)), i
    assert miss[-1] > 0
    # Where the pad is tightest (the first seconds, 0.72 of it measured by a red team) half of
    # it is caught; at 60 s the aim of issue 18, a pad at most 3x the bare hull's miss.
    assert np.any(miss > tube.pad / 2), np.max(miss / tube.pad)
    assert tube.pad[-1] <= 3.0 * miss[-1], (tube.pad[-1], miss[-1])


def test_beyond_the_turn_limits_the_grid_is_not_tried():
    # 0.3 rad/s over 70 s turns 21 rad > CAP_MAX_TURN: Gronwall's constants alone, refused at
    # 250 samples as before, without the grid's cost.
    body = RigidBody(np.diag(INERTIA), FAST, omega_frame="world")
    with pytest.raises(InvalidInputError, match="raise `samples`") as info:
        lifted_tube(body, GeodesicBall(np.eye(3), 0.17), np.arange(0.0, 71.0, 2.0), GRASP)
    assert "body-rate grid" not in str(info.value)
    assert 0.3 * 70 > CAP_MAX_TURN >= 0.3 * 60
    # Nor over 60 s at rho 0.5 (turn x rho = 9 rad^2 > CAP_MAX_SWEEP: its coarsest cells fail
    # at 24 s), refused at once.
    with pytest.raises(InvalidInputError, match="raise `samples`") as info:
        lifted_tube(body, GeodesicBall(np.eye(3), 0.5), np.arange(0.0, 61.0, 2.0), GRASP)
    assert "body-rate grid" not in str(info.value)
    assert 0.3 * 60 * 0.5 > CAP_MAX_SWEEP >= 0.3 * 60 * 0.17


def test_a_cap_too_wide_for_the_sphere_s_exponential_map_is_refused():
    # Step 1 needs rho + s < pi: at rho = 2.9 the grid refuses (the caller keeps Gronwall's).
    body = RigidBody(np.diag(INERTIA), FAST, omega_frame="world")
    with pytest.raises(InvalidInputError, match="rho \\+ its spacing < pi"):
        cap_orientation_bounds(body, np.eye(3), 2.9, np.arange(0.0, 3.0), GRASP)


def test_the_sphere_grid_covers_the_cap_within_its_radius_with_a_second_order_normal_part():
    # Steps 1 and 2: 2e4 body rates of the cap (half on its rim, some at the centres of the
    # grid's squares' corners, the holes), each within delta_V of its nearest grid point, the
    # offset's part along the grid point's normal within delta_V^2 / (2 |w0|); a covering
    # radius of 0.9 delta_V is exceeded (the check can fail).
    rng = np.random.default_rng(11)
    v0 = Rotation.from_rotvec([0.3, -0.2, 0.5]).apply([0.1, 0.25, -0.15])
    speed, rho, delta = float(np.linalg.norm(v0)), 0.4, 0.01
    spacing = np.sqrt(2.0) * delta / speed
    grid = cap_grid_points(v0, _disk_grid(rho, spacing))
    points, _ = _cap_points(v0, rho, 20_000, rng)
    # The holes: the corners of the grid's squares (farthest from their grid points).
    corners = _disk_grid(rho, spacing) + spacing / 2
    holes = cap_grid_points(v0, corners[np.linalg.norm(corners, axis=1) <= rho])
    points = np.concatenate([points, holes])
    gaps = np.linalg.norm(points[:, None] - grid[None], axis=-1)
    nearest = gaps.argmin(axis=1)
    assert np.allclose(np.linalg.norm(grid, axis=1), speed)
    assert gaps.min(axis=1).max() <= delta, gaps.min(axis=1).max()
    assert gaps.min(axis=1).max() > 0.9 * delta
    offset = points - grid[nearest]
    normal = np.abs(np.einsum("ki,ki->k", offset, grid[nearest])) / speed
    assert np.all(normal <= delta**2 / (2 * speed) * (1 + 1e-9))


def test_a_split_cell_s_children_cover_its_part_of_the_cap_within_half_the_radius():
    # Step 1's split, twice: every body rate of the cap (independent points: v0 turned by at
    # most rho about axes normal to it, scipy; half on the rim) whose plane point lies in a
    # split square is within delta_V / 2 (then / 4) of one of its children's grid points on
    # the sphere. The check can fail: the parents' grid points alone leave such points
    # beyond that radius.
    rng = np.random.default_rng(12)
    v0 = Rotation.from_rotvec([0.3, -0.2, 0.5]).apply([0.1, 0.25, -0.15])
    speed, rho, spacing = float(np.linalg.norm(v0)), 0.4, 0.1
    points, turns = _cap_points(v0, rho, 20_000, rng)
    # c(zeta) = exp(-hat(zeta)) v0: the plane point of each is -angle * axis in the grid's
    # plane basis (read off the grid's own map at two unit plane points).
    plane = np.stack([-_turning_vector(v0, cap_grid_points(v0, e[None])[0]) for e in np.eye(2)])
    zeta = -turns @ plane.T
    assert np.allclose(cap_grid_points(v0, zeta), points, atol=1e-12)
    parents = _disk_grid(rho, spacing)
    split = parents[rng.random(len(parents)) < 0.5]
    for level in (1, 2):
        children = _children(split, rho, spacing)
        # In a split square: within spacing / 2 of its centre in the max norm.
        nearest = cKDTree(split).query(zeta, p=np.inf)[0]
        covered = points[nearest <= spacing / 2 * (1 + 1e-12)]
        assert len(covered) > 500
        radius = speed * (spacing / 2) / np.sqrt(2.0)
        gap = cKDTree(cap_grid_points(v0, children)).query(covered)[0]
        assert gap.max() <= radius * (1 + 1e-9), (level, gap.max(), radius)
        alone = cKDTree(cap_grid_points(v0, split)).query(covered)[0]
        assert alone.max() > radius
        split, spacing = children, spacing / 2


def _truths_and_holes(body, ball, samples, times, count, seeds):
    """Grasp points (count + 2000, T, 3) of ``count`` solve_ivp realisations (half on the
    ball's sphere) and of 2000 orientations at the holes between ``samples`` boundary samples
    (the facet normals of their cover's hull, where the bare hull misses most)."""
    from scipy.spatial import ConvexHull

    from rgocp.geometry.covers import sphere_cover

    points = grasp_realisations(body, ball, GRASP, count, seeds[0], times)
    holes = ConvexHull(sphere_cover(samples)[0]).equations[:, :3]
    holes = ball.radius * holes / np.linalg.norm(holes, axis=1, keepdims=True)
    holes = holes[np.random.default_rng(seeds[1]).permutation(len(holes))[:2000]]
    R0 = Rotation.from_rotvec(holes).as_matrix()
    w0 = np.einsum("kji,j->ki", R0, body.omega)
    R, _ = propagate_attitude(INERTIA, R0, w0, times)
    return np.concatenate([points, R @ GRASP])


def _cap_points(v0, rho, n, rng):
    """Independent cap points (n, 3): ``v0`` turned by angle <= rho about axes normal to it
    (scipy), half on the rim; and the rotation vectors (n, 3) that turn it there."""
    axis = np.cross(v0, rng.normal(size=(n, 3)))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rho * np.sqrt(rng.random(n))
    angle[: n // 2] = rho
    turns = axis * angle[:, None]
    return Rotation.from_rotvec(turns).apply(v0), turns


def _turning_vector(v0, c):
    """The rotation vector turning ``v0`` to ``c`` about their common normal."""
    axis = np.cross(v0, c)
    angle = np.arctan2(np.linalg.norm(axis), v0 @ c)
    return angle * axis / np.linalg.norm(axis)


def test_a_small_gronwall_pad_skips_the_grid_and_the_option_is_checked(monkeypatch):
    # The paper's target: Gronwall's pad within GRONWALL_ENOUGH of |r|, neither the grid nor
    # boundary_curvature tried under "auto"; "curvature" tries the latter only (and it lowers
    # the pad).
    import rgocp.reach.lifted as lifted

    def no_grid(*_args, **_kwargs):
        raise AssertionError("the body-rate grid was tried")

    monkeypatch.setattr(lifted, "cap_orientation_bounds", no_grid)
    body = RigidBody(np.diag(INERTIA), [0.0, 0.0698, 0.0], omega_frame="world")
    ball, times = GeodesicBall(np.eye(3), 0.17), np.arange(0.0, 31.0, 1.0)
    tube = lifted_tube(body, ball, times, GRASP, samples=250, bound="gronwall")
    assert tube.orientation_bound == "gronwall"
    assert np.all(tube.pad <= GRONWALL_ENOUGH * 1.0)
    curved = lifted_tube(
        body, ball, times, GRASP, samples=250, bound="gronwall", orientation_term="curvature"
    )
    assert curved.orientation_bound == "boundary_curvature"
    assert curved.pad[-1] < tube.pad[-1]
    with pytest.raises(InvalidInputError, match="`orientation_term`"):
        lifted_tube(body, ball, times, GRASP, samples=50, orientation_term="grid")


@pytest.mark.slow
def test_a_long_turn_s_tube_with_many_samples_holds_dense_independent_realisations():
    # As above with 1000 boundary samples, every 6 s: the refined cover is tried though the
    # pad is within GRONWALL_ENOUGH of |r| (19.0 mm from the dense re-cover's interior case
    # before, 10.5x the bare hull's miss on the bench's 1 s grid; issue 18), before the dense
    # re-cover, which its pad makes needless (the dense cover's own pad is foreseen above it:
    # 1440 samples, not 4852), and at 60 s its finer cover of refined_cover's step 5. 4000
    # solve_ivp realisations, half on the ball's sphere, plus 2000 at the holes between the
    # boundary samples, never outside at any of the 11 times (support, and exact membership at
    # 60 s). The pad at 60 s is 4.50 mm (2.5x the bare hull's miss) on this 6 s grid as on
    # the bench's 1 s grid: the body-rate grid's envelopes step on 1 s either way
    # (world_orientation, step 8; 7.86 mm here, 34.6 on a 12 s grid, on the output times
    # alone; 2026-12-25).
    body = RigidBody(np.diag(INERTIA), FAST, omega_frame="world")
    rho, samples = 0.17, 1000
    ball = GeodesicBall(np.eye(3), rho)
    times = np.arange(0.0, 61.0, 6.0)
    tube = lifted_tube(body, ball, times, GRASP, samples=samples)
    assert tube.orientation_bound == "refined_cover"
    assert tube.samples < 2 * samples  # the default interior, not the dense re-cover
    assert tube.pad[-1] < GRONWALL_ENOUGH * np.linalg.norm(GRASP)
    points = _truths_and_holes(body, ball, samples, times, 4_000, (37, 41))
    miss = support_miss(tube, points)
    assert np.all(miss <= tube.pad), (miss, tube.pad)
    assert np.all(padded_hull_contains(tube.target_set(-1), points[:, -1], 1e-12))
    assert miss[-1] > 0
    # Issue 18's aim on this 6 s grid too (4.4x on the output times alone).
    assert tube.pad[-1] <= 3.0 * miss[-1], (tube.pad[-1], miss[-1])


@pytest.mark.slow
def test_a_long_turn_s_pad_on_a_12_s_grid_is_the_1_s_grid_s():
    # 0.3 rad/s over 60 s, 1000 boundary samples, asked for every 12 s and every second: the
    # pads at 12, 24, ..., 60 s within 1.1x of the fine grid's (on the output times alone
    # 34.6 against 4.50 mm at 60 s, 7.7x; 2026-12-25). The containment of such a tube is the
    # test above (6 s grid) and the 30 s one on [0, 15, 30].
    body = RigidBody(np.diag(INERTIA), FAST, omega_frame="world")
    ball = GeodesicBall(np.eye(3), 0.17)
    coarse = lifted_tube(body, ball, np.arange(0.0, 61.0, 12.0), GRASP, samples=1000)
    fine = lifted_tube(body, ball, np.arange(0.0, 61.0), GRASP, samples=1000)
    assert np.all(coarse.pad <= 1.1 * fine.pad[::12]), (coarse.pad, fine.pad[::12])
