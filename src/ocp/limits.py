"""Every state limit of a linear RG-OCP as one table of linear rows, at the samples and between.

The rows a program imposes for its velocity limit ``v_max`` and its finite state bounds, for
every control of the set, in one form for every program (the cvxpy rows of
:mod:`~rgocp.ocp.rows`, the sparse QP of :mod:`~rgocp.ocp.qp`): row ``r`` reads

.. math:: X_r \\cdot \\mathrm{vec}(x) + U_r \\cdot \\mathrm{vec}(u) + \\rho_r R \\le b_r

(``vec`` row-major, ``x`` (N+1, n), ``u`` (N, m)). At the samples, ``sign x_k,c + R w_k(c) <= b``
with ``w_k(c)`` the exact worst case of :meth:`~rgocp.ocp.control_set.OffsetResponse.spread`;
for the components that bend within an interval, the rows of step 1 of
:mod:`~rgocp.ocp.between_samples` at its grid points instead, tightened by the prior allowance
(its module docstring says why; the grid includes every sample after ``t_0``, so of those
components only the row at ``t_0`` stands at the samples, the others being implied). Every
limit is tightened by :data:`~rgocp.ocp.containment.CERTIFICATE_MARGIN`: ``v_max`` relatively,
a state bound ``b`` by ``tau max(1, |b|)``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .between_samples import interval_grid, prior_bounds
from .containment import CERTIFICATE_MARGIN
from .control_set import OffsetResponse, memo

__all__ = ["LIMIT_FAMILIES", "LimitRows", "carries_allowance", "limit_rows"]

#: The limits of the rows, as the infeasibility diagnosis names their slack.
LIMIT_FAMILIES = ("v_max", "state")


@dataclass(frozen=True)
class LimitRows:
    """The rows ``X vec(x) + U vec(u) + radius R <= bound`` of every state limit.

    Attributes
    ----------
    X : scipy.sparse.csr_matrix, shape (L, (N+1) n)
    U : scipy.sparse.csr_matrix, shape (L, N m)
    radius : ndarray, shape (L,)
    bound : ndarray, shape (L,)
    family : ndarray of str, shape (L,)
        The limit of each row as the infeasibility diagnosis loosens it: ``"v_max"`` or
        ``"state"``.
    between : ndarray of bool, shape (L,)
        The rows between samples (the grid's, and its rows at ``t_N``).
    """

    X: sp.csr_matrix
    U: sp.csr_matrix
    radius: np.ndarray
    bound: np.ndarray
    family: np.ndarray
    between: np.ndarray


def limit_rows(problem: object, response: OffsetResponse, *, allowance: bool = True) -> LimitRows:
    """The :class:`LimitRows` of ``problem``'s limits for the control set of ``response``.

    Ordered by family (``v_max`` up, ``v_max`` down, ``state_upper``, ``state_lower``), the
    sample rows of all four first, then the rows between samples; within a family by time.
    Everything but the prior allowance's ``a h^2 / 8`` (which moves with ``x0``) is kept by the
    numbers it is made of, read-only: a program rebuilt for the same model and limits takes it.

    ``allowance=False`` leaves the prior allowance out (both ``a h^2 / 8`` and ``b h^2 / 8``):
    step 1's exact worst cases at the grid points, which every answer of the RG-OCP meets (step
    3 of :mod:`~rgocp.ocp.necessary`, why their infeasibility proves the RG-OCP's).
    """
    p = problem
    grid = interval_grid(p, response)
    allow, per_radius = (
        (np.zeros(0), np.zeros(0)) if grid is None else grid.prior_allowance(*prior_bounds(p))
    )
    if not allowance:
        allow, per_radius = np.zeros_like(allow), np.zeros_like(per_radius)
    limits = [None if b is None else b.tobytes() for b in (p.state_upper, p.state_lower)]
    key = (response.key, id(grid), per_radius.tobytes(), p.v_max, *limits)
    key += (tuple(p.dynamics.velocity_indices),)  # the entry keeps the grid alive (its id)
    table, column, _ = memo(
        ("limits", *key), lambda: (*_table(p, response, grid, per_radius), grid)
    )
    if not allow.size:
        return table
    tight = table.bound - np.where(column >= 0, allow[column], 0.0)  # the same for the others
    return dataclasses.replace(table, bound=tight)


def carries_allowance(problem: object, response: OffsetResponse) -> bool:
    """Whether the rows of :func:`limit_rows` take a positive prior allowance off any limit or
    add one to any spread: then they restrict the RG-OCP, and their infeasibility alone proves
    nothing about it."""
    grid = interval_grid(problem, response)
    if grid is None:
        return False
    allow, per_radius = grid.prior_allowance(*prior_bounds(problem))
    return bool(np.any(allow > 0.0) or np.any(per_radius > 0.0))


def _table(
    p: object, response: OffsetResponse, grid: object, per_radius: np.ndarray
) -> tuple[LimitRows, np.ndarray]:
    """:func:`limit_rows`' table without the allowance ``a h^2 / 8``, and the column of
    ``grid.components`` whose allowance each row takes off its bound (-1: none)."""
    N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
    families = []  # (name, sign, components, tightened limit per state component (n,))
    for bound, sign in ((p.state_upper, 1.0), (p.state_lower, -1.0)):
        if bound is not None:
            comps, limit = np.flatnonzero(np.isfinite(bound)), np.full(n, np.nan)
            b = bound[comps]
            limit[comps] = sign * b - CERTIFICATE_MARGIN * np.maximum(1.0, np.abs(b))
            families.append(("state", sign, comps, limit))
    if p.v_max is not None:
        vel = np.asarray(p.dynamics.velocity_indices)
        limit = np.full(n, (1.0 - CERTIFICATE_MARGIN) * p.v_max)
        families[:0] = [("v_max", 1.0, vel, limit), ("v_max", -1.0, vel, limit)]
    eye, spread = np.eye(n), response.spread()
    blocks = []  # per block of P rows: the columns of LimitRows, and the step and grid column

    def add(name, between, k, x, u, radius, limit, column) -> None:
        """P rows reading the state (P, n) and the control (P, m; None: none) of the steps
        ``k`` (P,), with the radius coefficients, the limits, the allowance's grid columns
        (-1: none), all (P,)."""
        P = len(k)
        u = np.zeros((P, m)) if u is None else u
        blocks.append((k, x, u, radius, limit, np.full(P, name), np.full(P, between), column))

    # x_k at the samples, k = 0..N; of a component that bends only at t_0: at t_k, k >= 1, the
    # grid's row at (k, 0) (and at t_N its end row) is this row tightened by the allowance.
    bends = np.zeros(n, dtype=bool)
    bends[[] if grid is None else grid.components] = True
    for name, sign, comps, limit in families:
        k, c = np.nonzero((np.arange(N + 1)[:, None] == 0) | ~bends[comps])
        c = comps[c]
        add(name, False, k, sign * eye[c], None, spread[k, c], limit[c], np.full(len(k), -1))
    for name, sign, comps, limit in families if grid is not None else ():
        # The grid points (k, q) of every interval, (0, 0) excepted (the given initial state),
        # each component's own (q < Q_c), in the order (k, q, component); then t_N's rows.
        mine = np.zeros(n, dtype=bool)
        mine[comps] = True
        cols = np.flatnonzero(mine[grid.components])
        first = np.arange(N)[:, None, None] + np.arange(len(grid.valid))[:, None] == 0
        k, q, j = np.nonzero(grid.valid[:, cols] & ~first)
        col, c = cols[j], grid.components[cols]
        x, u = sign * grid.rows[q, col], sign * grid.cols[q, col]
        inner = grid.spread[k, q, col] + per_radius[col]
        add(name, True, k, x, u, inner, limit[grid.components[col]], col)
        end = grid.end_spread[cols] + per_radius[cols]
        add(name, True, np.full(len(c), N), sign * eye[c], None, end, limit[c], cols)
    add("", False, np.zeros(0, int), eye[:0], None, np.zeros(0), np.zeros(0), np.zeros(0, int))
    k, x, u, radius, bound, family, between, column = (
        np.concatenate(a) for a in zip(*blocks, strict=True)
    )

    def matrix(steps: np.ndarray, coefficients: np.ndarray, width: int) -> sp.csr_matrix:
        """The rows ``coefficients`` (P, w) at the columns of ``steps`` (P,) of a (P, width)
        matrix, explicit zeros left out (each row's columns ascending: CSR directly)."""
        P, w = coefficients.shape
        cols = steps[:, None] * w + np.arange(w)
        out = sp.csr_matrix((coefficients.ravel(), cols.ravel(), np.arange(P + 1) * w), (P, width))
        out.eliminate_zeros()
        return out

    for part in (radius, bound, family, between, column):
        part.setflags(write=False)
    # The control rows of t_N (zero) read the last control.
    table = LimitRows(
        matrix(k, x, (N + 1) * n),
        matrix(np.minimum(k, N - 1), u, N * m),
        radius,
        bound,
        family,
        between,
    )
    return table, column
