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
   so for fixed ``tau`` the exact ``F(r) = sup_set |r.xdot(t_k^+)| = |r.xdot_nom| + R sum_j
   |D_j^T r|``. ``F`` is Lipschitz in ``r`` with ``L_F = |xdot_nom| + R sum_j |D_j|`` (triangle
   inequality). For ``tau = sigma_q + s`` in ``[sigma_q, sigma_{q+1}]``, ``r(tau) - r(sigma_q)
   = int_0^s Phi(sigma_q + s')^T (A^T)^2 e_c ds'`` (``r' = A^T r`` and ``A`` commutes with
   ``Phi``), and ``|Phi(sigma_q + s')^T v| <= e^{|A| s'} |Phi(sigma_q)^T v|``, so ``r`` moves by
   at most ``h e^{|A| h} |rho_q|`` with ``rho_q = Phi(sigma_q)^T (A^T)^2 e_c``. So
   ``M = max_q (F(r(sigma_q)) + L_F h e^{|A| h} |rho_q|)`` bounds ``|l''|`` over the interval
   and the set (:meth:`IntervalGrid.curvature`). (With ``|A|`` in place of ``|rho_q|``, as a
   plain Lipschitz bound of ``r`` would give, HCW's ``M`` is ten times its true value: the
   identity block of ``A`` dominates ``|A|`` but not ``(A^T)^2 e_c``, which is of order
   ``n^2`` for HCW's velocities: ``-n^2 e_c`` for the radial one.)
4. **Certified worst case:** step 1's largest value plus ``M h^2 / 8``
   (:meth:`IntervalGrid.worst`). Nothing is assumed but linear time-invariant dynamics and a
   control held over each interval; the matrices are ``expm``'s (trusted to rounding, far below
   the re-check's tolerance).

Every program (:func:`~rgocp.ocp.limits.limit_rows`) imposes the rows of step 1 at every
grid point (the samples of a bending component included, after ``t_0``, which is given),
tightened by an a-priori bound of step 3's ``M`` from the problem's own limits
(:meth:`IntervalGrid.prior_allowance`): step 4 adds ``M h^2 / 8`` to the largest grid value,
so a sample row without that allowance would let an answer fail it. The exact re-check
(:func:`~rgocp.ocp.certificate.limit_excess`) evaluates steps 1 to 4 on the answer: an answer
whose set leaves a limit between samples is not certified, whatever the program imposed. The
price: the program's rows are tightened by the prior allowance, ``(a + b R) h^2 / 8``, with
``Q`` the fewest pieces (at least 4) for which the a-priori bound of the true ``|l''|``
(:func:`prior_curvature`) costs at most :data:`ALLOWANCE` of each limit (:func:`substeps_for`:
4 for HCW with ``n = 0.02``, ``dt = 1 s``; 7 for ``n = 0.05``, ``dt = 3 s``), and the certified
bound exceeds the exact worst case by ``M h^2 / 8``
(measured by an independent checker over 744 certified HCW and adversarial answers: median
6e-5, largest 4e-4 of ``v_max`` on HCW).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .control_set import OffsetResponse

__all__ = [
    "ALLOWANCE",
    "SUBSTEPS",
    "IntervalGrid",
    "bending_components",
    "interval_grid",
    "limited_components",
    "prior_bounds",
    "prior_curvature",
    "substeps_for",
]

#: Most pieces of each control interval on which the sub-grid rows are imposed and checked.
SUBSTEPS = 32

#: Relative tightening of a limit that the grid's prior allowance may cost
#: (:func:`substeps_for`): 0.1 % of ``v_max`` against rows that grow with ``Q``.
ALLOWANCE = 1e-3


def bending_components(A: np.ndarray, B: np.ndarray, components: np.ndarray) -> np.ndarray:
    """The components among ``components`` that are not affine in time within an interval.

    ``l(tau) = e_c.x(t_k + tau)`` has ``l'' = e_c^T A^2 x + e_c^T A B w``: affine in ``tau``
    for every state and control exactly when both rows vanish (then the samples bound it).
    """
    components = np.asarray(components, dtype=int)
    curvature = np.hstack([(A @ A)[components], (A @ B)[components]])
    return components[np.any(curvature != 0.0, axis=1)]


class IntervalGrid:
    """Responses of the control set's trajectories at interior points of every interval.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
        The continuous-time model ``xdot = A x + B u``.
    dt : float
        Control interval, s.
    response : OffsetResponse
        The control set's step responses ``H[k, j]`` on the exact discretisation of ``A``,
        ``B`` over ``dt`` (its offsets and first offset step).
    components : array_like of int
        State components under a limit that bend within an interval
        (:func:`bending_components`).
    substeps : int
        ``Q`` of the module's derivation.

    Attributes
    ----------
    phi : ndarray, shape (Q, n, n)
    gamma : ndarray, shape (Q, n, m)
        ``Phi(sigma_q)`` and ``Gamma(sigma_q)`` at the grid points ``q = 0..Q-1`` of an
        interval (``q = 0`` is the sample ``t_k`` itself: ``I`` and 0).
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
        response: OffsetResponse,
        components: np.ndarray,
        substeps: int = SUBSTEPS,
    ) -> None:
        from scipy.linalg import expm

        self.A, self.B = np.asarray(A, float), np.asarray(B, float)
        n, m = B.shape
        N = len(response.constant) - 1
        self.components = np.asarray(components, dtype=int)
        self.h = dt / substeps
        block = np.zeros((n + m, n + m))
        block[:n, :n], block[:n, n:] = self.A, self.B
        # exp(block q h) = exp(block h)^q: one expm for the whole grid, q = 0..Q-1.
        step = expm(block * self.h)
        flows = [np.eye(n + m)]
        for _ in range(substeps - 1):
            flows.append(flows[-1] @ step)
        flows = np.array(flows)
        self.phi, self.gamma = flows[:, :n, :n], flows[:, :n, n:]
        E = np.eye(n)[self.components]  # (C, n)
        own = (np.arange(N) >= response.start).astype(float)[:, None, None, None]
        # Step 1: e_c^T Z_{q,j}, through the state for j < k (rows E Phi(sigma_q) of the
        # response), through Gamma for j = k (the step's own offset, from `start` on).
        self.spread = _set_spread(response, E @ self.phi, own * (E @ self.gamma))  # (N, Q, C)
        self.end_spread = response.spread()[-1, self.components]
        # Step 3's pieces: r_q = Phi(sigma_q)^T A^T e_c for q = 0..Q-1, and the D_j.
        self._r = E @ self.A @ self.phi  # (Q, C, n)
        rho = E @ self.A @ self.A @ self.phi
        self._drift = (
            self.h * np.exp(np.linalg.norm(self.A, 2) * self.h) * np.linalg.norm(rho, axis=2)
        )
        # The parts of step 3 that do not depend on the answer: per unit R, the reach of the
        # offsets in F(r_q) (D_j^T r_q = r_q^T A H[k, j] for j < k, B^T r_q for j = k) and the
        # Lipschitz constant of F, sum_j |D_j| (per step) or |sum_j D_j| (constant).
        self._reach = _set_spread(response, self._r @ self.A, own * (self._r @ self.B))
        if response.offsets == "constant":
            total = self.A @ response.constant[:-1] + self.B * own[:, 0]
            self._offset_gain = np.linalg.norm(total, ord=2, axis=(1, 2))  # (N,)
        else:
            gains = response.per_step_sum(lambda H: np.linalg.norm(self.A @ H, 2, axis=(-2, -1)))
            self._offset_gain = gains[:-1] + np.linalg.norm(self.B, 2) * own[:, 0, 0, 0]

    def nominal(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The nominal components at the grid points, shape (N, Q, C)."""
        states = np.einsum("qnl,kl->kqn", self.phi, x[:-1]) + np.einsum(
            "qnm,km->kqn", self.gamma, u
        )
        return states[:, :, self.components]

    def curvature(self, x: np.ndarray, u: np.ndarray, R: float) -> np.ndarray:
        """``M``: a bound of ``|l''|`` over each interval and the whole set, shape (N, C).

        Step 3 of the module's derivation, from the answer's nominal ``x`` (N+1, n), ``u``
        (N, m) and radius ``R``.
        """
        xdot = x[:-1] @ self.A.T + u @ self.B.T  # (N, n) just after each sample
        along_nominal = np.abs(np.einsum("qcn,kn->kqc", self._r, xdot))  # (N, Q, C)
        lipschitz = np.linalg.norm(xdot, axis=1) + R * self._offset_gain  # (N,)
        F = along_nominal + R * self._reach  # (N, Q, C)
        return (F + lipschitz[:, None, None] * self._drift[None]).max(axis=1)

    def worst(
        self, x: np.ndarray, u: np.ndarray, R: float, sample_up: np.ndarray, sample_down: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Certified worst of ``l`` and of ``-l`` over each interval and the set, (N, C) each.

        ``sample_up`` and ``sample_down`` (N+1, C) are the exact worst cases of ``l`` and
        ``-l`` at the samples; step 4 of the module's derivation.
        """
        nominal = self.nominal(x, u)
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

        Step 3's ``M`` is ``max_q (F(r_q) + L_F drift_q)``; with ``|xdot_l| <= Xdot_l =
        (|A| X + |B| W)_l``, ``F(r_q) <= sum_l |r_q,l| Xdot_l + R max_k reach_k,q`` and ``L_F
        <= |Xdot| + R max_k gain_k``, and a maximum of sums is at most the sum of the maxima.
        Infinite where ``X`` is unknown: then ``(0, 0)``, and the re-check alone decides.
        """
        with np.errstate(invalid="ignore"):
            rate = np.nan_to_num(np.abs(self.A) @ state_bound + np.abs(self.B) @ control_bound)
        r = np.abs(self._r)  # (Q, C, n)
        a = (r @ rate + np.linalg.norm(rate) * self._drift).max(axis=0)  # (C,)
        b = (self._reach.max(axis=0) + self._offset_gain.max() * self._drift).max(axis=0)
        if not np.all(np.isfinite(rate)):
            a, b = np.zeros_like(a), np.zeros_like(b)
        return a * self.h**2 / 8.0, b * self.h**2 / 8.0


def prior_curvature(
    A: np.ndarray,
    B: np.ndarray,
    components: np.ndarray,
    state_bound: np.ndarray,
    control_bound: np.ndarray,
) -> np.ndarray:
    """An a-priori bound of ``|l''|`` per component, shape (C,) (infinite where unknown).

    ``|l''| = |e_c^T A^2 x + e_c^T A B w| <= sum_l |(A^2)_{c,l}| X_l + sum_l |(AB)_{c,l}| W_l``
    for states and controls within the per-component bounds ``X`` (n,) and ``W`` (m,) of
    :func:`prior_bounds`.
    """
    A2 = np.abs((A @ A)[components])
    AB = np.abs((A @ B)[components])
    with np.errstate(invalid="ignore"):
        return np.nan_to_num(A2 * state_bound, nan=0.0).sum(axis=1) + np.nan_to_num(
            AB * control_bound, nan=0.0
        ).sum(axis=1)


def substeps_for(problem: object, A: np.ndarray, B: np.ndarray, components: np.ndarray) -> int:
    """The fewest grid pieces ``Q`` (4 to 32) whose prior allowance ``M_prior (dt/Q)^2 / 8``
    stays within :data:`ALLOWANCE` of each component's limit (``v_max``, or the state bound's
    scale ``max(1, |bound|)``): a slow model needs few rows, a fast one more. (At least 4: with 2
    the certified bound was measured 100 times looser than with 8 on HCW, n = 0.01, dt = 3 s,
    2e-4 of v_max against 2e-6.)"""
    p = problem
    X, W = prior_bounds(p)
    M = prior_curvature(A, B, components, X, W)
    scale = np.ones(len(components))
    if p.v_max is not None:  # a given state bound: its own speed, the same for every start
        v = p.v_max if p.state_bound is None else X[components]
        scale = np.where(np.isin(components, p.dynamics.velocity_indices), v, scale)
    M = np.where(np.isfinite(M), M, 0.0) / scale
    needed = p.dt * np.sqrt(np.max(M, initial=0.0) / (8.0 * ALLOWANCE))
    return int(np.clip(np.ceil(needed), 4, SUBSTEPS))


def limited_components(problem: object) -> np.ndarray:
    """State components under a limit of ``problem`` (velocities with ``v_max``, finite state
    bounds), sorted, shape (C,)."""
    p = problem
    found: list[int] = list(p.dynamics.velocity_indices) if p.v_max is not None else []
    for bound in (p.state_upper, p.state_lower):
        if bound is not None:
            found += list(np.flatnonzero(np.isfinite(bound)))
    return np.unique(np.asarray(found, dtype=int))


def interval_grid(problem: object, response: object) -> IntervalGrid | None:
    """The :class:`IntervalGrid` of ``problem``'s limited components that bend, or None.

    None where every limited component is affine in time within an interval (the double
    integrator's velocities) or the model is not linear time-invariant. Kept on ``response``
    (an :class:`~rgocp.ocp.control_set.OffsetResponse`), keyed by everything it depends on
    besides the response (the model, ``dt``, the limited components, ``Q``): a response shared
    by problems with other limits gets their own grid. The last problem asked about is kept
    with its answer: a program and its re-check ask again at every solve.
    """
    last = response.__dict__.get("_last_grid")
    if last is not None and last[0] is problem:  # the same (frozen) problem: the same grid
        return last[1]
    response._last_grid = (problem, _grid_of(problem, response))
    return response._last_grid[1]


def _grid_of(p: object, response: object) -> IntervalGrid | None:
    from ..dynamics import LinearDynamics

    if not isinstance(p.dynamics, LinearDynamics):
        return None
    A, B = p.dynamics.A, p.dynamics.B
    bending = bending_components(A, B, limited_components(p))
    if not bending.size:
        return None
    Q = substeps_for(p, A, B, bending)
    key = (A.tobytes(), B.tobytes(), float(p.dt), tuple(bending), Q)
    grids = response.__dict__.setdefault("_interval_grids", {})
    if key not in grids:
        grids[key] = IntervalGrid(A, B, p.dt, response, bending, Q)
    return grids[key]


def prior_bounds(problem: object) -> tuple[np.ndarray, np.ndarray]:
    """Per-component bounds ``X`` (n,) of the states and ``W`` (m,) of the controls of any
    answer of ``problem``, for :meth:`IntervalGrid.prior_allowance`.

    Velocities: ``v_max`` (per component). Positions: ``|x0| + v_max T`` (a speed limit bounds
    the distance travelled). Any component bounded on both sides: that bound where tighter.
    Controls: ``u_max`` per component. Infinite where nothing bounds it. The problem's
    ``state_bound``, when given, in place of all of these for the states.
    """
    p = problem
    if p.state_bound is not None:
        return p.state_bound, np.full(p.dynamics.n_control, p.u_max)
    n = p.dynamics.n_state
    X = np.full(n, np.inf)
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
    return X, np.full(p.dynamics.n_control, p.u_max)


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
