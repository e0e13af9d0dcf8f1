r"""State limits between samples for linear chasers: a sub-grid and a certified curvature bound.

The limits of a linear RG-OCP are rows ``e_c.x(t) <= b`` on a state component ``c`` (a velocity
under ``v_max``, any component under ``state_lower`` / ``state_upper``), and they must hold for
every control of the set at every time, not only at the samples. Within the control interval
``[t_k, t_k + dt]`` the control ``w_k = u*_k + R s_k`` is constant, so for one control of the set
the component ``l(tau) = e_c.x(t_k + tau)`` is smooth, with

.. math:: x(t_k + \tau) = \Phi(\tau) x_k + \Gamma(\tau) w_k, \qquad
          \ddot x(t_k + \tau) = A \dot x(t_k + \tau) = A \Phi(\tau) \dot x(t_k^+),

``Phi(tau) = e^{A tau}``, ``Gamma(tau) = int_0^tau e^{A r} dr B`` and
``xdot(t_k^+) = A x_k + B w_k``. For the double integrator's velocities ``l`` is affine in
``tau`` (``e_c^T A^2 = 0`` and ``e_c^T A B = 0``), so the sample rows are exact and nothing is
added; for HCW's velocities (and for positions under state bounds) ``l`` bends and its maximum
can lie between samples, where the sample rows do not look (measured: HCW, ``n = 0.05``,
``dt = 3``: +7e-4 m/s beyond ``v_max`` at an interior time of an answer exact at the samples).

Derivation of the bound used (per interval ``k``, component ``c``; ``|.|`` Euclidean, operator
norms for matrices; the offsets ``s_j`` of the set are free in the unit ball, one per step or one
for all steps):

1. **Sub-grid.** Split the interval into ``Q`` pieces of length ``h = dt / Q`` at
   ``sigma_q = q h``. At every ``sigma_q`` the state is affine in the offsets,
   ``x(t_k + sigma_q) = x_nom(t_k + sigma_q) + R sum_j Z_{q,j} s_j`` with ``Z_{q,j} =
   Phi(sigma_q) H[k, j]`` for ``j < k`` and ``Z_{q,k} = Gamma(sigma_q)`` (the step's own offset,
   from ``offset_start`` on), so its exact worst case over the set is
   ``e_c.x_nom(t_k + sigma_q) + R sum_j |Z_{q,j}^T e_c|`` (per step; ``R |sum_j Z_{q,j}^T e_c|``
   for one offset): Cauchy-Schwarz, attained, as at the samples (``sigma_0``, ``sigma_Q``).
2. **Between grid points.** For one control, ``l`` minus its chord on ``[sigma_q,
   sigma_{q+1}]`` vanishes at both ends and has second derivative ``l''``, so (the
   interpolation error of a C^2 function) ``l(tau) <= max(l(sigma_q), l(sigma_{q+1})) +
   M (tau - sigma_q)(sigma_{q+1} - tau) / 2 <= max(...) + M h^2 / 8`` whenever ``|l''| <= M``
   on the piece. Taking the supremum over the set: the worst case over the interval is at most
   the largest worst case of step 1 over ``q = 0..Q`` plus ``M h^2 / 8``; the same for ``-l``.
3. **Curvature.** ``l''(tau) = r(tau).xdot(t_k^+)`` with ``r(tau) = Phi(tau)^T A^T e_c``, and
   ``xdot(t_k^+) = xdot_nom + R sum_j D_j s_j`` (``D_j = A H[k, j]`` for ``j < k``, ``D_k = B``),
   so for a fixed vector ``v`` the exact ``F(v) = sup_set |v.xdot(t_k^+)| = |v.xdot_nom| + R
   sum_j |D_j^T v|``, and ``|xdot(t_k^+)| <= L_F = |xdot_nom| + R sum_j |D_j|`` (triangle
   inequality). ``r' = A^T r`` (``A`` commutes with ``Phi``), so with ``rho_q =
   Phi(sigma_q)^T (A^T)^2 e_c`` and ``kappa_q = Phi(sigma_q)^T (A^T)^3 e_c``, Taylor's formula
   with integral remainder gives, for ``tau = sigma_q + s`` in ``[sigma_q, sigma_{q+1}]``,
   ``r(tau) = r(sigma_q) + s rho_q + int_0^s (s - s') Phi(s')^T kappa_q ds'``, and
   ``|Phi(s')^T v| <= e^{|A| s'} |v|`` bounds the remainder by ``h^2 e^{|A| h} |kappa_q| / 2``.
   So ``M = max_q (F(r(sigma_q)) + h F(rho_q) + L_F h^2 e^{|A| h} |kappa_q| / 2)`` bounds
   ``|l''|`` over the interval and the set (:meth:`IntervalGrid.curvature`). (The first-order
   form ``F(r(sigma_q)) + L_F h e^{|A| h} |rho_q|`` holds too, but its norm sees all of
   ``xdot``, velocities included, where ``F(rho_q)`` sees HCW's accelerations only, ``rho_0 =
   -n^2 e_c`` for its radial and cross-track velocities: 4 pieces instead of 3 for the latter
   at ``n = 0.05``, ``dt = 3 s``; with ``|A|`` for ``|rho_q|``, ten times looser still.)
4. **Certified worst case:** step 1's largest value plus ``M h^2 / 8``
   (:meth:`IntervalGrid.worst`). Nothing is assumed but linear time-invariant dynamics and a
   control held over each interval; the matrices are ``expm``'s (trusted to rounding, far below
   the re-check's tolerance).

Every program (:func:`~rgocp.ocp.limits.limit_rows`) imposes the rows of step 1 at every
grid point (the samples of a bending component included, after ``t_0``, which is given),
tightened by an a-priori bound ``(a + b R) h^2 / 8`` of step 4's allowance from the problem's
own limits (:meth:`IntervalGrid.prior_allowance`; without it an answer on the rows would fail
step 4), on the fewest pieces ``Q_c`` per component for which ``a h^2 / 8`` costs at most
:data:`ALLOWANCE` of the limit (:func:`substeps_for`). The exact re-check
(:func:`~rgocp.ocp.certificate.limit_excess`) evaluates steps 1 to 4 on the answer: an answer
whose set leaves a limit between samples is not certified, whatever the program imposed.
Measured against an independent oracle (``tests/test_between_samples.py``'s
``worst_velocity``: ``expm`` and the exact worst case over the set at 61 times per interval) on
six certified HCW answers with ``v_max`` active (``n`` 0.01 to 0.06, ``dt`` 1 to 5 s, both
offset kinds): the certified bound exceeds the truth by 1.6e-5 to 8.6e-5 of ``v_max``, the
cost rises by 1e-4 to 3.6e-4 relative (the allowance), and without the allowance the set
escapes between samples (+1e-5 m/s at ``n = 0.02``). A red team with its own ``expm`` found
1.5e-6 to 5.1e-4 of ``v_max`` on 427 certified and about 285 arbitrary answers, none below.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .control_set import memo

if TYPE_CHECKING:
    from .control_set import OffsetResponse

__all__ = [
    "ALLOWANCE",
    "SUBSTEPS",
    "IntervalGrid",
    "bending_limits",
    "interval_grid",
    "prior_bounds",
    "substeps_for",
]

#: Most pieces of each control interval on which the sub-grid rows are imposed and checked.
SUBSTEPS = 32

#: Grid pieces where the states have no a-priori bound (no allowance: the re-check alone
#: decides, and a finer grid keeps its bound close to the truth).
UNKNOWN_SUBSTEPS = 4

#: Relative tightening of a limit that the grid's prior allowance may cost
#: (:func:`substeps_for`): 0.1 % of ``v_max`` against rows that grow with ``Q``.
ALLOWANCE = 1e-3


def bending_limits(problem: object, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """State components under a limit of ``problem`` (velocities with ``v_max``, finite state
    bounds) that are not affine in time within an interval, sorted, shape (C,).

    ``l(tau) = e_c.x(t_k + tau)`` has ``l'' = e_c^T A^2 x + e_c^T A B w``: affine in ``tau``
    for every state and control exactly when both rows vanish (then the samples bound it).
    """
    p = problem
    found: list[int] = list(p.dynamics.velocity_indices) if p.v_max is not None else []
    for bound in (p.state_upper, p.state_lower):
        if bound is not None:
            found += list(np.flatnonzero(np.isfinite(bound)))
    limited = np.unique(np.asarray(found, dtype=int))
    curvature = np.hstack([(A @ A)[limited], (A @ B)[limited]])
    return limited[np.any(curvature != 0.0, axis=1)]


class IntervalGrid:
    """Responses of the control set's trajectories at interior points of every interval.

    Each component ``c`` has its own grid of ``Q_c`` pieces (:func:`substeps_for`); the arrays
    below run to the largest, ``Q = max Q_c``, and a component's points past its own ``Q_c``
    repeat its ``q = 0`` (the sample ``t_k``, a point of every grid: the maxima of steps 1, 3
    and 4 are unchanged, and the programs' rows leave them out, :attr:`valid`).

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
        The continuous-time model ``xdot = A x + B u``.
    dt : float
        Control interval, s.
    response : OffsetResponse or None
        The control set's step responses ``H[k, j]`` on the exact discretisation of ``A``,
        ``B`` over ``dt`` (its offsets and first offset step); None: the grid's rows and
        :meth:`prior_curvature` alone (the scan of :func:`substeps_for`).
    components : array_like of int
        State components under a limit that bend within an interval (:func:`bending_limits`).
    substeps : array_like of int
        ``Q_c`` of the module's derivation, per component (or one for all).

    Attributes
    ----------
    h : ndarray, shape (C,)
        Piece length ``dt / Q_c``, s.
    valid : ndarray of bool, shape (Q, C)
        ``q < Q_c``: the component's own grid points.
    rows : ndarray, shape (Q, C, n)
    cols : ndarray, shape (Q, C, m)
        ``e_c^T Phi(sigma_q)`` and ``e_c^T Gamma(sigma_q)`` at the grid points ``sigma_q = q
        h_c`` of an interval (``q = 0`` is the sample ``t_k`` itself: ``e_c`` and 0).
    spread : ndarray, shape (N, Q, C)
        Worst deviation of each component at each grid point, per unit ``R`` (step 1).
    end_spread : ndarray, shape (C,)
        The same at ``t_N``.
    """

    def __init__(
        self,
        A: np.ndarray,
        B: np.ndarray,
        dt: float,
        response: OffsetResponse | None,
        components: np.ndarray,
        substeps: np.ndarray | int = SUBSTEPS,
    ) -> None:
        self.A, self.B = np.asarray(A, float), np.asarray(B, float)
        self.components = np.asarray(components, dtype=int)
        pieces = np.broadcast_to(np.asarray(substeps, dtype=int), self.components.shape)
        self.h, self.valid, self.rows, self.cols, self._r, self._rho, self._drift = _geometry(
            self.A, self.B, float(dt), self.components, pieces
        )
        if response is None:
            return
        N = len(response.constant) - 1
        own = (np.arange(N) >= response.start).astype(float)[:, None, None, None]
        # Step 1: e_c^T Z_{q,j}, through the state for j < k (the rows above read the response),
        # through Gamma for j = k (the step's own offset, from `start` on).
        # The parts of step 3 that do not depend on the answer: per unit R, the reach of the
        # offsets in F(r_q) and F(rho_q) (D_j^T v = v^T A H[k, j] for j < k, B^T v for j = k)
        # and the bound of |xdot| over the set, sum_j |D_j| (per step) or |sum_j D_j| (constant).
        # The three spreads are one evaluation, their rows side by side: (N, Q, C) each.
        rows = np.concatenate([self.rows, self._r @ self.A, self._rho @ self.A], axis=1)
        direct = np.concatenate([self.cols, self._r @ self.B, self._rho @ self.B], axis=1)
        spreads = np.split(_set_spread(response, rows, own * direct), 3, axis=2)
        self.spread, self._reach, self._reach_rho = spreads
        self.end_spread = response.spread()[-1, self.components]
        if response.offsets == "constant":
            total = self.A @ response.constant[:-1] + self.B * own[:, 0]
            self._offset_gain = np.linalg.norm(total, ord=2, axis=(1, 2))  # (N,)
        else:
            gains = response.per_step_sum(lambda H: np.linalg.norm(self.A @ H, 2, axis=(-2, -1)))
            self._offset_gain = gains[:-1] + np.linalg.norm(self.B, 2) * own[:, 0, 0, 0]

    def curvature(self, x: np.ndarray, u: np.ndarray, R: float) -> np.ndarray:
        """``M``: a bound of ``|l''|`` over each interval and the whole set, shape (N, C).

        Step 3 of the module's derivation, from the answer's nominal ``x`` (N+1, n), ``u``
        (N, m) and radius ``R``.
        """
        xdot = x[:-1] @ self.A.T + u @ self.B.T  # (N, n) just after each sample
        lipschitz = np.linalg.norm(xdot, axis=1) + R * self._offset_gain  # (N,)
        F_r = np.abs(np.einsum("qcn,kn->kqc", self._r, xdot)) + R * self._reach  # (N, Q, C)
        F_rho = np.abs(np.einsum("qcn,kn->kqc", self._rho, xdot)) + R * self._reach_rho
        return (F_r + self.h * F_rho + lipschitz[:, None, None] * self._drift[None]).max(axis=1)

    def worst(
        self, x: np.ndarray, u: np.ndarray, R: float, sample_up: np.ndarray, sample_down: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Certified worst of ``l`` and of ``-l`` over each interval and the set, (N, C) each.

        ``sample_up`` and ``sample_down`` (N+1, C) are the exact worst cases of ``l`` and
        ``-l`` at the samples; step 4 of the module's derivation, from the nominal components
        at the grid points (N, Q, C) and step 3's ``M``.
        """
        nominal = np.einsum("qcn,kn->kqc", self.rows, x[:-1]) + np.einsum(
            "qcm,km->kqc", self.cols, u
        )
        allowance = self.curvature(x, u, R) * self.h**2 / 8.0
        out = []
        for sign, samples in ((1.0, sample_up), (-1.0, sample_down)):
            grid = (sign * nominal + R * self.spread).max(axis=1)  # (N, C), from t_k
            out.append(np.maximum(grid, samples[1:]) + allowance)  # ... to t_{k+1}
        return out[0], out[1]

    def prior_allowance(
        self, state_bound: np.ndarray, control_bound: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(a, b) h^2 / 8`` per component with ``M <= a + b R`` for every answer whose states
        and controls lie within the per-component bounds ``X`` (n,) and ``W`` (m,), shape (C,)
        each: the program's rows take ``a h^2 / 8`` off the limit and add ``b h^2 / 8`` to the
        spread, so that an answer on them passes the re-check's step 4 as well.

        Step 3's ``M`` is ``max_q (F(r_q) + h F(rho_q) + L_F drift_q)``; with ``|x_nom| <= X``
        and ``|u_nom| <= W`` per component, ``|v.xdot_nom| = |v^T A x_nom + v^T B u_nom| <=
        |v^T A| X + |v^T B| W`` (absolute values per entry: the products first, so that
        cancellations within ``v^T A`` count), ``|xdot_nom| <= ||A| X + |B| W|``, and a maximum
        of sums is at most the sum of the maxima. Infinite where ``X`` is unknown: then
        ``(0, 0)``, and the re-check alone decides. Kept by the grid and the bounds.
        """

        def make() -> tuple:
            a = self.prior_curvature(state_bound, control_bound)
            reach = self._reach.max(axis=0) + self.h * self._reach_rho.max(axis=0)  # (Q, C)
            b = (reach + self._offset_gain.max() * self._drift).max(axis=0)
            known = np.isfinite(a)
            a, b = np.where(known, a, 0.0), np.where(known, b, 0.0)
            return self, a * self.h**2 / 8.0, b * self.h**2 / 8.0  # the entry holds the grid

        bounds = (np.asarray(v, float).tobytes() for v in (state_bound, control_bound))
        return memo(("allowance", id(self), *bounds), make)[1:]

    def prior_curvature(self, X: np.ndarray, W: np.ndarray) -> np.ndarray:
        """``a`` of :meth:`prior_allowance`, shape (C,): the part of step 3's ``M`` that does
        not grow with ``R``, for nominal states within ``X`` and controls within ``W``
        (infinite where ``X`` is)."""
        A, B, r, rho = self.A, self.B, self._r, self._rho
        speed = np.linalg.norm(_bound(A, X) + _bound(B, W))  # of |A| X + |B| W
        reach = _bound(r @ A, X) + _bound(r @ B, W)
        reach = reach + self.h * (_bound(rho @ A, X) + _bound(rho @ B, W))
        return (reach + np.where(self._drift != 0.0, speed, 0.0) * self._drift).max(axis=0)


def substeps_for(
    problem: object,
    A: np.ndarray,
    B: np.ndarray,
    components: np.ndarray,
) -> np.ndarray:
    """The fewest grid pieces ``Q_c`` (1 to :data:`SUBSTEPS`) per component, shape (C,), for
    which ``a_c h^2 / 8`` (:meth:`IntervalGrid.prior_allowance`, ``h = dt / Q_c``) stays within
    :data:`ALLOWANCE` of the component's limit (``v_max``, or 1 for a state bound); where the
    states have no a-priori bound, :data:`UNKNOWN_SUBSTEPS`. Measured: 1 for every velocity of
    HCW at ``n = 0.02``, ``dt = 1 s``, ``v_max = 0.25``; 4, 7 and 3 for the radial, along-track
    and cross-track ones at ``n = 0.05``, ``dt = 3 s``, ``v_max = 0.3``.

    Each component takes its own ``Q_c``: steps 1 to 4 of the module's derivation bound one
    component from its own rows and its own ``M``. ``Q_c = 1`` is the interval's chord (the
    grid is the sample ``t_k`` alone): step 2 holds for any ``Q >= 1``, the certified bound
    exceeding the exact worst case by up to ``M dt^2 / 8``, which the allowance pays for."""
    p = problem
    X, W = prior_bounds(p)
    components = np.asarray(components, dtype=int)
    scale = np.ones(len(components))
    if p.v_max is not None:  # a given state bound: its own speed, the same for every start
        v = p.v_max if p.state_bound is None else X[components]
        velocity = np.zeros(p.dynamics.n_state, dtype=bool)
        velocity[list(p.dynamics.velocity_indices)] = True
        scale = np.where(velocity[components], v, scale)
    budget = ALLOWANCE * scale
    key = (p.dt, *(np.ascontiguousarray(v).tobytes() for v in (A, B, components, X, W, budget)))
    return memo(
        ("pieces", *key), lambda: _fewest_pieces(A, B, p.dt, components, X, W, budget)
    ).copy()


def _fewest_pieces(
    A: np.ndarray,
    B: np.ndarray,
    dt: float,
    components: np.ndarray,
    X: np.ndarray,
    W: np.ndarray,
    budget: np.ndarray,
) -> np.ndarray:
    """:func:`substeps_for`'s scan: the fewest pieces with ``a_c h^2 / 8 <= budget_c``."""
    E = np.eye(len(A))[components]
    # Every grid has sigma_0 = 0, where a's term is at least |e_c^T A A| X + |e_c^T A B| W (its
    # other terms are >= 0), whatever Q: so Q_c >= dt sqrt(that / (8 budget)), where to start.
    with np.errstate(invalid="ignore"):
        low = _bound(E @ A @ A, X) + _bound(E @ A @ B, W)
        start = np.ceil(dt * np.sqrt(low / (8.0 * budget)))
    Q = np.where(np.isfinite(low), 0, UNKNOWN_SUBSTEPS)  # unknown: the re-check alone decides
    start = np.clip(np.nan_to_num(start, posinf=SUBSTEPS), 1, SUBSTEPS).astype(int)
    while np.any(Q == 0):
        pieces = int(start[Q == 0].min())
        grid = IntervalGrid(A, B, dt, None, components, pieces)
        tried = (Q == 0) & (start <= pieces)
        fits = tried & (grid.prior_curvature(X, W) * grid.h**2 / 8.0 <= budget)
        Q[fits | (tried & (pieces == SUBSTEPS))] = pieces
        start[tried] = pieces + 1
    return Q


def interval_grid(problem: object, response: OffsetResponse) -> IntervalGrid | None:
    """The :class:`IntervalGrid` of ``problem``'s limited components that bend, or None.

    None where every limited component is affine in time within an interval (the double
    integrator's velocities) or the model is not linear time-invariant. Kept by everything it
    is made of (``response``'s :attr:`~rgocp.ocp.control_set.OffsetResponse.key`, the model,
    ``dt``, the limited components, their ``Q_c``), so that programs rebuilt for the same model
    share it; and by the (frozen) problem itself: a program and its re-check ask at every solve.
    """
    key = ("grid of", id(problem), *response.key)  # the entry holds the problem: its id stays
    return memo(key, lambda: (problem, _grid_of(problem, response)))[1]


def _grid_of(p: object, response: OffsetResponse) -> IntervalGrid | None:
    from ..dynamics import LinearDynamics

    grid = None
    if isinstance(p.dynamics, LinearDynamics):
        A, B = p.dynamics.A, p.dynamics.B
        bending = bending_limits(p, A, B)
        if bending.size:
            Q = substeps_for(p, A, B, bending)
            key = (response.key, A.tobytes(), B.tobytes(), float(p.dt), tuple(bending), tuple(Q))
            grid = memo(("grid", *key), lambda: IntervalGrid(A, B, p.dt, response, bending, Q))
    return grid


def prior_bounds(problem: object) -> tuple[np.ndarray, np.ndarray]:
    """Per-component bounds ``X`` (n,) of the states and ``W`` (m,) of the nominal controls of
    any answer of ``problem``, for :meth:`IntervalGrid.prior_allowance`.

    Velocities: ``v_max``. Positions: ``|x0| + v_max T`` (a speed limit bounds the distance
    travelled). A two-sided state bound where tighter; infinite where nothing bounds it; the
    problem's ``state_bound`` in place of all these. Controls: ``W = min(u_max, W_v)``
    (:func:`_control_bound`; with ``u_max`` alone, ``u_max = 1e6`` swallowed ``v_max`` in the
    allowance of every grid). Nothing certified rests on ``X`` or ``W``: the re-check decides.
    """
    p = problem
    if p.state_bound is not None:
        X = np.asarray(p.state_bound, dtype=float)
        return X, np.minimum(p.u_max, _control_bound(p, X))
    X = np.full(p.dynamics.n_state, np.inf)
    if p.v_max is not None:
        vel = np.asarray(p.dynamics.velocity_indices)
        pos = np.asarray(p.dynamics.position_indices)
        X[vel] = max(p.v_max, float(np.max(np.abs(p.x0[vel]))))
        if len(pos) == len(vel):
            X[pos] = np.abs(p.x0[pos]) + X[vel] * p.N * p.dt
    if p.state_upper is not None and p.state_lower is not None:
        hi, lo = p.state_upper, p.state_lower  # only a two-sided bound bounds |x|
        both = np.isfinite(hi) & np.isfinite(lo)
        X = np.where(both, np.minimum(X, np.maximum(np.abs(hi), np.abs(lo))), X)
    return X, np.minimum(p.u_max, _control_bound(p, X))  # (m,): _control_bound's shape


def _control_bound(p: object, X: np.ndarray) -> np.ndarray:
    """``W_v`` (m,): a bound of every nominal control of every answer from its velocities.

    1. The exact discretisation over ``dt``, velocity rows ``_v``: ``v_{k+1} = Phi_v x_k +
       Gamma_v u_k``; where ``Gamma_v`` is square (as many controls as
       velocities) and invertible, ``u_k = Gamma_v^{-1} (v_{k+1} - Phi_v x_k)``.
    2. The nominal, the set's ``s = 0``, meets the rows at every ``t_{k+1}`` (the program's and
       the RG-OCP's): ``|v_{k+1}| <= v_max <= X_v`` (or ``state_bound``), ``|x_k| <= X``.
    3. Triangle inequality per entry: ``|u_k| <= |Gamma_v^{-1}| X_v + |Gamma_v^{-1} Phi_v| X``.

    Infinite (``W = u_max``) without ``v_max``, for other than linear dynamics or ``Gamma_v``
    not square or ill-conditioned (condition over 1e8). Measured (HCW, 32 kg): 5.7 to 19.9 N
    on the six cases of ``tests/test_between_samples.py`` (``u_max = 0.5``), at least 2.0
    ``u_max`` on 200 of rt-gate33's: their ``W`` and the built-in scenarios' tables unchanged.
    """
    from ..dynamics import LinearDynamics

    d, vel = p.dynamics, np.asarray(p.dynamics.velocity_indices, dtype=int)
    if p.v_max is None or not isinstance(d, LinearDynamics) or len(vel) != d.n_control:
        return np.full(d.n_control, np.inf)

    def maps() -> tuple | None:  # (Gamma_v^{-1}, Gamma_v^{-1} Phi_v), or None where it fails
        Phi, Gamma = (np.asarray(M, dtype=float)[vel] for M in d.discretize(p.dt))
        if not np.all(np.isfinite(Gamma)) or np.linalg.cond(Gamma) > 1e8:
            return None
        return np.linalg.inv(Gamma), np.linalg.solve(Gamma, Phi)

    key = ("control bound", d.A.tobytes(), d.B.tobytes(), d.B.shape, float(p.dt), vel.tobytes())
    found = memo(key, maps)
    if found is None:
        return np.full(d.n_control, np.inf)
    return _bound(found[0], X[vel]) + _bound(found[1], X)


def _set_spread(response: OffsetResponse, rows: np.ndarray, direct: np.ndarray) -> np.ndarray:
    """Per unit ``R``, the exact worst of ``rows_q . (x_k - x_nom,k) + direct_kq . s_k`` over
    the set, shape (N, Q, C): ``rows`` (Q, C, n) read the state at ``t_k`` (moved by the offsets
    of the steps before, :attr:`~rgocp.ocp.control_set.OffsetResponse.steps`), ``direct``
    (N, Q, C, m) the step's own offset. Cauchy-Schwarz per offset, as step 1 of the module's
    derivation: a sum of dual norms per step, the dual norm of the sum for one offset."""
    if response.offsets == "constant":
        through = np.einsum("qcn,knm->kqcm", rows, response.constant[:-1])
        return np.linalg.norm(through + direct, axis=3)
    through = response.per_step_sum(
        lambda H: np.linalg.norm(np.einsum("qcn,...nm->...qcm", rows, H), axis=-1)
    )
    return through[:-1] + np.linalg.norm(direct, axis=3)


def _flows(A: np.ndarray, B: np.ndarray, dt: float, pieces: int) -> np.ndarray:
    """``exp([[A, B], [0, 0]] q h)`` for ``q = 0..pieces-1``, ``h = dt / pieces``, shape (Q,
    n+m, n+m): ``Phi`` and ``Gamma`` at the grid points, from one ``expm`` (``exp(M q h) =
    exp(M h)^q``). Kept by its inputs, read-only: the scan of :func:`substeps_for` and the
    grids ask for the same ones."""
    from scipy.linalg import expm

    def make() -> np.ndarray:
        n, m = B.shape
        block = np.zeros((n + m, n + m))
        block[:n, :n], block[:n, n:] = A, B
        step = expm(block * (dt / pieces))
        flows = [np.eye(n + m)]
        for _ in range(pieces - 1):
            flows.append(flows[-1] @ step)
        flows = np.array(flows)
        flows.setflags(write=False)
        return flows

    return memo(("flows", A.tobytes(), B.tobytes(), B.shape, float(dt), int(pieces)), make)


def _geometry(
    A: np.ndarray, B: np.ndarray, dt: float, components: np.ndarray, pieces: np.ndarray
) -> tuple[np.ndarray, ...]:
    """:class:`IntervalGrid`'s ``h``, ``valid``, ``rows``, ``cols`` and step 3's ``r_q = e_c^T A
    Phi(sigma_q)`` (= ``e_c^T Phi A``), ``rho_q = e_c^T A^2 Phi(sigma_q)`` for ``q = 0..Q-1``
    and the remainder's factor ``h_c^2 e^{|A| h_c} |kappa_q| / 2``, (Q, C). Kept by its inputs,
    read-only: the last try of :func:`substeps_for`'s scan and the grid of the chosen ``Q_c``
    are often the same."""

    def make() -> tuple[np.ndarray, ...]:
        n, C, Q = len(A), len(components), int(pieces.max())
        h = dt / pieces
        valid = np.arange(Q)[:, None] < pieces[None, :]
        at = np.zeros((Q, C, n + B.shape[1]))  # e_c^T exp(block sigma_q)
        at[:, :, :n] = np.eye(n)[components]
        for pieces_c in np.unique(pieces):
            mine = pieces == pieces_c
            at[:pieces_c, mine] = _flows(A, B, dt, pieces_c)[:, components[mine]]
        rows, cols = at[:, :, :n], at[:, :, n:]
        r = rows @ A
        rho = r @ A
        kappa = np.linalg.norm(rho @ A, axis=2)
        drift = 0.5 * h**2 * np.exp(_spectral_norm(A) * h) * kappa
        out = (h, valid, rows, cols, r, rho, drift)
        for part in out:
            part.setflags(write=False)
        return out

    key = (A.tobytes(), B.tobytes(), B.shape, dt, components.tobytes(), pieces.tobytes())
    return memo(("geometry", *key), make)


def _spectral_norm(A: np.ndarray) -> float:
    """``|A|``, the largest singular value, kept by ``A``'s numbers (every grid asks)."""
    return memo(("spectral norm", A.shape, A.tobytes()), lambda: np.linalg.norm(A, 2))


def _bound(coefficients: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """``sum_l |c_l| limits_l`` over the last axis, a zero coefficient counting 0 against an
    unbounded component (``limits_l = inf``)."""
    finite = np.isfinite(limits)
    out = np.abs(coefficients) @ np.where(finite, limits, 0.0)
    if not finite.all():
        out = np.where(np.abs(coefficients) @ (~finite).astype(float) > 0.0, np.inf, out)
    return out
