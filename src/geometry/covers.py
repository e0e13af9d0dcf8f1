"""Finite covers with certified covering radii: the unit sphere, the unit ball, balls of SO(3).

A cover of a set ``X`` is a finite set ``P`` with covering radius
``delta = sup_{x in X} min_{p in P} dist(x, p)``: every point of ``X`` lies within ``delta`` of the
cover. The reachability layer turns ``delta`` into padding of sampled enclosures (paper section VI;
Lew et al.), so every radius returned here is an upper bound that has been proved, never an
estimate from nearest neighbours:

- :func:`sphere_cover`, :func:`covering_angle`: the covering angle of points on the unit sphere,
  exact to rounding, from the spherical Voronoi diagram.
- :func:`ball_cover`: concentric shells of sphere covers and the centre; the radius is a bound
  derived from the shells' exact covering angles and maximised exactly over the distance to the
  centre.
- :func:`so3_ball_cover`, :func:`so3_sphere_cover`: the same in the tangent space of a geodesic
  ball ``B(Ro, rho)`` of SO(3), carried to SO(3) by the exponential map, which is 1-Lipschitz.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from ..checks import as_finite_array, as_positive_int
from ..errors import InvalidInputError
from . import so3
from .geodesic_ball import GeodesicBall

__all__ = [
    "SO3Cover",
    "ball_cover",
    "covering_angle",
    "so3_ball_cover",
    "so3_sphere_cover",
    "sphere_cover",
]

#: Largest deviation ``| |p| - 1 |`` accepted for a point of the unit sphere.
UNIT_NORM_TOLERANCE = 1e-9

#: Offset of the first and last rings of the Fibonacci lattice, in units of the ring spacing. The
#: textbook midpoint rule uses 1/2 and leaves the worst holes next to the poles; 1/4 gives a
#: covering angle about 5 % smaller for every m from 20 to 3000 (measured with covering_angle:
#: ``theta * sqrt(m)`` falls from 2.73 to 2.59 - 2.68).
_FIBONACCI_OFFSET = 0.25

_GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))


def sphere_cover(m: int) -> tuple[np.ndarray, float]:
    """A deterministic cover of the unit sphere by a Fibonacci (golden spiral) lattice.

    Point ``i`` has height ``z_i = 1 - 2 (i + 1/4) / (m - 1/2)`` and longitude ``i`` times the
    golden angle ``pi (3 - sqrt 5)``. The points depend on ``m`` only, so results that use them
    are reproducible bit for bit. The covering angle grows like ``2.6 / sqrt(m)`` radians
    (1.31 for m = 4, 0.26 for m = 100, 0.082 for m = 1000).

    Parameters
    ----------
    m : int
        Number of points, at least 4 (fewer cannot leave the origin inside their convex hull, so
        some open hemisphere would hold no point).

    Returns
    -------
    points : numpy.ndarray, shape (m, 3)
        Unit vectors.
    angle : float
        Exact covering angle, radians: the largest angle from any point of the sphere to its
        nearest point of the cover (see :func:`covering_angle`).

    Raises
    ------
    InvalidInputError
        When ``m`` is not an integer >= 4.
    """
    points, angle = _sphere_cover(as_positive_int(m, "m", minimum=4))
    return points.copy(), angle


@functools.lru_cache(maxsize=64)
def _sphere_cover(m: int) -> tuple[np.ndarray, float]:
    # Cached: the Voronoi diagram costs more than everything else a small target tube does.
    i = np.arange(m)
    z = 1.0 - 2.0 * (i + _FIBONACCI_OFFSET) / (m - 1.0 + 2.0 * _FIBONACCI_OFFSET)
    longitude = _GOLDEN_ANGLE * i
    s = np.sqrt(1.0 - z * z)
    points = np.stack([s * np.cos(longitude), s * np.sin(longitude), z], axis=1)
    points.setflags(write=False)
    return points, _covering_angle(points)


def covering_angle(points: object) -> float:
    """Exact covering angle of a finite set of unit vectors.

    The covering angle is ``max_{|x| = 1} min_k angle(x, p_k)``. On each spherical Voronoi cell
    the distance to the cell's generator ``p`` is largest at a vertex of the cell: when the
    origin lies strictly inside the convex hull of the points, every cell lies in the open
    hemisphere ``p.x > 0`` (some point has a positive inner product with any ``x``, and the
    generator has the largest one), so the cell is the radial projection of the cone of its
    vertices ``v_j``, and for ``x = sum a_j v_j / |sum a_j v_j|`` with ``a_j >= 0``,

    .. math:: p \\cdot x \\ge \\frac{\\sum_j a_j\\, p \\cdot v_j}{\\sum_j a_j}
        \\ge \\min_j p \\cdot v_j

    because ``|sum a_j v_j| <= sum a_j`` and the numerator is positive. Hence the covering angle is
    the largest angle between a Voronoi vertex and a generator of its cell, exact up to rounding
    (about 1e-15 rad). The Voronoi vertices are the outward normals of the facets of the points'
    convex hull (the spherical Delaunay triangulation), equidistant from the facet's vertices:
    one ``ConvexHull`` gives them all (``scipy.spatial.SphericalVoronoi`` gives the same vertices,
    at several times the cost).

    Parameters
    ----------
    points : array_like, shape (m, 3)
        Distinct unit vectors (norm within :data:`UNIT_NORM_TOLERANCE` of 1), ``m >= 4``, with the
        origin strictly inside their convex hull, i.e. no closed hemisphere free of points.

    Returns
    -------
    float
        Covering angle, radians, in ``(0, pi/2)``.

    Raises
    ------
    InvalidInputError
        On a wrong shape, non-finite entries, vectors that are not unit, repeated or coplanar
        points, or an origin outside the open convex hull (the covering angle is then at least
        ``pi/2`` and the vertex rule above no longer holds).
    """
    p = as_finite_array(points, "points", (None, 3))
    if p.shape[0] < 4:
        raise InvalidInputError(f"Expected `points` to hold at least 4 vectors, got {p.shape[0]}.")
    deviation = float(np.max(np.abs(np.linalg.norm(p, axis=1) - 1.0)))
    if deviation > UNIT_NORM_TOLERANCE:
        raise InvalidInputError(
            f"Expected `points` to be unit vectors (| |p| - 1 | <= {UNIT_NORM_TOLERANCE:g}), "
            f"got a deviation of {deviation:.3g}."
        )
    # Angles depend on directions only; SphericalVoronoi wants them exactly on the sphere.
    return _covering_angle(p / np.linalg.norm(p, axis=1, keepdims=True))


def _covering_angle(p: np.ndarray) -> float:
    try:
        hull = ConvexHull(p)
    except QhullError as exc:
        raise InvalidInputError(
            "Expected `points` to span 3-D space (not all on one great circle), "
            "but their convex hull is degenerate."
        ) from exc
    # hull.equations rows are (n, c) with n.x + c <= 0 inside: the origin is strictly inside
    # exactly when every offset c is negative.
    worst_offset = float(np.max(hull.equations[:, 3]))
    if worst_offset >= -1e-12:
        raise InvalidInputError(
            "Expected `points` to have the origin strictly inside their convex hull (no closed "
            "hemisphere without a point), got a hull face at distance "
            f"{-worst_offset:.3g} from the origin; the covering angle is then >= pi/2."
        )
    # The spherical Voronoi vertices of points on the unit sphere are the outward unit normals of
    # their convex hull's facets (the hull's facets are the spherical Delaunay triangles, whose
    # circumcentres on the sphere are the normals), each equidistant from its facet's vertices,
    # which are the nearest generators (empty circumcircles). So the covering angle is the
    # largest angle between a facet's normal and one of its vertices: no Voronoi diagram needed.
    if len(np.unique(np.round(p, 15), axis=0)) < len(p):
        raise InvalidInputError("Expected `points` to be distinct, but some repeat.")
    normals = hull.equations[:, :3]
    corners = p[hull.simplices[:, 0]]
    # atan2 of |cross| and dot keeps full relative accuracy at small angles, where arccos loses it.
    sines = np.linalg.norm(np.cross(normals, corners), axis=1)
    cosines = np.einsum("ij,ij->i", normals, corners)
    return float(np.max(np.arctan2(sines, cosines)))


def ball_cover(
    shells: int,
    points: int | Sequence[int],
    *,
    radii: Sequence[float] | None = None,
) -> tuple[np.ndarray, float]:
    """A cover of the closed unit ball of R^3 by concentric shells and the centre.

    Shell ``j`` (``j = 1..K``) is the sphere of radius ``s_j`` covered by ``sphere_cover(m_j)``
    with exact covering angle ``theta_j``; the centre counts as shell 0 with ``s_0 = 0``.

    **Certified radius.** Take ``x`` with ``|x| = r <= 1``. Shell ``j`` has a point ``s_j q`` with
    ``angle(x, q) <= theta_j``, at squared distance
    ``r^2 + s_j^2 - 2 r s_j cos(angle) <= r^2 + s_j^2 - 2 r s_j cos(theta_j)``
    (true also for ``j = 0``). So the nearest cover point is within ``sqrt(D(r))``,

    .. math:: D(r) = r^2 + \\min_{j} \\left(s_j^2 - 2 r s_j \\cos\\theta_j\\right),

    the common ``r^2`` plus the lower envelope of ``K + 1`` lines in ``r``, which is concave and
    piecewise linear. On each linear piece ``D`` is a convex quadratic, largest at an end of the
    piece, so ``max_{[0, 1]} D`` is attained at ``r = 0``, ``r = 1`` or a crossing
    ``r = (s_j^2 - s_k^2) / (2 (s_j cos theta_j - s_k cos theta_k))`` of two lines inside
    ``[0, 1]``. The function evaluates ``D`` at all those candidates: the maximisation is exact,
    and the returned radius ``sqrt(max D)`` is a proved covering radius. It is conservative only
    in that it takes each shell's worst angle ``theta_j`` for every direction.

    Parameters
    ----------
    shells : int
        Number ``K >= 1`` of shells.
    points : int or sequence of int
        Either the number of points on the outermost shell, the inner shells then getting
        ``max(4, ceil(points * (s_j / s_K)^2))`` so that the spacing stays about the same; or a
        sequence of ``K`` counts, innermost first, each at least 4.
    radii : sequence of float, optional
        Shell radii ``0 < s_1 < ... < s_K <= 1``; default ``s_j = j / K``.

    Returns
    -------
    points : numpy.ndarray, shape (n, 3)
        The centre (row 0) then the shells, innermost first; ``n = 1 + sum_j m_j``.
    radius : float
        Certified Euclidean covering radius of the unit ball.

    Raises
    ------
    InvalidInputError
        On a non-integer or too small ``shells`` or count, or radii that are not increasing in
        ``(0, 1]`` or of the wrong length.
    """
    shells = as_positive_int(shells, "shells")
    if radii is None:
        s = np.arange(1, shells + 1) / shells
    else:
        s = as_finite_array(radii, "radii", (shells,))
        if s[0] <= 0 or s[-1] > 1 or np.any(np.diff(s) <= 0):
            raise InvalidInputError(
                f"Expected `radii` to increase strictly within (0, 1], got {s.tolist()}."
            )
    if isinstance(points, (int, np.integer)) and not isinstance(points, bool):
        outer = as_positive_int(points, "points", minimum=4)
        counts = [max(4, int(np.ceil(outer * (sj / s[-1]) ** 2))) for sj in s]
    else:
        try:
            counts = [as_positive_int(c, "points", minimum=4) for c in points]  # type: ignore[union-attr]
        except TypeError as exc:
            raise InvalidInputError(
                f"Expected `points` to be an int or a sequence of ints, got {points!r}."
            ) from exc
        if len(counts) != shells:
            raise InvalidInputError(
                f"Expected `points` to hold {shells} counts (one per shell), got {len(counts)}."
            )
    blocks = [np.zeros((1, 3))]
    thetas = []
    for sj, mj in zip(s, counts, strict=True):
        unit, theta = sphere_cover(mj)
        blocks.append(sj * unit)
        thetas.append(theta)
    return np.concatenate(blocks), _shell_radius(s, np.array(thetas))


def _shell_radius(s: np.ndarray, theta: np.ndarray) -> float:
    """Exact ``sqrt(max_{r in [0, 1]} D(r))`` for the bound D of :func:`ball_cover`."""
    offset = np.concatenate([[0.0], s**2])  # line j: offset_j - slope_j * r
    slope = np.concatenate([[0.0], 2.0 * s * np.cos(theta)])
    d_offset = offset[:, None] - offset[None, :]
    d_slope = slope[:, None] - slope[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        crossings = d_offset / d_slope
    crossings = crossings[np.isfinite(crossings) & (crossings > 0) & (crossings < 1)]
    r = np.concatenate([[0.0, 1.0], crossings])
    envelope = np.min(offset[None, :] - slope[None, :] * r[:, None], axis=1)
    return float(np.sqrt(np.max(r**2 + envelope)))


@dataclass(frozen=True)
class SO3Cover:
    """Rotations covering a geodesic ball of SO(3), or its boundary, with a certified radius.

    Attributes
    ----------
    ball : GeodesicBall
        The covered ball ``B(Ro, rho)``.
    rotations : numpy.ndarray, shape (m, 3, 3)
        Cover rotations ``Ro exp(hat(xi_k))``, world-from-body.
    tangents : numpy.ndarray, shape (m, 3)
        Their tangent vectors ``xi_k``, radians, ``|xi_k| <= rho``.
    covering_radius : float
        Radians. Every rotation of the covered set (ball or boundary) is within this geodesic
        distance of a cover rotation, and every tangent vector of the covered set (``|xi| <= rho``
        or ``|xi| = rho``) within this Euclidean distance of a ``xi_k``.
    covering_angle : float or None
        For a boundary cover, the exact covering angle ``theta`` of the directions
        ``xi_k / rho`` on the unit sphere; None for a ball cover.
    """

    ball: GeodesicBall
    rotations: np.ndarray
    tangents: np.ndarray
    covering_radius: float
    covering_angle: float | None = None

    def __post_init__(self) -> None:
        # A cover is a certificate: freeze its arrays so that it cannot drift from its radius.
        self.rotations.setflags(write=False)
        self.tangents.setflags(write=False)

    @property
    def covering_arc(self) -> float | None:
        """For a boundary cover, the covering radius along the tangent sphere: ``rho * theta``.

        The geodesic distance on the sphere ``|xi| = rho`` from any of its points to the nearest
        ``xi_k``; use it with bounds on derivatives taken along that sphere. None for a ball
        cover.
        """
        if self.covering_angle is None:
            return None
        return self.ball.radius * self.covering_angle


def so3_ball_cover(
    ball: GeodesicBall,
    shells: int,
    points: int | Sequence[int],
    *,
    radii: Sequence[float] | None = None,
) -> SO3Cover:
    """Rotations covering a geodesic ball ``B(Ro, rho)``, with a certified geodesic radius.

    The tangent vectors are ``xi_k = rho * b_k`` for the unit-ball cover ``b_k`` of
    :func:`ball_cover` (same ``shells``, ``points``, ``radii``), whose certified radius ``delta``
    becomes ``rho * delta`` in the tangent ball ``|xi| <= rho``. That radius carries over to SO(3)
    because the exponential map is 1-Lipschitz from the tangent space with its Euclidean norm to
    SO(3) with the angle metric:

    .. math:: d(R_o \\exp(\\hat a), R_o \\exp(\\hat b)) \\le |a - b|.

    Proof: the distance is left-invariant, so drop ``Ro``. The path ``exp(a + t (b - a))``,
    ``t in [0, 1]``, joins the two rotations; its left-trivialised velocity is
    ``J_r(xi) (b - a)`` with ``J_r`` the right Jacobian of exp at ``xi = a + t (b - a)``, and the
    metric norm of a left-trivialised velocity is its Euclidean norm. ``J_r(xi)`` has singular
    value 1 along ``xi`` and ``|sin(|xi|/2) / (|xi|/2)| <= 1`` twice across it (for a unit
    ``v`` normal to ``xi``, ``J_r v = (sin t / t) v - ((1 - cos t) / t) (xi/t) x v`` with
    ``t = |xi|``, of norm ``2 |sin(t/2)| / t``). So the path is at most ``|b - a|`` long, and the
    distance is at most the length of any path. This holds for any ``a``, ``b``.

    Parameters
    ----------
    ball : GeodesicBall
        The ball ``B(Ro, rho)`` to cover.
    shells, points, radii
        As in :func:`ball_cover`.

    Returns
    -------
    SO3Cover
        With ``covering_radius = rho * delta`` (radians) and ``covering_angle = None``.
    """
    ball = _check_ball(ball)
    unit, delta = ball_cover(shells, points, radii=radii)
    tangents = ball.radius * unit
    return SO3Cover(
        ball=ball,
        rotations=ball.center @ so3._exp(tangents),
        tangents=tangents,
        covering_radius=ball.radius * delta,
    )


def so3_sphere_cover(ball: GeodesicBall, m: int) -> SO3Cover:
    """Rotations covering the boundary ``{Ro exp(hat(xi)) : |xi| = rho}`` of a geodesic ball.

    The tangent vectors are ``xi_k = rho * s_k`` for ``(s_k, theta) = sphere_cover(m)``. A point
    ``xi`` of the tangent sphere is within angle ``theta`` of some ``s_k`` as seen from the
    origin, hence within the chord ``2 rho sin(theta / 2)`` of ``xi_k`` in the tangent space and,
    by the 1-Lipschitz exponential map (see :func:`so3_ball_cover`), within that geodesic
    distance of ``Ro exp(hat(xi_k))``. The returned ``covering_radius`` is this chord; the arc
    ``rho * theta`` along the tangent sphere is :attr:`SO3Cover.covering_arc`.

    Parameters
    ----------
    ball : GeodesicBall
        The ball ``B(Ro, rho)`` whose boundary is covered.
    m : int
        Number of cover points, at least 4.

    Returns
    -------
    SO3Cover
        With ``covering_radius = 2 rho sin(theta / 2)`` (radians) and ``covering_angle = theta``.
    """
    ball = _check_ball(ball)
    unit, theta = sphere_cover(m)
    tangents = ball.radius * unit
    return SO3Cover(
        ball=ball,
        rotations=ball.center @ so3._exp(tangents),
        tangents=tangents,
        covering_radius=float(2.0 * ball.radius * np.sin(theta / 2.0)),
        covering_angle=theta,
    )


def _check_ball(ball: object) -> GeodesicBall:
    if not isinstance(ball, GeodesicBall):
        raise InvalidInputError(f"Expected `ball` to be a GeodesicBall, got {type(ball).__name__}.")
    return ball
