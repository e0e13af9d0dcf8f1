"""The certification gate of the RG-OCP: raw solver answers in, results out.

Every backend (cvxpy, qpsolvers, Clarabel direct, the IPOPT baseline, the linear and the
nonlinear SCP) returns a :class:`RawAnswer`, what its solver said and nothing more, and
:func:`assemble` alone turns it into an :class:`~rgocp.ocp.RGOCPResult`. It hands ``(u*, R)``
to the problem's certifier, which re-checks the answer from those alone, and sets ``certified``
only when the solver said OPTIMAL, the certifier gives guarantees and its check holds. An answer
a certifier refutes is reported ``inaccurate`` with the worst row; a failed solve keeps its
status and the backend's reason. No backend decides ``certified``.

A certifier (:class:`CertifierLike`) is one of

- :class:`Certifier`, linear dynamics: the nominal rolled out again with the program's own
  discrete model and the exact re-check of :func:`~rgocp.ocp.certificate.recheck` (every limit
  at its worst case over the control set, between samples too, and the containment by its
  least-norm witnesses);
- :class:`~rgocp.ocp.brouwer.BrouwerCertifier`, nonlinear dynamics with a second-order bound:
  the Brouwer certificate at the final ``u*``;
- :class:`~rgocp.ocp.brouwer.SampledCertifier`, nonlinear dynamics without one: no guarantee,
  said in the reason.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from time import perf_counter
from types import MappingProxyType
from typing import Protocol

import numpy as np

from ..status import Status
from .certificate import Recheck, recheck
from .containment import make_containment
from .control_set import OffsetResponse, check_model, discrete_model
from .result import RGOCPResult, timings

__all__ = ["WITH_POINT", "Certifier", "CertifierLike", "RawAnswer", "assemble"]

#: Statuses with a point worth re-checking.
WITH_POINT = (Status.OPTIMAL, Status.OPTIMAL_INACCURATE)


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
    method, backend, iterations, timings_ms, history
        As the result's (:class:`~rgocp.ocp.RGOCPResult`).
    clock : (build_s, started, solver_s), optional
        Instead of ``timings_ms``: the build time, s, when the solve started
        (``perf_counter``) and the solver's own time, s (or None); the timings are then taken
        when the result is made, the gate's work counted in the solve.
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
    clock: tuple[float, float, float | None] | None = None
    history: tuple = ()


class CertifierLike(Protocol):
    """What :func:`assemble` needs of a problem structure's re-check."""

    #: Whether a check that holds certifies the answer (False: the formulation has no
    #: certificate, and the check says why in its note).
    guarantees: bool
    #: The containment form and the offsets the guarantee covers, for the result.
    containment: str
    offsets: str
    problem: object

    def check(
        self, u: np.ndarray, R: float, target: object, endpoint: np.ndarray, x0: np.ndarray
    ) -> Recheck:
        """The re-check of ``(u, R)`` with the values in force."""

    def rollouts(self, check: Recheck, u: np.ndarray, R: float, x0: np.ndarray) -> np.ndarray:
        """The trajectories of ``u + R s_j``, shape (M, N+1, n)."""


class Certifier:
    """The exact re-check of one problem structure, built once and kept by its program.

    Parameters
    ----------
    problem : RGOCP
        Linear dynamics.
    model : (A, B, c), optional
        The discrete affine model the program is posed with, checked here
        (:func:`~rgocp.ocp.control_set.check_model`; default: the exact discretisation).
    """

    def __init__(
        self, problem: object, model: tuple[np.ndarray, np.ndarray, np.ndarray | None] | None = None
    ) -> None:
        self.problem = p = problem
        N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
        self.model = discrete_model(p) if model is None else check_model(model, N, n, m)
        self.response = OffsetResponse(*self.model[:2], p.offsets, p.offset_start)
        #: The containment rows the answer is checked against (the programs pose theirs).
        self.target_rows = make_containment(p, self.response.endpoint(p.position_indices))
        self.containment, self.offsets = p.containment, p.offsets

    guarantees = True

    def check(
        self, u: np.ndarray, R: float, target: object, endpoint: np.ndarray, x0: np.ndarray
    ) -> Recheck:
        """:func:`~rgocp.ocp.certificate.recheck` of ``(u, R)`` with the values in force."""
        return recheck(
            self.problem, self.model, self.response, self.target_rows, target, endpoint, x0, u, R
        )

    def rollouts(self, check: Recheck, u: np.ndarray, R: float, x0: np.ndarray) -> np.ndarray:
        """``x_nom + R G s_j`` (exact for linear dynamics), shape (M, N+1, n)."""
        G = self.response.constant  # (N+1, n, m); one matrix product (einsum took twice as long)
        S = self.problem.directions
        return check.x[None] + R * (S @ G.reshape(-1, G.shape[2]).T).reshape(len(S), *G.shape[:2])


def assemble(
    raw: RawAnswer,
    certifier: CertifierLike | None,
    *,
    problem: object | None = None,
    target: object | None = None,
    endpoint: np.ndarray | None = None,
    x0: np.ndarray | None = None,
    with_rollouts: bool = True,
) -> RGOCPResult:
    """The result of one solve: ``raw`` re-checked by ``certifier``, ``certified`` decided here
    alone (as the module docstring says).

    ``problem`` is the problem with the values in force (default: the certifier's; required
    where ``certifier`` is None, which only an answer without a point may be), and
    ``target``, ``endpoint`` (m), ``x0`` the values in force after a re-solve (default:
    ``problem``'s). ``with_rollouts=False`` leaves the result's ``rollouts`` empty, shape
    (0, N+1, n) (they play no part in the re-check).
    """
    p = certifier.problem if problem is None else problem
    common = {
        "method": raw.method,
        "backend": raw.backend,
        "iterations": int(raw.iterations),
        "history": tuple(raw.history),
    }
    status = Status.parse(raw.status)
    if raw.u is None or status not in WITH_POINT:
        return RGOCPResult.unsolved(p, status, raw.message, timings_ms=_timings(raw), **common)
    u = np.asarray(raw.u, dtype=float)
    if u.shape != (p.N, p.dynamics.n_control):
        why = (
            f"the solver returned controls of shape {u.shape}, not ({p.N}, {p.dynamics.n_control})"
        )
        return RGOCPResult.unsolved(p, Status.SOLVER_ERROR, why, timings_ms=_timings(raw), **common)
    R = max(float(raw.R), 0.0)
    target = p.target if target is None else target
    endpoint = p.nominal_endpoint if endpoint is None else endpoint
    x0 = p.x0 if x0 is None else x0
    check = certifier.check(u, R, target, endpoint, x0)
    reason = raw.message
    if certifier.guarantees and not check.holds:
        status = Status.OPTIMAL_INACCURATE
        reason = (
            f"the solver's answer fails the exact re-check by {check.worst:.3g} (relative) at "
            f"{check.where}; not certified"
        )
    else:
        reason += check.note
    lam = raw.Lambda if raw.Lambda is not None else check.Lambda
    if with_rollouts:
        rollouts = certifier.rollouts(check, u, R, x0)
    else:
        rollouts = np.empty((0, *np.shape(check.x)))
    return RGOCPResult(
        status=status,
        reason=reason,
        u_nominal=u,
        x_nominal=check.x,
        R_delta=R,
        Lambda=lam,
        directions=p.directions,
        rollouts=rollouts,
        cost=float(p.cost(u, R)),
        certified=status is Status.OPTIMAL and certifier.guarantees and check.holds,
        # Without witnesses of its own (the sampled formulation), the offsets the coefficients
        # claim; none where the solver returned no coefficients (an unsolved subproblem).
        witnesses=check.witnesses
        if check.witnesses is not None or lam is None
        else np.asarray(lam) @ p.directions,
        containment=certifier.containment,
        offsets=certifier.offsets,
        recheck_slack=check.worst,
        t=p.times,
        timings_ms=_timings(raw),
        **common,
    )


def _timings(raw: RawAnswer) -> Mapping[str, float]:
    """``raw``'s timings, or those of its clock, now."""
    if raw.clock is None:
        return raw.timings_ms
    build_s, started, solver_s = raw.clock
    return timings(build_s, perf_counter() - started, solver_s)
