"""The gates of the lifted tube's costlier routes (rgocp.reach.lifted: GATE_SAMPLES and others).

Red team rt35 found large pads where ``bound="auto"`` did not try the refined cover: behind the
fixed 2 % gate on fine covers, and beyond ``CAP_MAX_TURN``. The cases here are theirs (the
paper's body, an exact world-frame rate); the truths are solve_ivp motions of
tests/reference.py (rtol 1e-12), half of them on the ball's sphere, plus motions from the holes
between the boundary samples, never rgocp's integrator.
"""

import numpy as np
import pytest
from memo import memoised
from reference import (
    grasp_realisations,
    padded_hull_contains,
    propagate_attitude,
    support_miss,
)
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

import rgocp.reach.lifted as lifted
from rgocp.dynamics import RigidBody
from rgocp.geometry.covers import sphere_cover
from rgocp.geometry.geodesic_ball import GeodesicBall
from rgocp.reach import world_orientation
from rgocp.reach.lifted import (
    CAP_FAST_SWEEP,
    CAP_FAST_TURN,
    CAP_MAX_TURN,
    GATE_RADIUS,
    GATE_SAMPLES,
    GRONWALL_ENOUGH,
    _gronwall_enough,
    lifted_tube,
)

INERTIA = np.array([29.2, 30.0, 38.4])
GRASP = np.array([1.0, 0.0, 0.0])
PAPER_RATE = np.array([0.0, 0.0698, 0.0])


@pytest.fixture(scope="module", autouse=True)
def _shared_routes():
    """The body-rate grid's cells, the refined cover's pad and the boundary curvature once per
    exact argument set in this module (tests/memo.py): a test that rebuilds a tube with one of
    them broken (its honest result changed after the call) gets the honest result of the same
    call without computing it again, and the broken one is then applied to it as before. A
    break of anything before the call changes the arguments and is computed afresh."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(world_orientation, "_split_cells", memoised(world_orientation._split_cells))
        patch.setattr(lifted, "refined_pad", memoised(lifted.refined_pad))
        patch.setattr(lifted, "_curved_boundary_miss", memoised(lifted._curved_boundary_miss))
        yield


def test_the_gate_is_the_fixed_fraction_on_coarse_covers_and_tighter_on_fine_ones():
    # The largest pad the gate keeps, found by bisection on a constant pad: the fixed fraction
    # wherever the cover is no finer than the paper's, never more, and shrinking like the
    # boundary case's c_b^2 / rho (rho / samples) below it.
    def largest(samples, rho):
        low, high = 0.0, 1.0
        for _ in range(60):
            mid = (low + high) / 2
            low, high = (
                (mid, high) if _gronwall_enough(np.full(3, mid), 1.0, samples, rho) else (low, mid)
            )
        return low

    fixed = GRONWALL_ENOUGH
    for samples in (20, 100, GATE_SAMPLES):
        for rho in (GATE_RADIUS, 0.35, 0.5, 1.0):
            assert largest(samples, rho) == pytest.approx(fixed, rel=1e-12)
    for samples in (20, 250, 1000, 4000):
        for rho in (0.01, 0.02, 0.17, 0.5):
            assert largest(samples, rho) <= fixed * (1 + 1e-12)
    assert largest(4 * GATE_SAMPLES, GATE_RADIUS) == pytest.approx(fixed / 4, rel=1e-12)
    assert largest(GATE_SAMPLES, GATE_RADIUS / 2) == pytest.approx(fixed / 2, rel=1e-12)
    assert largest(2 * GATE_SAMPLES, GATE_RADIUS / 4) == pytest.approx(fixed / 8, rel=1e-12)
    # The grasp radius scales it (a pad in metres against |r|).
    assert _gronwall_enough(np.full(3, 0.03), 2.0, GATE_SAMPLES, GATE_RADIUS)
    assert not _gronwall_enough(np.full(3, 0.03), 1.0, GATE_SAMPLES, GATE_RADIUS)


@pytest.mark.parametrize("samples", [250, 1000])
def test_the_paper_s_rows_stay_on_gronwall(monkeypatch, samples):
    # The paper's target at its default samples and at 1000 (hard table rows whose reach must
    # not get slower): neither the body-rate grid nor the boundary curvature is tried.
    def tried(*_args, **_kwargs):
        raise AssertionError("a costlier route was tried")

    monkeypatch.setattr(lifted, "cap_orientation_bounds", tried)
    monkeypatch.setattr(lifted, "_curved_boundary_miss", tried)
    body = RigidBody(np.diag(INERTIA), PAPER_RATE, omega_frame="world")
    ball = GeodesicBall(np.eye(3), 0.17)
    tube = lifted_tube(
        body, ball, np.arange(0.0, 31.0), GRASP, samples=samples, sensitivities="boundary"
    )
    assert tube.orientation_bound == "gronwall"
    assert tube.refined_pad is None


def test_beyond_the_turn_limit_the_grid_is_tried_unsplit_on_small_sweeps_only(monkeypatch):
    # The grid's call recorded and refused (the tube keeps Gronwall's constants, cheaply): at
    # 0.7 rad/s over 30 s (21 rad) and rho 0.02 it is called without the rank-two splits; at
    # rho 0.17 (3.6 rad^2 > CAP_FAST_SWEEP) and past CAP_FAST_TURN it is not called at all.
    from rgocp import InvalidInputError

    calls = []

    def recorded(*_args, split=False, **_kwargs):
        calls.append(split)
        raise InvalidInputError("recorded")

    monkeypatch.setattr(lifted, "cap_orientation_bounds", recorded)
    monkeypatch.setattr(lifted, "refined_pad", lambda *a, **k: pytest.fail("refined cover"))
    monkeypatch.setattr(lifted, "_curved_boundary_miss", lambda *a, **k: None)  # its failure
    body = RigidBody(np.diag(INERTIA), [0.0, 0.7, 0.0], omega_frame="world")
    times = np.arange(0.0, 31.0, 3.0)
    tube = lifted_tube(body, GeodesicBall(np.eye(3), 0.02), times, GRASP, samples=250)
    assert calls == [False] and tube.orientation_bound != "cap_grid"
    with pytest.raises(InvalidInputError, match="raise `samples`"):
        lifted_tube(body, GeodesicBall(np.eye(3), 0.17), times, GRASP, samples=250)
    assert 0.7 * 30 * 0.17 > CAP_FAST_SWEEP and calls == [False]
    longer = np.arange(0.0, 41.0, 4.0)  # 28 rad > CAP_FAST_TURN, 0.28 rad^2 at rho 0.01
    lifted_tube(body, GeodesicBall(np.eye(3), 0.01), longer, GRASP, samples=250)
    assert 0.7 * 40 > CAP_FAST_TURN and 0.7 * 40 * 0.01 <= CAP_FAST_SWEEP and calls == [False]
    # Within CAP_MAX_TURN the splits are asked for as before (rank two not certified there).
    within = np.arange(0.0, 25.0, 3.0)  # 16.8 rad
    lifted_tube(body, GeodesicBall(np.eye(3), 0.02), within, GRASP, samples=250)
    assert 0.7 * 24 <= CAP_MAX_TURN and calls == [False, True]


def _truths(body, ball, samples, times, n, seed):
    """Grasp positions (m, T, 3): ``n`` realisations (half on the ball's sphere) and the
    motions from the holes between the boundary samples (their hull's facet normals on the
    sphere of radius rho, at most ``n / 2``)."""
    points = grasp_realisations(body, ball, GRASP, n, seed, times)
    holes = ConvexHull(sphere_cover(samples)[0]).equations[:, :3]
    holes = ball.radius * holes / np.linalg.norm(holes, axis=1, keepdims=True)
    holes = holes[np.random.default_rng(seed + 1).permutation(len(holes))[: n // 2]]
    R0 = ball.center @ Rotation.from_rotvec(holes).as_matrix()
    R, _ = propagate_attitude(INERTIA, R0, np.einsum("kji,j->ki", R0, body.omega), times)
    return np.concatenate([points, R @ GRASP])


def _contained(tube, truth):
    """The measured miss per time, after checking that no truth leaves the set at any time
    (support function) nor the last target set (exact membership)."""
    miss = support_miss(tube, truth)
    assert np.all(miss <= tube.pad), np.max(miss / tube.pad)
    assert np.all(padded_hull_contains(tube.target_set(-1), truth[:, -1], 1e-12))
    return miss


def _same_samples_miss(broken, tube, miss):
    """The measured miss of ``tube``'s truths for ``broken``, a tube of the same samples
    (checked: the bare hull's miss depends on the samples and the truths alone, not on the
    pad), so measured once."""
    assert np.array_equal(broken.points, tube.points) and np.array_equal(broken.times, tube.times)
    return miss


def _without_gap(monkeypatch):
    """A broken refined cover: its pad without the hull gaps of its step 3 (the cover term
    alone), as if every cover point's image were in the samples' hull."""
    honest = lifted.refined_pad

    def broken(*args, **kwargs):
        out = honest(*args, **kwargs)
        return out._replace(pad=np.where(np.isfinite(out.pad), out.cover_term, np.inf))

    monkeypatch.setattr(lifted, "refined_pad", broken)


def _refined_tightly_and_gaps_needed(monkeypatch, body, ball, times, samples, seed):
    """The tube on the refined cover, every truth inside at every time and its pad within 3x
    their miss at the last time; the same tube without the cover's hull gaps misses some of
    the same truths. Returns the tube."""
    tube = lifted_tube(body, ball, times, GRASP, samples=samples, sensitivities="boundary")
    assert tube.orientation_bound == "refined_cover"
    truth = _truths(body, ball, samples, times, 4_000, seed)
    miss = _contained(tube, truth)
    assert tube.pad[-1] <= 3.0 * miss[-1], (tube.pad[-1], miss[-1])
    _without_gap(monkeypatch)
    broken = lifted_tube(body, ball, times, GRASP, samples=samples, sensitivities="boundary")
    assert np.any(_same_samples_miss(broken, tube, miss) > broken.pad)
    return tube


@pytest.mark.slow
def test_a_fast_spin_beyond_the_turn_limit_is_certified_tightly(monkeypatch):
    # rt35: 0.7 rad/s about the intermediate axis over 30 s (21 rad > CAP_MAX_TURN), rho 0.02,
    # 250 samples: Gronwall's pad 91.8 mm, 83x the bare hull's miss (1.11 mm). The grid
    # without its rank-two splits (0.42 rad^2 <= CAP_FAST_SWEEP) and the refined cover: 1.37
    # mm, within 3x the miss, every truth inside at every time.
    body = RigidBody(np.diag(INERTIA), [0.0, 0.7, 0.0], omega_frame="world")
    ball, times, samples = GeodesicBall(np.eye(3), 0.02), np.arange(0.0, 31.0), 250
    assert CAP_FAST_TURN >= 0.7 * 30 > CAP_MAX_TURN and 0.7 * 30 * 0.02 <= CAP_FAST_SWEEP
    _refined_tightly_and_gaps_needed(monkeypatch, body, ball, times, samples, 3)


@pytest.mark.slow
def test_a_large_ball_with_many_samples_gets_the_refined_cover(monkeypatch):
    # rt35: rho 0.5, the paper's rate, 1000 samples: Gronwall's 15.2 mm (8.4x the miss) was
    # within the fixed 2 % of |r| and kept; the scaled gate (5 mm at 1000 samples) tries the
    # grid and the refined cover: 3.27 mm.
    body = RigidBody(np.diag(INERTIA), PAPER_RATE, omega_frame="world")
    ball, times, samples = GeodesicBall(np.eye(3), 0.5), np.arange(0.0, 31.0), 1000
    tube = _refined_tightly_and_gaps_needed(monkeypatch, body, ball, times, samples, 5)
    assert tube.pad[-1] < GRONWALL_ENOUGH  # behind the fixed gate before


@pytest.mark.slow
def test_a_small_ball_with_many_samples_gets_the_boundary_curvature(monkeypatch):
    # rt35: rho 0.02, 0.3 rad/s over 60 s, 1000 samples: Gronwall's 10.05 mm (31x the miss)
    # was kept; the scaled gate tries the costlier routes, the boundary curvature gives 0.44.
    body = RigidBody(np.diag(INERTIA), [0.0, 0.3, 0.0], omega_frame="world")
    ball, times, samples = GeodesicBall(np.eye(3), 0.02), np.arange(0.0, 61.0), 1000
    tube = lifted_tube(body, ball, times, GRASP, samples=samples, sensitivities="boundary")
    assert tube.orientation_bound == "boundary_curvature"
    truth = _truths(body, ball, samples, times, 4_000, 7)
    miss = _contained(tube, truth)
    assert tube.pad[-1] <= 3.0 * miss[-1], (tube.pad[-1], miss[-1])
    # A boundary case a tenth of the certified one is caught.
    honest = lifted._curved_boundary_miss

    def broken(*args, **kwargs):
        out = honest(*args, **kwargs)
        return None if out is None else out._replace(miss=out.miss / 10)

    monkeypatch.setattr(lifted, "_curved_boundary_miss", broken)
    low = lifted_tube(body, ball, times, GRASP, samples=samples, sensitivities="boundary")
    # Not the same samples: the broken tube takes the dense re-cover (4852 against 1440).
    assert np.any(support_miss(low, truth) > low.pad)


@pytest.mark.slow
def test_a_long_spin_beyond_the_turn_limit_is_certified_tightly():
    # rt35: 0.3 rad/s about the intermediate axis over 80 s (24 rad), rho 0.02, 250 samples:
    # Gronwall's pad 203 mm, 144x the bare hull's miss (1.42 mm); the unsplit grid (0.48
    # rad^2) and the refined cover: 1.78 mm, in about 35 s of CPU (the cover's allowance).
    body = RigidBody(np.diag(INERTIA), [0.0, 0.3, 0.0], omega_frame="world")
    ball, times, samples = GeodesicBall(np.eye(3), 0.02), np.arange(0.0, 81.0), 250
    tube = lifted_tube(body, ball, times, GRASP, samples=samples, sensitivities="boundary")
    assert tube.orientation_bound == "refined_cover"
    miss = _contained(tube, _truths(body, ball, samples, times, 3_000, 9))
    assert tube.pad[-1] <= 3.0 * miss[-1], (tube.pad[-1], miss[-1])


@pytest.mark.slow
def test_a_fast_spin_refused_before_is_certified_and_contains_its_truths():
    # 0.7 rad/s over 30 s at rho 0.1 (2.1 rad^2, the largest sweep CAP_FAST_SWEEP admits):
    # Gronwall refused (1.33 m); the unsplit grid and the refined cover certify 38.5 mm,
    # 8.1x the bare hull's measured 4.76 (above issue 18's 3x: the grid's constants at 2.1
    # rad^2), every truth inside at every time.
    body = RigidBody(np.diag(INERTIA), [0.0, 0.7, 0.0], omega_frame="world")
    ball, times, samples = GeodesicBall(np.eye(3), 0.1), np.arange(0.0, 31.0), 250
    assert 0.7 * 30 * 0.1 <= CAP_FAST_SWEEP
    tube = lifted_tube(body, ball, times, GRASP, samples=samples, sensitivities="boundary")
    assert tube.orientation_bound == "refined_cover" and tube.pad[-1] < 0.05
    miss = _contained(tube, _truths(body, ball, samples, times, 4_000, 11))
    assert miss[-1] > 0


@pytest.mark.slow
@pytest.mark.parametrize("samples", [20, 30])
def test_the_paper_s_few_sample_rows_hold_dense_truths_on_the_refined_cover(monkeypatch, samples):
    """The bench rows "paper, 20 samples" and "paper, 30 samples" (``bound="auto"`` takes the
    refined cover there): the scenario's own tube against 1e4 solve_ivp realisations (half on
    the ball's sphere) and the motions from all 36 (56) holes between the boundary samples,
    inside at every time. Measured (seed 21): miss / pad at most 0.96 (0.93), at 2 s; at 30 s
    the pad is 1.13x (1.20x) the miss. The same tube without the cover's hull gaps misses
    some of the same truths."""
    from rgocp import scenario

    config = scenario.resolve({"target": {"samples": samples}})
    tube, _ = scenario.build(config)
    assert tube.orientation_bound == "refined_cover" and tube.boundary_samples == samples
    body, ball = scenario.target_body(config)
    assert np.array_equal(tube.grasp_point, GRASP)  # the truths' grasp point (_truths)
    assert np.array_equal(body.principal_moments, INERTIA)
    assert np.array_equal(body.omega, PAPER_RATE) and body.omega_frame == "world"
    truth = _truths(body, ball, samples, tube.times, 10_000, 21) + tube.center[None]
    assert len(truth) == 10_000 + 2 * samples - 4  # every hole of the spherical triangulation
    miss = _contained(tube, truth)
    assert tube.pad[-1] <= 3.0 * miss[-1], (tube.pad[-1], miss[-1])
    _without_gap(monkeypatch)
    broken, _ = scenario.build(config)
    assert np.any(_same_samples_miss(broken, tube, miss) > broken.pad)
