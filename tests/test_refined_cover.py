"""The pad of a finer propagated cover against the samples' hull (rgocp.reach.refined_cover).

Reference motions come from scipy's solve_ivp (tests/reference.py) and exact distances to a
hull from a conic program (cvxpy, Clarabel), nothing of rgocp's integrator or gap search.
"""

import cvxpy as cp
import numpy as np
from reference import propagate_attitude, random_tangent_ball, support_miss
from scipy.optimize import nnls
from scipy.spatial import ConvexHull, cKDTree
from scipy.spatial.transform import Rotation

from rgocp.dynamics import RigidBody
from rgocp.dynamics.integration_error import ALLOWANCE_FLOOR
from rgocp.geometry import so3
from rgocp.geometry.covers import ball_cover
from rgocp.reach.attitude_bounds import variation_bounds
from rgocp.reach.refined_cover import cover_miss, hull_gaps, largest_hull_gap, refined_pad

INERTIA = np.array([29.2, 30.0, 38.4])
GRASP = np.array([1.0, 0.0, 0.0])
FAST = np.array([0.0, 0.3, 0.0])


def _exact_distance(vertices, q):
    """Distance of ``q`` to ``hull(vertices)``: min |V^T lam - q| over the simplex."""
    lam = cp.Variable(len(vertices), nonneg=True)
    problem = cp.Problem(cp.Minimize(cp.norm(vertices.T @ lam - q)), [cp.sum(lam) == 1])
    problem.solve(solver="CLARABEL", tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11)
    return problem.value


def _cap(rng, n, angle):
    """Points of the unit sphere within ``angle`` of the pole (n, 3), as grasp images are."""
    d = rng.normal(size=(n, 3))
    d[:, 2] = 0.0
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    a = angle * np.sqrt(rng.random(n))
    return np.cos(a)[:, None] * np.array([0.0, 0.0, 1.0]) + np.sin(a)[:, None] * d


def test_the_gaps_bound_the_exact_distances_to_the_hull_and_the_largest_is_attained():
    rng = np.random.default_rng(3)
    vertices, queries = _cap(rng, 200, 0.3), _cap(rng, 3000, 0.3)
    local = hull_gaps(vertices, queries)
    largest = largest_hull_gap(vertices, queries)
    # A lower bound of every distance, independent of the gap search: the facet planes.
    planes = ConvexHull(vertices).equations
    lower = (queries @ planes[:, :3].T + planes[:, 3]).max(axis=1)
    assert largest >= lower.max() - 1e-12
    chosen = np.unique(np.concatenate([np.argsort(local)[-12:], np.argsort(lower)[-12:]]))
    exact = np.array([_exact_distance(vertices, queries[j]) for j in chosen])
    assert np.all(local[chosen] >= exact - 1e-9), np.min(local[chosen] - exact)
    # ... and is the exact distance where the nearest facet is incident to the nearest vertex,
    # as for most queries on a cap (a local bound that is always infinite is caught; mut34).
    assert np.mean(np.abs(local[chosen] - exact) <= 1e-9) > 0.5
    assert largest >= exact.max() - 1e-9
    # Attained (an exact distance at one query), so a gap 1 % smaller is caught.
    assert largest <= exact.max() + 1e-9
    assert 0.99 * largest < exact.max()


def _distance_below(vertices, q):
    """A lower bound of the distance of ``q`` outside ``hull(vertices)``: ``a.q - h(a)`` with
    ``a`` towards ``q`` from an approximate projection (scipy's NNLS, the simplex weighted in)."""
    weight = 1e3
    A = np.vstack([vertices.T, weight * np.ones(len(vertices))])
    lam, _ = nnls(A, np.append(q, weight))
    a = q - vertices.T @ lam / lam.sum()
    a /= np.linalg.norm(a)
    return a @ q - (vertices @ a).max()


def test_the_refined_pad_holds_independent_motions_and_its_cover_term_bounds_the_cover_s_miss():
    # 0.3 rad/s about the intermediate axis, 8 s, Gronwall's global constants (valid on the
    # whole ball). The samples: a coarse ball cover, propagated by rgocp; the truth: 1500
    # solve_ivp realisations, half on the sphere, and the finer cover's own motions.
    body = RigidBody(np.diag(INERTIA), FAST, omega_frame="world")
    rho, times = 0.17, np.arange(0.0, 9.0, 1.0)
    unit, _ = ball_cover(2, [12, 60])
    R0 = so3._exp(rho * unit)
    rates = body._initial_body_rates(R0, np.zeros((len(R0), 3)))
    images = body._turned_points(R0, rates, times, GRASP)
    l_1, k_1 = variation_bounds(INERTIA, 0.3, times, "world", float(INERTIA.max() * 0.3))
    constants = (l_1, l_1, k_1 + l_1 * l_1)  # |r| = 1: L_f = |r| L_1, H = |r| K_1 + L_P L_f
    rank_two = np.zeros(len(times), bool)
    cover = (6, 300)
    result = refined_pad(
        body, np.eye(3), rho, times, GRASP, images, constants, rank_two, cover=cover
    )
    fine = rho * cover_miss(*cover, rho, 1.0, *constants, rank_two)[0]
    n = 1500
    xi = np.concatenate([random_tangent_ball(n, rho, np.random.default_rng(5)), fine])
    R0 = Rotation.from_rotvec(xi).as_matrix()
    R, _ = propagate_attitude(INERTIA, R0, np.einsum("kji,j->ki", R0, FAST), times)
    truth = R @ GRASP
    samples = type("Samples", (), {"times": times, "points": images})
    miss = support_miss(samples, truth)
    assert np.all(miss <= result.pad), (miss, result.pad)
    assert np.all(miss > 0)
    # The gap is attained by the finer cover's own (independent) motions: 1 % below is caught
    # (lower bounds of their distances to the hull, the 10 farthest by the facet planes).
    for i in range(1, len(times)):
        planes = ConvexHull(images[:, i]).equations
        own = truth[n:, i]
        far = np.argsort((own @ planes[:, :3].T + planes[:, 3]).max(axis=1))[-10:]
        below = max(_distance_below(images[:, i], own[j]) for j in far)
        assert below <= result.gap[i] + 1e-9, i
        assert below > 0.99 * result.gap[i], (i, below, result.gap[i])
    # The cover term bounds how far the cover's own hull misses the realisations, for this
    # cover and a coarser one (its own solve_ivp motions; half of it is caught at 0 s, where
    # the measured miss is 0.55 of it); the measured misses shrink by about the square of the
    # chords' ratio, the claimed order (3.8; measured 2.9 to 5.7 over the times, where a first
    # order would give the root, 1.9).
    coarse_unit, coarse_chord, _, coarse_term = cover_miss(3, 80, rho, 1.0, *constants, rank_two)
    R1 = Rotation.from_rotvec(rho * coarse_unit).as_matrix()
    R, _ = propagate_attitude(INERTIA, R1, np.einsum("kji,j->ki", R1, FAST), times)
    measured = {}
    for name, points in (("fine", truth[n:]), ("coarse", R @ GRASP)):
        cover_hull = type("Cover", (), {"times": times, "points": points})
        measured[name] = support_miss(cover_hull, truth[:n])
    assert np.all(measured["fine"] <= result.cover_term), (measured["fine"], result.cover_term)
    assert np.any(measured["fine"] > result.cover_term / 2)
    assert np.all(measured["coarse"] <= coarse_term), (measured["coarse"], coarse_term)
    ratio = (coarse_chord / result.chord) ** 2
    shrink = measured["coarse"][1:] / measured["fine"][1:]
    print(
        "ratio",
        ratio,
        "shrink",
        shrink,
        "fine",
        measured["fine"],
        result.cover_term,
        "coarse",
        measured["coarse"],
        coarse_term,
    )
    assert np.all(shrink > np.sqrt(ratio)), (shrink, ratio)


def test_the_cover_term_bounds_the_miss_of_maps_with_exact_constants():
    """Step 2 on maps whose constants are exact, against the cover's exact distances (scipy's
    cKDTree): a maximiser in the deepest hole of the ball is missed by ``H d^2 / 2`` on a bowl
    (the interior case) and by ``L d`` on a cone (the first-order case, ``H`` infinite), ``d``
    its distance to the cover; the terms come within 4 % of those misses, so a term 5 % smaller
    is caught (mut34: the interior case had no test that its boundary case did not hide)."""
    rho, cover, one, no = 0.17, (2, 1000), np.ones(1), np.zeros(1, bool)
    unit, _, delta, _ = cover_miss(*cover, rho, 1.0, one, one, one, no)
    rng = np.random.default_rng(1)
    x = random_tangent_ball(100_000, rho, rng)
    distance, _ = cKDTree(rho * unit).query(x)
    star, d = x[np.argmax(distance)], float(distance.max())
    assert d <= delta  # the certified covering radius (its own claim)
    # The bowl a.f = -H |x - x*|^2 / 2 along a = e_1: |D^2 f[v, v]| = H |v|^2, |Df| <= H (rho +
    # |x*|); its maximiser x* is interior, where the boundary case does not apply.
    H, size = 3.0, 1.0
    L_f = H * (rho + np.linalg.norm(star))
    term = cover_miss(*cover, rho, size, one * L_f / size, one * L_f, one * H, no)[3][0]
    assert H * d**2 / 2 <= term < H * d**2 / 2 / 0.95
    # The cone a.f = -L |x - x*| (not twice differentiable: H = inf), |r| = 2: the first-order
    # term |r| L_P delta with L_P = L / |r|.
    L, size = 10.0, 2.0
    term = cover_miss(*cover, rho, size, one * L / size, one * L, one * np.inf, no)[3][0]
    assert L * d <= term < L * d / 0.95
    # Where rank two is certified the interior case is |r| (L_P delta)^2 / 2 (step 2; an exact
    # rank-two map, |r| Rot(L_P x) e_3, comes to 0.06 of it only: its image moves in two of the
    # three directions, so no map realises it and the derivation is the oracle): with a small
    # H and the boundary case below it, the term is that case.
    L_P, size, H = 2.0, 1.5, 0.01
    yes = np.ones(1, bool)
    term = cover_miss(*cover, rho, size, one * L_P, one * 1e-3, one * H, yes)[3][0]
    np.testing.assert_allclose(term, size * (L_P * delta) ** 2 / 2, rtol=1e-12)


def test_the_largest_gap_reaches_a_far_query_behind_many_loose_local_bounds():
    """A tetrahedron with a wide top face and its apex below the face's middle: queries just
    above the middle have the apex as their nearest vertex, whose facets are the slanted
    ones, so their local bounds (about 1 m) are loose against their distance (0.1 m); queries
    beyond a corner are out by their offset with tight local bounds. The largest gap is the
    farthest query's exact distance (Clarabel's) wherever it ranks among the loose ones: first
    (2 m out), after them (0.5 m out), or at a block's start followed by a close one (0.05 m
    out); mut34: a search that stopped after one block's worth of starts, skipped the
    largest local bound, or tested a block's second query for the stop, answered less."""
    corners = np.array([[10.0, 0.0, 0.0], [-5.0, 8.66, 0.0], [-5.0, -8.66, 0.0], [0, 0, -1.0]])
    outward = corners[:3] / np.linalg.norm(corners[:3], axis=1, keepdims=True)
    rng = np.random.default_rng(2)
    above = np.column_stack([rng.uniform(-0.5, 0.5, size=(100, 2)), np.full(100, 0.1)])
    cases = (  # (queries, the farthest one's offset)
        (np.vstack([above, corners[0] + 0.5 * outward[0]]), 0.5),
        (
            np.vstack([above[:32], corners[0] + 0.5 * outward[0], corners[2] + 0.05 * outward[2]]),
            0.5,
        ),
        (np.vstack([above[:10], corners[1] + 2.0 * outward[1]]), 2.0),
    )
    for queries, offset in cases:
        local = hull_gaps(corners, queries)
        assert np.all(local[: len(above[:10])] > 0.9)  # the case: loose bounds
        far = int(np.argmax([_exact_distance(corners, q) for q in queries[-2:]])) - 2
        exact = _exact_distance(corners, queries[far])
        np.testing.assert_allclose(exact, offset, atol=1e-8)
        assert _exact_distance(corners, queries[0]) < offset
        assert exact - 1e-9 <= largest_hull_gap(corners, queries) <= exact + 1e-9, offset


def _dense_hull_coarse_ladders(monkeypatch):
    """Step 5's case: a dense sample hull (5 shells, 700 samples) of the fast world-frame
    tumble over 8 s, with small ladders set so that the default cover's term exceeds the gap
    at the last time (the code path is the default one). Returns the module, the body, rho,
    the times, the samples' images (K, T, 3) and step 7's constants."""
    from rgocp.reach import refined_cover

    monkeypatch.setattr(refined_cover, "LADDER", ((2, 40),))
    monkeypatch.setattr(refined_cover, "FINE_LADDER", ((5, 250), (8, 700), (12, 2000)))
    body = RigidBody(np.diag(INERTIA), FAST, omega_frame="world")
    rho, times = 0.17, np.arange(0.0, 9.0, 2.0)
    unit, _ = ball_cover(5, [20, 60, 120, 200, 300])
    R0 = so3._exp(rho * unit)
    rates = body._initial_body_rates(R0, np.zeros((len(R0), 3)))
    images = body._turned_points(R0, rates, times, GRASP)
    l_1, k_1 = variation_bounds(INERTIA, 0.3, times, "world", float(INERTIA.max() * 0.3))
    return refined_cover, body, rho, times, images, (l_1, l_1, k_1 + l_1 * l_1)


def test_the_last_time_s_finer_cover_holds_independent_motions_and_its_gap_is_attained(
    monkeypatch,
):
    """Step 5: with a dense sample hull and a coarse default cover (small ladders set here, so
    the test stays fast; the code path is the default one), the cover term exceeds the gap
    at the last time and a finer cover of FINE_LADDER gives the last pad. That pad holds 1500
    solve_ivp realisations and the finer cover's own solve_ivp motions; its gap is attained
    by those motions (a gap 1 % smaller, or one measured at another time or on the default
    cover's motions, is caught); its cover term is the finer cover's and bounds how far that
    cover's own hull misses the realisations (the default cover's term is larger). The chosen
    cover's term is below the gap (measured 1.31 against 1.72 mm), so a pad without the gap is
    caught by the finer cover's own motions."""
    refined_cover, body, rho, times, images, constants = _dense_hull_coarse_ladders(monkeypatch)
    rank_two = np.zeros(len(times), bool)
    args = (body, np.eye(3), rho, times, GRASP, images, constants, rank_two)
    result = refined_pad(*args)
    default = refined_pad(*args, fine=False)
    assert result.last_points > 0, (default.cover_term[-1], default.gap[-1])
    assert result.pad[-1] < default.pad[-1]
    np.testing.assert_array_equal(result.pad[:-1], default.pad[:-1])  # the last time alone
    chosen = next(
        c
        for c in refined_cover.FINE_LADDER
        if len(cover_miss(*c, rho, 1.0, *constants, rank_two)[0]) == result.last_points
    )
    fine_unit, _, _, fine_term = cover_miss(*chosen, rho, 1.0, *constants, rank_two)
    assert result.cover_term[-1] == fine_term[-1] < default.cover_term[-1]
    assert result.cover_term[-1] < result.gap[-1]  # the rule's stop (the case of the test)
    n = 1500
    xi = np.concatenate([random_tangent_ball(n, rho, np.random.default_rng(7)), rho * fine_unit])
    R1 = Rotation.from_rotvec(xi).as_matrix()
    R, _ = propagate_attitude(INERTIA, R1, np.einsum("kji,j->ki", R1, FAST), times)
    truth = R @ GRASP
    miss = support_miss(type("Samples", (), {"times": times, "points": images}), truth)
    assert np.all(miss <= result.pad), (miss, result.pad)
    own = truth[n:, -1]
    planes = ConvexHull(images[:, -1]).equations
    far = np.argsort((own @ planes[:, :3].T + planes[:, 3]).max(axis=1))[-10:]
    below = max(_distance_below(images[:, -1], own[j]) for j in far)
    assert 0.99 * result.gap[-1] < below <= result.gap[-1] + 1e-9, (below, result.gap[-1])
    fine_hull = type("Cover", (), {"times": times[-1:], "points": truth[n:, -1:]})
    fine_miss = support_miss(fine_hull, truth[:n, -1:])[0]
    assert fine_miss <= result.cover_term[-1], (fine_miss, result.cover_term[-1])


def test_a_cover_whose_own_allowance_exceeds_the_samples_certifies_nothing(monkeypatch):
    """Step 4: the cover is a batch of its own (its largest energy may set another step grid),
    so its derived integrator allowance must be within the caller's. Where it is not, at
    every time (step 3's cover) no pad is certified; at the last time alone (step 5's finer
    cover, integrated to the last time only) the default cover's pad stays there; with the
    caller's allowance as large, both are used again (found by rt35: the check was missing)."""
    refined_cover, body, rho, times, images, constants = _dense_hull_coarse_ladders(monkeypatch)
    args = (body, np.eye(3), rho, times, GRASP, images, constants, np.zeros(len(times), bool))
    plain = refined_pad(*args)
    assert np.all(np.isfinite(plain.pad)) and plain.last_points > 0
    above = 2.0 * ALLOWANCE_FLOOR
    # Every cover batch above the floor: nothing certified at any time.
    monkeypatch.setattr(
        refined_cover,
        "allowance_or_inf",
        lambda b, w, t: np.full(len(t), above),
        raising=False,  # the check's own name: a cover without it is caught below
    )
    assert np.all(refined_pad(*args).pad == np.inf)
    # ... unless the caller's pad adds as much for its samples: the same pads.
    wide = refined_pad(*args, allowance=np.full(len(times), above))
    np.testing.assert_array_equal(wide.pad, plain.pad)
    # Only the last time's finer cover (integrated on [0, T]) above: the default cover's pad.
    monkeypatch.setattr(
        refined_cover,
        "allowance_or_inf",
        lambda b, w, t: np.full(len(t), above if len(t) == 2 else ALLOWANCE_FLOOR),
    )
    last = refined_pad(*args)
    assert last.last_points == 0
    np.testing.assert_array_equal(last.pad, refined_pad(*args, fine=False).pad)
    assert last.pad[-1] > plain.pad[-1]
