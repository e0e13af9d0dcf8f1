"""The body-frame rate pad from a finer rate cover (rgocp.reach.refined_rates) against solve_ivp.

Reference motions come from scipy's solve_ivp (tests/reference.py, rtol 1e-12), nothing of
rgocp's integrator; half of the rates lie on the rate sphere, where the maximisers are.
"""

import numpy as np
import pytest
from reference import body_frame_extremes, propagate_attitude, random_tangent_ball, support_miss
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from rgocp.dynamics import RigidBody
from rgocp.geometry.covers import ball_cover, sphere_cover
from rgocp.geometry.geodesic_ball import GeodesicBall
from rgocp.reach import lifted, refined_rates
from rgocp.reach.lifted import lifted_tube

INERTIA = np.array([29.2, 30.0, 38.4])
GRASP = np.array([1.0, 0.0, 0.0])
PAPER_RATE = np.array([0.0, 0.0698, 0.0])


def _grasps(rates, times):
    """``u(d) = Psi(t; d) r`` of solve_ivp motions from the identity, (K, T, 3)."""
    R, _ = propagate_attitude(INERTIA, np.broadcast_to(np.eye(3), (len(rates), 3, 3)), rates, times)
    return R @ GRASP


def _rate_miss(coarse, truth):
    """Per time, ``max_b (max_d b.u(d) - max_j b.u(d_j))`` over 3000 directions and the coarse
    hull's facet normals, m: how far the coarse rate cover's hull misses ``truth``."""
    out = np.empty(coarse.shape[1])
    for i in range(len(out)):
        b = sphere_cover(3000)[0]
        if i > 0:  # at t = 0 every image is r: no hull, and the miss is 0 along every b
            b = np.concatenate([b, ConvexHull(coarse[:, i]).equations[:, :3]])
        out[i] = np.max((truth[:, i] @ b.T).max(0) - (coarse[:, i] @ b.T).max(0))
    return out


@pytest.mark.parametrize("omega_radius, cover", [(0.02, (2, 40)), (0.005, (2, [80, 120]))])
def test_refined_rate_pad_holds_dense_rate_realisations(omega_radius, cover):
    # Step 4's claim at every time: sup_d b.u(d) <= max_j b.u(d_j) + eps_d' for every unit b,
    # against 12000 solve_ivp rates (half on the rate sphere) and the coarse cover's own motions.
    body = RigidBody(np.diag(INERTIA), PAPER_RATE, omega_frame="body", omega_radius=omega_radius)
    times = np.arange(0.0, 31.0, 3.0)
    grid, at = lifted._local_grid(times, float(np.linalg.norm(PAPER_RATE)) + omega_radius)
    offsets = omega_radius * ball_cover(*cover)[0]
    out = refined_rates.refined_rate_pad(body, offsets, grid, GRASP, at)
    assert out.points == len(ball_cover(*refined_rates.FINE_RATE_COVER)[0])
    assert np.all(np.isfinite(out.pad[1:]))
    rng = np.random.default_rng(5)
    truth = _grasps(PAPER_RATE + random_tangent_ball(12_000, omega_radius, rng), times)
    miss = _rate_miss(_grasps(PAPER_RATE + offsets, times), truth)
    assert np.all(miss <= out.pad), (miss, out.pad)
    # The test can fail: without the excess of the fine images over the coarse hull (step 3)
    # the pad is exceeded (measured at 30 s, 0.02 with (2, 40): miss 47.2 mm, pad 52.5, eps' 4.3).
    # (At t = 0 every image is r: Qhull fails on the coarse hull and the bound is inf there.)
    dropped = out.pad[1:] - out.gap[1:]
    assert np.any(miss[1:] > dropped), (miss, dropped)
    print(
        f"30 s: pad {out.pad[-1]:.5f} m (eps' {out.fine_pad[-1]:.5f}, excess {out.gap[-1]:.5f}),"
        f" miss {miss[-1]:.5f} m"
    )


@pytest.mark.slow
@pytest.mark.parametrize(
    "omega_radius, horizon, step, cover, drop_gap",
    [
        (0.02, 30.0, 3.0, (2, 120), True),
        (0.03, 60.0, 12.0, None, False),
        (0.05, 30.0, 6.0, None, False),
    ],
    ids=["0.02 (2, 120), and with the excess dropped", "0.03 over 60 s", "0.05"],
)
def test_tube_with_refined_rate_pad_holds_the_true_sets_extremes(
    omega_radius, horizon, step, cover, drop_gap, monkeypatch
):
    # The tube (step 8 of local_bounds, its rate part from refined_rates where smaller)
    # against the exact caps of 1e4 solve_ivp rates turned to each direction's extreme
    # (reference.body_frame_extremes): 3000 directions and every facet normal of the samples'
    # hull. The broken version (the excess of step 3 dropped) must be caught; the 0.03 rad/s
    # ball over 60 s and the 0.05 one over 30 s were refused before this bound (a rate pad of
    # metres). Measured: 0.02,
    # (2, 120): pad 27.4 mm, miss 15.0 at 30 s; 0.03 over 60 s (3 s steps): 151.8 and 38.2.
    body = RigidBody(np.diag(INERTIA), PAPER_RATE, omega_frame="body", omega_radius=omega_radius)
    ball = GeodesicBall(Rotation.from_rotvec([0.1, -0.2, 0.05]).as_matrix(), 0.17)
    times = np.arange(0.0, horizon + 1.0, step)
    tube = lifted_tube(body, ball, times, GRASP, samples=60, omega_cover=cover)
    assert tube.bound == "local"
    normals = sphere_cover(3000)[0]
    directions = [
        np.concatenate([normals, ConvexHull(tube.points[:, i]).equations[:, :3]])
        for i in range(len(times))
    ]
    extremes = body_frame_extremes(body, ball, GRASP, 10_000, 9, times, directions)
    miss = support_miss(tube, extremes)
    assert np.all(miss <= tube.pad), (miss, tube.pad)
    print(f"pad {tube.pad[-1]:.4f} m, miss {miss[-1]:.4f} m")
    if drop_gap:
        # The same tube with the excess dropped: its samples are the honest tube's (only the
        # pad changes), so the same extremes and the same miss measure it (two thirds of the
        # case's cost, once instead of twice).
        monkeypatch.setattr(refined_rates, "largest_hull_gap", lambda *_: 0.0)
        broken = lifted_tube(body, ball, times, GRASP, samples=60, omega_cover=cover)
        assert np.array_equal(broken.points, tube.points) and np.any(broken.pad < tube.pad)
        assert np.any(miss > broken.pad), (miss, broken.pad)
