"""The thinned lifted set (rgocp.reach.thinning): exact excess, containment of the truth."""

import dataclasses
from fractions import Fraction

import numpy as np
import pytest
import qpsolvers
from reference import grasp_realisations, support_miss
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from rgocp import scenario as scenarios
from rgocp.errors import InvalidInputError
from rgocp.reach import thin_dense_tube, thin_tube
from rgocp.reach.thinning import MAX_GROWTH, MAX_REBUILDS, PAD_OVER_MISS, hull_excess


def _hull_distance(y, V):
    """Distance from ``y`` to ``hull(V)`` by a QP over the convex weights (qpsolvers, Clarabel)."""
    m = len(V)
    centre = V.mean(axis=0)  # translated: the same distance, better conditioned
    V, y = V - centre, y - centre
    lam = qpsolvers.solve_qp(
        V @ V.T,
        -V @ y,
        A=np.ones((1, m)),
        b=np.ones(1),
        lb=np.zeros(m),
        solver="clarabel",
        tol_gap_abs=1e-13,
        tol_gap_rel=1e-13,
        tol_feas=1e-13,
    )
    lam = np.clip(lam, 0.0, None)
    return float(np.linalg.norm(V.T @ (lam / lam.sum()) - y))


def test_hull_excess_is_the_exact_distance_outside_and_zero_inside():
    rng = np.random.default_rng(3)
    V = rng.normal(size=(30, 3))
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    # Points inside, just outside, far outside and near edges and corners of the hull.
    q = rng.normal(size=(240, 3))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    scale = rng.choice([0.3, 0.9, 1.0, 1.02, 1.3], size=(240, 1))
    q *= scale
    q[:30] = V * 1.01 + 1e-3 * rng.normal(size=(30, 3))
    excess = hull_excess(q, V)
    truth = np.array([_hull_distance(y, V) for y in q])
    assert np.all(excess >= truth - 1e-9)  # an upper bound everywhere
    assert np.max(np.abs(excess - truth)) < 1e-7  # and the distance itself
    assert np.sum(truth > 1e-6) > 100  # many points were outside
    # Deep inside (the hull of 30 such points holds the ball of radius 0.3): exactly 0.
    deep = scale[30:, 0] == 0.3
    assert deep.sum() > 20 and np.all(excess[30:][deep] == 0)


def test_hull_excess_is_exact_where_the_most_violated_facet_is_not_the_nearest(paper_tube):
    # The paper's samples at t = 0 against the hull of the 40 kept for T_f: a flat cap of
    # nearly coplanar facets, where for some points the nearest point of the hull lies on an
    # edge of facets other than the most violated one (the most violated facet's triangle is
    # then over 10 mm farther), so the least over the other triangles decides.
    kept = thin_tube(paper_tube, 40).points[:, 0]
    q = paper_tube.points[:, 0]
    excess = hull_excess(q, kept)
    truth = np.array([_hull_distance(y, kept) for y in q])
    # The QP's distance is good to about 5e-7 m (its gap tolerance 1e-13 on d^2 / 2): it puts
    # the kept points themselves up to 2e-7 m off their own hull.
    assert np.max(np.abs(excess - truth)) < 1e-6
    hull = ConvexHull(kept)
    violation = (q @ hull.equations[:, :3].T + hull.equations[:, 3]).max(axis=1)
    assert np.max(truth - violation) > 1e-3  # nearest points off the most violated plane


def _plane_distance_squared(q, A, B, C):
    """Exact squared distance from ``q`` to the plane of ``A, B, C`` (floats read exactly)."""
    q, A, B, C = ([Fraction(float(x)) for x in p] for p in (q, A, B, C))
    ab = [b - a for a, b in zip(A, B, strict=True)]
    ac = [c - a for a, c in zip(A, C, strict=True)]
    n = [
        ab[1] * ac[2] - ab[2] * ac[1],
        ab[2] * ac[0] - ab[0] * ac[2],
        ab[0] * ac[1] - ab[1] * ac[0],
    ]
    aq = [x - a for a, x in zip(A, q, strict=True)]
    return sum(x * m for x, m in zip(aq, n, strict=True)) ** 2 / sum(m * m for m in n)


@pytest.mark.parametrize("thin, offset", [(0.3, 0.0), (0.3, 1e3), (1e-13, 0.0), (1e-10, 1e3)])
def test_hull_excess_is_never_below_the_exact_distance_beyond_a_facet(thin, offset):
    # A facet ABC (a sliver for small `thin`: C that close to the segment AB) and points just
    # outside it. The hull lies behind the facet's plane, so the exact distance to that plane,
    # in rational arithmetic, bounds the distance to the hull from below. A sliver's plane
    # distance in floating point falls short of it by up to 2e-5 m (a review's case); the
    # rounding of |q - p| is what the allowance covers (0 allowance fails here).
    rng = np.random.default_rng(5)
    below = []
    for _ in range(40):
        R = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
        A, B = np.array([-1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
        C = np.array([rng.uniform(-0.9, 0.9), -2 * thin, 0.0])
        V = np.array([A, B, C, [0, 0.5, 1.0], [0.2, 0.8, 0.9], [-0.3, 0.6, 0.7]]) @ R.T + offset
        outward = -R[:, 2]
        p = rng.dirichlet([1, 1, 1], size=6) @ V[:3]
        q = p + np.array([1e-9, 1e-6, 1e-4, 1e-2, 0.1, 0.3])[:, None] * outward
        excess = hull_excess(q, V)
        below += [
            Fraction(float(e)) ** 2 < _plane_distance_squared(y, *V[:3])
            for e, y in zip(excess, q, strict=True)
        ]
    assert len(below) == 240 and not any(below)


def test_thinned_tube_keeps_its_samples_within_the_excess(paper_tube):
    thinned = thin_tube(paper_tube, 25)
    assert thinned.points.shape == (25, len(paper_tube.times), 3)
    assert np.allclose(thinned.pad, paper_tube.pad + thinned.vertex_excess)
    dense, kept = paper_tube.points[:, -1], thinned.points[:, -1]
    distances = np.array([_hull_distance(y, kept) for y in dense])
    excess = thinned.vertex_excess[-1]
    assert distances.max() <= excess + 1e-7
    assert distances.max() >= excess - 1e-6  # the excess is attained: no slack in it
    # The kept points are samples of the dense tube, the same ones at every time.
    rows = [np.flatnonzero(np.all(dense == p, axis=1)) for p in kept]
    assert all(len(r) == 1 for r in rows)
    index = [int(r[0]) for r in rows]
    assert np.array_equal(thinned.points, paper_tube.points[index])


@pytest.mark.parametrize("count", [25, 40, 60])
def test_thinning_inserts_the_farthest_sample_each_time(paper_tube, count):
    # Farthest-point insertion computed plainly, every sample's distance at every insertion:
    # the tube's lazy insertion (stale distances as bounds) keeps the same samples in order.
    final = paper_tube.points[:, -1]
    kept = thin_tube(paper_tube, count).points[:, -1]
    order = [int(np.flatnonzero(np.all(final == p, axis=1))[0]) for p in kept]
    chosen = order[:4]  # the start (four extreme points) is not what is tested here
    while len(chosen) < count:
        distance = hull_excess(final, final[chosen])
        distance[chosen] = -1.0
        chosen.append(int(np.argmax(distance)))
    assert chosen == order


@pytest.mark.parametrize(("vertices", "samples"), [(20, 250), (25, 250), (40, 250), (40, 1000)])
def test_thinned_paper_sets_contain_independent_realisations(paper_scenario, vertices, samples):
    """The bench rows "paper, 20 / 25 / 40 vertices" and "paper, 40 vertices of 1000 samples"
    against 1e4 of the test's own solve_ivp motions (half on the ball's sphere), at every time:
    inside the thinned hull + pad. Measured (seed 11): miss / pad at most 0.87, 0.85, 0.93 and
    0.93 (at ``t = 0``), so a halved pad is caught; the miss exceeds ``pad - excess`` at some
    time (dropping the excess is caught) and the excess at ``T_f`` (1.07, 1.01, 1.03 and 1.01
    of it: step 3, the excess bounds the miss). The dense tube is rebuilt (250 -> 477 samples)
    only for 40 of 250, until the dense pad is at most twice the excess (thin_dense_tube steps 1
    to 4), so the pad stays within 3x the miss: 2.07, 2.36, 2.31 and 1.71 here."""
    config = scenarios.load("paper")
    config["target"].update(vertices=vertices, samples=samples)
    tube, problem = scenarios.build(config)
    rebuilt = (vertices, samples) == (40, 250)
    assert (tube.boundary_samples > samples) is rebuilt
    assert len(problem.target.vertices) == vertices
    assert problem.target.pad == pytest.approx(tube.pad[-1])
    assert "thinned" in tube.summary()
    assert tube.certificate()["vertex_excess_m"] == pytest.approx(tube.vertex_excess[-1])
    excess = tube.vertex_excess
    assert tube.pad[-1] - excess[-1] <= (PAD_OVER_MISS - 1) * excess[-1]  # step 4's rule
    body, ball = scenarios.target_body(paper_scenario)
    truth = grasp_realisations(body, ball, tube.grasp_point, 10_000, 11, tube.times)
    miss = support_miss(tube, truth + tube.center[None])
    assert np.all(miss <= tube.pad), (miss / tube.pad).max()  # the certificate, at every time
    assert np.max(miss / tube.pad) > 0.5  # a halved pad is caught
    # Neither term alone is enough: the oracle sees the dense pad's share at the end, and the
    # excess at some time (early, where the samples kept for T_f sit worst).
    assert np.any(miss > tube.pad - excess)
    assert miss[-1] >= excess[-1] - 1e-6  # step 3: the excess bounds the miss
    assert tube.pad[-1] <= PAD_OVER_MISS * miss[-1]  # the aim


def test_thinning_leaves_small_or_flat_tubes_unchanged(paper_tube):
    assert thin_tube(paper_tube, len(paper_tube.points)) is paper_tube
    flat = paper_tube.points.copy()
    flat[..., 2] = 0.0
    flat_tube = dataclasses.replace(paper_tube, points=flat)
    assert thin_tube(flat_tube, 25) is flat_tube


@pytest.mark.parametrize("value", [3, "some", True, 2.5])
def test_bad_vertex_counts_name_the_key(value):
    config = scenarios.load("paper")
    config["target"]["vertices"] = value
    with pytest.raises(InvalidInputError, match=r"target\.vertices"):
        scenarios.build(config)


def test_vertices_only_for_the_lifted_set():
    config = scenarios.load("paper")
    config["target"].update(vertices=25, enclosure="prism")
    with pytest.raises(InvalidInputError, match=r"target\.vertices"):
        scenarios.build(config)


def test_thin_tube_checks_its_vertex_count(paper_tube):
    with pytest.raises(InvalidInputError, match=r"`vertices`.*>= 4"):
        thin_tube(paper_tube, 3)
    assert len(thin_tube(paper_tube, 4).points) == 4  # the least it takes


@pytest.mark.parametrize("over", [0.0, 1.9, 2.1])
def test_sets_within_the_rule_keep_the_samples_given(paper_tube, over):
    # 25 vertices: excess 3.9 mm, dense pad 5.45 <= 2 x 3.9: one tube, the one asked for. A
    # dense pad raised to `over` times the excess: a rebuild exactly where it passes 2x.
    built = []
    excess = thin_tube(paper_tube, 25).vertex_excess[-1]
    pad = paper_tube.pad + (over * excess - paper_tube.pad[-1] if over else 0.0)
    tube = dataclasses.replace(paper_tube, pad=pad)

    def build(samples):
        built.append(samples)
        return tube

    thinned = thin_dense_tube(build, 250, 25)
    assert len(built) == (2 if over > PAD_OVER_MISS - 1 else 1) and built[0] == 250
    reference = thin_tube(tube, 25)
    assert np.array_equal(thinned.points, reference.points)
    assert np.array_equal(thinned.pad, reference.pad)


def _dense_pads(paper_tube, pad_at, built):
    """A build whose dense pad at every time is ``pad_at(samples)``, m (the paper's points)."""

    def build(samples):
        built.append(samples)
        return dataclasses.replace(paper_tube, pad=np.full(len(paper_tube.times), pad_at(samples)))

    return build


def test_denser_tubes_stop_where_the_pad_does_not_follow_the_samples(paper_tube):
    # 5 mm over the samples and 20 mm that no sample count lowers (an inertia box's, say):
    # 25 mm at 250, 22.5 at 500 where one over the samples predicts 12.5, less than half the
    # fall: one rebuild, and the smaller thinned pad (the rebuild's) kept, certified by step 1.
    built = []
    build = _dense_pads(paper_tube, lambda s: 5e-3 * 250 / s + 0.02, built)
    thinned = thin_dense_tube(build, 250, 40)
    assert built == [250, MAX_GROWTH * 250]
    assert thinned.pad[-1] == pytest.approx(0.0225 + thinned.vertex_excess[-1])
    # A denser tube with a larger pad (20 -> 21 mm): it stops there and keeps the first.
    built = []
    thinned = thin_dense_tube(
        _dense_pads(paper_tube, lambda s: 0.02 + 1e-3 * (s > 250), built), 250, 40
    )
    assert built == [250, MAX_GROWTH * 250]
    assert thinned.pad[-1] == pytest.approx(0.02 + thinned.vertex_excess[-1])


def test_denser_tubes_are_bounded_in_number_and_growth(paper_tube):
    # 40 mm over the samples and 5 mm not: each rebuild falls as predicted but never meets
    # the rule (10 mm at 2000 samples against twice the excess, 2.9 mm). The rule's next count
    # (3934 samples from 250) is held to MAX_GROWTH times the one before, MAX_REBUILDS times.
    built = []
    build = _dense_pads(paper_tube, lambda s: 0.04 * 250 / s + 5e-3, built)
    thinned = thin_dense_tube(build, 250, 40)
    assert len(built) == MAX_REBUILDS + 1
    assert built == [250 * MAX_GROWTH**k for k in range(MAX_REBUILDS + 1)]
    assert thinned.pad[-1] == pytest.approx(
        0.04 * 250 / built[-1] + 5e-3 + thinned.vertex_excess[-1]
    )


def test_thin_dense_tube_checks_its_counts(paper_tube):
    with pytest.raises(InvalidInputError, match=r"`vertices`.*>= 4"):
        thin_dense_tube(lambda s: paper_tube, 250, 3)
    with pytest.raises(InvalidInputError, match=r"`samples`.*>= 1"):
        thin_dense_tube(lambda s: paper_tube, 0, 40)
