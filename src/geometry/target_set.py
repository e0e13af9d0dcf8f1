r"""The target set handed from reachability to the RG-OCP: the hull of points, padded by a ball.

A certified target set at the interception time is ``Y = hull{p_k} ⊕ B(0, eps)``: the grasp
positions ``p_k`` of propagated samples and a pad ``eps`` that makes the set enclose every
position the target can really have (:mod:`rgocp.reach.lifted` certifies it). Its support
function is exact and cheap,

.. math:: h_Y(a) = \max_k a.p_k + \varepsilon |a|,

and a convex set ``X`` contains ``Y`` iff ``h_Y <= h_X`` in every direction, which is how the
RG-OCP consumes it: one row per hull vertex against the reachable ellipsoid, or one row per
facet normal of a polytope of reachable endpoints. Consumers that need vertices (the SCP's
convex-combination containment, plots) take :meth:`TargetSet.outer_polytope`, a polytope with a
bounded number of vertices that contains ``Y``.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
from scipy.spatial import ConvexHull, QhullError, cKDTree

from ..checks import as_finite_array, as_positive_float, as_positive_int
from ..errors import InvalidInputError
from .covers import sphere_cover
from .sets import ConvexSet, Polytope

__all__ = ["OUTER_VERTICES", "TargetSet"]

#: Vertices of the outer polytope that stands for a padded set where vertices are needed.
OUTER_VERTICES = 64


class TargetSet(ConvexSet):
    """``hull(points) ⊕ B(0, pad)`` in R^d (d = 2 or 3), m.

    Parameters
    ----------
    points : array_like, shape (K, d)
        Points whose convex hull, padded, is the set (any number >= 1, degenerate hulls allowed).
    pad : float, optional
        Radius of the ball added, >= 0, m.
    outward : array_like, shape (K, d), optional
        A candidate direction per point in which that point alone is the largest (the lifted
        sets' points lie on a sphere about the body origin: its outward normals). Where each
        certifies its point (:func:`_all_extreme`) the vertices are all the points, without a
        hull computed; else Qhull finds them as without it. The vertices are the same.

    Attributes
    ----------
    points : ndarray, shape (K, d)
    pad : float
    vertices : ndarray, shape (V, d)
        The extreme points of ``hull(points)`` (all points when the hull is degenerate), in
        lexicographic order; the containment rows of the RG-OCP need only these.
    """

    def __init__(self, points: object, pad: float = 0.0, *, outward: object = None) -> None:
        points = as_finite_array(points, "points", (None, None))
        if points.shape[0] == 0 or points.shape[1] not in (2, 3):
            raise InvalidInputError(
                f"Expected `points` to have shape (K, 2) or (K, 3) with K >= 1, got {points.shape}."
            )
        if outward is not None:
            outward = as_finite_array(outward, "outward", points.shape)
        self.points = points
        self.pad = as_positive_float(pad, "pad", allow_zero=True)
        self.dim = points.shape[1]
        self.vertices = _extreme_points(points, outward)
        self.points.setflags(write=False)
        self.vertices.setflags(write=False)

    @classmethod
    def from_vertices(cls, vertices: object) -> TargetSet:
        """A polytope given by its vertices, no pad (the paper's target polytope)."""
        return cls(vertices, 0.0)

    def support(self, directions: object) -> np.ndarray:
        d = self._check_directions(directions)
        return (d @ self.vertices.T).max(axis=-1) + self.pad * np.linalg.norm(d, axis=-1)

    def distance(self, points: object) -> np.ndarray:
        x = self._check_points(points)
        flat = x.reshape(-1, self.dim)
        base = (
            self._hull.distance(flat)
            if self._hull is not None
            else _flat_distance(self.vertices, flat)
        )
        return np.maximum(base - self.pad, 0.0).reshape(x.shape[:-1])

    @cached_property
    def _hull(self) -> Polytope | None:
        try:
            return Polytope.from_vertices(self.vertices)
        except InvalidInputError:  # a flat hull: distances within its affine hull instead
            return None

    @property
    def diameter(self) -> float:
        """Largest distance between two points of the set, m."""
        v = self.vertices
        spread = np.linalg.norm(v[:, None] - v[None], axis=-1).max() if len(v) > 1 else 0.0
        return float(spread + 2 * self.pad)

    def outer_polytope(self, max_vertices: int = 64) -> Polytope:
        """A polytope with at most ``max_vertices`` vertices that contains the set.

        Without a pad and with few enough hull vertices it is the hull itself (exact). Otherwise
        it is ``{x : a_j.x <= h(a_j)}`` over the unit directions ``a_j`` of a sphere (circle)
        cover: every point of the set satisfies every row because ``h`` is the exact support
        function, so the polytope contains the set; a simple polytope with F facets in R^3 has
        at most ``2 F - 4`` vertices, which sets F.

        Parameters
        ----------
        max_vertices : int, optional
            At least 8 (3-D) or 4 (2-D).
        """
        minimum = 8 if self.dim == 3 else 4
        max_vertices = as_positive_int(max_vertices, "max_vertices", minimum)
        if self.pad == 0 and len(self.vertices) <= max_vertices and self._hull is not None:
            return self._hull
        if self.dim == 3:
            directions = sphere_cover(max_vertices // 2 + 2)[0]
        else:
            angles = 2 * np.pi * np.arange(max_vertices) / max_vertices
            directions = np.column_stack([np.cos(angles), np.sin(angles)])
        offsets = self.support(directions)
        return Polytope.from_halfspaces(directions, offsets)

    @cached_property
    def outer_vertices(self) -> np.ndarray:
        """Vertices of :meth:`outer_polytope` with :data:`OUTER_VERTICES`, shape (V, d), m."""
        if self.pad == 0:
            return self.vertices
        return self.outer_polytope(OUTER_VERTICES).vertices

    def translated(self, offset: object) -> TargetSet:
        """The set moved by ``offset`` (d,), m."""
        offset = as_finite_array(offset, "offset", (self.dim,))
        return TargetSet(self.vertices + offset, self.pad)

    def certificate(self) -> dict[str, object] | None:
        """What the set's rows claim beyond its points and pad, for ``result.json`` (which
        ``rgocp verify`` rebuilds and compares); None for ``hull ⊕ ball``, which claims nothing
        more. A set built otherwise (the per-direction polytope of
        :class:`~rgocp.reach.facet_pad.DirectionPadSet`) says how."""
        return None

    def __repr__(self) -> str:
        return (
            f"TargetSet({len(self.points)} points, {len(self.vertices)} hull vertices, "
            f"pad={self.pad:.4g}, dim={self.dim})"
        )


#: A point is certified extreme where its direction puts every other point at least this far
#: behind it, relative to the points' largest coordinate (:func:`_all_extreme`): 1e6 times
#: the rounding of the test itself and far beyond Qhull's precision (about 1e-15 relative), so
#: Qhull would find that point a vertex too. The paper's online sets pass by 20x or more.
_EXTREME_MARGIN = 1e-10


#: The most points :func:`_all_extreme` is asked about: its test is ``K x K`` in time and memory,
#: where Qhull's is about ``K log K``: measured per call (3-D points on a sphere), 0.28 against
#: 0.99 ms at 100 points, even at 321, 6.7 against 4.2 ms at 500, 1.1 s against 56 ms at
#: 5000; a dense lifted set (64521 points) would need 33 GB.
_CERTIFIED_MAX = 400


def _extreme_points(points: np.ndarray, outward: np.ndarray | None = None) -> np.ndarray:
    """The extreme points of ``hull(points)`` in ``np.unique``'s (lexicographic) order.

    ``np.unique(points, axis=0)`` by a lexicographic sort: the same rows in the same order
    (duplicates are equal rows, so which one stays does not matter), without the structured
    view and its comparisons (most of the cost for a few dozen points). Then all of them where
    ``outward`` certifies each (distinct points; :func:`_sphere_extreme` for points on one
    sphere, any count, else :func:`_all_extreme` up to :data:`_CERTIFIED_MAX`), else Qhull's
    vertices.
    """
    order = np.lexsort(points.T[::-1])
    ordered = points[order]
    distinct = np.ones(len(points), bool)
    distinct[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    unique = ordered[distinct]
    if len(unique) <= points.shape[1]:
        return unique
    if outward is not None and distinct.all():
        if _sphere_extreme(points, outward) or (
            len(points) <= _CERTIFIED_MAX and _all_extreme(points, outward)
        ):
            return unique
    try:
        return unique[ConvexHull(unique).vertices]
    except QhullError:  # flat: every point may be extreme, keep them all
        return unique


def _all_extreme(points: np.ndarray, outward: np.ndarray) -> bool:
    """Whether each point ``p_k`` (K, d) is the strict largest in its direction ``u_k``.

    1. ``u_k.p_j < u_k.p_k - m`` for every ``j != k`` (``m`` of :data:`_EXTREME_MARGIN`) puts
       every convex combination of the other points strictly behind ``p_k`` in ``u_k``: ``p_k``
       is not one of them, so it is an extreme point of the hull.
    2. Where that holds for every ``k``, the extreme points are all the points.

    The directions are only candidates (any ``u_k`` that passes is a certificate): where one
    fails (a point inside the hull, near-coplanar neighbours within the margin, or a poor
    candidate) the answer is False and the caller asks Qhull.
    """
    lengths = np.sqrt(np.einsum("kd,kd->k", outward, outward))
    if not np.all(lengths > 0):
        return False
    unit = outward / lengths[:, None]
    ahead = (
        unit @ points.T - np.einsum("kd,kd->k", unit, points)[:, None]
    )  # (K, K): u_k.(p_j - p_k)
    np.fill_diagonal(ahead, -np.inf)
    return bool(ahead.max() < -_EXTREME_MARGIN * float(np.abs(points).max()))


def _sphere_extreme(points: np.ndarray, outward: np.ndarray) -> bool:
    """Whether every point is extreme because the points lie on one sphere, in ``K log K``.

    With ``c_k = p_k - o_k`` (``o_k`` the outward directions), ``u_k = o_k / |o_k|``,
    ``a, b`` the smallest and largest ``|o_k|``, ``e`` the largest ``|c_k - c_0|`` and ``delta``
    the smallest chord ``|u_j - u_k|`` between two directions (nearest neighbours, a k-d tree):

    1. ``u_k.(p_j - p_k) = u_k.(c_j - c_k) + u_k.o_j - |o_k| <= 2 e + u_k.o_j - a``.
    2. ``u_k.o_j = |o_j| (1 - |u_j - u_k|^2 / 2)``: at most ``b (1 - delta^2 / 2)`` where that
       cosine is positive, and negative (below it too, while ``delta^2 <= 2``) where not.
    3. So ``u_k.(p_j - p_k) <= b (1 - delta^2 / 2) - a + 2 e`` for every ``j != k``: where that
       is below ``-m`` (:data:`_EXTREME_MARGIN` relative to the largest coordinate, as in
       :func:`_all_extreme`, whose step 1 then certifies every point), all are extreme.

    It holds for distinct points on a sphere about a common centre (a lifted set's grasp
    positions, ``o_k = p_k - c``: ``a = b``, ``e`` at rounding), nearly never otherwise: then
    False, and the caller tries :func:`_all_extreme` or Qhull.
    """
    lengths = np.sqrt(np.einsum("kd,kd->k", outward, outward))
    if len(points) < 2 or not np.all(lengths > 0):
        return False
    unit = outward / lengths[:, None]
    centres = points - outward
    spread = float(np.sqrt(np.einsum("kd,kd->k", centres - centres[0], centres - centres[0])).max())
    chord = _nearest_chord(unit)
    if not chord**2 <= 2.0:
        return False
    behind = float(lengths.max()) * (1.0 - chord**2 / 2.0) - float(lengths.min()) + 2.0 * spread
    return behind < -_EXTREME_MARGIN * float(np.abs(points).max())


#: Points up to which :func:`_nearest_chord` compares every pair (``K x K`` distances, 1.3 MB
#: at 400) rather than build a k-d tree, whose set-up dominates for the few dozen directions
#: of an online set (58 directions: 0.30 against 0.10 ms per call, load 5).
_PAIRWISE_MAX = 400


def _nearest_chord(unit: np.ndarray) -> float:
    """The smallest distance between two of the rows of ``unit`` (K, d), K >= 2: by every
    pair up to :data:`_PAIRWISE_MAX` rows, else the nearest neighbours of a k-d tree (the same
    Euclidean distances, each from its own coordinate differences)."""
    if len(unit) > _PAIRWISE_MAX:
        return float(cKDTree(unit).query(unit, k=2)[0][:, 1].min())
    coordinates = np.ascontiguousarray(unit.T)  # (d, K): K x K differences per coordinate
    gaps = coordinates[:, :, None] - coordinates[:, None, :]
    squared = np.einsum("djk,djk->jk", gaps, gaps)
    np.fill_diagonal(squared, np.inf)
    return float(np.sqrt(squared.min()))


def _flat_distance(vertices: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance from ``points`` (K, d) to the hull of ``vertices`` spanning fewer than d dims.

    Exact: the distance splits into the part normal to the affine hull and the distance, within
    it, to the hull (a polytope of its own dimension, a segment, or a point).
    """
    origin = vertices.mean(axis=0)
    _, singular, axes = np.linalg.svd(vertices - origin)
    scale = max(float(np.abs(vertices).max()), 1e-300)
    basis = axes[: int(np.sum(singular > 1e-10 * scale))]  # (r, d)
    local = (vertices - origin) @ basis.T
    query = (points - origin) @ basis.T
    normal = np.linalg.norm(points - origin - query @ basis, axis=1)
    if len(basis) == 0:
        within = np.zeros(len(points))
    elif len(basis) == 1:
        low, high = local.min(), local.max()
        within = np.maximum(np.maximum(low - query[:, 0], query[:, 0] - high), 0.0)
    else:
        within = Polytope.from_vertices(local).distance(query)
    return np.hypot(within, normal)
