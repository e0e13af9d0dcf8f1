"""The RG-OCP: problem statement, exact convex program, SCP formulation, backends, results."""

from .backends import BACKENDS, available_backends, make_solver, missing_backends, residuals
from .convex import ConvexRGOCP
from .problem import CONTROL_SETS, RGOCP, Halfspace
from .qp import QPRGOCP
from .result import STATUSES, RGOCPResult
from .scp import SCPRGOCP
from .solve import METHODS, solve

__all__ = [
    "BACKENDS",
    "CONTROL_SETS",
    "METHODS",
    "QPRGOCP",
    "RGOCP",
    "SCPRGOCP",
    "STATUSES",
    "ConvexRGOCP",
    "Halfspace",
    "RGOCPResult",
    "available_backends",
    "make_solver",
    "missing_backends",
    "residuals",
    "solve",
]
