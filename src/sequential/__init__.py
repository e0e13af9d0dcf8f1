"""Generic sequential convex programming (SCvx).

Write the convex part of a problem in cvxpy, declare the smooth nonconvex constraints as
:class:`NonconvexConstraint`, and solve with :func:`solve_scp` or a reusable :class:`SCPSolver`.
The convex subproblem is built once with Parameters (DPP) and re-solved at each iteration; a trust
region, virtual controls with an exact l1 penalty and SCvx acceptance drive the iteration
(:class:`~rgocp.sequential.loop.SCvxLoop`). A problem whose subproblem is cheaper to assemble
directly in a solver's form follows :class:`Subproblem` and runs on :class:`DirectSCPSolver`,
the same loop. Nothing here knows of the RG-OCP: it plugs in through these same classes.
"""

from __future__ import annotations

from .direct import DirectSCPSolver, Evaluation, Solution, Subproblem
from .linearization import Linearization
from .problem import NONCONVEX_KINDS, NonconvexConstraint, SCPProblem
from .result import SCPIteration, SCPResult, SCPStatus, SCPTimings
from .scvx import SCPSolver, solve_scp
from .settings import TRUST_REGION_KINDS, SCPSettings, check_solver
from .trust_region import RadiusUpdate, TrustRegion, update_radius

__all__ = [
    "NONCONVEX_KINDS",
    "TRUST_REGION_KINDS",
    "DirectSCPSolver",
    "Evaluation",
    "Linearization",
    "NonconvexConstraint",
    "RadiusUpdate",
    "SCPIteration",
    "SCPProblem",
    "SCPResult",
    "SCPSettings",
    "SCPSolver",
    "SCPStatus",
    "SCPTimings",
    "Solution",
    "Subproblem",
    "TrustRegion",
    "check_solver",
    "solve_scp",
    "update_radius",
]
