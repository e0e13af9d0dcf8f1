"""Which limits make an infeasible RG-OCP so, and by how much: a phase-1 slack program."""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from ..dynamics import LinearDynamics
from .containment import make_containment
from .control_set import OffsetResponse, check_model, discrete_model
from .problem import RGOCP
from .rows import obstacle_rows, trajectory_rows

__all__ = ["diagnose"]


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
    p = problem
    N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
    if model is None and not isinstance(p.dynamics, LinearDynamics):
        return "no control set meets every limit and contains the target"
    model = discrete_model(p) if model is None else check_model(model, N, n, m)
    response = OffsetResponse(*model[:2], p.offsets, p.offset_start)
    containment = make_containment(p, response.endpoint(p.position_indices))
    target = p.target if target is None else target
    u, x = cp.Variable((N, m)), cp.Variable((N + 1, n))
    R = cp.Variable(nonneg=True)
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
        return "no control set meets every limit and contains the target"
    if diagnosis.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        return "no control set meets every limit and contains the target"
    units = {"u_max": "N", "v_max": "m/s", "delta_nom": "m", "state": "", "obstacles": "m"}
    limits = {"u_max": p.u_max, "v_max": p.v_max, "delta_nom": p.delta_nom}
    needed = []
    for name, variable in slack.items():
        amount = float(variable.value)
        if amount > 1e-7 * max(scales[name], 1.0):
            if name in limits:
                needed.append(
                    f"`{name}` rises by {amount:.4g} {units[name]} (to {limits[name] + amount:.4g})"
                )
            elif name == "state":
                needed.append(f"the state box widens by {amount:.4g}")
            else:
                needed.append(f"the obstacles move back by {amount:.4g} m")
    if not needed:
        return "no control set meets every limit and contains the target (solver inaccuracy?)"
    return (
        "no control set meets every limit and contains the target; it becomes reachable if "
        + " and ".join(needed)
    )
