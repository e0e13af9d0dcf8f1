"""The RG-OCP's rows in cvxpy, for every control of the set, and the infeasibility diagnosis.

Shared by the convex program (:mod:`~rgocp.ocp.convex`) and the linear SCP
(:mod:`~rgocp.ocp.scp_linear`); :func:`diagnose` poses them with a slack per limit group to say
which limits make an infeasible problem so. Every row holds for the whole set (the state limits
through :func:`~rgocp.ocp.limits.limit_rows`), tightened by
:data:`~rgocp.ocp.containment.CERTIFICATE_MARGIN`.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from ..dynamics import LinearDynamics
from ..status import Status, map_status
from .assemble import Certifier
from .containment import CERTIFICATE_MARGIN, Containment, make_containment, memory_refusal
from .control_set import OffsetResponse
from .limits import LIMIT_FAMILIES, limit_rows
from .problem import RGOCP

__all__ = [
    "CVXPY_STATUS",
    "CvxpyProgram",
    "diagnose",
    "dynamics_constraints",
    "obstacle_rows",
    "trajectory_rows",
]

#: cvxpy's statuses (one set for every cvxpy solver) mapped onto rgocp's. The RG-OCP's cost is
#: bounded below (zero), so a report of unboundedness is a solver failure, and "infeasible or
#: unbounded" is infeasible. An inaccurate infeasibility is no proof: a solver failure, with
#: cvxpy's word in the reason.
CVXPY_STATUS = {
    cp.OPTIMAL: Status.OPTIMAL,
    cp.OPTIMAL_INACCURATE: Status.OPTIMAL_INACCURATE,
    cp.INFEASIBLE: Status.INFEASIBLE,
    cp.INFEASIBLE_INACCURATE: Status.SOLVER_ERROR,
    cp.USER_LIMIT: Status.USER_LIMIT,
    cp.UNBOUNDED: Status.SOLVER_ERROR,
    cp.UNBOUNDED_INACCURATE: Status.SOLVER_ERROR,
    cp.settings.INFEASIBLE_OR_UNBOUNDED: Status.INFEASIBLE,
    cp.SOLVER_ERROR: Status.SOLVER_ERROR,
}


def dynamics_constraints(
    x: cp.Variable, u: cp.Variable, A: np.ndarray, B: np.ndarray, c: np.ndarray | None
) -> list[cp.Constraint]:
    """``x_{k+1} = A_k x_k + B_k u_k + c_k`` as one vectorised constraint (sparse if varying)."""
    if c is None and np.all(A == A[0]) and np.all(B == B[0]):
        return [x[1:] == x[:-1] @ A[0].T + u @ B[0].T]
    A_all, B_all = (sp.block_diag(list(M), format="csr") for M in (A, B))
    rhs = A_all @ cp.vec(x[:-1], order="C") + B_all @ cp.vec(u, order="C")
    if c is not None:
        rhs = rhs + c.reshape(-1)
    return [cp.vec(x[1:], order="C") == rhs]


def trajectory_rows(
    p: RGOCP,
    x: cp.Expression,
    u: cp.Expression,
    R: cp.Expression,
    model: tuple[np.ndarray, np.ndarray, np.ndarray | None],
    response: OffsetResponse,
    x0: cp.Expression,
    endpoint: cp.Expression,
    slack: dict[str, cp.Expression] | None = None,
    *,
    allowance: bool = True,
) -> list[cp.Constraint]:
    """The rows every cvxpy program of the RG-OCP starts from, for every control of the set.

    ``x_0 = x0``; the dynamics of ``model``; the controls in the control set's norm; every state
    limit by the rows of :func:`~rgocp.ocp.limits.limit_rows` (exact worst cases over the set at
    the samples, the certified grid between them); the nominal endpoint in its box. Each limit
    is tightened by the relative :data:`CERTIFICATE_MARGIN`. ``slack`` (used by the
    infeasibility diagnosis) loosens the limits named by its keys, ``"u_max"``, ``"v_max"``,
    ``"state"`` and ``"delta_nom"``, by the given amounts. ``allowance=False`` poses the state
    limits without the prior allowance between samples (:func:`~rgocp.ocp.limits.limit_rows`'s
    relaxation).
    """
    slack = slack or {}
    tight = 1.0 - CERTIFICATE_MARGIN
    norm = cp.abs(u) if p.control_set == "box" else cp.norm(u, 2, axis=1)
    rows = [x[0] == x0, *dynamics_constraints(x, u, *model)]
    rows.append(norm + R <= tight * p.u_max + slack.get("u_max", 0.0))
    table = limit_rows(p, response, allowance=allowance)
    if table.bound.size:
        looser = sum(
            slack[k] * (table.family == k).astype(float) for k in slack if k in LIMIT_FAMILIES
        )
        rows.append(
            table.X @ cp.vec(x, order="C") + table.U @ cp.vec(u, order="C") + table.radius * R
            <= table.bound + looser
        )
    final = x[p.N, p.position_indices]
    rows.append(cp.abs(final - endpoint) <= tight * p.delta_nom + slack.get("delta_nom", 0.0))
    return rows


def obstacle_rows(
    p: RGOCP,
    x: cp.Expression,
    R: cp.Expression,
    response: OffsetResponse,
    slack: cp.Expression | float = 0.0,
) -> list[cp.Constraint]:
    """The crude RTC rows: ``p.c_nom,i + R w_i(p) + a + h <= slack`` per obstacle and interval.

    A trajectory of the set stays within ``a = L dt / 2`` of the midpoint ``c_i`` of its samples
    between them (its RTC ellipsoid, foci the samples, lies in that ball; ``L`` the problem's
    :meth:`~rgocp.ocp.RGOCP.speed_bound`), and ``p.c_i <= p.c_nom,i + R w_i(p)`` over the set
    (:meth:`~rgocp.ocp.control_set.OffsetResponse.interval_spread`), so the rows keep every
    trajectory of the set on the free side between samples; tightened by the certificate margin.
    """
    if not p.obstacles:
        return []
    pos = p.position_indices
    semi_major = 0.5 * p.speed_bound() * p.dt
    margin = CERTIFICATE_MARGIN * max(1.0, semi_major)
    rows = []
    for obstacle in p.obstacles:
        centre = 0.5 * (x[:-1, pos] + x[1:, pos]) @ obstacle.normal
        worst = response.interval_spread(obstacle.normal, pos)
        rows.append(centre + R * worst + semi_major + obstacle.offset + margin <= slack)
    return rows


def diagnose(
    problem: RGOCP,
    solver: str = "CLARABEL",
    model: tuple[np.ndarray, np.ndarray, np.ndarray | None] | None = None,
) -> str:
    """Say which limits make an infeasible RG-OCP so, and by how much, from a slack solve.

    Every limit group gets a non-negative slack, weighted by the inverse of its size, and the
    containment (in the problem's form, of its target) stays exact; the smallest loosening that
    makes the target reachable is reported. ``model`` (A, B, c) poses it on an affine model
    instead of the exact discretisation: the SCP's phase 1, on the dynamics linearised about a
    reference.
    """
    p, none = problem, "no control set meets every limit and contains the target"
    if model is None and not isinstance(p.dynamics, LinearDynamics):
        return none
    N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
    structure = Certifier(p, model)  # the checked model, its response and containment rows
    model, response, containment = structure.model, structure.response, structure.target_rows
    u, x, R = cp.Variable((N, m)), cp.Variable((N + 1, n)), cp.Variable(nonneg=True)
    scales = {"u_max": p.u_max, "delta_nom": max(p.delta_nom, 1e-3)}
    if p.v_max is not None:
        scales["v_max"] = p.v_max
    if p.state_lower is not None or p.state_upper is not None:
        scales["state"] = 1.0
    if p.obstacles:
        scales["obstacles"] = 1.0
    slack = {name: cp.Variable(nonneg=True, name=name) for name in scales}
    constraints = trajectory_rows(p, x, u, R, model, response, p.x0, p.nominal_endpoint, slack)
    constraints += containment.cvxpy_rows(
        x[N, p.position_indices], R, containment.capacity_needed(p.target)
    )
    containment.update(p.target)
    constraints += obstacle_rows(p, x, R, response, slack.get("obstacles", 0.0))
    penalty = sum(slack[name] / scale for name, scale in scales.items())
    diagnosis = cp.Problem(cp.Minimize(penalty + 1e-6 * cp.sum_squares(u)), constraints)
    try:
        diagnosis.solve(solver=solver)
    except cp.error.SolverError:
        return none
    if diagnosis.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        return none
    units = {"u_max": "N", "v_max": "m/s", "delta_nom": "m", "state": "", "obstacles": "m"}
    limits = {"u_max": p.u_max, "v_max": p.v_max, "delta_nom": p.delta_nom}
    needed = []
    for name, variable in slack.items():
        amount = float(variable.value)
        if amount > 1e-7 * max(scales[name], 1.0):
            if name in limits:
                # From this program's own limit (a caller's tightened one, where it tightens).
                was, unit = limits[name], units[name]
                needed.append(
                    f"`{name}` of this program ({was:.4g} {unit}) rises by {amount:.4g} {unit} "
                    f"to {was + amount:.4g} {unit}"
                )
            elif name == "state":
                needed.append(f"the state box widens by {amount:.4g}")
            else:
                needed.append(f"the obstacles move back by {amount:.4g} m")
    if not needed:
        return f"{none} (solver inaccuracy?)"
    return f"{none}; it becomes reachable if " + " and ".join(needed)


class CvxpyProgram:
    """The convex RG-OCP posed once in cvxpy: :func:`trajectory_rows`, the containment's rows,
    :func:`obstacle_rows` and the cost ``w_u |u|^2 / 2 + w_R N R^2 / 2``.

    The initial state and the nominal endpoint are Parameters (as the containment's target
    points are), so a re-solve with new values needs no rebuild (DPP); a target with more
    containment rows than the program has room for poses it again, larger. Posed for
    :class:`~rgocp.ocp.convex.ConvexRGOCP`, and with ``allowance=False`` for the certifiable
    stage of :meth:`~rgocp.ocp.resolve.Program._relax` (:mod:`~rgocp.ocp.necessary`, whose
    subclass poses the RG-OCP's necessary conditions): nothing here certifies or claims anything.

    Parameters
    ----------
    problem : RGOCP
        Its target, nominal endpoint and initial state are the first values.
    model : (A, B, c)
        The checked discrete model, shapes (N, n, n), (N, n, m), (N, n) or None.
    response : OffsetResponse
        The model's offset response.
    containment : Containment, optional
        This program's own containment rows (default: new ones of the problem's form).
    allowance : bool
        Whether the state limits carry the prior allowance between samples
        (:func:`~rgocp.ocp.limits.limit_rows`).

    Attributes
    ----------
    refusal : str
        Non-empty when the compile would outgrow the memory budget
        (:func:`~rgocp.ocp.containment.memory_refusal`): nothing is posed, a solve says why.
    """

    def __init__(
        self,
        problem: RGOCP,
        model: tuple[np.ndarray, np.ndarray, np.ndarray | None],
        response: OffsetResponse,
        containment: Containment | None = None,
        *,
        allowance: bool = True,
    ) -> None:
        if containment is None:
            containment = make_containment(problem, response.endpoint(problem.position_indices))
        self.problem, self.model, self.response = problem, model, response
        self.containment, self.allowance, self.target = containment, allowance, problem.target
        self.pose(containment.capacity_needed(problem.target), problem.x0, problem.nominal_endpoint)

    def pose(self, capacity: int, x0: np.ndarray, endpoint: np.ndarray) -> None:
        """Pose the program with room for ``capacity`` containment rows, unless its compile
        would outgrow the memory budget (then :attr:`refusal` says why)."""
        p = self.problem
        N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
        self.u = u = cp.Variable((N, m), name="u")
        self.x = x = cp.Variable((N + 1, n), name="x")
        self.radius = R = cp.Variable(nonneg=True, name="R_delta")
        self._x0 = cp.Parameter(n, name="x0", value=x0)
        self._endpoint = cp.Parameter(len(p.position_indices), name="nominal_endpoint")
        self._endpoint.value = endpoint
        points = len(self.containment.points(self.target))
        self.refusal = memory_refusal(p, self.containment.name, capacity, points)
        self.capacity = 0 if self.refusal else capacity  # refused: posed at the next target
        if self.refusal:
            return
        model, response = self.model, self.response
        constraints = trajectory_rows(
            p, x, u, R, model, response, self._x0, self._endpoint, allowance=self.allowance
        )
        constraints += self.containment.cvxpy_rows(x[N, p.position_indices], R, capacity)
        constraints += obstacle_rows(p, x, R, response)
        self.containment.update(self.target)
        cost = 0.5 * p.control_weight * cp.sum_squares(u) + 0.5 * p.radius_weight * N * cp.square(R)
        self.cvxpy_problem = cp.Problem(cp.Minimize(cost), constraints)
        if not self.cvxpy_problem.is_dpp():
            raise AssertionError("the convex RG-OCP must be DPP")  # a bug, not a user error

    def update(
        self, target: object | None, endpoint: np.ndarray | None, x0: np.ndarray | None
    ) -> bool:
        """Set the checked values of a re-solve (None keeps the one in force); True when the
        target needed more containment rows and the program was posed again."""
        if endpoint is not None:
            self._endpoint.value = endpoint
        if x0 is not None:
            self._x0.value = x0
        if target is None:
            return False
        self.target = target
        if self.containment.capacity_needed(target) > self.capacity:
            self.pose(
                self.containment.capacity_needed(target), self._x0.value, self._endpoint.value
            )
            return True
        self.containment.update(target)
        return False

    def run(self, solver: str, settings: dict) -> tuple[Status, str, object]:
        """Solve with cvxpy's ``solver`` and its ``settings``: the status through
        :data:`CVXPY_STATUS`, the solver's words ("" when optimal) and cvxpy's ``solver_stats``
        (None when nothing of this solve is known)."""
        if self.refusal:
            return Status.SOLVER_ERROR, self.refusal, None
        problem = self.cvxpy_problem
        try:
            problem.solve(solver=solver, **settings)
        except cp.error.SolverError as exc:
            # cvxpy raises for a solver's failure, before or without updating solver_stats:
            # nothing of this solve is known, and nothing of an earlier one may be reported.
            return Status.SOLVER_ERROR, str(exc), None
        except MemoryError as exc:  # beyond the estimate of the budget: a status, not a crash
            return (
                Status.SOLVER_ERROR,
                f"cvxpy ran out of memory compiling or solving the program: {exc}",
                None,
            )
        status = map_status(CVXPY_STATUS, problem.status, f"cvxpy ({solver})")
        return status, "" if status is Status.OPTIMAL else problem.status, problem.solver_stats

    def point(self) -> tuple | None:
        """``(u, x, R, mu)`` of the last solve (``mu`` the sampled containment's coefficients,
        else None), or None where cvxpy holds no value."""
        mu = getattr(self.containment, "mu", None)  # the sampled form's coefficients only
        values = (self.u.value, self.x.value, self.radius.value)
        if any(v is None for v in values) or (mu is not None and mu.value is None):
            return None
        u, x, R = values
        return np.asarray(u), np.asarray(x), float(R), None if mu is None else mu.value
