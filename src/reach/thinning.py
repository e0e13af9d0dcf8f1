r"""A certified target set with fewer vertices: some of the samples, the pad grown by the excess.

A lifted tube certifies ``truth(t) ⊂ hull(Q(t)) ⊕ B(eps(t))`` with ``Q`` the grasp positions of
every sample: on the paper's target 321 points, every one a hull vertex (they lie on the grasp
sphere), so the containment program carries 321 rows. Coarsening the cover instead
(``samples=20``) makes the pad of the cover grow with the square of its chord (88 mm on the
paper's target, 3.7x the hull's true miss). This module keeps the dense cover's certificate and
thins its polytope: it picks ``m`` of the samples and adds to the pad their hull's exact excess.

Derivation (norms Euclidean; ``V`` the chosen points at a time, ``P = hull(V)``):

1. **Containment carries over.** Let ``D = max_{q in Q} dist(q, P)``. Every ``q`` is ``v_q + e_q``
   with ``v_q`` in ``P`` and ``|e_q| <= D``; a convex combination ``z = sum_q lambda_q q`` of
   ``Q`` is then ``sum lambda_q v_q`` (in ``P``, convex) plus ``sum lambda_q e_q`` (norm at most
   ``D``). So ``hull(Q) ⊂ P ⊕ B(D)`` and ``truth ⊂ P ⊕ B(D + eps)``: the thinned set is
   certified with the pad ``eps + D``, at every time, whatever points ``V`` are.
2. **The excess exactly.** Qhull's triangulated facets (:class:`scipy.spatial.ConvexHull`)
   bound ``P' = hull`` of its vertices, ``P' ⊂ P`` (equal unless Qhull drops nearly coplanar
   points). Each triangle lies in ``P``, so the distance from ``q`` to any triangle bounds
   ``dist(q, P)`` from above, for every ``q``; for ``q`` outside ``P'`` the nearest point of
   ``P'`` lies on its boundary, so the smallest of these distances is ``dist(q, P')``. The
   distance to a triangle is taken to the projection of ``q`` on its plane where that falls
   inside the triangle (barycentric coordinates ``v, w >= 0``, ``v + w <= 1``), else to the
   nearest of its three edges (segments, the parameter clamped to ``[0, 1]``): always ``|q -
   p|`` for a point ``p`` computed from the corners with coefficients in the triangle (step 4
   bounds its rounding), never the plane distance ``|(q - a).n| / |n|``, which falls short on a
   sliver triangle (``n = ab x ac`` loses its digits: found by a review, now a test). A point
   outside is at least ``max_f (n_f . q + b_f)`` away from ``P'`` (it lies in every facet's
   halfspace), so where the distance to the most violated facet's triangle is within
   :data:`DISTANCE_ALLOWANCE` of that violation it is taken as it is (an upper bound in any
   case); elsewhere the least over the triangles is, of those whose plane is within that
   triangle's distance ``d`` (plus the allowance) of ``q``: every other triangle lies in a
   plane at least ``d`` away, so it is no nearer (a plane misplaced by Qhull's rounding can
   only leave a triangle out, which keeps the least an upper bound).
3. **Inside points.** A point with ``n_f . q + b_f < -margin`` for every facet (outward unit
   normals ``n_f``) lies inside the polytope the facets bound (Qhull's output is a closed
   convex triangulated surface), whose corners are points of ``V``: its excess is 0. Every
   other point takes the triangle distance of step 2 (an upper bound whether it is inside or
   not). The margin :data:`INSIDE_MARGIN` (relative to the coordinates' size) is about ``1e6``
   times Qhull's rounding of its facet planes (a few units of ``1e-16`` relative).
4. **Rounding.** Each distance is ``|q - p|`` for a point ``p = a + v ab + w ac`` (or on an
   edge) with coefficients in the triangle: rounding puts the computed ``p`` within a few units
   of ``1e-16 s`` of a point of the triangle (coordinates of size ``s``), and the norm adds as
   little. :data:`DISTANCE_ALLOWANCE` (relative to ``s``) is added to ``D``, about ten million
   times that. Nearness to the nearest point does not matter: only the upper bound does.

Which points are chosen does not touch the certificate. They are chosen at the last time (the
interception, where the containment is posed) by farthest-point insertion: start from a
tetrahedron of extreme points, then add the point farthest from the current hull until ``m``
points or nothing is outside (a point inside stays inside: the hull only grows). The same
samples are kept at every time and each time gets its own excess. Where the points are
degenerate (fewer than four affinely independent, e.g. an exact target) or already at most
``m``, the tube is returned unchanged.

Measured (``python -m rgocp.bench hard --cases "paper, 25 vertices"``): on the paper's target
the 321 samples thinned to 25 have ``D`` = 3.9 mm (the 25-point cover's own hull misses the
truth by 23.8 mm); see BENCHMARKS.md for the ratios. The excess is exact, so a thinned pad
is lowered by a denser certificate rather than by the choice of points: 40 of the 321 samples
add 1.43 mm to the tube's 5.45 (a local search moving the kept points measured 1.23 at most;
the kept points pushed off the samples by a share of ``D``, 0.92 to 1.50 mm, and at best
2.75x the miss, which moves with them), 40 of the 1000-sample tube's 1440 add 1.77 mm to its 1.27
(``target.samples = 1000``). :func:`thin_dense_tube` takes the density from the rule that
the pad stay within 3x a lower bound of the thinned polytope's miss: 40 vertices of the
paper's target from 477 boundary samples (611 points), ``D`` 1.99 mm, pad 4.74 mm, 2.26x
the miss of 2e4 realisations (6.89 mm and 3.35x from the 250 asked for).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from ..checks import as_positive_int
from .lifted import LiftedTube

__all__ = [
    "DISTANCE_ALLOWANCE",
    "INSIDE_MARGIN",
    "MAX_GROWTH",
    "MAX_REBUILDS",
    "PAD_OVER_MISS",
    "hull_excess",
    "thin_dense_tube",
    "thin_tube",
]

#: Step 3's margin, relative to the largest coordinate (at least 1 m): m per m.
INSIDE_MARGIN = 1e-9

#: Step 4's allowance added to every computed distance, relative as :data:`INSIDE_MARGIN`.
DISTANCE_ALLOWANCE = 1e-9

#: Points whose distance :func:`_farthest_insertion` computes again at first per insertion.
_LAZY_BATCH = 32

#: :func:`thin_dense_tube`'s aim: the thinned pad at most this many times its polytope's miss.
PAD_OVER_MISS = 3.0

#: :func:`thin_dense_tube`'s denser rebuilds at most, each with at most this many times the
#: samples of the one before (step 5: at most 8 times the samples asked for).
MAX_REBUILDS = 3
MAX_GROWTH = 2


def _dot(u: tuple, v: tuple) -> np.ndarray:
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _minus(u: tuple, v: tuple) -> tuple:
    return u[0] - v[0], u[1] - v[1], u[2] - v[2]


def _triangle_distances(q: np.ndarray, A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Exact distances from points ``q`` to triangles ``(A, B, C)``, arrays (..., 3) broadcast."""
    # Vectors as triples of components: every step is a few operations on whole arrays
    # (twenty times faster than arrays with a last axis of length 3).
    x, a, b, c = (tuple(P[..., i] for i in range(3)) for P in (q, A, B, C))
    ab, ac, ax = _minus(b, a), _minus(c, a), _minus(x, a)
    d00, d01, d11 = _dot(ab, ab), _dot(ab, ac), _dot(ac, ac)
    d20, d21 = _dot(ax, ab), _dot(ax, ac)
    det = d00 * d11 - d01 * d01
    # The distance to the point a + v ab + w ac itself, not to the plane (step 4). A flat
    # triangle (det 0) gives no finite v, w: its edges decide.
    with np.errstate(divide="ignore", invalid="ignore"):
        v = (d11 * d20 - d01 * d21) / det
        w = (d00 * d21 - d01 * d20) / det
        r = tuple(ax[i] - v * ab[i] - w * ac[i] for i in range(3))
        inner = np.sqrt(_dot(r, r))
        inside = (v >= 0) & (w >= 0) & (v + w <= 1)

    def segment(pq: tuple, px: tuple) -> np.ndarray:
        s = np.clip(_dot(px, pq) / _dot(pq, pq), 0.0, 1.0)
        r = tuple(px[i] - s * pq[i] for i in range(3))
        return np.sqrt(_dot(r, r))

    edges = np.minimum(
        np.minimum(segment(ab, ax), segment(_minus(c, b), _minus(x, b))), segment(ac, ax)
    )
    return np.where(inside, inner, edges)


def _facets(vertices: np.ndarray, hull: ConvexHull) -> tuple[np.ndarray, np.ndarray]:
    """Qhull's facet planes ``(n, b)`` (F, 4) and their triangles' corners (F, 3, 3)."""
    return hull.equations, vertices[hull.simplices]


def _excess(
    points: np.ndarray, equations: np.ndarray, corners: np.ndarray, size: float
) -> np.ndarray:
    """Steps 2 to 4 for ``points`` (..., K, 3) against facets (..., F, 4), (..., F, 3, 3); m."""
    violation = points @ np.swapaxes(equations[..., :3], -1, -2) + equations[..., None, :, 3]
    worst = violation.argmax(axis=-1)
    lower = np.take_along_axis(violation, worst[..., None], axis=-1)[..., 0]
    out = np.zeros(lower.shape)
    near = lower > -INSIDE_MARGIN * size
    if not np.any(near):
        return out
    # The most violated facet's triangle first (an upper bound, step 2). A point outside is at
    # least its violation away from the hull (the hull lies in the facet's halfspace), so where
    # the two agree that is the distance; elsewhere take the least over every triangle.
    tri = np.take_along_axis(corners, worst[..., None, None], axis=-3)
    distance = _triangle_distances(points, tri[..., 0, :], tri[..., 1, :], tri[..., 2, :])
    loose = np.nonzero(near & (distance > lower + DISTANCE_ALLOWANCE * size))
    if loose[0].size:
        # A triangle lies in its facet's plane, so it is at least the plane's distance away:
        # only facets whose plane is nearer than the triangle at hand can hold a nearer one
        # (a few of tens). A plane Qhull misplaced can only drop a triangle from the least,
        # which leaves it an upper bound.
        bound = distance[loose]
        rows, facets = np.nonzero(
            np.abs(violation[loose]) < (bound + DISTANCE_ALLOWANCE * size)[:, None]
        )
        C = corners[(*(index[rows] for index in loose[:-1]), facets)]  # (pairs, 3, 3)
        pairs = _triangle_distances(points[loose][rows], C[:, 0], C[:, 1], C[:, 2])
        np.minimum.at(bound, rows, pairs)
        distance[loose] = bound
    out[near] = distance[near] + DISTANCE_ALLOWANCE * size
    return out


def hull_excess(points: object, vertices: object) -> np.ndarray:
    """Upper bounds of each point's distance to ``hull(vertices)`` (steps 2 to 4), m.

    Exact to :data:`DISTANCE_ALLOWANCE` for points outside the hull; 0 for points inside it by
    more than :data:`INSIDE_MARGIN`; at most the distance to the hull's boundary in between.

    Parameters
    ----------
    points : array_like, shape (..., K, 3)
    vertices : array_like, shape (..., M, 3)
        Per leading index at least four affinely independent points.

    Returns
    -------
    ndarray, shape (..., K)

    Raises
    ------
    scipy.spatial.QhullError
        Where ``vertices`` are degenerate (flat).
    """
    points = np.asarray(points, float)
    vertices = np.asarray(vertices, float)
    size = max(1.0, float(np.abs(points).max()), float(np.abs(vertices).max()))
    lead = vertices.shape[:-2]
    flat = vertices.reshape(-1, *vertices.shape[-2:])
    facets = [_facets(V, ConvexHull(V)) for V in flat]
    # Every set of facets padded to the most by repeating its first (a repeat changes no
    # minimum or maximum), so that all are computed at once.
    most = max(len(e) for e, _ in facets)
    equations = np.stack([np.concatenate([e, e[:1].repeat(most - len(e), 0)]) for e, _ in facets])
    corners = np.stack([np.concatenate([c, c[:1].repeat(most - len(c), 0)]) for _, c in facets])
    equations = equations.reshape(*lead, most, 4)
    corners = corners.reshape(*lead, most, 3, 3)
    return _excess(points, equations, corners, size)


def _start(points: np.ndarray) -> list[int]:
    """Four extreme points: farthest from the mean, from it, from their line, from their plane."""
    first = int(np.argmax(np.linalg.norm(points - points.mean(axis=0), axis=1)))
    second = int(np.argmax(np.linalg.norm(points - points[first], axis=1)))
    a = points[first]
    u = points[second] - a
    u /= max(np.linalg.norm(u), 1e-300)
    off_line = (points - a) - np.outer((points - a) @ u, u)
    third = int(np.argmax(np.linalg.norm(off_line, axis=1)))
    normal = np.cross(u, points[third] - a)
    fourth = int(np.argmax(np.abs((points - a) @ normal)))
    return [first, second, third, fourth]


def _farthest_insertion(points: np.ndarray, count: int) -> list[int]:
    """Indices of up to ``count`` points chosen by farthest-point insertion (see above).

    Lazily: a point's distance to the hull only falls as the hull grows, so its last computed
    distance bounds it, and only the points whose bound is the largest are computed again,
    until the largest distance computed exceeds every other bound (the same point as computing
    every distance, but for a tie within rounding: the choice never touches the certificate).
    """
    size = max(1.0, float(np.abs(points).max()))
    chosen = _start(points)
    if len(set(chosen)) < 4:
        raise QhullError("fewer than four distinct extreme points")
    hull = ConvexHull(points[chosen], incremental=True)
    outside = np.arange(len(points))
    bound = _excess(points, *_facets(hull.points, hull), size)
    while len(chosen) < count:
        facets = _facets(hull.points, hull)
        # Candidates by decreasing bound (ties by index, as argmax over every point takes).
        order = outside[np.lexsort((outside, -bound[outside]))]
        batch = min(len(order), _LAZY_BATCH)
        while True:
            top = np.sort(order[:batch])
            bound[top] = _excess(points[top], *facets, size)
            rest = bound[order[batch:]].max() if batch < len(order) else -np.inf
            best = top[np.argmax(bound[top])]
            if bound[best] > rest or batch == len(order):
                break
            batch = min(len(order), 2 * batch)
        # A point inside the hull stays inside (the hull only grows): drop it for good.
        outside = outside[bound[outside] > 0]
        if outside.size == 0:
            break
        k = int(best)
        chosen.append(k)
        hull.add_points(points[k : k + 1])
        outside = outside[outside != k]
    hull.close()
    return chosen


def _choose(tube: LiftedTube, count: int) -> list[int] | None:
    """The samples kept at the last time, or None where there is nothing to thin."""
    final = tube.points[:, -1]
    if len(final) <= count:
        return None
    try:
        return _farthest_insertion(final, count)
    except QhullError:  # flat points (an exact or planar target): nothing to thin
        return None


def _thinned(tube: LiftedTube, chosen: list[int]) -> LiftedTube:
    """The tube on the samples ``chosen``, its pad grown by their excess at every time."""
    kept = tube.points[chosen]
    try:
        excess = hull_excess(np.swapaxes(tube.points, 0, 1), np.swapaxes(kept, 0, 1)).max(-1)
    except QhullError:  # the kept points flat at some earlier time: nothing to thin
        return tube
    return replace(tube, points=kept, pad=tube.pad + excess, vertex_excess=excess)


def thin_tube(tube: LiftedTube, vertices: int) -> LiftedTube:
    """The tube with at most ``vertices`` of its points, its pad grown by their excess (step 1).

    Parameters
    ----------
    tube : LiftedTube
        A certified lifted tube (any bound).
    vertices : int
        Points to keep, at least 4.

    Returns
    -------
    LiftedTube
        ``points`` the chosen samples' grasp positions (the same samples at every time),
        ``pad`` the tube's pad plus the excess of step 2 at each time, ``vertex_excess`` that
        excess, m, shape (T,). The other fields are the dense tube's (its certificate).
        Unchanged where the tube has at most ``vertices`` points or they are flat.
    """
    count = as_positive_int(vertices, "vertices", minimum=4)
    chosen = _choose(tube, count)
    return tube if chosen is None else _thinned(tube, chosen)


def thin_dense_tube(build: Callable[[int], LiftedTube], samples: int, vertices: int) -> LiftedTube:
    r"""A thinned tube whose dense certificate is fine enough for its ``vertices`` points.

    The thinned pad is ``eps + D`` (step 1: ``eps`` the dense tube's pad, ``D`` the excess at
    ``T_f``). A dense pad much larger than ``D`` makes the thinned set's pad many times what
    its polytope misses of the truth (the paper's target, 250 boundary samples thinned to
    40: ``eps`` 5.45 mm, ``D`` 1.43, pad 3.35x the miss of 2e4 realisations). So the tube
    is rebuilt denser until the pad is at most :data:`PAD_OVER_MISS` times a lower bound of
    that miss. Which tube is kept never touches the certificate: each is a certified lifted
    tube, thinned by step 1.

    Derivation (``h_X(a) = max_{x in X} a.x`` the support of a set along a unit ``a``; ``Q``
    the dense tube's points at ``T_f``, ``V`` the kept ones, ``T`` the true set):

    1. **The excess is a support gap.** For compact convex sets ``A, B``,
       ``max_{x in A} dist(x, B) = max(0, max_|a|=1 (h_A(a) - h_B(a)))`` (the separating
       direction of the point of ``A`` farthest from ``B``). With ``A = hull(Q)``, ``B =
       hull(V)``: ``D* = max_a (h_Q(a) - h_V(a))``, the exact excess (:func:`hull_excess`
       computes ``D >= D*``, and ``D <= D* + DISTANCE_ALLOWANCE s``).
    2. **The samples are realisations.** Each point of ``Q`` is the grasp position of a motion
       from an orientation, rate, inertia and centre within their balls and box (the tube's
       samples and cover points), computed within the tube's integrator allowance ``e`` of
       the true one. So ``h_T(a) >= h_Q(a) - e`` along every ``a``.
    3. **A lower bound of the miss.** The thinned polytope's miss is ``miss = max_a (h_T(a) -
       h_V(a)) >= max_a (h_Q(a) - h_V(a)) - e = D* - e`` (steps 1 and 2).
    4. **The rule.** Where ``eps <= (k - 1) D`` with ``k`` = :data:`PAD_OVER_MISS`, the pad
       ``eps + D <= k D <= k (miss + e + DISTANCE_ALLOWANCE s)``: within ``k`` times the
       miss up to the allowances (about ``1e-8`` m on the paper's target: the integrator's
       floor of ``1e-8`` rad at ``|r| = 1`` m, and ``1e-9`` of the coordinates' size).
       Otherwise the tube is rebuilt with
       ``ceil(samples eps / ((k - 1) D))`` boundary samples: the samples' share of ``eps`` is
       second order in their chord, whose square falls as one over their count (measured on
       the paper's target, ``eps`` x samples = 1363, 1325, 1310, 1274 mm at 250, 400, 500,
       1000), and ``D`` hardly moves with the density (1.4 to 2.1 mm at 40 vertices from 250
       to 1000 samples: it follows the shape, not the cover).
    5. **Where it fails.** ``eps`` may not fall with the samples (an inertia box, a rate ball
       or a centre ball dominates it: ``inertia +-5 %`` from 23.9 to 18.7 mm at twice its
       250 samples, where one over the samples gives 12.0), or ``D`` may fall with them.
       Each rebuild takes at most :data:`MAX_GROWTH` times the samples before, at most
       :data:`MAX_REBUILDS` of them; they stop where ``eps`` fell by less than half what one
       over the samples predicts. The tube with the smallest thinned pad is then kept (a
       certified set, its pad above ``k`` times the bound of step 3). ``D = 0`` (the kept
       points' hull holds every sample) needs no rebuild.

    Parameters
    ----------
    build : callable
        ``build(samples)``: the certified :class:`~rgocp.reach.lifted.LiftedTube` with that
        many boundary samples (the other settings fixed).
    samples : int
        Boundary samples of the first tube, at least 1; the least used.
    vertices : int
        Points to keep, at least 4.

    Returns
    -------
    LiftedTube
        As :func:`thin_tube`, of the tube kept (its ``boundary_samples`` say how many samples
        it took). Unchanged (dense) where there is nothing to thin.
    """
    count = as_positive_int(vertices, "vertices", minimum=4)
    samples = as_positive_int(samples, "samples")
    best = None  # (thinned pad at T_f, tube, chosen)
    previous = None  # (samples, dense pad) of the tube before
    for _ in range(MAX_REBUILDS + 1):
        tube = build(samples)
        chosen = _choose(tube, count)
        if chosen is None:
            return tube
        final = tube.points[:, -1]
        excess = float(hull_excess(final, final[chosen]).max())
        dense = float(tube.pad[-1])
        candidate = (dense + excess, tube, chosen)
        if dense <= (PAD_OVER_MISS - 1.0) * excess or excess == 0.0:
            best = candidate  # step 4 met (or nothing dropped): kept even if a pad was lower
            break
        if best is None or candidate[0] < best[0]:
            best = candidate
        if previous is not None and dense > previous[1] * (1 + previous[0] / samples) / 2:
            break  # step 5: less than half the fall of one over the samples
        previous = (samples, dense)
        want = math.ceil(samples * dense / ((PAD_OVER_MISS - 1.0) * excess))
        samples = min(want, MAX_GROWTH * samples)
    return _thinned(best[1], best[2])
