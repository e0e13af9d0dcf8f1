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

from ..lazy import lazy_attributes

_LAZY = {
    "DirectSCPSolver": ".direct",
    "Evaluation": ".direct",
    "Linearization": ".linearization",
    "NONCONVEX_KINDS": ".problem",
    "NonconvexConstraint": ".problem",
    "RadiusUpdate": ".trust_region",
    "SCPIteration": ".result",
    "SCPProblem": ".problem",
    "SCPResult": ".result",
    "SCPSettings": ".settings",
    "SCPSolver": ".scvx",
    "SCPStatus": ".result",
    "SCPTimings": ".result",
    "Solution": ".direct",
    "Subproblem": ".direct",
    "TRUST_REGION_KINDS": ".settings",
    "TrustRegion": ".trust_region",
    "check_solver": ".settings",
    "solve_scp": ".scvx",
    "update_radius": ".trust_region",
}

__all__ = sorted(_LAZY)


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, __all__)
