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
   identity block of ``A`` dominates ``|A|`` but not ``(A^T)^2 e_c``, which is ``-n^2 e_c`` for
   an in-plane velocity.)
4. **Certified worst case:** step 1's largest value plus ``M h^2 / 8``
   (:meth:`IntervalGrid.worst`). Nothing is assumed but linear time-invariant dynamics and a
   control held over each interval; the matrices are ``expm``'s (trusted to rounding, far below
   the re-check's tolerance).

The program (:mod:`~rgocp.ocp.convex`, :mod:`~rgocp.ocp.qp`) imposes the rows of step 1 at every
grid point (the samples of a bending component included, after ``t_0``, which is given),
tightened by ``M_prior h^2 / 8`` with an a-priori curvature bound from the problem's own limits
(:meth:`IntervalGrid.prior_allowance`): step 4 adds ``M h^2 / 8`` to the largest grid value,
so a sample row without that allowance would let an answer fail it. The exact re-check
(:func:`~rgocp.ocp.certificate.limit_excess`) evaluates steps 1 to 4 on the answer: an answer
whose set leaves a limit between samples is not certified, whatever the program imposed. The
price: ``M h^2 / 8`` with ``Q = 8``, measured 1e-5 to 1e-4 of ``v_max`` on HCW.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "SUBSTEPS",
    "InteriorRows",
    "IntervalGrid",
    "bending_components",
    "interior_rows",
    "interval_grid",
    "limited_components",
    "prior_bounds",
]

#: Pieces of each control interval on which the sub-grid rows are imposed and checked.
SUBSTEPS = 8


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
    steps : ndarray, shape (N+1, N, n, m)
        ``H[k, j]`` of :class:`~rgocp.ocp.control_set.OffsetResponse`, zero before its start.
    offsets : {"per_step", "constant"}
    start : int
        First step whose control carries the offset.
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
        steps: np.ndarray,
        offsets: str,
        start: int,
        components: np.ndarray,
        substeps: int = SUBSTEPS,
    ) -> None:
        from scipy.linalg import expm

        self.A, self.B = np.asarray(A, float), np.asarray(B, float)
        n, m = B.shape
        N = steps.shape[1]
        self.components = np.asarray(components, dtype=int)
        self.h = dt / substeps
        self.offsets, self.start = offsets, start
        block = np.zeros((n + m, n + m))
        block[:n, :n], block[:n, n:] = self.A, self.B
        flows = np.array([expm(block * (q * self.h)) for q in range(substeps)])  # q = 0..Q-1
        self.phi, self.gamma = flows[:, :n, :n], flows[:, :n, n:]
        E = np.eye(n)[self.components]  # (C, n)
        own = (np.arange(N) >= start).astype(float)  # does step k carry its own offset
        # Rows of Z_{q,j}^T e_c: through the state for j < k, through Gamma for j = k.
        through = np.einsum("cn,qnl,kjlm->kqjcm", E, self.phi, steps[:-1])  # (N, Q, N, C, m)
        direct = np.einsum("cn,qnm->qcm", E, self.gamma)[None] * own[:, None, None, None]
        if offsets == "constant":
            total = through.sum(axis=2) + direct  # (N, Q, C, m)
            self.spread = np.linalg.norm(total, axis=3)
        else:
            self.spread = np.linalg.norm(through, axis=4).sum(axis=2) + np.linalg.norm(
                direct, axis=3
            )
        end = np.einsum("cn,jnm->jcm", E, steps[-1])  # (N, C, m): rows of H[N, j]^T e_c
        if offsets == "constant":
            self.end_spread = np.linalg.norm(end.sum(axis=0), axis=1)
        else:
            self.end_spread = np.linalg.norm(end, axis=2).sum(axis=0)
        # Step 3's pieces: r_q = Phi(sigma_q)^T A^T e_c for q = 0..Q-1, and the D_j.
        self._r = np.einsum("qnl,cn->qcl", self.phi, E @ self.A)  # (Q, C, n)
        rho = np.einsum("qnl,cn->qcl", self.phi, E @ self.A @ self.A)
        self._drift = (
            self.h * np.exp(np.linalg.norm(self.A, 2) * self.h) * np.linalg.norm(rho, axis=2)
        )
        self._D = np.einsum("ab,kjbm->kjam", self.A, steps[:-1])  # (N, N, n, m), j < k
        self._own = own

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
        through = np.einsum("qcn,kjnm->kqjcm", self._r, self._D)  # (N, Q, N, C, m)
        direct = np.einsum("qcn,nm->qcm", self._r, self.B)[None] * self._own[:, None, None, None]
        if self.offsets == "constant":
            reach = np.linalg.norm(through.sum(axis=2) + direct, axis=3)
            lipschitz = np.linalg.norm(xdot, axis=1) + R * np.linalg.norm(
                self._D.sum(axis=1) + self.B[None] * self._own[:, None, None], ord=2, axis=(1, 2)
            )
        else:
            reach = np.linalg.norm(through, axis=4).sum(axis=2) + np.linalg.norm(direct, axis=3)
            lipschitz = (
                np.linalg.norm(xdot, axis=1)
                + R * np.linalg.norm(self._D, ord=2, axis=(2, 3)).sum(axis=1)
                + R * np.linalg.norm(self.B, 2) * self._own
            )
        F = along_nominal + R * reach  # (N, Q, C)
        return (F + lipschitz[:, None, None] * self._drift[None]).max(axis=1)

    def worst(
        self, x: np.ndarray, u: np.ndarray, R: float, sign: float, sample_worst: np.ndarray
    ) -> np.ndarray:
        """Certified worst of ``sign * l`` over each interval and the set, shape (N, C).

        ``sample_worst`` (N+1, C) is the exact worst of ``sign * l`` at the samples; step 4 of
        the module's derivation.
        """
        grid = (sign * self.nominal(x, u) + R * self.spread).max(axis=1)  # (N, C), from t_k
        grid = np.maximum(grid, sample_worst[1:])  # ... to t_{k+1}
        return grid + self.curvature(x, u, R) * self.h**2 / 8.0

    def prior_allowance(self, state_bound: np.ndarray, control_bound: np.ndarray) -> np.ndarray:
        """``M_prior h^2 / 8`` per component, for the program's rows, shape (C,).

        ``|l''| = |e_c^T A^2 x + e_c^T A B w| <= sum_l |(A^2)_{c,l}| X_l + sum_l |(AB)_{c,l}|
        W_l`` for states and controls within the given per-component bounds ``X`` (n,) and
        ``W`` (m,) (infinite where unknown: the allowance is then 0 and the re-check alone
        decides). This only sizes the program's tightening; the certificate is the re-check.
        """
        A2 = np.abs((self.A @ self.A)[self.components])
        AB = np.abs((self.A @ self.B)[self.components])
        with np.errstate(invalid="ignore"):
            M = np.nan_to_num(A2 * state_bound, nan=0.0).sum(axis=1) + np.nan_to_num(
                AB * control_bound, nan=0.0
            ).sum(axis=1)
        return np.where(np.isfinite(M), M, 0.0) * self.h**2 / 8.0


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
    integrator's velocities) or the model is not linear time-invariant. Built once per
    ``response`` (an :class:`~rgocp.ocp.control_set.OffsetResponse`) and kept on it.
    """
    from ..dynamics import LinearDynamics

    p = problem
    if not isinstance(p.dynamics, LinearDynamics):
        return None
    cached = getattr(response, "_interval_grid", False)
    if cached is not False:
        return cached
    A, B = p.dynamics.A, p.dynamics.B
    bending = bending_components(A, B, limited_components(p))
    grid = None
    if bending.size:
        grid = IntervalGrid(A, B, p.dt, response.steps, response.offsets, response.start, bending)
    response._interval_grid = grid
    return grid


def prior_bounds(problem: object) -> tuple[np.ndarray, np.ndarray]:
    """Per-component bounds ``X`` (n,) of the states and ``W`` (m,) of the controls of any
    answer of ``problem``, for :meth:`IntervalGrid.prior_allowance`.

    Velocities: ``v_max`` (per component). Positions: ``|x0| + v_max T`` (a speed limit bounds
    the distance travelled). Any component bounded on both sides: that bound where tighter.
    Controls: ``u_max`` per component. Infinite where nothing bounds it.
    """
    p = problem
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


@dataclass(frozen=True)
class InteriorRows:
    """One family of the program's rows at the grid points of every interval.

    ``sign * l_c(t_k + sigma_q) + R spread[k, q, c] <= limit[c]`` for the grid's components
    ``columns``, every interval ``k`` and grid point ``q`` but ``(k, q) = (0, 0)`` (the given
    initial state), and at ``t_N``.

    Attributes
    ----------
    family : str
        The limit's name as the infeasibility diagnosis loosens it: ``"v_max"`` or ``"state"``.
    sign : float
    columns : ndarray of int
        Indices into :attr:`IntervalGrid.components`.
    limit : ndarray, shape (len(columns),)
        The limit, tightened by the certificate's margin and by the prior allowance.
    """

    family: str
    sign: float
    columns: np.ndarray
    limit: np.ndarray


def interior_rows(problem: object, grid: IntervalGrid) -> list[InteriorRows]:
    """The row families a program imposes between samples (module docstring, last part)."""
    from .containment import CERTIFICATE_MARGIN

    p = problem
    allow = grid.prior_allowance(*prior_bounds(p))
    comps = grid.components
    rows = []
    if p.v_max is not None:
        cols = np.flatnonzero(np.isin(comps, p.dynamics.velocity_indices))
        if cols.size:
            limit = (1.0 - CERTIFICATE_MARGIN) * p.v_max - allow[cols]
            rows += [InteriorRows("v_max", sign, cols, limit) for sign in (1.0, -1.0)]
    for bound, sign in ((p.state_upper, 1.0), (p.state_lower, -1.0)):
        if bound is None:
            continue
        cols = np.flatnonzero(np.isfinite(bound[comps]))
        if cols.size:
            b = bound[comps[cols]]
            limit = sign * b - CERTIFICATE_MARGIN * np.maximum(1.0, np.abs(b)) - allow[cols]
            rows.append(InteriorRows("state", sign, cols, limit))
    return rows
