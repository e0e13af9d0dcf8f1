"""The certification gate of the convex RG-OCP: raw solver answers in, results out.

Every convex backend (cvxpy, qpsolvers, Clarabel direct, the IPOPT baseline) returns a
:class:`RawAnswer`, what its solver said and nothing more, and :func:`assemble` alone turns it
into an :class:`~rgocp.ocp.RGOCPResult`: it rolls the nominal out again from ``u*`` with the
program's own discrete model, runs the exact re-check of :func:`~rgocp.ocp.certificate.recheck`
from ``(u*, R)`` alone (every limit at its worst case over the control set, between samples
too, and the containment by its least-norm witnesses), and sets ``certified`` only when the
solver said OPTIMAL and that re-check holds. An answer the re-check refutes is reported
``inaccurate`` with the worst row; a failed solve keeps its status and the backend's reason.
No backend decides ``certified``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from ..status import Status
from .certificate import Recheck, recheck
from .containment import Containment, make_containment
from .control_set import OffsetResponse, discrete_model
from .result import RGOCPResult

__all__ = ["Certifier", "RawAnswer", "assemble"]

#: Statuses with a point worth re-checking.
_WITH_POINT = (Status.OPTIMAL, Status.OPTIMAL_INACCURATE)


@dataclass(frozen=True)
class RawAnswer:
    """What a solver returned for one solve, before any check.

    Attributes
    ----------
    status : Status
        The solver's own code mapped through its family's table.
    message : str
        The solver's words, or the backend's for a failure it explained (an infeasibility
        diagnosis, a stopped solve).
    u : ndarray, shape (N, m), or None
        Nominal controls, N; None when the solver returned no point.
    R : float
        Radius of the control ball, N (NaN without a point).
    Lambda : ndarray, shape (V, M), or None
        The sampled form's convex coefficients (rows sum to 1), for the result only.
    method, backend : str
        ``"convex"`` or ``"nlp"``, and the registry name.
    iterations : int
    timings_ms : mapping
    """

    status: Status
    message: str
    u: np.ndarray | None
    R: float = float("nan")
    Lambda: np.ndarray | None = None
    method: str = "convex"
    backend: str = ""
    iterations: int = 1
    timings_ms: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))


class Certifier:
    """The exact re-check of one problem structure, built once and kept by its program.

    Parameters
    ----------
    problem : RGOCP
        Linear dynamics.
    model : (A, B, c), optional
        The discrete model the program is posed with (default: the exact discretisation).
    response : OffsetResponse, optional
    containment : Containment, optional
        The program's own, when it has built them.
    """

    def __init__(
        self,
        problem: object,
        model: tuple[np.ndarray, np.ndarray, np.ndarray | None] | None = None,
        response: OffsetResponse | None = None,
        containment: Containment | None = None,
    ) -> None:
        p = problem
        self.problem = p
        self.model = discrete_model(p) if model is None else model
        if response is None:
            response = OffsetResponse(*self.model[:2], p.offsets, p.offset_start)
        self.response = response
        if containment is None:
            containment = make_containment(p, response.endpoint(p.position_indices))
        self.containment = containment

    def check(
        self, u: np.ndarray, R: float, target: object, endpoint: np.ndarray, x0: np.ndarray
    ) -> Recheck:
        """:func:`~rgocp.ocp.certificate.recheck` of ``(u, R)`` with the values in force."""
        return recheck(
            self.problem, self.model, self.response, self.containment, target, endpoint, x0, u, R
        )


def assemble(
    raw: RawAnswer,
    certifier: Certifier,
    *,
    problem: object | None = None,
    target: object | None = None,
    endpoint: np.ndarray | None = None,
    x0: np.ndarray | None = None,
) -> RGOCPResult:
    """The result of one solve: ``raw`` re-checked exactly, ``certified`` decided here alone.

    Parameters
    ----------
    raw : RawAnswer
    certifier : Certifier
        The problem structure the answer was solved on.
    problem : RGOCP, optional
        The problem with the values in force (default: the certifier's).
    target, endpoint, x0 : optional
        The target set, nominal endpoint (m) and initial state in force after a re-solve
        (default: ``problem``'s).

    Returns
    -------
    RGOCPResult
        ``certified`` only for an OPTIMAL answer whose re-check holds; an answer that fails it
        is OPTIMAL_INACCURATE with the worst row in ``reason``.
    """
    p = certifier.problem if problem is None else problem
    common = {
        "method": raw.method,
        "backend": raw.backend,
        "iterations": int(raw.iterations),
        "timings_ms": raw.timings_ms,
    }
    status = Status.parse(raw.status)
    if raw.u is None or status not in _WITH_POINT:
        return RGOCPResult.unsolved(p, status, raw.message, **common)
    u = np.asarray(raw.u, dtype=float)
    R = max(float(raw.R), 0.0)
    target = p.target if target is None else target
    endpoint = p.nominal_endpoint if endpoint is None else endpoint
    x0 = p.x0 if x0 is None else x0
    check = certifier.check(u, R, target, endpoint, x0)
    reason = raw.message
    if not check.holds:
        status = Status.OPTIMAL_INACCURATE
        reason = (
            f"the solver's answer fails the exact re-check by {check.worst:.3g} (relative) at "
            f"{check.where}; not certified"
        )
    S = p.directions
    G = certifier.response.constant  # (N+1, n, m)
    return RGOCPResult(
        status=status,
        reason=reason,
        u_nominal=u,
        x_nominal=check.x,
        R_delta=R,
        Lambda=raw.Lambda,
        directions=S,
        rollouts=check.x[None] + R * np.einsum("kam,jm->jka", G, S),
        cost=float(p.cost(u, R)),
        certified=status is Status.OPTIMAL and check.holds,
        witnesses=check.witnesses,
        containment=p.containment,
        offsets=p.offsets,
        recheck_slack=check.worst,
        **common,
    )
