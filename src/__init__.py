"""rgocp: Reachability-Guaranteed Optimal Control.

Plan a set of controls that provably reaches every configuration an uncertain moving target can be
in at the interception time, with every trajectory of the set respecting the limits between samples
too. The method is the RG-OCP of the paper in ``shared/paper``.
"""

from .errors import InvalidInputError, RGOCPError, SolverError, SolverNotAvailableError

__version__ = "0.1.0"

__all__ = [
    "InvalidInputError",
    "RGOCPError",
    "SolverError",
    "SolverNotAvailableError",
    "__version__",
]
