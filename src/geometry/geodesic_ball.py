"""Geodesic balls on SO(3).

``B(Ro, rho) = {Ro exp(hat(xi)) : |xi| <= rho}``, the set of rotations within angle ``rho`` of the
centre ``Ro`` (paper eq. GeodesicBall). A ball is strongly convex only for ``rho < pi/2``
(Hartley et al., the paper's Lemma LimitingRadius); rgocp refuses anything larger, since every
enclosure built on a ball relies on that convexity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..checks import as_positive_float
from ..errors import InvalidInputError
from . import so3

__all__ = ["CONVEXITY_RADIUS", "GeodesicBall", "check_ball_radius"]

#: Radius, in radians, below which a geodesic ball of SO(3) is strongly convex.
CONVEXITY_RADIUS = np.pi / 2


def check_ball_radius(radius: object, name: str = "radius") -> float:
    """Return ``radius`` as a float in ``[0, pi/2)`` or raise :class:`InvalidInputError`."""
    value = as_positive_float(radius, name, allow_zero=True)
    if value >= CONVEXITY_RADIUS:
        raise InvalidInputError(
            f"Expected `{name}` to be in [0, pi/2) so that the geodesic ball is strongly convex, "
            f"got {value!r}."
        )
    return value


@dataclass(frozen=True)
class GeodesicBall:
    """A geodesic ball ``B(center, radius)`` on SO(3).

    Parameters
    ----------
    center : array_like, shape (3, 3), or scipy.spatial.transform.Rotation
        Centre rotation, world-from-body.
    radius : float
        Angular radius, radians, in ``[0, pi/2)``.
    """

    center: np.ndarray
    radius: float

    def __post_init__(self) -> None:
        center = so3.as_rotation_matrix(self.center, "center")
        if center.shape != (3, 3):
            raise InvalidInputError(f"Expected `center` to have shape (3, 3), got {center.shape}.")
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "radius", check_ball_radius(self.radius, "radius"))

    @classmethod
    def _of_rotation(cls, center: np.ndarray, radius: float) -> GeodesicBall:
        """Internal: the ball of a ``center`` that is a rotation by construction (a validated
        measurement's, an integrated motion's: unit quaternions' matrices), without checking
        it again; the radius is checked as always. The online cycle makes two per
        measurement, and the orthonormality and determinant test of the constructor is most
        of their cost."""
        ball = object.__new__(cls)
        object.__setattr__(ball, "center", center)
        object.__setattr__(ball, "radius", check_ball_radius(radius, "radius"))
        return ball

    def distance(self, R: object) -> np.ndarray:
        """Geodesic distance from the centre to rotations ``R`` of shape ``(..., 3, 3)``."""
        return so3.distance(self.center, R)

    def contains(self, R: object, atol: float = 0.0) -> np.ndarray:
        """Whether each rotation of ``R`` lies in the ball (within ``atol`` radians)."""
        return self.distance(R) <= self.radius + atol

    def padded(self, pad: float) -> GeodesicBall:
        """The ball with the same centre and radius ``radius + pad``."""
        pad = as_positive_float(pad, "pad", allow_zero=True)
        return GeodesicBall(self.center, self.radius + pad)

    def from_tangent(self, xi: object) -> np.ndarray:
        """Rotations ``center @ exp(hat(xi))`` for tangent vectors ``xi`` of shape ``(..., 3)``."""
        return self.center @ so3.exp(xi)

    def to_tangent(self, R: object) -> np.ndarray:
        """Tangent vectors ``log(center^T R)``, shape ``(..., 3)``: the inverse of from_tangent."""
        return so3.log(self.center.T @ so3.as_rotation_matrix(R, "R"))

    def sample(self, n: int, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """Rotations drawn uniformly in the tangent ball ``|xi| <= radius``, shape ``(n, 3, 3)``.

        Uniform in the rotation-vector ball, which is what the paper's parametric uncertainty
        means; it is not the Haar measure restricted to the ball.
        """
        rng = np.random.default_rng(rng)
        direction = rng.normal(size=(n, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        length = self.radius * rng.random(n) ** (1.0 / 3.0)
        return self.from_tangent(direction * length[:, None])

    def sample_boundary(self, n: int, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """Rotations drawn uniformly on the boundary ``|xi| = radius``, shape ``(n, 3, 3)``."""
        rng = np.random.default_rng(rng)
        direction = rng.normal(size=(n, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        return self.from_tangent(self.radius * direction)
