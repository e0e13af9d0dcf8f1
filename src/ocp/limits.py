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

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .between_samples import interval_grid, prior_bounds
from .containment import CERTIFICATE_MARGIN
from .control_set import OffsetResponse

__all__ = ["LIMIT_FAMILIES", "LimitRows", "limit_rows"]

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


def limit_rows(problem: object, response: OffsetResponse) -> LimitRows:
    """The :class:`LimitRows` of ``problem``'s limits for the control set of ``response``.

    Ordered by family (``v_max`` up, ``v_max`` down, ``state_upper``, ``state_lower``), the
    sample rows of all four first, then the rows between samples; within a family by time.
    """
    p = problem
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
    X, U, radius, bound, family, between = [], [], [], [], [], []

    def add(name, inside, x_cols, x_vals, u_cols, u_vals, spread, limit, keep=None) -> None:
        """Rows (P, C): ``x_vals`` at the columns ``x_cols`` of ``vec(x)`` (P, C, n or 1), the
        same for ``u`` (None: none), the radius coefficients ``spread`` and ``limit`` (C,);
        only where ``keep`` (P, C) holds, if given."""
        if keep is not None:  # the kept entries alone, as one axis (columns (P, 1, n or m))
            at = np.nonzero(keep)
            x_cols, x_vals, spread = x_cols[at[0], 0], x_vals[at], spread[at]
            limit = np.broadcast_to(limit, keep.shape)[at]
            if u_cols is not None:
                u_cols, u_vals = u_cols[at[0], 0], u_vals[at]
        r = sum(map(len, radius)) + np.arange(spread.size).reshape(spread.shape)
        X.append(np.broadcast_arrays(r[..., None], x_cols, x_vals))
        if u_cols is not None:
            U.append(np.broadcast_arrays(r[..., None], u_cols, u_vals))
        radius.append(spread.ravel())
        bound.append(np.broadcast_to(limit, spread.shape).ravel())
        family.append(np.full(spread.size, name))
        between.append(np.full(spread.size, inside))

    spread, grid = response.spread(), interval_grid(p, response)
    # x_k at the samples, k = 0..N; of a component that bends only at t_0: at t_k, k >= 1, the
    # grid's row at (k, 0) (and at t_N its end row) is this row tightened by the allowance.
    bends = np.isin(np.arange(n), [] if grid is None else grid.components)
    for name, sign, comps, limit in families:
        k, c = np.nonzero((np.arange(N + 1)[:, None] == 0) | ~bends[comps])
        c = comps[c]
        add(name, False, (k * n + c)[:, None], sign, None, None, spread[k, c], limit[c])
    if grid is not None:
        allow, per_radius = grid.prior_allowance(*prior_bounds(p))
        # The grid points (k, q) of every interval, (0, 0) excepted (the given initial state),
        # each component's own (q < Q_c).
        Q = len(grid.valid)
        kk, qq = np.meshgrid(np.arange(N), np.arange(Q), indexing="ij")
        kk, qq = kk.ravel()[:, None, None], qq.ravel()
        first = (kk[:, 0, 0] + qq) == 0
        for name, sign, comps, limit in families:
            cols = np.flatnonzero(np.isin(grid.components, comps))
            if not cols.size:
                continue
            c = grid.components[cols]
            keep = grid.valid[qq][:, cols] & ~first[:, None]  # (P, C)
            tight = limit[c] - allow[cols]
            inner = grid.spread[kk[:, 0, 0], qq][:, cols] + per_radius[cols]
            x_vals, u_vals = sign * grid.rows[qq][:, cols], sign * grid.cols[qq][:, cols]
            x_cols, u_cols = kk * n + np.arange(n), kk * m + np.arange(m)
            add(name, True, x_cols, x_vals, u_cols, u_vals, inner, tight, keep)
            end = (grid.end_spread[cols] + per_radius[cols])[None]  # and at t_N
            add(name, True, (N * n + c)[None, :, None], sign, None, None, end, tight)

    count = sum(map(len, radius))

    def matrix(parts: list, width: int) -> sp.csr_matrix:
        rows, cols, vals = (np.concatenate([q[i].ravel() for q in parts] or [[]]) for i in range(3))
        out = sp.csr_matrix((vals, (rows.astype(int), cols.astype(int))), (count, width))
        out.eliminate_zeros()
        return out

    def joined(parts: list, dtype: type) -> np.ndarray:
        return np.concatenate(parts) if parts else np.zeros(0, dtype)

    return LimitRows(
        matrix(X, (N + 1) * n),
        matrix(U, N * m),
        joined(radius, float),
        joined(bound, float),
        joined(family, str),
        joined(between, bool),
    )
