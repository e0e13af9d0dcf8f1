"""Polytopes enclosing the lift of a geodesic ball on SO(3) to R^3.

For a body point r and a ball ``B(Ro, rho)``, the world points ``{R r : R in B}`` form exactly the
spherical cap of angular radius rho around ``Ro r`` on the sphere of radius ``|r|``: the angle
between ``exp(hat(xi)) r`` and r is at most ``|xi|``, with equality when ``xi`` is normal to r. With
``u = Ro r / |r|`` the axis, the cap's convex hull is the spherical segment

.. math:: S = \\{x : |x| \\le |r|,\\; u \\cdot x \\ge |r| \\cos\\rho\\},

a solid of revolution whose profile, the distance to the axis at height ``s`` along u, is
``sqrt(|r|^2 - s^2)`` for ``s`` in ``[|r| cos rho, |r|]``. A grasp point of a target whose centre of
mass is at c is ``y = c + R r``; the enclosures take that c as ``center``.

Both enclosures below are regular k-gon stacks about the axis. Orientation, fixed so that results
are reproducible: ``e1`` is the world coordinate axis least aligned with u (the first of equal
ones) made normal to u, ``e2 = u x e1``; the polygons' edge midpoints, where they touch their
inscribed circles, lie at azimuths ``2 pi j / k`` from ``e1`` and their vertices halfway between.
For ``Ro = I``, ``r = [1, 0, 0]`` and k = 4 the prism is the axis-aligned bounding box of the
segment.
"""

from __future__ import annotations

import numpy as np

from ..checks import as_finite_array, as_positive_int
from ..errors import InvalidInputError
from .geodesic_ball import GeodesicBall
from .sets import Polytope

__all__ = ["cap_hull_volume", "cap_polytope", "cap_prism", "conservatism"]


def cap_prism(
    ball: GeodesicBall, point: object, sides: int = 4, center: object | None = None
) -> Polytope:
    """Prism with a regular k-gon base enclosing the lifted cap (the paper's 8-vertex box).

    The segment lies in the cylinder of radius ``|r| sin rho`` about the axis between heights
    ``|r| cos rho`` and ``|r|`` (for ``rho < pi/2`` the widest section is the base), and a k-gon
    of circumradius ``|r| sin rho / cos(pi/k)`` circumscribes that cylinder's section. Its volume
    is ``k R_c^2 sin(2 pi/k) / 2 * |r| (1 - cos rho)``, ``R_c`` the circumradius.

    Parameters
    ----------
    ball : GeodesicBall
        Orientations, world-from-body, radius in ``(0, pi/2)``; below about 1e-5 rad the
        enclosure is too flat for floating point and the call raises.
    point : array_like, shape (3,)
        Non-zero body point r, metres.
    sides : int, optional
        Number k >= 3 of polygon sides; the prism has 2k vertices.
    center : array_like, shape (3,), optional
        World translation c added to every point, metres (default the origin).

    Returns
    -------
    Polytope
        In world coordinates.
    """
    radius, axis, basis, offset = _check(ball, point, center)
    k = as_positive_int(sides, "sides", minimum=3)
    rho = ball.radius
    circumradius = radius * np.sin(rho) / np.cos(np.pi / k)
    heights = radius * np.array([np.cos(rho), 1.0])
    ring = circumradius * _polygon(k, basis)
    vertices = offset + (heights[:, None, None] * axis + ring[None]).reshape(-1, 3)
    return _build(vertices, ball)


def cap_polytope(
    ball: GeodesicBall,
    point: object,
    sides: int = 8,
    rings: int = 2,
    center: object | None = None,
) -> Polytope:
    """A tighter enclosure of the lifted cap: tangent planes of the sphere over the cap.

    The polytope is the intersection of the base halfspace ``u.x >= |r| cos rho`` with the
    tangent halfspaces ``n.x <= |r|`` of the sphere at the points ``|r| n``, for the unit normals
    ``n`` at polar angles ``theta_i = rho i / rings`` (``i = 0 .. rings``; ``i = 0`` is the single
    pole plane) and azimuths ``2 pi j / sides``.

    Conservative: the ball ``|x| <= |r|`` lies in every tangent halfspace, so the segment, which
    is the part of that ball in the base halfspace, lies in their intersection. Tangent planes at
    angles up to rho only, with the rim ring at exactly rho, make the base section the k-gon
    circumscribing the rim circle, which no supporting plane through the rim can shrink.

    Its vertices are known in closed form: consecutive tangent lines of the profile circle at
    ``theta_{i-1}`` and ``theta_i`` meet at polar angle ``(theta_{i-1} + theta_i)/2`` and distance
    ``|r| / cos(rho / (2 rings))``, where a k-gon of inradius equal to that point's distance to the
    axis is the section; the base adds the k-gon of inradius ``|r| sin rho``. So there are
    ``sides * (rings + 1)`` vertices; ``rings=1`` is a frustum with as many vertices as
    :func:`cap_prism` and a top of inradius ``|r| tan(rho/2)`` instead of ``|r| sin rho``.

    Parameters
    ----------
    ball : GeodesicBall
        Orientations, world-from-body, radius in ``(0, pi/2)``; below about 1e-5 rad the
        enclosure is too flat for floating point and the call raises.
    point : array_like, shape (3,)
        Non-zero body point r, metres.
    sides : int, optional
        Polygon sides k >= 3.
    rings : int, optional
        Number >= 1 of tangent-plane rings, the pole not counted.
    center : array_like, shape (3,), optional
        World translation c added to every point, metres.

    Returns
    -------
    Polytope
        In world coordinates, with ``sides * (rings + 1)`` vertices.
    """
    radius, axis, basis, offset = _check(ball, point, center)
    k = as_positive_int(sides, "sides", minimum=3)
    m = as_positive_int(rings, "rings", minimum=1)
    rho = ball.radius
    # Corners of the profile (height along u, inradius of the section), from the pole down.
    middle = rho * (np.arange(m) + 0.5) / m
    reach = radius / np.cos(rho / (2 * m))
    heights = np.append(reach * np.cos(middle), radius * np.cos(rho))
    inradii = np.append(reach * np.sin(middle), radius * np.sin(rho))
    ring = _polygon(k, basis) / np.cos(np.pi / k)
    vertices = heights[:, None, None] * axis + inradii[:, None, None] * ring[None]
    return _build(offset + vertices.reshape(-1, 3), ball)


def cap_hull_volume(ball: GeodesicBall, point: object) -> float:
    """Volume of the lifted cap's convex hull, the spherical segment, cubic metres.

    .. math:: V = \\pi h^2 (3 |r| - h) / 3, \\qquad h = |r| (1 - \\cos\\rho)
              = 2 |r| \\sin^2(\\rho/2).
    """
    radius, *_ = _check(ball, point, None)
    h = 2.0 * radius * np.sin(0.5 * ball.radius) ** 2
    return float(np.pi * h * h * (3.0 * radius - h) / 3.0)


def conservatism(polytope: Polytope, ball: GeodesicBall, point: object) -> float:
    """Ratio of a polytope's volume to the lifted cap's hull volume (>= 1 for an enclosure)."""
    if not isinstance(polytope, Polytope) or polytope.dim != 3:
        raise InvalidInputError(
            f"Expected `polytope` to be a 3-D Polytope, got {type(polytope).__name__}."
        )
    return polytope.volume / cap_hull_volume(ball, point)


def _check(
    ball: object, point: object, center: object | None
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Validate; return |r|, the world axis u, the polygon basis (e1, e2) and the translation."""
    if not isinstance(ball, GeodesicBall):
        raise InvalidInputError(f"Expected `ball` to be a GeodesicBall, got {type(ball).__name__}.")
    if ball.radius <= 0:
        raise InvalidInputError(
            f"Expected `ball` to have a radius in (0, pi/2), got {ball.radius!r}."
        )
    r = as_finite_array(point, "point", (3,))
    radius = float(np.linalg.norm(r))
    if radius == 0:
        raise InvalidInputError("Expected `point` to be non-zero, got the origin.")
    offset = np.zeros(3) if center is None else as_finite_array(center, "center", (3,))
    axis = ball.center @ r / radius
    reference = np.eye(3)[np.argmin(np.abs(axis))]
    e1 = reference - (reference @ axis) * axis
    e1 /= np.linalg.norm(e1)
    return radius, axis, np.stack([e1, np.cross(axis, e1)]), offset


def _build(vertices: np.ndarray, ball: GeodesicBall) -> Polytope:
    try:
        return Polytope.from_vertices(vertices)
    except InvalidInputError as exc:
        # Only a cap too thin for floating point (height |r| rho^2 / 2) gets here.
        raise InvalidInputError(
            f"Expected `ball` to have a radius large enough for a full-dimensional enclosure in "
            f"floating point, got {ball.radius!r}."
        ) from exc


def _polygon(k: int, basis: np.ndarray) -> np.ndarray:
    """Vertices (k, 3) of the k-gon of circumradius 1 whose edge midpoints are at 2 pi j / k."""
    angles = (2 * np.arange(k) + 1) * np.pi / k
    return np.column_stack([np.cos(angles), np.sin(angles)]) @ basis
