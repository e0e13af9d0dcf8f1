"""The RG-OCP's rows in cvxpy, for every control of the set: dynamics, limits, obstacles.

Shared by the convex program (:mod:`~rgocp.ocp.convex`), its infeasibility diagnosis
(:mod:`~rgocp.ocp.diagnosis`) and the linear SCP (:mod:`~rgocp.ocp.scp_linear`). Every row holds
for the whole set (the state limits through :func:`~rgocp.ocp.limits.limit_rows`), tightened by
:data:`~rgocp.ocp.containment.CERTIFICATE_MARGIN`.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from .containment import CERTIFICATE_MARGIN
from .control_set import OffsetResponse
from .limits import LIMIT_FAMILIES, limit_rows
from .problem import RGOCP

__all__ = [
    "dynamics_constraints",
    "lifted_containment",
    "obstacle_rows",
    "trajectory_rows",
]


def dynamics_constraints(
    x: cp.Variable, u: cp.Variable, A: np.ndarray, B: np.ndarray, c: np.ndarray | None
) -> list[cp.Constraint]:
    """``x_{k+1} = A_k x_k + B_k u_k + c_k`` as one vectorised constraint (sparse if varying)."""
    if c is None and np.all(A == A[0]) and np.all(B == B[0]):
        return [x[1:] == x[:-1] @ A[0].T + u @ B[0].T]
    N = len(A)
    lhs = cp.vec(x[1:], order="C")
    rhs = sp.block_diag(list(A), format="csr") @ cp.vec(x[:-1], order="C") + sp.block_diag(
        list(B), format="csr"
    ) @ cp.vec(u, order="C")
    if c is not None:
        rhs = rhs + c.reshape(N * A.shape[1])
    return [lhs == rhs]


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
) -> list[cp.Constraint]:
    """The rows every cvxpy program of the RG-OCP starts from, for every control of the set.

    ``x_0 = x0``; the dynamics of ``model``; the controls in the control set's norm; every state
    limit by the rows of :func:`~rgocp.ocp.limits.limit_rows` (exact worst cases over the set at
    the samples, the certified grid between them); the nominal endpoint in its box. Each limit
    is tightened by the relative :data:`CERTIFICATE_MARGIN`. ``slack`` (used by the
    infeasibility diagnosis) loosens the limits named by its keys, ``"u_max"``, ``"v_max"``,
    ``"state"`` and ``"delta_nom"``, by the given amounts.
    """
    slack = slack or {}
    tight = 1.0 - CERTIFICATE_MARGIN
    norm = cp.abs(u) if p.control_set == "box" else cp.norm(u, 2, axis=1)
    rows = [x[0] == x0, *dynamics_constraints(x, u, *model)]
    rows.append(norm + R <= tight * p.u_max + slack.get("u_max", 0.0))
    table = limit_rows(p, response)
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
    """The crude RTC rows: ``p.c_nom,i + R w_i(p) + a + h <= slack`` per obstacle (tightened)."""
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


def lifted_containment(
    p: RGOCP,
    x: cp.Expression,
    R: cp.Expression,
    mu: cp.Variable,
    G: np.ndarray,
    vertices: cp.Expression,
) -> list[cp.Constraint]:
    """The paper's ``y_i = P x_N + P G_N sum_j mu_ij s_j``, ``sum_j mu_ij = R`` (``mu = R Lambda``).

    For the SCP's linear path; :class:`~rgocp.ocp.containment.SampledContainment` is the same
    rows with a margin and Parameters.
    """
    pos = p.position_indices
    V, d = vertices.shape
    final = x[p.N, pos]
    reach = p.directions @ G[p.N][pos].T  # (M, d): endpoint offset per unit direction
    return [
        cp.sum(mu, axis=1) == R,
        vertices == np.ones((V, 1)) @ cp.reshape(final, (1, d), order="C") + mu @ reach,
    ]
