"""The RG-OCP: problem statement, exact convex program, SCP formulation, backends, results."""

from .backends import (
    BACKENDS,
    available_backends,
    get_backend,
    make_solver,
    missing_backends,
)
from .conic import ConicRGOCP
from .convex import ConvexRGOCP
from .problem import CONTAINMENTS, CONTROL_SETS, RGOCP, Halfspace
from .qp import QPRGOCP
from .residuals import Residuals, residuals
from .result import STATUSES, RGOCPResult
from .scp import SCPRGOCP
from .solve import METHODS, solve

__all__ = [
    "BACKENDS",
    "CONTAINMENTS",
    "CONTROL_SETS",
    "METHODS",
    "QPRGOCP",
    "RGOCP",
    "SCPRGOCP",
    "STATUSES",
    "ConicRGOCP",
    "ConvexRGOCP",
    "Halfspace",
    "RGOCPResult",
    "Residuals",
    "available_backends",
    "get_backend",
    "make_solver",
    "missing_backends",
    "residuals",
    "solve",
]
