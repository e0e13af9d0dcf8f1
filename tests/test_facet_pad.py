"""Per-direction certified pads of the lifted set (rgocp.reach.facet_pad).

Against realisations propagated by scipy's solve_ivp (tests/reference.py, nothing of rgocp),
half of their orientations on the ball's boundary sphere: at every output time each
direction's pad bounds its measured support miss, so every realisation lies in the polytope;
pads a quarter as large are caught; without the per-sample data the pad is the sphere bound
or the uniform pad.
"""

import numpy as np
import pytest
from reference import grasp_realisations
from scipy.spatial import ConvexHull

from rgocp import InvalidInputError
from rgocp.dynamics import RigidBody
from rgocp.geometry.geodesic_ball import GeodesicBall
from rgocp.reach import facet_pad
from rgocp.reach.facet_pad import (
    chosen_target_set,
    direction_pad_set,
    direction_pads,
    directional_sample_miss,
)
from rgocp.reach.lifted import lifted_tube
from rgocp.reach.thinning import thin_tube
from rgocp.verify import _direction_pad_check

INERTIA = np.array([29.2, 30.0, 38.4])
GRASP = np.array([1.0, 0.0, 0.0])
CENTER = np.array([5.5, 0.0, 0.0])
RATE = np.array([0.0, 0.0698, 0.0])  # the paper's, world frame
RHO = 0.17

#: Realisations' integration error (solve_ivp at rtol 1e-12 over 30 s): far below it.
_ROUNDING = 1e-9


def _beyond(points, directions, offsets):
    """How far the points (n, 3) reach beyond the planes ``a.x <= offset`` at most, m."""
    return float(np.max((points @ directions.T).max(axis=0) - offsets))


@pytest.fixture(scope="module")
def paper_few():
    """The paper's target with 60 boundary samples (the boundary case of boundary_curvature,
    below which the refined cover sets the uniform pad, so that a scenario keeps the hull)
    and 1e4 independent realisations at its times."""
    body = RigidBody(np.diag(INERTIA), RATE)
    ball = GeodesicBall(np.eye(3), RHO)
    times = np.arange(0.0, 31.0, 3.0)
    tube = lifted_tube(body, ball, times, GRASP, center=CENTER, samples=60)
    truth = CENTER + grasp_realisations(body, ball, GRASP, 10_000, 3, times)
    return tube, truth


@pytest.mark.slow
def test_every_direction_pad_bounds_its_miss_at_every_time(paper_few):
    tube, truth = paper_few
    assert tube.boundary_curvature is not None  # the per-sample route is the one tested
    gains = []
    for i in range(len(tube.times)):
        out = direction_pad_set(tube, i)
        assert out is not None
        polytope, directions, pads = out
        support = (tube.points[:, i] @ directions.T).max(axis=0)
        miss = (truth[:, i] @ directions.T).max(axis=0) - support
        assert np.all(pads >= miss - _ROUNDING), (i, float(np.max(miss - pads)))
        assert _beyond(truth[:, i], directions, support + pads) <= _ROUNDING
        # The polytope's vertices are those planes' intersection: the same set.
        assert _beyond(polytope.vertices, directions, support + pads) <= 1e-9
        assert np.all(pads <= tube.pad[i] + 1e-15)  # never above the uniform pad
        # A quarter of the pads is caught where the truth leaves the hull at all.
        if np.max(miss) > 1e-6:
            assert _beyond(truth[:, i], directions, support + pads / 4) > 0
        gains.append(float(np.median(pads) / tube.pad[i]))
    # Not all directions pay the worst one's pad (measured: median about 0.75 at 30 s).
    assert min(gains) < 0.9


#: The centre's uncertainty of the Gronwall tube, m: every true grasp point is one of the
#: rigid motion's plus a centre displacement of at most this.
CENTER_RADIUS = 0.01


@pytest.fixture(scope="module")
def gronwall_tube():
    """The paper's target on Gronwall's boundary case (no per-sample data), three times, its
    centre known to :data:`CENTER_RADIUS`."""
    body = RigidBody(np.diag(INERTIA), RATE)
    ball = GeodesicBall(np.eye(3), RHO)
    times = np.array([0.0, 15.0, 30.0])
    return lifted_tube(
        body, ball, times, GRASP, center=CENTER, samples=60, orientation_term="gronwall",
        center_radius=CENTER_RADIUS,
    )  # fmt: skip


def test_without_per_sample_data_the_pad_is_the_sphere_or_the_uniform_pad(gronwall_tube):
    tube = gronwall_tube
    assert tube.boundary_curvature is None
    directions = np.eye(3)
    support = (tube.points[:, -1] @ directions.T).max(axis=0)
    sphere = directions @ CENTER + 1.0 + CENTER_RADIUS - support
    np.testing.assert_allclose(
        direction_pads(tube, directions, -1), np.minimum(sphere, tube.pad[-1]), rtol=0, atol=0
    )
    # The sphere bound against the truth: solve_ivp motions, each moved by the centre's
    # radius along the direction (the worst displacement). Towards a sample's own image the
    # hull reaches the grasp sphere, so the bound is the centre's radius alone and the truth
    # comes within the realisations' spacing of it: a pad without the centre's term (or with
    # it subtracted) is caught by about that radius (mut34: facet_pad's sphere bound).
    body = RigidBody(np.diag(INERTIA), RATE)
    ball = GeodesicBall(np.eye(3), RHO)
    truth = CENTER + grasp_realisations(body, ball, GRASP, 2000, 7, tube.times)
    for i in range(len(tube.times)):
        toward = tube.points[:, i] - tube.center[i]
        toward /= np.linalg.norm(toward, axis=1, keepdims=True)
        pads = direction_pads(tube, toward, i)
        support = (tube.points[:, i] @ toward.T).max(axis=0)
        miss = (truth[:, i] @ toward.T).max(axis=0) + CENTER_RADIUS - support
        assert np.all(pads >= miss - _ROUNDING), (i, float(np.max(miss - pads)))
        assert np.max(miss - (pads - CENTER_RADIUS / 2)) > 0, i  # half the term is caught
    # A scenario keeps the hull with its uniform pad there.
    chosen = chosen_target_set(tube)
    assert chosen.pad == tube.pad[-1]
    np.testing.assert_array_equal(chosen.vertices, tube.target_set(-1).vertices)


@pytest.mark.slow
def test_a_scenario_with_few_samples_keeps_the_refined_hull_and_the_polytope_holds(paper_few):
    tube, truth = paper_few
    chosen = chosen_target_set(tube)
    polytope, _, _ = direction_pad_set(tube, -1)
    # The refined cover, tried wherever the body-rate grid is, sets the uniform pad here below
    # every per-sample term the directions use: the scenario keeps the hull with that pad.
    assert tube.refined_pad is not None and tube.refined_pad[-1] < tube.pad_second[-1]
    assert chosen.pad == tube.pad[-1]
    np.testing.assert_array_equal(chosen.vertices, tube.target_set(-1).vertices)
    hull = ConvexHull(chosen.vertices).equations  # inside hull (+) ball needs these rows
    assert float(np.max(truth[:, -1] @ hull[:, :3].T + hull[:, 3])) <= chosen.pad + _ROUNDING
    # The per-direction polytope, certified too (what a report and `rgocp verify` read: the
    # rows' pads against the realisations' misses, which fails once the pads are a quarter).
    assert polytope.pad == 0.0
    planes = ConvexHull(polytope.vertices).equations  # the polytope's own facets
    assert float(np.max(truth[:, -1] @ planes[:, :3].T + planes[:, 3])) <= _ROUNDING
    assert "per-direction polytope" in polytope.summary()
    assert polytope.certificate()["largest_pad_m"] <= tube.pad_second[-1]
    check = _direction_pad_check(polytope, truth[:, -1])
    assert check.ok and check.value <= 0.0
    polytope.direction_pads = polytope.direction_pads / 4
    assert not _direction_pad_check(polytope, truth[:, -1]).ok


@pytest.fixture(scope="module")
def paper_two_times():
    """The paper's target with 60 boundary samples at 0 and 30 s (per-sample data, 0.3 s)."""
    body = RigidBody(np.diag(INERTIA), RATE)
    ball = GeodesicBall(np.eye(3), RHO)
    return lifted_tube(body, ball, np.array([0.0, 30.0]), GRASP, center=CENTER, samples=60)


def test_a_thinned_tube_takes_the_sphere_or_the_uniform_pad(paper_two_times):
    """A thinned tube keeps its per-sample boundary data, but its points are no longer the
    samples the data belong to: step 3 does not apply (the module docstring, "Where it
    fails"), and every direction's pad is the sphere bound or the thinned uniform pad, which
    hold independent realisations (mut34: with the thinned tube let into step 3 the samples'
    misses were paired with other points)."""
    body = RigidBody(np.diag(INERTIA), RATE)
    ball = GeodesicBall(np.eye(3), RHO)
    thin = thin_tube(paper_two_times, 66)
    assert thin.boundary_curvature is not None and thin.vertex_excess is not None  # the case
    truth = CENTER + grasp_realisations(body, ball, GRASP, 2000, 9, thin.times)
    for i in range(len(thin.times)):
        _, directions, pads = direction_pad_set(thin, i)
        support = (thin.points[:, i] @ directions.T).max(axis=0)
        sphere = directions @ CENTER + 1.0 - support
        np.testing.assert_array_equal(pads, np.maximum(np.minimum(sphere, thin.pad[i]), 0.0))
        miss = (truth[:, i] @ directions.T).max(axis=0) - support
        assert np.all(pads >= miss - _ROUNDING), (i, float(np.max(miss - pads)))


def test_each_pairs_own_miss_is_its_own_whatever_pairs_come_with_it(paper_two_times):
    """Step 3's ``b_k(a)`` of a (sample, direction) pair depends on that pair alone: computed
    with the pairs in reverse order, or beyond one chunk, each pair's value is the same, finite
    and non-negative (mut34: a chunk loop from 1 left the first pair's value uninitialised)."""
    curvature = paper_two_times.boundary_curvature
    rng = np.random.default_rng(4)
    n = facet_pad._CHUNK + 5  # two chunks
    samples = rng.integers(0, len(curvature.cell_arcs), n)
    directions = rng.normal(size=(n, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    forward = directional_sample_miss(curvature, samples, directions, 1)
    backward = directional_sample_miss(curvature, samples[::-1], directions[::-1], 1)
    assert np.all(np.isfinite(forward)) and np.all(forward >= 0)
    np.testing.assert_array_equal(forward, backward[::-1])


def test_bad_time_index_names_the_argument(gronwall_tube):
    with pytest.raises(InvalidInputError, match="index"):
        direction_pad_set(gronwall_tube, 99)
    with pytest.raises(InvalidInputError, match="sphere_directions"):
        direction_pad_set(gronwall_tube, -1, 2)


def test_the_inertia_grids_union_keeps_no_members_boundary_case(monkeypatch):
    """Where the inertia box refuses, the tube is the union of a grid of inertias' tubes with
    the worst member's fields: its per-sample boundary case is not the union's (rt-tube33:
    facet_pad paired it with the last member's boundary points, 16 mm apart), so the union
    carries none and a scenario gets the hull with its uniform pad."""
    from rgocp.reach import lifted

    members, own = [], lifted.lifted_tube

    def refusing_box(*args, **kwargs):
        if kwargs.get("_inertia_cell") is not None:
            raise InvalidInputError("the box refused (forced)")
        members.append(own(*args, **kwargs))
        return members[-1]

    monkeypatch.setattr(lifted, "lifted_tube", refusing_box)
    body = RigidBody(np.diag(INERTIA), RATE)
    ball = GeodesicBall(np.eye(3), RHO)
    union = own(
        body, ball, np.arange(0.0, 31.0, 10.0), GRASP, samples=20, inertia_tolerance=0.05,
        inertia_grid=2,
    )  # fmt: skip
    assert union.inertia_grid == len(members) > 1
    assert all(m.boundary_curvature is not None for m in members)  # the case that mattered
    assert union.boundary_curvature is None
    assert chosen_target_set(union).pad == union.pad[-1]


def test_on_the_refined_cover_the_pads_hold_and_a_scenario_keeps_the_hull():
    """With 20 boundary samples the refined cover (rgocp.reach.refined_cover) sets the uniform
    pad, below ``pad_second``: the directions' pads must take the rest of the pad beyond the
    refined orientation pad (from ``pad_second`` they were 3.8 mm under the truth at 0 s), and
    a scenario keeps the hull, which the polytope no longer beats."""
    body = RigidBody(np.diag(INERTIA), RATE)
    ball = GeodesicBall(np.eye(3), RHO)
    times = np.array([0.0, 15.0, 30.0])
    tube = lifted_tube(body, ball, times, GRASP, center=CENTER, samples=20)
    assert tube.refined_pad is not None and np.all(tube.refined_pad < tube.pad_second)
    truth = CENTER + grasp_realisations(body, ball, GRASP, 4000, 5, times)
    for i in range(len(times)):
        _, directions, pads = direction_pad_set(tube, i)
        support = (tube.points[:, i] @ directions.T).max(axis=0)
        miss = (truth[:, i] @ directions.T).max(axis=0) - support
        assert np.all(pads >= miss - _ROUNDING), (i, float(np.max(miss - pads)))
    chosen = chosen_target_set(tube)
    assert chosen.pad == tube.pad[-1]
