"""rgocp: Reachability-Guaranteed Optimal Control.

Plan a set of controls that provably reaches every configuration an uncertain moving target can be
in at the interception time, with every trajectory of the set respecting the limits between samples
too. The method is the RG-OCP of the paper in ``shared/paper``.

The public names below load on first use, so that ``import rgocp`` stays light (the benchmarks set
the BLAS thread count before numpy loads).
"""

from __future__ import annotations

from .errors import InvalidInputError, RGOCPError, SolverError, SolverNotAvailableError
from .lazy import lazy_attributes

__version__ = "0.1.0"

_LAZY = {
    "DoubleIntegrator": "rgocp.dynamics",
    "Dynamics": "rgocp.dynamics",
    "GeodesicBall": "rgocp.geometry",
    "HCW": "rgocp.dynamics",
    "Halfspace": "rgocp.ocp",
    "LiftedTube": "rgocp.reach",
    "LinearDynamics": "rgocp.dynamics",
    "Polytope": "rgocp.geometry",
    "RGOCP": "rgocp.ocp",
    "RGOCPResult": "rgocp.ocp",
    "RigidBody": "rgocp.dynamics",
    "Status": "rgocp.status",
    "TargetTube": "rgocp.reach",
    "solve": "rgocp.ocp",
    "lifted_tube": "rgocp.reach",
    "target_tube": "rgocp.reach",
    "verify": "rgocp.verify",
}

__all__ = [
    "HCW",
    "RGOCP",
    "DoubleIntegrator",
    "Dynamics",
    "GeodesicBall",
    "Halfspace",
    "InvalidInputError",
    "LiftedTube",
    "LinearDynamics",
    "Polytope",
    "RGOCPError",
    "RGOCPResult",
    "RigidBody",
    "SolverError",
    "SolverNotAvailableError",
    "Status",
    "TargetTube",
    "__version__",
    "lifted_tube",
    "solve",
    "target_tube",
    "verify",
]


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, __all__)
