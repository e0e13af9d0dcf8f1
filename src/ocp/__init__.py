"""The RG-OCP: problem statement, exact convex program, SCP formulation, results."""

from .convex import ConvexRGOCP
from .problem import CONTROL_SETS, RGOCP, Halfspace
from .result import STATUSES, RGOCPResult
from .scp import SCPRGOCP
from .solve import METHODS, solve

__all__ = [
    "CONTROL_SETS",
    "METHODS",
    "RGOCP",
    "SCPRGOCP",
    "STATUSES",
    "ConvexRGOCP",
    "Halfspace",
    "RGOCPResult",
    "solve",
]
