"""TargetSet: support, membership and the outer polytope, against dense independent sampling."""

import numpy as np
import pytest
from ocp_reference import unit_sphere
from scipy.spatial import ConvexHull

from rgocp.errors import InvalidInputError
from rgocp.geometry import TargetSet
from rgocp.geometry import target_set as target_set_module


@pytest.fixture(scope="module")
def cloud():
    rng = np.random.default_rng(11)
    return rng.normal(size=(200, 3)) * [0.3, 0.2, 0.1] + [5.0, 0.0, -1.0]


def test_support_is_attained_and_bounds_every_point(cloud):
    target = TargetSet(cloud, 0.01)
    rng = np.random.default_rng(1)
    directions = unit_sphere(500, 3, rng)
    # Points of the set: hull points plus the pad in every direction.
    points = cloud[rng.integers(len(cloud), size=20000)] + 0.01 * unit_sphere(20000, 3, rng)
    h = target.support(directions)
    assert np.all(points @ directions.T <= h + 1e-12)
    # Attained: the farthest vertex pushed by the pad along the direction.
    best = (cloud @ directions.T).max(axis=0) + 0.01
    assert np.allclose(h, best, atol=1e-12)
    # Homogeneous of degree one.
    assert np.allclose(target.support(3 * directions), 3 * h)


def test_vertices_are_the_hull_vertices(cloud):
    target = TargetSet(cloud)
    expected = cloud[ConvexHull(cloud).vertices]
    assert np.array_equal(np.unique(target.vertices, axis=0), np.unique(expected, axis=0))


def test_membership_matches_the_definition(cloud):
    target = TargetSet(cloud, 0.02)
    rng = np.random.default_rng(2)
    queries = cloud.mean(axis=0) + rng.normal(size=(3000, 3)) * 0.4
    hull = ConvexHull(cloud)
    # Distance to the bare hull by the facet planes is a lower bound; the exact test is to the
    # padded set: a point inside the hull is inside; one beyond a facet plane by more than the
    # pad is outside.
    beyond = (queries @ hull.equations[:, :3].T + hull.equations[:, 3]).max(axis=1)
    inside = target.contains(queries)
    assert np.all(inside[beyond <= 0])
    assert not np.any(inside[beyond > 0.02 + 1e-12])


@pytest.mark.parametrize("max_vertices", [8, 32, 128])
def test_outer_polytope_contains_the_set(cloud, max_vertices):
    target = TargetSet(cloud, 0.01)
    outer = target.outer_polytope(max_vertices)
    assert len(outer.vertices) <= max_vertices
    rng = np.random.default_rng(max_vertices)
    boundary = target.vertices[rng.integers(len(target.vertices), size=20000)]
    boundary = boundary + 0.01 * unit_sphere(20000, 3, rng)
    assert np.all(outer.contains(boundary, atol=1e-12))
    # Looser with fewer vertices, and never smaller than the set's own hull of samples.
    assert outer.volume >= ConvexHull(boundary).volume - 1e-12


def test_degenerate_sets_are_allowed():
    point = TargetSet([[1.0, 2.0, 3.0]], 0.5)
    assert point.contains([[1.0, 2.0, 3.4]])[0] and not point.contains([[1.0, 2.0, 3.6]])[0]
    flat = TargetSet([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], 0.0)
    assert flat.contains([[0.5, 0.5, 0.0]])[0] and not flat.contains([[0.5, 0.5, 1e-3]])[0]
    assert len(flat.outer_polytope(8).vertices) <= 8


def test_bad_input_names_the_argument():
    with pytest.raises(InvalidInputError, match="points"):
        TargetSet(np.zeros((0, 3)))
    with pytest.raises(InvalidInputError, match="pad"):
        TargetSet(np.zeros((4, 3)), -1.0)
    with pytest.raises(InvalidInputError, match="max_vertices"):
        TargetSet(np.eye(3)).outer_polytope(3)
    with pytest.raises(InvalidInputError, match="outward"):
        TargetSet(np.eye(3), outward=np.eye(3)[:2])


def test_vertices_are_numpy_unique_rows_and_qhull_vertices():
    """The lexicographic sort stands for np.unique(axis=0): the same rows, the same order, with
    duplicates and a flat set among them; the vertices are Qhull's of those rows."""
    rng = np.random.default_rng(3)
    for trial in range(60):
        points = rng.normal(size=(int(rng.integers(4, 70)), 3)) + np.array([5.5, 0.0, 0.0])
        if trial % 3 == 0:
            points[rng.integers(1, len(points), size=3)] = points[0]  # duplicates
        if trial % 7 == 0:
            points[:, 2] = 0.0  # flat: every distinct point kept
        unique = np.unique(points, axis=0)
        try:
            expected = unique[ConvexHull(unique).vertices]
        except Exception:
            expected = unique
        assert np.array_equal(TargetSet(points).vertices, expected)


def test_outward_directions_certify_sphere_points_and_catch_an_interior_one():
    """On a sphere every point is extreme, certified by its normal: the vertices are all the
    points, in np.unique's order, as Qhull finds them. A point moved inside, or a direction
    that does not single its point out, fails the certificate and Qhull decides."""
    rng = np.random.default_rng(4)
    center = np.array([5.5, 0.0, 0.0])
    cap = unit_sphere(20000, 3, rng)
    cap = cap[cap[:, 0] > 0.97][:50]  # a small cap, as a lifted set's samples
    points = center + cap
    assert target_set_module._all_extreme(points, points - center)
    fast = TargetSet(points, outward=points - center)
    assert np.array_equal(fast.vertices, np.unique(points, axis=0))
    assert np.array_equal(fast.vertices, TargetSet(points).vertices)
    inside = points.copy()
    inside[7] = center + 0.999 * cap[7]  # still extreme? no: behind its neighbours' facet
    assert not target_set_module._all_extreme(inside, inside - center)
    moved = TargetSet(inside, outward=inside - center)
    assert np.array_equal(moved.vertices, TargetSet(inside).vertices)
    hull = np.unique(inside, axis=0)
    assert np.array_equal(moved.vertices, hull[ConvexHull(hull).vertices])
    # A direction that is not its point's: the certificate refuses (Qhull answers instead).
    wrong = points - center
    wrong[3] = -wrong[3]
    assert not target_set_module._all_extreme(points, wrong)
    assert np.array_equal(TargetSet(points, outward=wrong).vertices, fast.vertices)


def test_the_nearest_chord_by_pairs_is_the_k_d_tree_s():
    """The sphere certificate's smallest chord by every pair (up to _PAIRWISE_MAX
    directions) is the k-d tree's nearest-neighbour distance to the bit, on random sets and
    on an online-sized one; beyond the limit the tree answers; a repeated direction gives 0."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(8)
    for count in (2, 58, target_set_module._PAIRWISE_MAX, target_set_module._PAIRWISE_MAX + 1):
        unit = unit_sphere(count, 3, rng)
        tree = float(cKDTree(unit).query(unit, k=2)[0][:, 1].min())
        assert target_set_module._nearest_chord(unit) == tree
    twice = np.vstack([unit[:5], unit[:1]])
    assert target_set_module._nearest_chord(twice) == 0.0


def test_a_large_set_is_never_asked_of_the_k_by_k_certificate(monkeypatch):
    """The K x K certificate stops at _CERTIFIED_MAX points (a dense lifted set of 64521
    points would have needed 33 GB): beyond, the sphere certificate answers for points on a
    sphere about a common centre, Qhull for any others, with Qhull's vertices either way."""
    points = unit_sphere(target_set_module._CERTIFIED_MAX + 1, 3, np.random.default_rng(5))
    expected = TargetSet(points).vertices

    def never(*_):
        raise AssertionError("the K x K certificate was asked about a large set")

    monkeypatch.setattr(target_set_module, "_all_extreme", never)
    assert target_set_module._sphere_extreme(points, points)
    assert np.array_equal(TargetSet(points, outward=points).vertices, expected)
    inside = points.copy()
    inside[7] *= 0.999
    assert not target_set_module._sphere_extreme(inside, inside)
    hull = np.unique(inside, axis=0)
    assert np.array_equal(
        TargetSet(inside, outward=inside).vertices, hull[ConvexHull(hull).vertices]
    )


def test_the_sphere_certificate_holds_on_dense_caps_and_refuses_off_the_sphere():
    """Points on one sphere (a lifted set's grasp positions, about 2000 on a small cap about a
    centre away from the origin) are all extreme, as Qhull finds them too; the certificate
    refuses a point moved inside by 1e-3 of the radius (no longer extreme: Qhull drops it),
    outward directions that do not share a centre, and a repeated direction."""
    rng = np.random.default_rng(8)
    center = np.array([5.5, -1.0, 0.3])
    cap = unit_sphere(200_000, 3, rng)
    cap = 1.3 * cap[cap[:, 0] > 0.98][:5000]
    points = center + cap
    assert target_set_module._sphere_extreme(points, points - center)
    unique = np.unique(points, axis=0)
    assert np.array_equal(unique[ConvexHull(unique).vertices], unique)
    assert np.array_equal(TargetSet(points, outward=points - center).vertices, unique)
    moved = points.copy()
    middle = int(np.argmax(cap[:, 0]))  # not on the cap's rim, which stays extreme
    moved[middle] = center + (1 - 1e-3) * cap[middle]
    assert not target_set_module._sphere_extreme(moved, moved - center)
    kept = np.unique(moved, axis=0)
    assert len(ConvexHull(kept).vertices) == len(kept) - 1
    shifted = points - center
    shifted[5] = 0.5 * shifted[5]  # the same direction, another centre
    assert not target_set_module._sphere_extreme(points, shifted)
    twin = points - center
    twin[3] = 2.0 * twin[4]
    assert not target_set_module._sphere_extreme(points, twin)


def test_a_plain_set_claims_nothing_beyond_its_points_and_pad(cloud):
    """``certificate()`` is what ``result.json`` records as ``target.rows`` (and ``rgocp
    verify`` compares): None for ``hull ⊕ ball``; the per-direction polytope's is its own
    (tests/test_facet_pad.py)."""
    assert TargetSet(cloud, 0.01).certificate() is None
    assert TargetSet(cloud).translated(np.ones(3)).certificate() is None
