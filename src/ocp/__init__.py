"""The RG-OCP: problem statement, exact convex program, SCP formulation, backends, results.

The public names load on first use: the QP and conic paths never import cvxpy, which only the
cvxpy backends and the SCP need. (``solve`` and ``residuals`` share their modules' names, so they
are bound here at once: a lazy name would be shadowed by its module once that is imported.)
"""

from __future__ import annotations

from ..lazy import lazy_attributes
from .residuals import Residuals, residuals
from .solve import METHODS, solve

_LAZY = {
    "BACKENDS": ".registry",
    "CONTAINMENTS": ".problem",
    "CONTROL_SETS": ".problem",
    "QPRGOCP": ".qp",
    "RGOCP": ".problem",
    "SCPRGOCP": ".scp",
    "STATUSES": ".result",
    "ConicRGOCP": ".conic",
    "ConvexRGOCP": ".convex",
    "Halfspace": ".problem",
    "RGOCPResult": ".result",
    "available_backends": ".registry",
    "get_backend": ".registry",
    "make_solver": ".solve",
    "missing_backends": ".registry",
}

__all__ = ["METHODS", "Residuals", "residuals", "solve"]
__all__ += sorted(_LAZY)

__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, __all__)
