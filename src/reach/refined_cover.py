r"""The second-order pad on a finer cover of propagated motions that are not hull vertices.

The orientation pad of :mod:`~rgocp.reach.lifted` (its steps 5 to 7) is second order in the
samples' chords, ``(L_f / rho + H) c_b^2 / 2`` on the boundary and ``H delta_B^2 / 2`` inside,
with constants over the whole ball. Where those constants are large (an exact world-frame rate
over a long turn: at 0.3 rad/s over 60 s the body-rate grid's ``H`` is 158 m/rad^2 and the pad
80 mm against a bare-hull miss of 7 mm), more samples would shrink the chords, but every
sample is a vertex of the hull and a row of the programs. Here the chords shrink instead on a
finer cover ``Y`` of the ball whose motions are propagated (grasp positions only, no
variations) and compared with the hull of the samples; the hull does not change.

Derivation (``f(xi)`` the grasp position relative to the centre at one time and one rate,
``xi`` in the tangent ball ``|xi| <= rho``, :mod:`~rgocp.reach.lifted`'s notation; ``F`` the
computed images of the samples, ``hull(F)`` the tube's hull at that time):

1. **The cover.** ``Y = rho U``, ``U`` the shells of :func:`~rgocp.geometry.covers.ball_cover`
   (the centre, ``shells`` spheres of radii ``j / shells``), with the certified covering
   radius ``delta_Y`` of the whole ball and, on the boundary shell (``|y| = rho``,
   ``sphere_cover(m)`` with exact covering angle ``theta``), the chord ``c_Y = 2 rho sin(theta
   / 2)``: every point of the boundary sphere is within ``c_Y`` of a boundary point of ``Y``.
2. **A maximiser and its nearest cover point.** For a unit ``a`` let ``xi*`` maximise ``phi =
   a.f`` over the ball. Steps 4 to 6 of :mod:`~rgocp.reach.lifted` hold for any cover of the
   ball with its chords in place of the samples', given bounds ``L_f >= |Df|``, ``H >=
   |D^2 f[v, v]|`` and ``L_P >= |P|`` on the segments from ``xi*`` to its nearest cover point:
   ``max_j phi(y_j) >= phi(xi*) - m_Y`` with ``m_Y`` the larger of the boundary case ``(L_f /
   rho + H) c_Y^2 / 2`` and the interior case (``|r| (L_P delta_Y)^2 / 2`` where rank two is
   certified over the ball, else ``H delta_Y^2 / 2``), or the first-order ``|r| L_P delta_Y``
   (no maximiser argument), whichever is smaller. The constants must hold on the **whole
   ball** (``xi*`` is anywhere): the caller passes only such (Gronwall's ``L_1``, ``K_1`` and
   the body-rate grid's of :mod:`~rgocp.reach.world_orientation`), not the sample-local
   ``max_k |P_k| + K_1 delta``, which holds only within ``delta`` of a sample.
3. **Each cover point against the hull.** For any point ``q_j`` of ``hull(F)``, ``a.f(y_j) <=
   a.q_j + |f(y_j) - q_j| <= h_hull(a) + g_j`` with ``g_j = |f(y_j) - q_j|`` (``|a| = 1``).
   ``q_j`` is the closest point of a triangle of three sample images (a convex combination,
   hence in the hull), the best over the facets of ``hull(F)`` (Qhull) incident to the
   :data:`NEIGHBOURS` hull vertices nearest to ``f(y_j)`` (:func:`hull_gaps`), and, for the
   queries whose bound could be the largest, over every facet near enough to hold the closest
   point of the hull (:func:`largest_hull_gap`: then ``g_j = dist(f(y_j), hull(F))``). Any
   triangle of sample images would do for the bound (a facet Qhull got wrong, or a pruning
   that missed the nearest one, only makes ``g_j`` larger); the nearby facets make it close.
   The closest point of a triangle is the nearest of the clamped projections on its three
   edges and, where the projection on its plane has non-negative barycentric weights, that
   projection; a rounding allowance of :data:`ROUNDING` ``|r|`` is added.
4. **The pad.** From 2 and 3, ``sup_xi a.f(xi) <= h_hull(a) + max_j g_j + m_Y`` for every unit
   ``a``: ``eps_Y = max_j g_j + m_Y`` bounds the same miss as the tube's orientation pad, and
   the smaller of the two is a certificate at each time. The integrator's error in the
   computed ``f(y_j)`` is bounded as the samples' is (the same integrator,
   :meth:`~rgocp.dynamics.RigidBody._turned_points`), but the cover is a batch of its own,
   whose largest energy may set another step grid: its own derived allowance
   (:func:`~rgocp.dynamics.integration_error.integration_allowance`) must be at most the
   tube's ``eps_num`` at each time, and then the tube's ``|r| eps_num`` covers it as it covers
   theirs (it bounds the true ``f(y_j)`` against the computed one; the hull is the computed
   one in both). Where it is not, no pad is certified (``inf``).
5. **The last time's cover follows the samples.** ``m_Y`` does not shrink with the samples
   (its constants are the whole ball's) while the gaps do (they are at most the true miss of
   the samples' hull, step 3), so with many samples the pad of step 4 is mostly ``m_Y``. At
   the last time alone, where ``m_Y`` exceeds the largest gap ``g`` found there, steps 1 to 4
   are repeated with the first cover of :data:`FINE_LADDER` whose ``m_Y`` is at most ``g``
   (else its largest), its motions propagated to the last time only (the integrator's steps
   depend only on the last time; their own allowance is checked against the tube's at the
   last time as in step 4, else the default cover's pad stays); the smaller of the two
   pads is kept there. Any cover of the ball is a certificate (steps 2 to 4 hold for each), so
   this choice, made on the computed gap, only trades time for size.

Where it fails: Qhull fails on a time's images (flat or too few), a constant is not finite
there, or the cover's own integrator allowance exceeds the caller's (step 4): that time's pad
is ``inf`` and the caller keeps its own (never a smaller uncertified pad; in step 5 the
default cover's pad stays). The cover's size is the first of
:data:`LADDER` whose ``m_Y`` at the last time is at most :data:`TARGET_FRACTION` of ``|r|``,
else the largest; the price is one propagated motion per cover point and the gaps. Where the
caller's pad (``ceiling``) is not above that ``m_Y`` at the last time, nothing is propagated
and the pad is ``inf`` at every time (the last target set is the one the programs use; the
other times keep the caller's pads).

Measured (0.3 rad/s about the intermediate axis of the paper's body, 60 s, ``rho = 0.17``,
grasp ``(1, 0, 0)``, the body-rate grid's constants, ``H`` 158 m/rad^2 at 60 s). With 718
samples (BENCHMARKS.md, branch tube33w, before step 5): the largest cover (14619 points) with
``m_Y = 8.45`` mm and a largest gap of 6.45 mm at 60 s (the bare hull's measured miss: 6.81
mm; a gap is a realisation's own distance, so at most the true miss), pad 14.9 mm where the
samples' chords gave 79.9; 12.4 s of CPU (2.5 s the motions, about 0.16 s a time the gaps),
against the 48 s of the rest of the build. With 1000 boundary samples (4852 in all, bare-hull
miss 1.80 mm; branch tube35b), at 60 s: the cover (16, 2500) gives ``m_Y`` 8.45 mm plus a gap
of 1.67 mm; (20, 4000) 5.40 plus 1.70 (1.9 s of CPU at the last time alone); (24, 6000) 3.61
plus 1.79 (4.1 s); (28, 8000), step 5's choice, 2.69 plus 1.81: pad 4.50 mm (6.1 s; 2.5x the
bare hull's miss), the same on the default interior's 1440 samples.

Assumptions: one rate (no rate cover), an exact inertia, the caller's constants hold on the
whole ball; the images lie on the grasp sphere (step 3's exact pass).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree

from ..dynamics import RigidBody
from ..dynamics.integration_error import ALLOWANCE_FLOOR, allowance_or_inf
from ..geometry import so3
from ..geometry.covers import ball_cover, sphere_cover

__all__ = [
    "FINE_LADDER",
    "LADDER",
    "NEIGHBOURS",
    "ROUNDING",
    "TARGET_FRACTION",
    "RefinedPad",
    "cover_miss",
    "hull_gaps",
    "largest_hull_gap",
    "refined_pad",
]

#: Candidate covers ``(shells, boundary points)`` of step 1, smallest first (the inner shells
#: get ``ceil(points s_j^2)`` points): about 1.9e3, 3.9e3, 6.8e3, 1.0e4 and 1.5e4 points.
LADDER = ((8, 600), (10, 1000), (12, 1500), (14, 2000), (16, 2500))

#: Finer covers for the last time alone (step 5), smallest first: about 2.9e4, 5.1e4 and
#: 7.9e4 points (the largest about 6 s of CPU against a hull of 5e3 vertices).
FINE_LADDER = ((20, 4000), (24, 6000), (28, 8000))

#: The cover is the first of :data:`LADDER` whose second-order term ``m_Y`` at the last time is
#: at most this fraction of ``|r|`` (step 4; the gaps ``g_j`` are near the bare hull's miss).
TARGET_FRACTION = 0.01

#: Hull vertices nearest to each cover point's image whose incident facets are tried (step 3).
NEIGHBOURS = 1

#: Rounding allowance of the gaps, a fraction of ``|r|`` (step 3).
ROUNDING = 1e-12

#: Queries per block of :func:`largest_hull_gap`'s exact distances.
_BLOCK = 32


class RefinedPad(NamedTuple):
    """The pad of :func:`refined_pad` per time, m."""

    pad: np.ndarray  # (T,) eps_Y = max_j g_j + m_Y (inf where step 3 failed)
    gap: np.ndarray  # (T,) max_j g_j
    cover_term: np.ndarray  # (T,) m_Y (step 2; at the last time step 5's where it was used)
    points: int  # cover points
    chord: float  # c_Y, rad
    covering_radius: float  # delta_Y, rad
    last_points: int = 0  # points of step 5's cover where it gave the last time's pad, else 0


def cover_miss(
    shells: int,
    outer: int,
    rho: float,
    size: float,
    jacobian: np.ndarray,
    lipschitz: np.ndarray,
    hessian: np.ndarray,
    rank_two: np.ndarray,
) -> tuple[np.ndarray, float, float, np.ndarray]:
    """Steps 1 and 2: the cover's unit points, ``c_Y``, ``delta_Y`` and ``m_Y`` per time.

    Parameters
    ----------
    shells, outer : int
        Shells of the cover and points on its boundary shell.
    rho : float
        Radius of the tangent ball, rad.
    size : float
        ``|r|``, m.
    jacobian, lipschitz, hessian : ndarray, shape (T,)
        ``L_P`` (rad per rad), ``L_f`` (m per rad), ``H`` (m per rad^2) over the whole ball.
    rank_two : ndarray of bool, shape (T,)
        Whether rank two is certified over the whole ball at each time.

    Returns
    -------
    unit : ndarray, shape (n, 3)
        Cover points of the unit ball (the centre first, the boundary shell last).
    chord, covering_radius : float
        ``c_Y`` and ``delta_Y``, rad.
    miss : ndarray, shape (T,)
        ``m_Y``, m.
    """
    radii = np.arange(1, shells + 1) / shells
    counts = [max(4, int(np.ceil(outer * s * s))) for s in radii]
    unit, unit_radius = ball_cover(shells, counts, radii=radii)
    delta = rho * unit_radius
    chord = float(2.0 * rho * np.sin(sphere_cover(outer)[1] / 2.0))
    boundary = (lipschitz / rho + hessian) * chord**2 / 2.0
    interior = np.where(rank_two, size * (jacobian * delta) ** 2 / 2.0, hessian * delta**2 / 2.0)
    first = size * jacobian * delta
    return unit, chord, delta, np.minimum(np.maximum(boundary, interior), first)


def _triangle_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Distance from ``p`` to the triangle ``(a, b, c)`` (step 3), all (..., 3); (...,)."""
    best = np.full(p.shape[:-1], np.inf)
    for u, v in ((a, b), (b, c), (c, a)):
        e = v - u
        t = np.einsum("...i,...i->...", p - u, e) / np.maximum(
            np.einsum("...i,...i->...", e, e), np.finfo(float).tiny
        )
        q = u + np.clip(t, 0.0, 1.0)[..., None] * e
        best = np.minimum(best, np.linalg.norm(p - q, axis=-1))
    v0, v1, v2 = b - a, c - a, p - a
    d00 = np.einsum("...i,...i->...", v0, v0)
    d01 = np.einsum("...i,...i->...", v0, v1)
    d11 = np.einsum("...i,...i->...", v1, v1)
    d20 = np.einsum("...i,...i->...", v2, v0)
    d21 = np.einsum("...i,...i->...", v2, v1)
    denom = d00 * d11 - d01 * d01
    with np.errstate(divide="ignore", invalid="ignore"):
        wb = (d11 * d20 - d01 * d21) / denom
        wc = (d00 * d21 - d01 * d20) / denom
    inside = (denom > 0) & (wb >= 0) & (wc >= 0) & (wb + wc <= 1)
    q = a + np.where(inside, wb, 0.0)[..., None] * v0 + np.where(inside, wc, 0.0)[..., None] * v1
    return np.where(inside, np.minimum(best, np.linalg.norm(p - q, axis=-1)), best)


class _Hull(NamedTuple):
    """Qhull's facets of a time's images and each hull vertex's incident facets."""

    facets: np.ndarray  # (F, 3) vertex indices
    incident: np.ndarray  # (3 F,) facet indices, grouped by vertex
    starts: np.ndarray  # (K,) each vertex's first entry of ``incident``
    degree: np.ndarray  # (K,) its number of facets
    on_hull: np.ndarray  # (V,) indices of the hull's vertices


def _hull(vertices: np.ndarray) -> _Hull | None:
    """The facets of ``hull(vertices)`` and their incidence; None where Qhull fails."""
    try:
        hull = ConvexHull(vertices)
    except (QhullError, ValueError):
        return None
    facets = hull.simplices
    owner = facets.ravel()
    order = np.argsort(owner, kind="stable")
    incident = np.repeat(np.arange(len(facets)), 3)[order]
    starts = np.searchsorted(owner[order], np.arange(len(vertices)))
    degree = np.bincount(owner, minlength=len(vertices))
    return _Hull(facets, incident, starts, degree, hull.vertices)


def _facet_distances(vertices: np.ndarray, facets: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Distance of each query (Q, 3) to the nearest of its triangles (Q, C, 3) (vertex indices)."""
    tri = vertices[facets]  # (Q, C, 3, 3)
    return _triangle_distance(queries[:, None], tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]).min(
        axis=1
    )


def _local_gaps(vertices: np.ndarray, hull: _Hull, queries: np.ndarray) -> np.ndarray:
    """:func:`hull_gaps` on a built hull: one (query, facet) pair per incident facet of each
    query's nearest hull vertices, the smallest distance per query."""
    k = min(NEIGHBOURS, len(hull.on_hull))
    _, near = cKDTree(vertices[hull.on_hull]).query(queries, k=k)
    near = hull.on_hull[np.reshape(near, (len(queries), k))].ravel()
    counts = hull.degree[near]  # >= 3 on a hull vertex
    first = np.cumsum(counts) - counts
    which = np.repeat(np.arange(len(queries)), counts.reshape(len(queries), k).sum(axis=1))
    offsets = np.arange(counts.sum()) - np.repeat(first, counts)
    pairs = hull.incident[np.repeat(hull.starts[near], counts) + offsets]
    tri = vertices[hull.facets[pairs]]  # (P, 3, 3)
    distance = _triangle_distance(queries[which], tri[:, 0], tri[:, 1], tri[:, 2])
    return np.minimum.reduceat(distance, first.reshape(len(queries), k)[:, 0])


def hull_gaps(vertices: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Step 3's local bound: for each query (Q, 3), the distance to the nearest of the facets of
    ``hull(vertices)`` (K, 3) incident to its :data:`NEIGHBOURS` nearest hull vertices, (Q,),
    an upper bound of its distance to the hull (without the rounding allowance); ``inf``
    where Qhull fails."""
    hull = _hull(vertices)
    if hull is None:
        return np.full(len(queries), np.inf)
    return _local_gaps(vertices, hull, queries)


def largest_hull_gap(vertices: np.ndarray, queries: np.ndarray) -> float:
    """Step 3: an upper bound of ``max_j dist(queries_j, hull(vertices))``, m.

    The local bounds ``L_j`` of :func:`hull_gaps` first; then, largest first in blocks of
    :data:`_BLOCK`, each query's distance to every facet ``T`` with ``|q_j - m_T| <= L_j +
    R_T`` (``m_T`` its centroid, ``R_T`` its largest distance to a vertex: the closest point
    of the hull lies on a facet within ``L_j`` of the query, and every point of ``T`` is within
    ``R_T`` of ``m_T``), which is its exact distance to the hull for a query outside it (as
    every query on the grasp sphere is: a point of a sphere is no convex combination of other
    points of it), until the next ``L_j`` is at most the largest exact distance so far (every
    later query's distance is below its ``L_j``). ``inf`` where Qhull fails.
    """
    hull = _hull(vertices)
    if hull is None:
        return float("inf")
    local = _local_gaps(vertices, hull, queries)
    facets = hull.facets
    tri = vertices[facets]  # (F, 3, 3)
    centroid = tri.mean(axis=1)
    reach = np.linalg.norm(tri - centroid[:, None], axis=-1).max(axis=1)
    order = np.argsort(local)[::-1]
    best = 0.0
    for start in range(0, len(order), _BLOCK):
        block = order[start : start + _BLOCK]
        if local[block[0]] <= best:
            break
        far = np.linalg.norm(queries[block, None] - centroid[None], axis=-1)
        near = np.flatnonzero(np.any(far <= local[block, None] + reach[None], axis=0))
        exact = _facet_distances(
            vertices, np.broadcast_to(facets[near], (len(block), len(near), 3)), queries[block]
        )
        best = max(best, float(np.minimum(exact, local[block]).max()))
    return best


def refined_pad(
    body: RigidBody,
    center: np.ndarray,
    rho: float,
    times: np.ndarray,
    r: np.ndarray,
    images: np.ndarray,
    constants: tuple[np.ndarray, np.ndarray, np.ndarray],
    rank_two: np.ndarray,
    *,
    cover: tuple[int, int] | None = None,
    ceiling: np.ndarray | None = None,
    fine: bool = True,
    allowance: np.ndarray | None = None,
) -> RefinedPad:
    """Steps 1 to 4: the pad of a finer propagated cover against the samples' hull.

    Parameters
    ----------
    body : RigidBody
        The target (one rate: ``omega_radius == 0``; an exact inertia).
    center : ndarray, shape (3, 3)
        Centre ``Ro`` of the orientation ball.
    rho : float
        Its radius, rad.
    times : ndarray, shape (T,)
        Output times, s (as the samples').
    r : ndarray, shape (3,)
        Grasp point, body frame, m.
    images : ndarray, shape (K, T, 3)
        The samples' computed grasp positions relative to the centre, m.
    constants : tuple of ndarray, each shape (T,)
        ``(L_P, L_f, H)`` over the whole ball (step 2).
    rank_two : ndarray of bool, shape (T,)
        Rank two certified over the whole ball.
    cover : (int, int), optional
        ``(shells, boundary points)``; default the first of :data:`LADDER` that meets
        :data:`TARGET_FRACTION` at the last time, else its largest.
    ceiling : ndarray, shape (T,), optional
        The caller's pad: times where ``m_Y`` alone reaches it are skipped (pad ``inf``), and
        every time where it does at the last time (nothing propagated).
    fine : bool, optional
        Step 5 at the last time (only with the default ``cover``).
    allowance : ndarray, shape (T,), optional
        The integrator's allowance, rad, that the caller's pad adds for the samples (step 4;
        default the floor, :data:`~rgocp.dynamics.integration_error.ALLOWANCE_FLOOR`): a
        cover whose own derived allowance exceeds it at a time certifies nothing there.

    Returns
    -------
    RefinedPad
    """
    size = float(np.linalg.norm(r))
    jacobian, lipschitz, hessian = constants
    limit = np.full(len(times), ALLOWANCE_FLOOR) if allowance is None else np.asarray(allowance)
    ladder = (cover,) if cover is not None else LADDER
    for shells, outer in ladder:
        unit, chord, delta, miss = cover_miss(
            shells, outer, rho, size, jacobian, lipschitz, hessian, rank_two
        )
        if miss[-1] <= TARGET_FRACTION * size:
            break
    wanted = np.isfinite(miss) if ceiling is None else np.isfinite(miss) & (miss < ceiling)
    if not wanted[-1]:  # the last target set cannot gain: nothing propagated
        none = np.full(len(times), np.inf)
        return RefinedPad(none, none, miss, len(unit), chord, delta)
    # Step 4: the cover's own batch must be within the caller's allowance (else inf there).
    wanted &= _own_allowance(body, center, rho, unit, times) <= limit
    if not wanted[-1]:
        none = np.full(len(times), np.inf)
        return RefinedPad(none, none, miss, len(unit), chord, delta)
    gap = np.array(
        [
            largest_hull_gap(images[:, i], grasp) if wanted[i] else np.inf
            for i, grasp in enumerate(
                _cover_images(body, center, rho, unit, times, r).swapaxes(0, 1)
            )
        ]
    )
    gap = gap + ROUNDING * size
    pad = np.where(np.isfinite(miss), gap + miss, np.inf)
    last_points = 0
    if fine and cover is None and np.isfinite(gap[-1]) and miss[-1] > gap[-1]:
        # Step 5: a finer cover at the last time, the first whose m_Y is within the gap there.
        for shells, outer in FINE_LADDER:
            unit_f, _, _, miss_f = cover_miss(
                shells, outer, rho, size, jacobian, lipschitz, hessian, rank_two
            )
            if miss_f[-1] <= gap[-1]:
                break
        end = times[[0, -1]]  # the steps follow the last time alone
        if (
            miss_f[-1] < miss[-1]
            and _own_allowance(body, center, rho, unit_f, end)[-1] <= limit[-1]
        ):
            grasp = _cover_images(body, center, rho, unit_f, end, r)[:, -1]
            gap_f = largest_hull_gap(images[:, -1], grasp) + ROUNDING * size
            if gap_f + miss_f[-1] < pad[-1]:
                gap[-1], miss[-1], pad[-1] = gap_f, miss_f[-1], gap_f + miss_f[-1]
                last_points = len(unit_f)
    return RefinedPad(pad, gap, miss, len(unit), chord, delta, last_points)


def _own_allowance(
    body: RigidBody, center: np.ndarray, rho: float, unit: np.ndarray, times: np.ndarray
) -> np.ndarray:
    """Step 4: the derived integrator allowance of the cover ``rho unit``'s own batch at
    ``times``, rad, shape (T,); ``inf`` where it is refused (above its limit)."""
    R0 = center @ so3._exp(rho * unit)
    return allowance_or_inf(body, body._initial_body_rates(R0, np.zeros((len(R0), 3))), times)


def _cover_images(
    body: RigidBody,
    center: np.ndarray,
    rho: float,
    unit: np.ndarray,
    times: np.ndarray,
    r: np.ndarray,
) -> np.ndarray:
    """Step 3's motions: the grasp positions ``f(y_j)`` of the cover ``rho unit`` (n, 3) at
    ``times``, relative to the centre, m, shape (n, T, 3) (one rate: the world rate's)."""
    R0 = center @ so3._exp(rho * unit)
    rates = body._initial_body_rates(R0, np.zeros((len(R0), 3)))
    return body._turned_points(R0, rates, times, r)
