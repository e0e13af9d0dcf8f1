"""The result of an RG-OCP solve, and the helpers that build it.

:class:`RGOCPResult` is complete when constructed and never changed after (its status is a
:class:`~rgocp.status.Status`, its timings a read-only mapping in ms from :func:`timings`);
:func:`dataclasses.replace` makes a new one. The convex, QP and conic paths build theirs after
the exact re-check of :func:`rgocp.ocp.certificate.recheck`; :func:`build_result` builds the
NLP baseline's from its raw answer, re-checked with :func:`recheck_residuals`, which also
re-checks the SCP's answers of linear dynamics in :func:`rgocp.ocp.solve`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from ..dynamics import LinearDynamics
from ..status import Status

__all__ = [
    "STATUSES",
    "RGOCPResult",
    "build_result",
    "normalise_rows",
    "recheck_residuals",
    "timings",
]

#: Every status a solve can end with (:class:`~rgocp.status.Status`); only OPTIMAL is a success.
STATUSES = tuple(Status)


def timings(build_s: float, solve_s: float, solver_s: float | None = None) -> Mapping[str, float]:
    """The read-only timings of a result, ms: ``build``, ``solve``, ``total`` (and ``solver``).

    Parameters
    ----------
    build_s, solve_s : float
        Wall time of building the program (0 for a re-solve) and of the solve, s.
    solver_s : float, optional
        The solver's own setup and solve time inside ``solve_s``, s (NaN when it reports none).
    """
    out = {"build": 1e3 * build_s, "solve": 1e3 * solve_s, "total": 1e3 * (build_s + solve_s)}
    if solver_s is not None:
        out["solver"] = 1e3 * solver_s
    return MappingProxyType(out)


@dataclass(frozen=True)
class RGOCPResult:
    """What a solve found, and how.

    Attributes
    ----------
    status : Status
        How the solve ended (a ``str`` enum: ``str(status)`` is "solved", "inaccurate", ...).
    reason : str
        What happened, in words a user can act on.
    u_nominal : ndarray, shape (N, m)
        Nominal controls ``u*``, N; NaN when no solution was found.
    x_nominal : ndarray, shape (N+1, n)
        Nominal trajectory.
    R_delta : float
        Radius of the control ball, N.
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
        "convex", "nlp" or "scp".
    backend : str
        The registry name of the solver (``"cvxpy:clarabel"``, ``"qp:piqp"``, ``"nlp:ipopt"``).
    iterations : int
        Iterations of the method: 1 for a convex solve, IPOPT's iterations for the NLP, the
        SCP's convex subproblems.
    history : tuple
        Per-iteration records of the SCP (empty for the other methods).
    timings_ms : mapping
        ``build``, ``solve`` and ``total`` wall times, ms, and ``solver`` (the solver's own time)
        when known; read-only.
    certified : bool
        Whether the answer carries the guarantee; False unless a check that can fail said so.
        For linear dynamics: when the exact re-check of
        :func:`~rgocp.ocp.certificate.recheck` holds (every limit at its worst case over the
        control set, between samples too, every target point reached by a witness
        ``|s| <= 1``), evaluated from ``(u*, R)`` alone without margin. Nonlinear answers are
        not certified unless their path says how (:func:`rgocp.verify.verify` checks them by
        simulation). Never True for a status other than OPTIMAL.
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

    status: Status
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
    history: Sequence[Any] = field(default_factory=tuple)
    timings_ms: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))
    certified: bool = False
    witnesses: np.ndarray | None = None
    containment: str = "sampled"
    offsets: str = "constant"
    recheck_slack: float = float("nan")

    def __post_init__(self) -> None:
        # Normalised at construction (not after): a word of an older document becomes the enum,
        # and the containers become read-only so the result stays as it was built.
        object.__setattr__(self, "status", Status.parse(self.status))
        object.__setattr__(self, "history", tuple(self.history))
        object.__setattr__(self, "timings_ms", MappingProxyType(dict(self.timings_ms)))
        # Fail closed: whatever a path claimed, an answer that is not OPTIMAL carries no
        # guarantee (a failed or unverified solve is never certified).
        object.__setattr__(self, "certified", bool(self.certified) and self.success)

    @classmethod
    def unsolved(
        cls,
        problem: Any,
        status: Status | str,
        reason: str,
        method: str,
        backend: str,
        **fields: Any,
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
        """True only for status OPTIMAL ("solved")."""
        return self.status is Status.OPTIMAL

    def __str__(self) -> str:
        """A few lines like scipy's ``OptimizeResult``: no arrays but the scalars that matter."""
        times = ", ".join(f"{k} {v:.3g}" for k, v in self.timings_ms.items())
        rows = [
            ("success", str(self.success)),
            ("status", f"{self.status.name} ({self.status})"),
            ("reason", self.reason),
            ("cost", f"{self.cost:.6g}"),
            ("R_delta", f"{self.R_delta:.6g} N"),
            ("method", f"{self.method} ({self.backend})"),
            ("iterations", str(self.iterations)),
            ("certified", str(self.certified)),
            ("timings_ms", times or "-"),
        ]
        width = max(len(key) for key, _ in rows)
        return "\n".join(f"{key.rjust(width)}: {value}" for key, value in rows)

    def __repr__(self) -> str:
        total = self.timings_ms.get("total", float("nan"))
        return (
            f"RGOCPResult(status={self.status.name}, cost={self.cost:.6g}, "
            f"R_delta={self.R_delta:.6g}, method={self.method!r}, backend={self.backend!r}, "
            f"iterations={self.iterations}, total_ms={total:.3g})"
        )

    def to_dict(self) -> dict[str, Any]:
        """Every field as plain Python (lists, floats, str), ready for ``json.dumps``.

        NaN stays NaN (``json.dumps`` writes it as ``NaN``; :func:`rgocp.results.write_result`
        writes null). The SCP history is a list of dicts of its records' fields.
        """
        import dataclasses

        def plain(value: Any) -> Any:
            if isinstance(value, Status):
                return value.value
            if isinstance(value, np.ndarray):
                return value.tolist()
            if isinstance(value, Mapping):
                return {str(k): plain(v) for k, v in value.items()}
            if dataclasses.is_dataclass(value) and not isinstance(value, type):
                return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
            if isinstance(value, (list, tuple)):
                return [plain(v) for v in value]
            if isinstance(value, np.generic):
                return value.item()
            return value

        out = {f.name: plain(getattr(self, f.name)) for f in dataclasses.fields(self)}
        out["success"] = self.success
        return out


def build_result(
    problem: Any,
    status: Status,
    reason: str,
    answer: tuple[np.ndarray, np.ndarray, float, np.ndarray] | None,
    *,
    method: str,
    backend: str,
    timings_ms: Mapping[str, float],
    iterations: int = 1,
    history: Sequence[Any] = (),
    certified: bool | None = None,
    offset_response: np.ndarray | None = None,
    coefficients: str = "mu",
    check: bool = True,
    cost: float | None = None,
) -> RGOCPResult:
    """The result of one solve from the solver's raw answer, re-checked (the NLP baseline's).

    Parameters
    ----------
    problem : RGOCP
    status : Status
        The solver's status, mapped through its table.
    reason : str
        The solver's words (or rgocp's, for a failure it diagnosed).
    answer : (u (N, m), x (N+1, n), R, coefficients (V, M)) or None
        The raw point, exactly as the solver returned it; None when it returned none (the
        arrays are then NaN whatever ``status`` says).
    method, backend : str
        See :class:`RGOCPResult`.
    timings_ms : mapping
        From :func:`timings`.
    iterations : int, optional
    history : sequence, optional
    certified : bool, optional
        Default: the re-check's verdict (linear dynamics, an OPTIMAL status and ``check``);
        False otherwise. True is taken only for an OPTIMAL answer that passes the re-check.
    offset_response : ndarray, shape (N+1, n, m), optional
        ``G_k``, to roll the samples out as ``x + R G s`` (exact for an affine model); without
        it they are rolled out through the dynamics.
    coefficients : {"mu", "lambda"}
        Whether the fourth entry of ``answer`` is ``mu = R Lambda`` or ``Lambda``.
    check : bool
        Re-check an OPTIMAL answer with :func:`recheck_residuals` (linear dynamics only: the
        residuals are those of the exact discretisation; False for an answer of another model).
    cost : float, optional
        The solver's cost; recomputed from ``(u, R)`` by default.

    Returns
    -------
    RGOCPResult
        OPTIMAL only if the re-check passes; otherwise OPTIMAL_INACCURATE with the largest
        residual in the reason.
    """
    status = Status.parse(status)
    rechecked = check and isinstance(problem.dynamics, LinearDynamics)
    # A claim defaults to False: only the re-check below (or the caller's own) can set it.
    certified = bool(status is Status.OPTIMAL and (rechecked if certified is None else certified))
    common = {
        "method": method,
        "backend": backend,
        "iterations": int(iterations),
        "history": tuple(history),
        "timings_ms": timings_ms,
        "certified": certified,
    }
    if answer is None:
        return RGOCPResult.unsolved(problem, status, reason, **common)
    u, x, R_raw, raw = (
        np.asarray(answer[0], float),
        np.asarray(answer[1], float),
        float(answer[2]),
        np.asarray(answer[3], float),
    )
    R = max(R_raw, 0.0)
    mu = raw if coefficients == "mu" else R * raw
    S = problem.directions
    if offset_response is not None:
        rollouts = x[None] + R * np.einsum("kam,jm->jka", offset_response, S)
    else:
        x0 = np.broadcast_to(problem.x0, (len(S), len(problem.x0)))
        rollouts = problem.dynamics.rollout(x0, u[None] + R * S[:, None, :], problem.dt)
    result = RGOCPResult(
        status=status,
        reason=reason,
        u_nominal=u,
        x_nominal=x,
        R_delta=R,
        Lambda=normalise_rows(raw),
        directions=S,
        rollouts=rollouts,
        cost=problem.cost(u, R_raw) if cost is None else float(cost),
        **common,
    )
    if check and status is Status.OPTIMAL:
        return recheck_residuals(problem, result, (u, x, R_raw, mu))
    return result


def recheck_residuals(
    problem: Any,
    result: RGOCPResult,
    answer: tuple[np.ndarray, np.ndarray, float, np.ndarray] | None = None,
    *,
    ignore: Sequence[str] = (),
) -> RGOCPResult:
    """``result``, or a copy marked OPTIMAL_INACCURATE if its answer violates a constraint.

    The check is :func:`~rgocp.ocp.residuals.residuals` with tolerance
    :data:`~rgocp.ocp.residuals.RESIDUAL_TOL` in each constraint's units; it needs linear
    dynamics (for nonlinear ones the result is returned unchanged: only simulation,
    :mod:`rgocp.verify`, can check it).

    Parameters
    ----------
    problem : RGOCP
    result : RGOCPResult
    answer : (u, x, R, mu), optional
        The raw point; by default the result's own ``(u_nominal, x_nominal, R_delta,
        R_delta Lambda)``.
    ignore : sequence of str
        Residual families not to check, for a path whose rows differ from the convex
        program's (the SCP's tighter obstacle rows: ``("obstacles",)``).
    """
    from dataclasses import replace

    from .residuals import RESIDUAL_TOL, residuals

    if not result.success or not isinstance(problem.dynamics, LinearDynamics):
        return result
    if answer is None:
        R = result.R_delta
        answer = (result.u_nominal, result.x_nominal, R, R * result.Lambda)
    u, x, R, mu = answer
    found = residuals(problem, u, R, mu, x).items
    checked = {name: value for name, value in found.items() if name not in ignore}
    worst = max(checked, key=checked.__getitem__)
    if checked[worst] <= RESIDUAL_TOL:
        return result
    if worst == "acceleration":  # the user's claim, not the solver's accuracy, is at fault
        return replace(
            result,
            status=Status.OPTIMAL_INACCURATE,
            certified=False,
            reason=(
                f"{result.reason}; but `a_max` = {problem.a_max:g} m/s^2 is refuted by the plan "
                f"(a trajectory of the set accelerates {checked[worst]:.3g} m/s^2 beyond it), "
                "and the obstacle rows rest on it: give a true bound of the set's acceleration"
            ),
        )
    return replace(
        result,
        status=Status.OPTIMAL_INACCURATE,
        certified=False,
        reason=(
            f"the solver reported optimal ({result.reason}), but rgocp's re-check finds the "
            f"`{worst}` constraint violated by {checked[worst]:.3g} (tolerance {RESIDUAL_TOL:g}"
            "; see rgocp.ocp.residuals): tighten the solver's tolerances or use another backend"
        ),
    )


def normalise_rows(coefficients: np.ndarray) -> np.ndarray:
    """Rows scaled to sum 1 (``Lambda`` from ``mu`` or from a solver's rounding); uniform if 0."""
    c = np.clip(coefficients, 0.0, None)
    sums = c.sum(axis=1, keepdims=True)
    return np.where(sums > 0, c / np.where(sums > 0, sums, 1.0), 1.0 / c.shape[1])
