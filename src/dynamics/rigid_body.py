"""Torque-free rigid-body attitude dynamics (paper eq. of the tumbling target, section VII).

The body rotates freely: ``dR/dt = R hat(w_B)`` (R world-from-body) and Euler's equation
``J dw_B/dt = -w_B x J w_B``. Kinetic energy ``w_B.J w_B / 2`` and the world angular momentum
``R J w_B`` are conserved.

Integration scheme
------------------
Everything is integrated in the principal frame of the inertia, where Euler's equation reads
``w_i' = c_i w_j w_k`` for cyclic ``(i, j, k)``, with ``c_i = (J_j - J_k) / J_i`` in ``[-1, 1]``
for a physical inertia. The orientation is carried as the unit quaternion of the rotation
relative to the initial one, ``q' = q (0, w) / 2``. Both equations are quadratic in the state, so
the Taylor coefficients of the solution follow from Cauchy products,

.. math:: z_{n+1} = \\frac{1}{n + 1} \\Big( M \\sum_{m=0}^{n} w_{n-m} \\otimes z_m + L z_n \\Big),

a few batched array operations per order for the whole batch of samples (sparse and free of BLAS
calls but for small products, see :class:`_SparseRows`; the plain system sums only the products
``w_a z_b`` its rows use). Each step sums the series until two
consecutive terms fall below :data:`_TERM_TOLERANCE` (relative), which makes the truncation
error negligible against rounding; the quaternion is renormalised after every step and at every
output, so the returned matrices are orthonormal to rounding. Steps have equal lengths of at
most ``_STEP_ANGLE / w_max``, with ``w_max`` a bound on ``|w_B(t)|`` from the conserved energy
(``|w|^2 <= 2 E / J_min``, each sample's own ``E``; the batch takes the largest), independently
of the output times, which are evaluated from the series of the step they fall in; the
steps are tried at the angle :data:`_LONG_STEP_ANGLE` first. On the paper's case
(``|w| = 0.07 rad/s``, 29 s) that is 2 steps (3 of order 15 at 0.9, 5 of order 14 at
:data:`_STEP_ANGLE`).

The variational equations of the flow are quadratic too, and are integrated by the same kernel
(:meth:`RigidBody.propagate_with_sensitivity`).
"""

from __future__ import annotations

import copy
import functools
from typing import Literal, NamedTuple

import numpy as np

from ..checks import as_finite_array, as_positive_float, as_vector
from ..errors import InvalidInputError, SolverError
from ..geometry.so3 import _hat, as_rotation_matrix

__all__ = ["RigidBody"]

#: Step length times the bound ``W`` on ``|w|``, radians. Why the series converge on such a step:
#: (1) Euler's equation is ``w' = B(w, w)`` with ``|B(a, b)| <= (sqrt(3) / 2) |a| |b|`` (as
#: ``|c_i| <= 1``), so by Cauchy's majorants the Taylor coefficients of ``w`` about any time where
#: ``|w| <= W`` are bounded by those of ``y' = y^2``, ``y(0) = W``: ``|w_n| <= W^(n+1)``,
#: convergent for ``|t| < 1 / W``; (2) the quaternion obeys ``q' = q (0, w) / 2``, linear with
#: ``|q (0, w)| = |q| |w|``, majorised by ``y' = W y / (2 (1 - W t))``, ``y = (1 - W t)^(-1/2)``,
#: whose coefficients are at most ``W^n``; (3) so on a step of ``a / W`` the ``n``-th term of the
#: state is at most ``a^n`` relative to its size: with ``a = 1/2`` the truncation test of
#: :data:`_TERM_TOLERANCE` holds by order 58 at worst, within :data:`_MAX_ORDER` (in practice 14).
#: That bound covers the plain state (rates and quaternion, whose sizes the motion conserves)
#: only. The variational states' majorants carry a factor polynomial in ``n`` as well (their
#: linear coefficients reach ``sqrt(3) W``); they converge on the same disc, but their
#: truncation test divides by their *initial* size ``max(1, |z0|)``, not the current one: where
#: they have grown by a factor ``G`` the test needs about ``log2 G`` more orders (at ``|S| =
#: 1e15`` about 71 orders in all, beyond :data:`_MAX_ORDER`), and an order reaching
#: :data:`_MAX_ORDER` raises rather than truncates. Half the radius rather than the quarter used
#: before: half the steps at two more orders each, 40 % less time for equal results. On the
#: paper's case the orientations of the two step lengths differ by rounding only (2e-15); they
#: are *not* equal to rounding in general: on spins near the intermediate axis the unstable
#: motion amplifies each step's rounding, and the two step lengths' orientations differ by
#: 1e-11 rad after 80 s at the earlier measurement's rate, but by 1.6e-2 rad at 1 rad/s and
#: 0.11 rad at 3 rad/s over 300 s (the error of either, not of the step length: the
#: allowance for it is derived per motion by :mod:`rgocp.dynamics.integration_error`).
_STEP_ANGLE = 0.5

#: The step angle tried first, radians. Why the series converge on such a step (a sharper
#: majorant than :data:`_STEP_ANGLE`'s, whose steps (1) and (2) drop the bilinear form's
#: constant): (1) ``B(a, b)_i = c_i (a_j b_k + a_k b_j) / 2`` with ``|c_i| <= 1`` and
#: ``(a_j b_k + a_k b_j)^2 <= 2 (a_j^2 b_k^2 + a_k^2 b_j^2)``, summed over the cyclic ``i``:
#: ``|B(a, b)|^2 <= (1 / 4) 2 sum_{j != k} a_j^2 b_k^2 <= |a|^2 |b|^2 / 2``, so ``beta =
#: 1 / sqrt(2)`` bounds the form (the docstring's ``sqrt(3) / 2`` does too, less tightly);
#: (2) the Taylor coefficients of ``w`` are then bounded by those of ``y' = beta y^2``,
#: ``y(0) = W``: ``y = W / (1 - beta W t)``, ``|w_n| <= beta^n W^(n+1)``; (3) the quaternion's
#: ``q' = q (0, w) / 2`` by ``y' = y W / (2 (1 - beta W t))``, ``y = (1 - beta W t)^(-g)`` with
#: ``g = 1 / (2 beta) = 0.71 <= 1``, whose binomial coefficients ``(g)_n / n!`` are at most 1:
#: ``|q_n| <= (beta W)^n``; (4) so on a step of ``a / W`` the ``n``-th term relative to the
#: state's size is at most ``(beta a)^n``: the series converge for ``a < sqrt(2)`` (the
#: variational states with a factor polynomial in ``n``, on the same disc). At ``a = 1.1``,
#: ``beta a = 0.78``: convergent, but the bound alone does not prove the truncation test within
#: :data:`_MAX_ORDER` (about 155 orders at worst). In practice the terms fall far faster (the actual
#: solutions' singularities lie well beyond ``1 / W``): the paper's online tubes (29 s at
#: 0.071 rad/s, 59 samples) take 2 steps instead of 3 at 0.9, 13 % less kernel time, their
#: quaternions within 7e-16 of 0.9's; random physical bodies at 1 rad/s over 60 s, a quarter
#: of them spinning near the intermediate axis, half with the sensitivities, never reached
#: :data:`_MAX_ORDER` at 1.1 or 1.2 and stayed within 3e-11 rad of solve_ivp's DOP853 at
#: ``rtol = 1e-12`` (2.3e-11 at 0.9; 5 of their 40 integrations at 1.2 needed more than 30
#: orders, none at 0.9). Where a step at this angle reaches :data:`_MAX_ORDER`,
#: the integration is done again at :data:`_STEP_ANGLE`, whose bound covers the plain state's
#: worst case (not the variational states' grown far beyond their initial size, see there:
#: those can fail at either angle, with :class:`SolverError`).
_LONG_STEP_ANGLE = 1.1

#: A Taylor series is truncated after two consecutive terms, scaled by the state's size, below
#: this. It is below the double-precision unit roundoff, so truncation does not limit accuracy.
_TERM_TOLERANCE = 1e-17

#: Highest Taylor order tried in a step. The plain state cannot reach it at :data:`_STEP_ANGLE`;
#: variational states grown far beyond their initial size can (:data:`_STEP_ANGLE`).
_MAX_ORDER = 60

#: Orders of a step's first series computed before the truncation test reads any of them
#: (:func:`_integrate`): then the test of every order so far at once, in order, which stops
#: at the same order as testing each as it comes (the terms are kept), in one call instead of
#: one per order. The paper's online tubes stop at orders 15 to 17 on both of their steps; a
#: series that would have stopped sooner only costs the orders computed beyond (steps of at
#: least :data:`_SHORT_STEP_ANGLE` need more than 12 at the tolerance; shorter ones read from
#: order 2, as before).
_UNTESTED_ORDERS = 12

#: Step angle, rad, below which a step's first series is tested from its first orders.
_SHORT_STEP_ANGLE = 0.1

#: Relative tolerance for the symmetry of a (3, 3) inertia and for its triangle inequalities.
_INERTIA_TOLERANCE = 1e-12

#: Relative tolerance for angular-velocity offsets lying in the uncertainty ball.
_OFFSET_TOLERANCE = 1e-9

# Layout of the integrated state of one sample, in the principal frame: body rate w (3),
# relative quaternion q = (scalar, vector) (4), then for the sensitivity the attitude tangent
# Jacobian d eta / d xi (3x3, row-major) and the rate Jacobian d w / d xi (3x3, row-major).
_W = slice(0, 3)
_Q = slice(3, 7)
_ETA = 7
_DW = 16
_SIZE_PLAIN = 7
_SIZE_SENSITIVITY = 25

_CYCLIC = ((0, 1, 2), (1, 2, 0), (2, 0, 1))


def _levi_civita() -> np.ndarray:
    eps = np.zeros((3, 3, 3))
    for i, j, k in _CYCLIC:
        eps[i, j, k] = 1.0
        eps[i, k, j] = -1.0
    return eps


class _SparseRows(NamedTuple):
    """Right-hand side ``z' = C s`` as a gather and segment sums, for a source vector ``s``.

    Each row has at least one entry (a zero weight where the row is empty), so that
    ``numpy.add.reduceat`` over ``starts`` yields every row. Sparse and BLAS-free on purpose: a
    dense ``C @ s`` is several times more arithmetic, and a multithreaded BLAS call of that size
    slows down by orders of magnitude when the cores are busy. The exception is a small system
    on a small batch (:data:`_DENSE_WORK`), where one single-threaded product costs less than
    the three calls of the gather (their fixed cost dominates there).
    """

    columns: np.ndarray  # (nnz,) indices into the source
    weights: np.ndarray  # (_MAX_ORDER, nnz, 1): the weights divided by the order n + 1
    starts: np.ndarray  # (d,) first entry of each row
    uses_state: bool  # whether the source holds z_n after vec(w outer z)
    #: (_MAX_ORDER, 2 P + d, P) the same rows as dense matrices on the ``P`` products
    #: ``w_a z_b`` that some row uses (``pairs``), for small systems only
    #: (:data:`_DENSE_ENTRIES`), else None: first the rows of the products' factors ``w_a``
    #: (P) and ``z_b`` (P), repeated from the state's rows, then the state's own ``d`` rows,
    #: so that one product gives the next order's factors and state together.
    dense: np.ndarray | None = None
    #: (rate index ``a``, state index ``b``) of the ``P`` used products, two (P,) arrays,
    #: with ``dense``.
    pairs: tuple[np.ndarray, np.ndarray] | None = None


#: Entries of a system's dense matrix up to which it is kept (the plain system's 7 x 21; the
#: sensitivity system's 25 x 100 stays sparse).
_DENSE_ENTRIES = 256

#: Multiply-adds of one dense product ``C s`` (rows x columns x samples) up to which the
#: integrator takes it instead of the gather and segment sums: OpenBLAS runs a product this
#: small on one thread whatever its thread count (it splits only above 4 x 65536), so the
#: slowdown of a multithreaded call on busy cores (:class:`_SparseRows`) cannot occur, and
#: one call replaces three (the paper's tube, 59 samples: 6 against 32 us per order).
_DENSE_WORK = 65536


def _sparse_rows(M: np.ndarray, L: np.ndarray) -> _SparseRows:
    C = np.hstack([M, L])
    columns, weights, starts = [], [], []
    for row in C:
        starts.append(len(columns))
        nonzero = np.flatnonzero(row)
        if nonzero.size == 0:
            nonzero = np.array([0])
        columns.extend(nonzero)
        weights.extend(row[nonzero])
    orders = np.arange(1, _MAX_ORDER + 1, dtype=float)
    uses_state = bool(np.any(L))
    dense = pairs = None
    if not uses_state and M.size <= _DENSE_ENTRIES:
        # Only the products some row uses (the plain system: 15 of the 21 w_a z_b; Euler's
        # rows take w_j w_k, j != k, and the quaternion's w_a q_b).
        used = np.flatnonzero(np.any(M != 0, axis=0))
        d = M.shape[0]  # M is (d, 3 d): column a d + b multiplies w_a z_b
        pairs = (used // d, used % d)
        state = M[:, used]
        dense = np.concatenate([state[pairs[0]], state[pairs[1]], state])
        dense = dense[None] / orders[:, None, None]
    return _SparseRows(
        np.array(columns),
        (np.array(weights)[None, :] / orders[:, None])[:, :, None],
        np.array(starts),
        uses_state,
        dense,
        pairs,
    )


@functools.lru_cache(maxsize=64)
def _quadratic_system(c: tuple[float, float, float], sensitivity: bool) -> _SparseRows:
    """The system ``z' = M vec(w outer z) + L z``, ``M`` (d, 3 d) and ``L`` (d, d).

    Cached by the inertia ratios ``c``: a body is built per measurement in the online loop,
    and the system is half the cost of building one. The arrays are only read.
    """
    d = _SIZE_SENSITIVITY if sensitivity else _SIZE_PLAIN
    M = np.zeros((d, 3, d))  # M[row, a, b] multiplies w_a * z_b
    L = np.zeros((d, d))
    eps = _levi_civita()
    for i, j, k in _CYCLIC:
        M[i, j, k] = c[i]  # Euler: w_i' = c_i w_j w_k
    # q' = q (0, w) / 2: s' = -v.w / 2, v' = (s w + v x w) / 2.
    for a in range(3):
        M[3, a, 4 + a] = -0.5
        M[4 + a, a, 3] = 0.5
        for b in range(3):
            for e in range(3):
                M[4 + a, e, 4 + b] += 0.5 * eps[a, b, e]
    if sensitivity:
        for col in range(3):
            for a in range(3):
                # eta' = -w x eta + dw, column by column.
                L[_ETA + 3 * a + col, _DW + 3 * a + col] = 1.0
                for b in range(3):
                    for e in range(3):
                        M[_ETA + 3 * a + col, b, _ETA + 3 * e + col] -= eps[a, b, e]
            for i, j, k in _CYCLIC:
                # dw_i' = c_i (w_j dw_k + dw_j w_k).
                M[_DW + 3 * i + col, j, _DW + 3 * k + col] += c[i]
                M[_DW + 3 * i + col, k, _DW + 3 * j + col] += c[i]
    rows = _sparse_rows(M.reshape(d, 3 * d), L)
    for array in (*rows[:3], *([] if rows.dense is None else [rows.dense, *rows.pairs])):
        array.flags.writeable = False  # shared by every body of these ratios (the cache)
    return rows


def _integrate(
    z0: np.ndarray,
    times: np.ndarray,
    system: _SparseRows,
    rate_bound: float,
    scale: np.ndarray,
    step_angle: float = _STEP_ANGLE,
    quaternion_only: bool = False,
    _orders: list | None = None,
) -> np.ndarray:
    """Taylor-series integration of ``z' = M vec(w outer z) + L z`` to every output time.

    Steps have equal lengths of at most ``step_angle / rate_bound``, independent of the output
    times: each output time inside a step is evaluated from that step's series.

    Parameters
    ----------
    z0 : ndarray, shape (K, d)
        Initial states, ``z[:, :3]`` the body rates and ``z[:, 3:7]`` a unit quaternion.
    times : ndarray, shape (T,)
        Output times, ``times[0] == 0``, increasing, seconds.
    rate_bound : float
        Bound on ``|w(t)|`` over the motion, rad/s.
    scale : ndarray, shape (d,)
        Size of each state component, for the relative truncation test.
    step_angle : float
        Step length times ``rate_bound``, radians, below 1 (:data:`_STEP_ANGLE`).
    quaternion_only : bool
        Evaluate only the quaternion at the output times (the orientations alone are wanted):
        the same sums for those entries, the other rows summed only at each step's end.
    _orders : list, optional
        Internal (tests): each step's stopping order is appended.

    Returns
    -------
    ndarray, shape (K, T, d), or (K, T, 4) with ``quaternion_only``
    """
    K, d = z0.shape
    T = times.size
    out = np.empty((T, 4 if quaternion_only else d, K))
    out[0] = z0.T[_Q] if quaternion_only else z0.T
    if T == 1:
        return np.moveaxis(out, 2, 0)
    t_end = float(times[-1])
    steps = 1 if rate_bound == 0 else max(1, int(np.ceil(t_end * rate_bound / step_angle)))
    h = t_end / steps
    inv_scale = 1.0 / scale
    # Coefficients last-but-one, samples last: every product below is a long vector operation.
    dense = system.dense is not None and system.dense[0].size * K <= _DENSE_WORK
    # A larger batch of a system with used pairs: the same Cauchy sums of the used pairs
    # alone, the next order's state from them by its own d rows of system.dense (not the
    # 2 P + d: the factors are gathered from the state instead, a copy rather than 2 P rows of
    # multiply-adds), in column blocks within _DENSE_WORK (single-threaded products).
    paired = system.dense is not None and not dense
    if dense:
        # Each order's coefficients carry the two factors of every used product w_a z_b
        # (the rates' P rows, then the states' P) above the state itself: the product with
        # the state's d rows of system.dense writes the state, one gather its factors (the
        # paper's tube, 59 samples: 22 % less kernel time than the product with all 2 P + d
        # rows), and the Cauchy sums take the used pairs alone.
        rows = np.concatenate(system.pairs)
        P = len(system.pairs[0])
        state_weights = system.dense[:, 2 * P :]  # (_MAX_ORDER, d, P)
        coefficients = np.empty((_MAX_ORDER + 1, 2 * P + d, K))
        factors, Z = coefficients[:, : 2 * P], coefficients[:, 2 * P :]
    else:
        Z = np.empty((_MAX_ORDER + 1, d, K))
    if paired:
        rate_rows, state_rows = system.pairs
        P = len(rate_rows)
        state_weights = system.dense[:, 2 * P :]  # (_MAX_ORDER, d, P)
        rate_factors, state_factors = np.empty((2, _MAX_ORDER + 1, P, K))
        width = max(1, _DENSE_WORK // (d * P))
        blocks = [slice(start, start + width) for start in range(0, K, width)]
    Z[0] = z0.T
    hint = 0
    done = 1
    scaled = inv_scale[:, None]
    # h^n by repeated products, as a running product would give them: powers[n] = h^n.
    powers_h = np.concatenate([[1.0], np.cumprod(np.full(_MAX_ORDER, h))])
    first_ahead = _UNTESTED_ORDERS if h * rate_bound >= _SHORT_STEP_ANGLE else 2
    for step in range(steps):
        t0 = step * h
        last = T if step == steps - 1 else int(np.searchsorted(times, t0 + h, side="right"))
        order = 0
        small = 0
        tested = 0  # the orders up to this one have been tested
        # Orders computed before the first test: the previous step's stopping order (the test
        # reads from one below it, as before), or _UNTESTED_ORDERS on the first step.
        ahead = hint if hint else first_ahead
        if dense:
            factors[0] = Z[0, rows]
        elif paired:
            Z[0].take(rate_rows, axis=0, out=rate_factors[0], mode="clip")
            Z[0].take(state_rows, axis=0, out=state_factors[0], mode="clip")
        while small < 2:
            if order == _MAX_ORDER:
                raise SolverError(
                    f"Taylor series did not converge within {_MAX_ORDER} orders: the state has "
                    "grown far beyond its initial size (variational states of an unstable "
                    "motion, tested relative to their initial size), or the step is too long "
                    "for these rates; shorten the horizon."
                )
            n = order
            term = Z[n + 1]
            if dense:
                # Cauchy products sum_m w_{n-m} z_m of the used pairs, the whole batch at once;
                # the next order's state from their d rows of system.dense, its factors
                # gathered from it (a copy, not 2 P more rows of multiply-adds).
                source = np.einsum("mpk,mpk->pk", factors[n::-1, :P], factors[: n + 1, P:])
                np.dot(state_weights[n], source, out=term)
                term.take(rows, axis=0, out=factors[n + 1], mode="clip")
            elif paired:
                source = np.einsum("mpk,mpk->pk", rate_factors[n::-1], state_factors[: n + 1])
                if len(blocks) == 1:
                    np.dot(state_weights[n], source, out=term)
                else:
                    for block in blocks:
                        term[:, block] = np.dot(state_weights[n], source[:, block])
                term.take(rate_rows, axis=0, out=rate_factors[n + 1], mode="clip")
                term.take(state_rows, axis=0, out=state_factors[n + 1], mode="clip")
            else:
                # Cauchy products sum_m w_{n-m} outer z_m, for the whole batch at once.
                source = np.einsum("mak,mbk->abk", Z[n::-1, :3], Z[: n + 1]).reshape(3 * d, K)
                if system.uses_state:
                    source = np.concatenate([source, Z[n]])
                np.add.reduceat(
                    source[system.columns] * system.weights[n], system.starts, 0, out=term
                )
            order = n + 1
            if order < ahead:
                continue
            # The truncation test of the orders not yet tested from hint - 1 on, in order: the
            # step ends at the first order that is the second small one in a row, as when
            # each order is tested as it comes (the same sizes: |term| scaled, its largest
            # entry, times h^n); the orders computed beyond it are left unused.
            low = max(tested + 1, hint - 1, 1)
            sizes = (np.abs(Z[low : order + 1]) * scaled).max(axis=(1, 2)) * powers_h[
                low : order + 1
            ]
            tested = order
            for m, size in enumerate(sizes.tolist(), start=low):
                small = small + 1 if size < _TERM_TOLERANCE else 0
                if small == 2:
                    order = m
                    break
        hint = order
        if _orders is not None:
            _orders.append(order)
        taus = np.append(times[done:last] - t0, h)
        powers = taus[:, None] ** np.arange(order + 1)
        # Each output's own sum (not a BLAS product, whose blocking would make an entry's
        # rounding depend on how many output times there are: extra times change nothing).
        if quaternion_only:
            values = np.einsum("tp,pdk->tdk", powers[:-1], Z[: order + 1, _Q])
            values /= np.sqrt(np.einsum("tik,tik->tk", values, values))[:, None]
            out[done:last] = values
            if step == steps - 1:  # the state at the last step's end is not wanted
                break
            end = np.einsum("tp,pdk->tdk", powers[-1:], Z[: order + 1])
            end[:, _Q] /= np.sqrt(np.einsum("tik,tik->tk", end[:, _Q], end[:, _Q]))[:, None]
            Z[0] = end[0]
        else:
            values = np.einsum("tp,pdk->tdk", powers, Z[: order + 1])
            values[:, _Q] /= np.sqrt(np.einsum("tik,tik->tk", values[:, _Q], values[:, _Q]))[
                :, None
            ]
            out[done:last] = values[:-1]
            Z[0] = values[-1]
        done = last
    return np.moveaxis(out, 2, 0)


def _quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices of unit quaternions ``(scalar, vector)``, shape (..., 4) -> (..., 3, 3)."""
    s, x, y, z = np.moveaxis(q, -1, 0)
    R = np.empty((*q.shape[:-1], 3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    R[..., 0, 1] = 2 * (x * y - s * z)
    R[..., 1, 0] = 2 * (x * y + s * z)
    R[..., 0, 2] = 2 * (x * z + s * y)
    R[..., 2, 0] = 2 * (x * z - s * y)
    R[..., 1, 2] = 2 * (y * z - s * x)
    R[..., 2, 1] = 2 * (y * z + s * x)
    return R


def _principal_inertia(inertia: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate an inertia; return the matrix, principal moments and axes (a rotation)."""
    J = as_finite_array(inertia, "inertia")
    if J.shape == (3,):
        moments, axes = J.copy(), np.eye(3)
        matrix = np.diag(moments)
    elif J.shape == (3, 3):
        if np.abs(J - J.T).max() > _INERTIA_TOLERANCE * np.abs(J).max():
            raise InvalidInputError(
                "Expected `inertia` to be a symmetric matrix, got an asymmetric one."
            )
        matrix = 0.5 * (J + J.T)
        if np.count_nonzero(matrix - np.diag(np.diag(matrix))) == 0:
            moments, axes = np.diag(matrix).copy(), np.eye(3)
        else:
            moments, axes = np.linalg.eigh(matrix)
            if np.linalg.det(axes) < 0:
                axes[:, 2] *= -1.0
    else:
        raise InvalidInputError(f"Expected `inertia` to have shape (3,) or (3, 3), got {J.shape}.")
    if np.any(moments <= 0):
        raise InvalidInputError(
            f"Expected `inertia` to be positive definite, got principal moments {moments}."
        )
    excess = moments - (moments.sum() - moments)  # J_i - (J_j + J_k)
    if np.any(excess > _INERTIA_TOLERANCE * moments.sum()):
        raise InvalidInputError(
            "Expected `inertia` to satisfy the triangle inequalities J_i <= J_j + J_k of a "
            f"physical body, got principal moments {moments}."
        )
    return matrix, moments, axes


class RigidBody:
    """A rigid body in torque-free rotation, with uncertain initial orientation and rate.

    Parameters
    ----------
    inertia : array_like, shape (3,) or (3, 3)
        Principal moments, or the symmetric positive-definite inertia matrix in the body frame,
        kg m^2. Its principal moments must satisfy ``J_i <= J_j + J_k``.
    omega : array_like, shape (3,)
        Nominal angular velocity, rad/s, expressed in ``omega_frame``.
    omega_frame : {"world", "body"}, optional
        Frame of ``omega``. With ``"world"``, a sample of initial orientation ``R0`` spins at body
        rate ``R0^T omega``, so the samples' body rates differ and the set of orientations
        deforms (the paper's tumbling case); with ``"body"`` every sample shares the body rate
        and the set moves rigidly.
    omega_radius : float, optional
        Radius of the angular-velocity uncertainty ball around ``omega``, rad/s, in the same
        frame; 0 (the default) for a known rate.
    """

    def __init__(
        self,
        inertia: object,
        omega: object,
        omega_frame: Literal["world", "body"] = "world",
        omega_radius: float = 0.0,
    ) -> None:
        self._inertia, self._moments, self._axes = _principal_inertia(inertia)
        self._diagonal = bool(np.array_equal(self._axes, np.eye(3)))
        self._omega = as_vector(omega, "omega", 3).copy()
        if omega_frame not in ("world", "body"):
            raise InvalidInputError(
                f"Expected `omega_frame` to be 'world' or 'body', got {omega_frame!r}."
            )
        self._omega_frame = omega_frame
        self._omega_radius = as_positive_float(omega_radius, "omega_radius", allow_zero=True)
        J1, J2, J3 = self._moments
        self._c = np.array([(J2 - J3) / J1, (J3 - J1) / J2, (J1 - J2) / J3])
        c = tuple(float(v) for v in self._c)
        self._systems = {flag: _quadratic_system(c, flag) for flag in (False, True)}
        # |w|^2 <= 2 E / J_min (the energy is conserved; _run takes each sample's own E).
        self._rate_growth = float(np.sqrt(self._moments.max() / self._moments.min()))

    def with_rate(self, omega: object, omega_radius: float = 0.0) -> RigidBody:
        """The same body (inertia, principal axes, ``omega_frame``) with another nominal rate
        and rate radius: what a new measurement of the rate gives, without decomposing the
        inertia again.

        Parameters
        ----------
        omega : array_like, shape (3,)
            Nominal angular velocity, rad/s, in :attr:`omega_frame`.
        omega_radius : float, optional
            Radius of its uncertainty ball, rad/s.
        """
        out = copy.copy(self)
        out._omega = as_vector(omega, "omega", 3).copy()
        out._omega_radius = as_positive_float(omega_radius, "omega_radius", allow_zero=True)
        return out

    @property
    def inertia(self) -> np.ndarray:
        """Inertia matrix in the body frame, kg m^2, shape (3, 3)."""
        return self._inertia.copy()

    @property
    def principal_moments(self) -> np.ndarray:
        """Principal moments of inertia, kg m^2, shape (3,)."""
        return self._moments.copy()

    @property
    def principal_axes(self) -> np.ndarray:
        """Rotation whose columns are the principal axes: ``inertia = A diag(moments) A^T``."""
        return self._axes.copy()

    @property
    def omega(self) -> np.ndarray:
        """Nominal angular velocity, rad/s, in :attr:`omega_frame`, shape (3,)."""
        return self._omega.copy()

    @property
    def omega_frame(self) -> str:
        """Frame of :attr:`omega`, ``"world"`` or ``"body"``."""
        return self._omega_frame

    @property
    def omega_radius(self) -> float:
        """Radius of the angular-velocity uncertainty ball, rad/s."""
        return self._omega_radius

    def initial_body_rates(self, R0: object, omega_offsets: object = None) -> np.ndarray:
        """Body rates of initial-orientation samples.

        Parameters
        ----------
        R0 : array_like, shape (K, 3, 3), or scipy.spatial.transform.Rotation
            Initial orientations, world-from-body.
        omega_offsets : array_like, shape (K, 3), optional
            Offsets of the angular velocity from :attr:`omega`, rad/s, in :attr:`omega_frame`,
            each of norm at most :attr:`omega_radius`. None for no offset.

        Returns
        -------
        numpy.ndarray, shape (K, 3)
            ``R0^T (omega + offset)`` for the world frame, ``omega + offset`` for the body frame.
        """
        return self._initial_body_rates(self._check_orientations(R0), omega_offsets)

    def _initial_body_rates(self, R0: np.ndarray, omega_offsets: object = None) -> np.ndarray:
        """:meth:`initial_body_rates` of orientations known to be rotations (K, 3, 3): the
        library's own samples (``Ro exp(hat(xi))``), whose check costs more than the product."""
        rates = np.broadcast_to(self._omega, (R0.shape[0], 3)).copy()
        if omega_offsets is not None:
            offsets = as_finite_array(omega_offsets, "omega_offsets", (R0.shape[0], 3))
            worst = float(np.linalg.norm(offsets, axis=1).max(initial=0.0))
            limit = self._omega_radius * (1 + _OFFSET_TOLERANCE) + 1e-300
            if worst > limit:
                raise InvalidInputError(
                    f"Expected `omega_offsets` to have norms <= omega_radius = "
                    f"{self._omega_radius!r}, got a norm of {worst!r}."
                )
            rates += offsets
        if self._omega_frame == "world":
            rates = np.einsum("kji,kj->ki", R0, rates)
        return rates

    def kinetic_energy(self, w_body: object) -> np.ndarray:
        """Kinetic energy ``w.J w / 2``, J, of body rates of shape (..., 3); shape (...)."""
        w = as_finite_array(w_body, "w_body", (3,), batched=True)
        return 0.5 * np.einsum("...i,ij,...j->...", w, self._inertia, w)

    def angular_momentum(self, R: object, w_body: object) -> np.ndarray:
        """World angular momentum ``R J w``, kg m^2/s, shape (..., 3)."""
        R = as_finite_array(R, "R", (3, 3), batched=True)
        w = as_finite_array(w_body, "w_body", (3,), batched=True)
        return np.einsum("...ij,jk,...k->...i", R, self._inertia, w)

    def propagate(
        self, R0: object, w0_body: object, times: object
    ) -> tuple[np.ndarray, np.ndarray]:
        """Orientations and body rates of a batch of samples at the output times.

        Accurate to about 1e-13 in angle and relative rate on the paper's case (see the module
        docstring for the scheme). When all initial body rates are equal, one motion is
        integrated and composed with every initial orientation, ``R_k(t) = R_k(0) Phi(t)``.

        Parameters
        ----------
        R0 : array_like, shape (K, 3, 3), or scipy.spatial.transform.Rotation
            Initial orientations, world-from-body.
        w0_body : array_like, shape (K, 3)
            Initial body rates, rad/s (see :meth:`initial_body_rates`).
        times : array_like, shape (T,)
            Output times, seconds, starting at 0 and strictly increasing.

        Returns
        -------
        R : numpy.ndarray, shape (K, T, 3, 3)
            Orientations, world-from-body.
        w_body : numpy.ndarray, shape (K, T, 3)
            Body rates, rad/s.
        """
        return self._propagate(*self._check_propagate(R0, w0_body, times))

    def _propagate(
        self, R0: np.ndarray, w0: np.ndarray, times: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`propagate` of inputs known to be valid: rotations (K, 3, 3), finite body
        rates (K, 3) and times (T,) from 0, increasing (the library's own samples)."""
        shared = bool(np.all(w0 == w0[0]))
        states = self._run(w0[:1] if shared else w0, times, sensitivity=False)
        Phi, w = self._to_body(states)
        R = self._to_principal(R0)[:, None] @ Phi
        if shared:
            w = np.broadcast_to(w, (R0.shape[0], *w.shape[1:])).copy()
        return R, w

    def _turned_points(
        self,
        R0: np.ndarray,
        w0: np.ndarray,
        times: np.ndarray,
        point: np.ndarray,
        at: np.ndarray | None = None,
        nominal: np.ndarray | None = None,
        quaternions: int | None = None,
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """``R_k(t) point`` of :meth:`_propagate`'s motions, valid inputs as there.

        The same integration, read as quaternions only: the point is turned by each output's
        quaternion (``u + 2 s (v x u) + 2 v x (v x u)``, ``u = A^T point`` in the principal
        frame) and then by its start, rather than through the (K, T, 3, 3) matrices of
        :meth:`_propagate`; equal to ``_propagate(R0, w0, times)[0] @ point`` to rounding.

        Parameters
        ----------
        at : ndarray of int, shape (A,), optional
            Output indices at which the points are wanted (default all): the other output
            times only set where the series are evaluated (the online tube's next-prior times).
        nominal : ndarray of int, shape (E,), optional
            Output indices at which the first motion's orientations are wanted too.
        quaternions : int, optional
            Also return the relative principal-frame quaternions ``q`` (K, A, 4) of every
            motion (``R_k(t) = R0_k A Q(q) A^T``, ``A`` the principal axes), and the points of
            the first ``quaternions`` motions only, without ``nominal`` (the boundary Jacobians
            of :mod:`rgocp.reach.boundary_jacobians`: their extra motions need no points).

        Returns
        -------
        ndarray, shape (K, A, 3), m (the unit of ``point``); with ``nominal`` also the first
        motion's orientations there, shape (E, 3, 3). Each entry's arithmetic is its own
        (the quaternion of its output time, then its start), so it does not depend on the
        other output times or on ``at``.
        """
        shared = bool(np.all(w0 == w0[0]))
        q = self._run(w0[:1] if shared else w0, times, sensitivity=False, quaternion_only=True)
        read = q if at is None else q[:, at]
        if quaternions is not None:
            everything = np.broadcast_to(read, (R0.shape[0], *read.shape[1:]))
            R0 = R0[:quaternions]
            read = everything[:quaternions]
        s, x, y, z = np.moveaxis(read, -1, 0)
        u = point @ self._axes  # A^T point, principal frame
        # 2 v x u and v x (2 v x u) by components (numpy.cross is several times slower here).
        tx, ty, tz = (2.0 * (y * u[2] - z * u[1]), 2.0 * (z * u[0] - x * u[2]),
                      2.0 * (x * u[1] - y * u[0]))  # fmt: skip
        turned = np.empty((*s.shape, 3))
        turned[..., 0] = u[0] + s * tx + (y * tz - z * ty)
        turned[..., 1] = u[1] + s * ty + (z * tx - x * tz)
        turned[..., 2] = u[2] + s * tz + (x * ty - y * tx)
        start = self._to_principal(R0)
        # (start @ turned^T)^T per motion as one batched product (an einsum is slower).
        points = turned @ np.swapaxes(start, 1, 2)
        if quaternions is not None:
            return points, everything
        if nominal is None:
            return points
        Phi = _quaternion_to_matrix(q[0, nominal])
        if not self._diagonal:
            Phi = np.einsum("...ij,kj->...ik", Phi, self._axes)
        return points, start[0] @ Phi

    def propagate_with_sensitivity(
        self, R0: object, w0_body: object, times: object
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Like :meth:`propagate`, plus the derivative of the flow w.r.t. the initial orientation.

        A sample perturbed to ``R0 exp(hat(xi))`` starts with the body rate
        ``exp(-hat(xi)) w0`` when :attr:`omega_frame` is ``"world"`` (the world rate is what is
        known) and with ``w0`` when it is ``"body"``. To first order in ``xi`` it then moves as

        .. math:: R(t; \\xi) = R(t) \\exp(\\widehat{S(t) \\xi}), \\qquad
                  w(t; \\xi) = w(t) + D(t) \\xi,

        with ``S`` and ``D`` from the variational equations ``S' = -hat(w) S + D``,
        ``J D' = (hat(J w) - hat(w) J) D``, ``S(0) = I`` and ``D(0) = hat(w0)`` (world) or 0 (body).

        Returns
        -------
        R : numpy.ndarray, shape (K, T, 3, 3)
        w_body : numpy.ndarray, shape (K, T, 3)
        attitude_jacobian : numpy.ndarray, shape (K, T, 3, 3)
            ``S(t)``, body-frame tangent of the orientation per unit ``xi``, rad/rad.
        rate_jacobian : numpy.ndarray, shape (K, T, 3, 3)
            ``D(t)``, body rate per unit ``xi``, rad/s per rad.
        """
        R0, w0, times = self._check_propagate(R0, w0_body, times)
        # Equal rates give equal variational states in either frame: integrate them once.
        shared = bool(np.all(w0 == w0[0]))
        states = self._run(w0[:1] if shared else w0, times, sensitivity=True)
        if shared:
            states = np.broadcast_to(states, (R0.shape[0], *states.shape[1:]))
        Phi, w = self._to_body(states)
        K, T = states.shape[:2]
        A = self._axes
        S = A @ states[:, :, _ETA:_DW].reshape(K, T, 3, 3) @ A.T
        D = A @ states[:, :, _DW:].reshape(K, T, 3, 3) @ A.T
        return self._to_principal(R0)[:, None] @ Phi, w, S, D

    # Internals.

    def _check_orientations(self, R0: object) -> np.ndarray:
        R0 = as_rotation_matrix(R0, "R0")
        if R0.ndim != 3:
            raise InvalidInputError(f"Expected `R0` to have shape (K, 3, 3), got {R0.shape}.")
        return R0

    def _check_propagate(
        self, R0: object, w0_body: object, times: object
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        R0 = self._check_orientations(R0)
        w0 = as_finite_array(w0_body, "w0_body", (R0.shape[0], 3))
        times = as_vector(times, "times")
        if times.size == 0 or times[0] != 0.0 or np.any(np.diff(times) <= 0):
            raise InvalidInputError(
                f"Expected `times` to start at 0 and increase strictly, got {times}."
            )
        if R0.shape[0] == 0:
            raise InvalidInputError("Expected `R0` to hold at least one rotation, got none.")
        return R0, w0, times

    def _run(
        self, w0: np.ndarray, times: np.ndarray, sensitivity: bool, quaternion_only: bool = False
    ) -> np.ndarray:
        """Integrate principal-frame states from body rates ``w0`` (K, 3); with
        ``quaternion_only`` only their quaternions at the output times (K, T, 4)."""
        A = self._axes
        K = w0.shape[0]
        d = _SIZE_SENSITIVITY if sensitivity else _SIZE_PLAIN
        z0 = np.zeros((K, d))
        wp = w0 @ A  # principal-frame rates A^T w
        z0[:, _W] = wp
        z0[:, 3] = 1.0
        if sensitivity:
            z0[:, _ETA:_DW] = np.eye(3).ravel()
            if self._omega_frame == "world":
                z0[:, _DW:] = _hat(wp).reshape(K, 9)
        # |w(t)|^2 <= 2 E / J_min with each sample's own energy 2 E = sum_i J_i w_i^2 (it is
        # conserved): at most _rate_growth |w0|, the bound taken before, and as much as 12 %
        # below it on the paper's body, whose step count it lowers (25 s at 0.07 rad/s: 4
        # steps instead of 5). The series' convergence needs only a bound (module docstring).
        energy = float(np.einsum("ki,i,ki->k", wp, self._moments, wp).max())
        rate_bound = min(
            float(np.sqrt(energy / self._moments.min())),
            self._rate_growth * float(np.linalg.norm(w0, axis=1).max()),
        )
        scale = np.ones(d)
        scale[_W] = max(rate_bound, 1e-300)
        if sensitivity:
            scale[_ETA:] = np.maximum(1.0, np.abs(z0[:, _ETA:]).max(axis=0))
        system = self._systems[sensitivity]
        try:  # the long step first, the guaranteed one where it does not converge in time
            return _integrate(
                z0, times, system, rate_bound, scale, _LONG_STEP_ANGLE, quaternion_only
            )
        except SolverError:
            return _integrate(z0, times, system, rate_bound, scale, _STEP_ANGLE, quaternion_only)

    def _to_principal(self, R: np.ndarray) -> np.ndarray:
        """``R A``: world-from-principal rotations of world-from-body ones (..., 3, 3)."""
        if self._diagonal:
            return R
        return np.einsum("...ij,jk->...ik", R, self._axes)

    def _to_body(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Relative rotations ``Phi_p A^T`` and body rates ``A w_p`` from principal-frame states."""
        Phi = _quaternion_to_matrix(states[..., _Q])
        w = states[..., _W]
        if self._diagonal:
            return Phi, np.ascontiguousarray(w)
        A = self._axes
        # einsum rather than one large BLAS product: see _SparseRows.
        return np.einsum("...ij,kj->...ik", Phi, A), np.einsum("...j,kj->...k", w, A)
