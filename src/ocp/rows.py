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
from .containment import CERTIFICATE_MARGIN, make_containment
from .control_set import OffsetResponse, check_model, discrete_model
from .limits import LIMIT_FAMILIES, limit_rows
from .problem import RGOCP

__all__ = [
    "diagnose",
    "dynamics_constraints",
    "obstacle_rows",
    "relaxation",
    "trajectory_rows",
]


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


def _posed(p: RGOCP, target: object, model: tuple | None) -> tuple:
    """What :func:`diagnose` and :func:`relaxation` pose alike: the model (the exact
    discretisation where None), its offset response, the containment, the target and the
    variables ``u`` (N, m), ``x`` (N+1, n), ``R``."""
    N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
    model = discrete_model(p) if model is None else check_model(model, N, n, m)
    response = OffsetResponse(*model[:2], p.offsets, p.offset_start)
    containment = make_containment(p, response.endpoint(p.position_indices))
    target = p.target if target is None else target
    u, x = cp.Variable((N, m)), cp.Variable((N + 1, n))
    return model, response, containment, target, u, x, cp.Variable(nonneg=True)


def diagnose(
    problem: RGOCP,
    solver: str = "CLARABEL",
    target: object = None,
    model: tuple[np.ndarray, np.ndarray, np.ndarray | None] | None = None,
) -> str:
    """Say which limits make an infeasible RG-OCP so, and by how much, from a slack solve.

    Every limit group gets a non-negative slack, weighted by the inverse of its size, and the
    containment (in the problem's form, for ``target`` or the problem's own) stays exact; the
    smallest loosening that makes the target reachable is reported. ``model`` (A, B, c) poses it
    on an affine model instead of the exact discretisation: the SCP's phase 1, on the dynamics
    linearised about a reference.
    """
    p, none = problem, "no control set meets every limit and contains the target"
    N = p.N
    if model is None and not isinstance(p.dynamics, LinearDynamics):
        return none
    model, response, containment, target, u, x, R = _posed(p, target, model)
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
        x[N, p.position_indices], R, containment.capacity_needed(target)
    )
    containment.update(target)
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


def relaxation(
    problem: RGOCP,
    solver: str = "CLARABEL",
    target: object = None,
    model: tuple[np.ndarray, np.ndarray, np.ndarray | None] | None = None,
) -> tuple[str, tuple | None]:
    """Solve the RG-OCP's program without the prior allowance between samples.

    The same rows, containment, obstacles and cost as the convex program
    (:mod:`~rgocp.ocp.convex`), the state limits posed by
    :func:`~rgocp.ocp.limits.limit_rows` with ``allowance=False``: every answer of the RG-OCP
    meets them, so this program's infeasibility proves the RG-OCP's, and its answer is one for
    the exact re-check to judge. Returns cvxpy's status and, when it found a point, ``(u, x, R,
    mu)`` (``mu`` the sampled containment's coefficients, else None); ``"solver_error"`` and
    None when cvxpy raised. ``target`` and ``model`` as :func:`diagnose`'s.
    """
    p = problem
    N = p.N
    model, response, containment, target, u, x, R = _posed(p, target, model)
    constraints = trajectory_rows(
        p, x, u, R, model, response, p.x0, p.nominal_endpoint, allowance=False
    )
    constraints += containment.cvxpy_rows(
        x[N, p.position_indices], R, containment.capacity_needed(target)
    )
    containment.update(target)
    constraints += obstacle_rows(p, x, R, response)
    cost = 0.5 * p.control_weight * cp.sum_squares(u) + 0.5 * p.radius_weight * N * cp.square(R)
    program = cp.Problem(cp.Minimize(cost), constraints)
    try:
        program.solve(solver=solver)
    except cp.error.SolverError:
        return cp.SOLVER_ERROR, None
    mu = getattr(containment, "mu", None)
    values = (u.value, x.value, R.value)
    if any(v is None for v in values) or (mu is not None and mu.value is None):
        return program.status, None
    point = (np.asarray(u.value), np.asarray(x.value), float(R.value))
    return program.status, (*point, None if mu is None else np.asarray(mu.value))
