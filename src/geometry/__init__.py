"""Pure geometry on numpy and scipy: SO(3) maps, covers, means, convex sets, enclosures.

Nothing here imports a solver or a higher layer of rgocp.
"""

from . import caps, covers, means, sets, so3
from .caps import cap_hull_volume, cap_polytope, cap_prism, conservatism
from .covers import (
    SO3Cover,
    ball_cover,
    covering_angle,
    so3_ball_cover,
    so3_sphere_cover,
    sphere_cover,
)
from .geodesic_ball import CONVEXITY_RADIUS, GeodesicBall
from .means import enclosing_ball, enclosing_ball_gain, karcher_mean, karcher_means
from .sets import Ball, ConvexSet, Ellipsoid, PaddedSet, Polytope
from .target_set import TargetSet

__all__ = [
    "CONVEXITY_RADIUS",
    "Ball",
    "ConvexSet",
    "Ellipsoid",
    "GeodesicBall",
    "PaddedSet",
    "Polytope",
    "SO3Cover",
    "TargetSet",
    "ball_cover",
    "cap_hull_volume",
    "cap_polytope",
    "cap_prism",
    "caps",
    "conservatism",
    "covering_angle",
    "covers",
    "enclosing_ball",
    "enclosing_ball_gain",
    "karcher_mean",
    "karcher_means",
    "means",
    "sets",
    "so3",
    "so3_ball_cover",
    "so3_sphere_cover",
    "sphere_cover",
]
