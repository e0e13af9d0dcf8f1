"""The RG-OCP's rows in cvxpy, for every control of the set: dynamics, limits, obstacles.

Shared by the convex program (:mod:`~rgocp.ocp.convex`), its infeasibility diagnosis
(:mod:`~rgocp.ocp.diagnosis`) and the linear SCP (:mod:`~rgocp.ocp.scp_linear`). Each limit
holds for the whole set through one row (``c.x_nom,k + R w_k(c) <= b`` with ``w_k(c)`` the exact
worst case of :class:`~rgocp.ocp.control_set.OffsetResponse`), tightened by
:data:`~rgocp.ocp.containment.CERTIFICATE_MARGIN`.
"""

from __future__ import annotations

from collections.abc import Callable

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from .between_samples import IntervalGrid, interior_rows, interval_grid
from .containment import CERTIFICATE_MARGIN
from .control_set import OffsetResponse
from .problem import RGOCP

__all__ = [
    "dynamics_constraints",
    "interior_limits",
    "lifted_containment",
    "obstacle_rows",
    "set_limits",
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
    """``x_0 = x0``, the dynamics of ``model`` and every limit of :func:`set_limits` for the
    whole set, between samples too: the rows every cvxpy program of the RG-OCP starts from."""
    rows = [x[0] == x0, *dynamics_constraints(x, u, *model)]
    grid = interval_grid(p, response)
    return rows + set_limits(p, x, u, R, response.spread(), endpoint, slack, grid)


def set_limits(
    p: RGOCP,
    x: cp.Expression,
    u: cp.Expression,
    R: cp.Expression,
    spread: np.ndarray,
    endpoint: cp.Expression,
    slack: dict[str, cp.Expression] | None = None,
    grid: IntervalGrid | None = None,
) -> list[cp.Constraint]:
    """Control, velocity, state and nominal-endpoint limits for every control of the set.

    The state component ``c`` of every trajectory of the set at step ``k`` lies within
    ``R spread[k, c]`` of the nominal one (:meth:`OffsetResponse.spread`, exact), so one row
    per limit suffices. Each row is tightened by the relative :data:`CERTIFICATE_MARGIN`.
    ``slack`` (used by the infeasibility diagnosis) loosens the limits named by its keys,
    ``"u_max"``, ``"v_max"``, ``"state"`` and ``"delta_nom"``, by the given amounts.

    Parameters
    ----------
    spread : ndarray, shape (N+1, n)
        Worst deviation of each state component per unit ``R``. A constant-offset response
        ``G`` (N+1, n, m) is accepted too, and then means ``|G_k^T e_c|`` (constant offsets).
    grid : IntervalGrid, optional
        The components that bend between samples (:func:`~rgocp.ocp.between_samples.
        interval_grid`): their limits are imposed at its interior points too.
    """
    slack = slack or {}
    tight = 1.0 - CERTIFICATE_MARGIN
    if spread.ndim == 3:
        spread = np.linalg.norm(spread, axis=2)

    def loose(name: str) -> cp.Expression | float:
        return slack.get(name, 0.0)

    if p.control_set == "box":
        rows = [cp.abs(u) + R <= tight * p.u_max + loose("u_max")]
    else:
        rows = [cp.norm(u, 2, axis=1) + R <= tight * p.u_max + loose("u_max")]
    if p.v_max is not None:
        vel = p.dynamics.velocity_indices
        rows.append(cp.abs(x[:, vel]) + R * spread[:, vel] <= tight * p.v_max + loose("v_max"))
    for bound, sign in ((p.state_upper, 1.0), (p.state_lower, -1.0)):
        if bound is None:
            continue
        finite = np.flatnonzero(np.isfinite(bound))
        if finite.size:
            limit = sign * bound[finite] - CERTIFICATE_MARGIN * np.maximum(
                1.0, np.abs(bound[finite])
            )
            rows.append(sign * x[:, finite] + R * spread[:, finite] <= limit + loose("state"))
    if grid is not None:
        rows += interior_limits(p, x, u, R, grid, loose)
    final = x[p.N, p.position_indices]
    rows.append(cp.abs(final - endpoint) <= tight * p.delta_nom + loose("delta_nom"))
    return rows


def interior_limits(
    p: RGOCP,
    x: cp.Expression,
    u: cp.Expression,
    R: cp.Expression,
    grid: IntervalGrid,
    loose: Callable[[str], cp.Expression | float],
) -> list[cp.Constraint]:
    """The rows between samples of :func:`~rgocp.ocp.between_samples.interior_rows`."""
    rows = []
    comps = grid.components
    families = interior_rows(p, grid)
    for q in range(len(grid.phi)):
        first = 1 if q == 0 else 0  # t_0: the given initial state
        value = x[first:-1] @ grid.phi[q][comps].T + u[first:] @ grid.gamma[q][comps].T
        for family in families:
            c = family.columns
            spread = grid.spread[first:, q, c] + family.radius_allowance[None, :]
            rows.append(
                family.sign * value[:, c] + R * spread
                <= family.limit[None, :] + loose(family.family)
            )
    for family in families:
        c = family.columns
        rows.append(
            family.sign * x[p.N, comps[c]] + R * (grid.end_spread[c] + family.radius_allowance)
            <= family.limit + loose(family.family)
        )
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
