"""The result of an RG-OCP solve.

:class:`RGOCPResult` is complete when constructed and never changed after (its status is a
:class:`~rgocp.status.Status`, its timings a read-only mapping in ms from :func:`timings`);
:func:`dataclasses.replace` makes a new one. Every result of linear dynamics is built by the
certification gate, :func:`rgocp.ocp.assemble.assemble`, from its solver's raw answer; the
nonlinear SCP's carry their formulation's own exact re-check (Brouwer) or none.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from ..status import Status

__all__ = [
    "STATUSES",
    "RGOCPResult",
    "normalise_rows",
    "timings",
]

#: Every status a solve can end with (:class:`~rgocp.status.Status`); only OPTIMAL is a success.
STATUSES = tuple(Status)


def timings(build_s: float, solve_s: float, solver_s: float | None = None) -> Mapping[str, float]:
    """The read-only timings of a result, ms: ``build``, ``solve``, ``total`` (and ``solver``)
    from the wall times of building the program (0 for a re-solve) and of the solve, and the
    solver's own setup and solve time inside the latter (NaN when it reports none), s."""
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
        Trajectories of ``u* + R_delta s_j``; empty, shape (0, N+1, n), from a program whose
        ``keep_rollouts`` is False (:class:`~rgocp.ocp.resolve.Program`).
    cost : float
        :meth:`~rgocp.ocp.RGOCP.cost` of the answer.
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
        Read-only, from :func:`timings`.
    certified : bool
        Whether the answer carries the guarantee: set by the certification gate
        (:mod:`~rgocp.ocp.assemble`) only when its certifier's check of ``(u*, R)`` holds;
        never True for a status other than OPTIMAL (:func:`rgocp.verify.verify` checks any
        answer by simulation).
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
    t : ndarray, shape (N+1,)
        The sample times of ``x_nominal`` and ``rollouts``, ``k dt``, s (as scipy's ``OdeResult``
        names them); empty for a result made without its problem.
    message, nit
        ``reason`` and ``iterations`` under the names of scipy's ``OptimizeResult``.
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
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))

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
            containment=problem.containment,
            offsets=problem.offsets,
            t=problem.times,
            **fields,
        )

    @property
    def success(self) -> bool:
        """True only for status OPTIMAL ("solved")."""
        return self.status is Status.OPTIMAL

    @property
    def message(self) -> str:
        """``reason``, under scipy's name."""
        return self.reason

    @property
    def nit(self) -> int:
        """``iterations``, under scipy's name."""
        return self.iterations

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


def normalise_rows(coefficients: np.ndarray) -> np.ndarray:
    """Rows scaled to sum 1 (``Lambda`` from ``mu`` or from a solver's rounding); uniform if 0."""
    c = np.clip(coefficients, 0.0, None)
    sums = c.sum(axis=1, keepdims=True)
    return np.where(sums > 0, c / np.where(sums > 0, sums, 1.0), 1.0 / c.shape[1])
