"""The result of an RG-OCP solve."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["STATUSES", "RGOCPResult", "normalise_rows"]

#: Every status a solve can end with; only "solved" is a success.
STATUSES = (
    "solved",
    "infeasible",
    "inaccurate",
    "converged_infeasible",
    "iteration_limit",
    "solver_failure",
)


@dataclass(frozen=True)
class RGOCPResult:
    """What a solve found, and how.

    Attributes
    ----------
    status : str
        One of :data:`STATUSES`.
    reason : str
        What happened, in words a user can act on.
    u_nominal : ndarray, shape (N, m)
        Nominal controls ``u*``; NaN when no solution was found.
    x_nominal : ndarray, shape (N+1, n)
        Nominal trajectory.
    R_delta : float
        Radius of the control ball.
    Lambda : ndarray, shape (V, M), or None
        Convex coefficients writing each target vertex as a combination of the rolled-out
        endpoints (rows sum to 1): the paper's sampled containment only, else None.
    directions : ndarray, shape (M, m)
        The unit directions ``s_j`` of the control cover.
    rollouts : ndarray, shape (M, N+1, n)
        Trajectories of ``u* + R_delta s_j``.
    cost : float
        ``sum_i (w_u u_i.u_i + w_R R_delta^2) / 2``.
    method : str
        "convex" or "scp".
    backend : str
        The convex solver used.
    iterations : int
        Convex solves performed (1 for the convex method).
    history : list
        Per-iteration records of the SCP (empty for the convex method).
    timings_ms : dict
        ``build``, ``solve`` and ``total`` wall times, ms.
    certified : bool
        Whether the answer carries the guarantee. For linear dynamics: when the exact re-check
        of :func:`~rgocp.ocp.certificate.recheck` holds (every limit at its worst case over the
        control set, every target point reached by a witness ``|s| <= 1``), evaluated from
        ``(u*, R)`` alone without margin. Nonlinear answers are not certified unless their
        path says how (:func:`rgocp.verify.verify` checks them by simulation).
    witnesses : ndarray, shape (V, m), or None
        For each target point of the containment rows (the hull vertices of the target set, or
        the vertices of its outer polytope for the sampled form) a constant offset ``s_i``,
        ``|s_i| <= 1``, whose control ``u* + R s_i`` ends there; None without a solution.
    containment : str
        The containment form (:data:`~rgocp.ocp.problem.CONTAINMENTS`).
    offsets : str
        The control set the guarantee covers: ``"per_step"`` (one offset per step) or
        ``"constant"`` (one for the horizon).
    recheck_slack : float
        Worst relative violation found by the exact re-check (<= 0 when certified; NaN when
        not re-checked).
    """

    status: str
    reason: str
    u_nominal: np.ndarray
    x_nominal: np.ndarray
    R_delta: float
    Lambda: np.ndarray | None
    directions: np.ndarray
    rollouts: np.ndarray
    cost: float
    method: str
    backend: str
    iterations: int
    history: list[Any] = field(default_factory=list)
    timings_ms: dict[str, float] = field(default_factory=dict)
    certified: bool = True
    witnesses: np.ndarray | None = None
    containment: str = "sampled"
    offsets: str = "constant"
    recheck_slack: float = float("nan")

    @classmethod
    def unsolved(
        cls, problem: Any, status: str, reason: str, method: str, backend: str, **fields: Any
    ) -> RGOCPResult:
        """A result without a solution: NaN arrays shaped for ``problem`` (an RGOCP)."""
        N, n, m = problem.N, problem.dynamics.n_state, problem.dynamics.n_control
        V, M = len(problem.target_vertices), len(problem.directions)
        return cls(
            status=status,
            reason=reason,
            u_nominal=np.full((N, m), np.nan),
            x_nominal=np.full((N + 1, n), np.nan),
            R_delta=float("nan"),
            Lambda=np.full((V, M), np.nan) if problem.containment == "sampled" else None,
            directions=problem.directions,
            rollouts=np.full((M, N + 1, n), np.nan),
            cost=float("nan"),
            method=method,
            backend=backend,
            iterations=fields.pop("iterations", 1),
            certified=fields.pop("certified", False),
            containment=problem.containment,
            offsets=problem.offsets,
            **fields,
        )

    @property
    def success(self) -> bool:
        """True only for status "solved"."""
        return self.status == "solved"


def normalise_rows(coefficients: np.ndarray) -> np.ndarray:
    """Rows scaled to sum 1 (``Lambda`` from ``mu`` or from a solver's rounding); uniform if 0."""
    c = np.clip(coefficients, 0.0, None)
    sums = c.sum(axis=1, keepdims=True)
    return np.where(sums > 0, c / np.where(sums > 0, sums, 1.0), 1.0 / c.shape[1])
