r"""How far a torque-free motion moves when its inertia changes within a cell, along a sample.

The first-order inertia drift of :func:`~rgocp.reach.attitude_bounds.inertia_drift` is a
global Gronwall bound from ``|Omega_2 - Omega_1|``; it ignores that two bodies started with the
same world rate have the same angular velocity at ``t = 0`` and that their rates then part only
through the Euler equation, slowly near a steady spin: on the paper's target at +-5 % it is 170
mm where the motion moves by about 10 mm. This module bounds the move along each computed
sample motion instead.

Setting (principal frame of the body, axes ``A``: ``J = A diag(J_1, J_2, J_3) A^T``; body rates
``w`` in that frame). Euler's equation reads

.. math:: w' = k(J) \circ \pi(w), \qquad \pi(w) = (w_2 w_3,\ w_3 w_1,\ w_1 w_2), \qquad
          k(J) = \Big(\frac{J_2 - J_3}{J_1}, \frac{J_3 - J_1}{J_2}, \frac{J_1 - J_2}{J_3}\Big),

and ``R' = R hat(w)`` (world from principal). A sample is one initial state ``(R0, w0)`` and a
grid inertia ``J_g`` (motion ``R_g``, ``w_g``); a realisation has the same initial state and any
``J`` in the cell ``C`` (a box of moments around ``J_g``, inside the physical box).

Derivation:

1. **Parameters.** On a box each ``k_i`` is a product of an affine function of two moments and
   ``1 / J_i``, monotone in each, so its extremes over ``C`` are at ``C``'s corners:
   ``dk_i = max_corners |k_i - k_i(J_g)|`` bounds ``Delta k = k(J) - k(J_g)`` componentwise and
   ``kappa = max_corners max_i |k_i|`` bounds ``|k_i(J)|``. A second description of the
   same set: ``Delta k = Dk(J_g) Delta J + q`` with ``Delta J`` in the cell shifted by
   ``J_g`` and ``|q| <= q_max`` (Taylor, the Hessians of ``k_i`` at their largest over ``C``:
   :func:`_parameter_remainder`). For any matrix ``B`` the largest ``|B Delta k|`` is then at
   most the smaller of ``max_c |B c|`` over the corners ``c`` of the box ``|c_i| <= dk_i`` and
   ``max |B Dk Delta J_c| + |B| q_max`` over the cell's corners (a convex function of
   ``Delta k`` or ``Delta J`` is largest at a corner): this is how ``|B Delta k|`` is bounded
   below (``B = G``, ``hat(p_g) M``).
2. **The rate error** ``e = w - w_g`` (``e(0) = 0``). ``pi`` is quadratic, so exactly
   ``pi(w_g + e) = pi(w_g) + D pi(w_g) e + pi(e)`` and

   .. math:: e' = A_g e + \Delta k \circ \pi(w_g) + \Delta k \circ (D\pi(w_g) e)
                 + k(J) \circ \pi(e), \qquad A_g = \mathrm{diag}(k(J_g))\, D\pi(w_g).

   With ``G`` the sensitivity of ``w_g`` to ``k`` (``G' = A_g G + diag(pi(w_g))``,
   ``G(0) = 0``) and ``Phi_g`` the transition matrix of ``A_g``, variation of constants gives
   ``e(t) = G(t) Delta k + int_0^t Phi_g(t, s) [Delta k o (D pi e) + k o pi(e)] ds``.
3. **Constants.** The energy of the grid motion is conserved, so ``|w_g| <= W_E =
   sqrt(w0.J_g w0 / J_g,min)``. ``D pi(w)`` is symmetric with zero diagonal and off-diagonal
   entries ``w_1``, ``w_2``, ``w_3``; its eigenvalues solve ``lambda^3 - |w|^2 lambda - 2 w_1
   w_2 w_3 = 0``, whose largest root in modulus grows with ``|w_1 w_2 w_3| <= (|w|^2 / 3)^{3/2}``
   (AM-GM) and equals ``2 |w| / sqrt(3)`` there, so ``|D pi(w)| <= 2 |w| / sqrt(3)``
   (:data:`_DPI_GAIN`; the Frobenius norm ``sqrt(2) |w|`` was used before). Hence ``|A_g| <=
   alpha = max_i |k_i(J_g)| 2 W_E / sqrt(3)`` and ``|Phi_g(t, s)| <= e^{alpha (t - s)}``;
   ``|Delta k o (D pi e)| <= c_1 |e|`` with ``c_1 = max_i dk_i 2 W_E / sqrt(3)``; ``|pi(e)| <=
   |e|^2 / sqrt(3)`` (its largest value on the unit sphere), so ``|k o pi(e)| <= c_2 |e|^2``,
   ``c_2 = kappa / sqrt(3)``; ``|pi_i(w)| <= |w|^2 / 2``.
4. **Rate error bound on the grid.** ``|G(t_j) Delta k| <= g_G(t_j)`` by step 1; within
   ``I_j = [t_j, t_{j+1}]``, from ``G(t) = Phi_g(t, t_j) G(t_j) + int Phi_g diag(pi(w_g))``,
   ``|G(t) Delta k| <= g_j = e^{alpha dt_j} (g_G(t_j) + dt_j |dk| W_E^2 / 2)``. The remainder
   ``rho(t) = |e(t) - G(t) Delta k| = |int_0^t Phi_g(t, s) F(s) ds|``, ``F = Delta k o (D pi
   e) + k o pi(e)``, ``|F| <= c_1 |e| + c_2 |e|^2``, is continuous and 0 at 0. Splitting the
   integral at ``t_j``, ``rho(t) <= |Phi_g(t, t_j)| rho(t_j) + int_{t_j}^t |Phi_g(t, s)| |F|
   <= e^{alpha dt_j} (rho(t_j) + dt_j sup_{[t_j, t]} |F|)`` on ``I_j``. Let ``S_j >= rho(t_j)``
   (``S_0 = 0``) and ``U_m`` bound ``|e|`` on ``I_m`` (below). A value ``V`` with
   ``e^{alpha dt_j} (S_j + dt_j (c_1 (g_j + V) + c_2 (g_j + V)^2)) < V`` bounds ``rho`` on
   ``I_j`` (``rho(t_j) <= S_j < V``; at a first time where ``rho`` reached ``V``, ``|e| <= g_j
   + V`` up to then would put it below ``V``), and ``U_j = g_j + V`` bounds ``|e|`` there.
   ``V`` is found by iteration and then checked; where no such ``V`` exists the bound is
   infinite from there on (the caller keeps the global Gronwall drift). Two bounds of
   ``rho(t_{j+1})`` follow, and the smaller is ``S_{j+1}``:

   a. the step above at ``t = t_{j+1}``: ``e^{alpha dt_j} (S_j + dt_j (c_1 U_j + c_2 U_j^2))``;
   b. the whole integral with the *computed* kernel: for ``s`` in ``I_m``, ``Phi_g(t_{j+1}, s)
      = Phi_g(t_{j+1}, t_{m+1}) Phi_g(t_{m+1}, s)``, so ``rho(t_{j+1}) <= sum_{m <= j}
      |Phi_g(t_{j+1}, t_{m+1})| e^{alpha dt_m} dt_m (c_1 U_m + c_2 U_m^2)``, the norms of
      ``Phi_g(t_i) Phi_g(t_m)^{-1}`` from ``Phi_g`` integrated with the motion (relative
      allowance :data:`RELATIVE_ALLOWANCE`). Near a steady spin the computed kernel stays
      near 1 where ``e^{alpha t}`` compounds (paper, +-5 %, grid 3, corner cell, 50 samples:
      ``max |Phi_g(30 s, s)|`` 1.38 against ``e^{alpha 30 s}`` 2.13; on the bench row the
      remainder ``|r| (int rho + tau^2)`` of the worst sample falls from 2.5 to 1.7 mm and
      the drift from 12.90 to 12.34 mm, both steps together; the measured remainder of
      ``solve_ivp`` motions is at most 0.16 of it, ``tests/test_inertia_bounds.py``).
5. **The grasp.** ``Q = R R_g^T`` solves ``Q' = hat(nu) Q``, ``nu = R e`` (world frame), so
   its angle grows at most like ``tau(t) = int_0^t |e|`` and ``|Q - I| <= tau``. From ``Q(t) =
   I + hat(n) + int hat(nu) (Q - I)``, ``n = int_0^t nu``, ``|Q(t) - I - hat(n)| <= tau^2 /
   2``; and ``|n - int R_g e| <= int |R - R_g| |e| <= tau^2 / 2``, ``|int R_g e - M Delta k|
   <= int rho`` with ``M(t) = int_0^t R_g G`` (integrated with the motion). A body point ``r``
   moves by ``(Q - I) p_g`` (``p_g = R_g r``), and ``hat(n) p_g = -hat(p_g) n`` ignores the
   part of ``n`` along ``p_g`` (turning about the grasp does not move it), so

   .. math:: |R(t) r - R_g(t) r| \le \max_{\Delta k} |\hat p_g(t) M(t) \Delta k|
             + |r| \Big(\int_0^t \rho + \tau(t)^2\Big),

   the maximum bounded as in step 1,
   with ``tau(t_j) <= sum_{m < j} U_m dt_m`` and ``int rho <= sum_{m < j} V_m dt_m``.

Where it fails: step 4's check fails on some interval (the cell is too large for the motion):
the bound is infinite from there on and :func:`~rgocp.reach.lifted.lifted_tube` falls back to
the global Gronwall drift of :func:`~rgocp.reach.attitude_bounds.inertia_drift`. Step 4b is
only ever the smaller of two bounds of the same ``rho(t_{j+1})``: where the computed kernel is
large (a tumble far from a steady spin) 4a is kept.

Assumptions: the integrator's error in ``G`` and ``M`` is within :data:`RELATIVE_ALLOWANCE`
(DOP853, ``rtol = 1e-10``; the tests compare the bound with ``solve_ivp`` realisations). This
is an assumption, not derived: the adaptive DOP853 gives an error estimate, not a bound.
Measured against ``G``, ``M`` and ``Phi_g`` integrated independently at ``rtol = 1e-13``
(``tests/test_inertia_bounds.py``): absolute errors at most 1.4e-12 (``G``), 1.1e-7 (``M``,
``|M|`` 217) and 1.2e-12 (``Phi_g``) at 1 rad/s over 100 s; 5.5e-9, 4.6e-8 and 1.8e-9 near an
intermediate axis (``J = (1, 2, 2.5)``, 3 rad/s, 30 s); relative errors at most 5e-9 even near
the separatrix over 300 s (``|M|`` 576, absolute 2.8e-6), and the kernel norms of step 4b off
by at most 3.7e-9 relative there; so the allowance holds on every motion measured, by 200
times or more relative to the norms. It is first order in the cell: it falls like the grid
spacing.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.integrate import solve_ivp

from ..errors import InvalidInputError
from ..geometry import so3
from .matrix_norms import largest_of_components

__all__ = ["RELATIVE_ALLOWANCE", "DriftParts", "cell_drift", "drift_parts", "euler_parameters"]

#: Relative allowance on the integrated ``G`` and ``M`` (and absolute, rad per unit ``k``).
RELATIVE_ALLOWANCE = 1e-6

#: Fixed-point iterations of step 4 per interval; the check afterwards decides.
_ITERATIONS = 30

#: ``max |D pi(w)| / |w|`` over the rates (step 3): ``2 / sqrt(3)``, at ``|w_1| = |w_2| = |w_3|``.
_DPI_GAIN = 2.0 / np.sqrt(3.0)


def euler_parameters(moments: np.ndarray) -> np.ndarray:
    """``k(J)`` of step 1 for principal moments ``(..., 3)``, kg m^2; shape ``(..., 3)``."""
    J = np.asarray(moments, float)
    J1, J2, J3 = J[..., 0], J[..., 1], J[..., 2]
    return np.stack([(J2 - J3) / J1, (J3 - J1) / J2, (J1 - J2) / J3], -1)


def _parameter_jacobian(J: np.ndarray) -> np.ndarray:
    """``Dk(J)`` (3, 3): row ``i`` the gradient of ``k_i`` in the moments."""
    J1, J2, J3 = J
    return np.array(
        [
            [-(J2 - J3) / J1**2, 1 / J1, -1 / J1],
            [-1 / J2, -(J3 - J1) / J2**2, 1 / J2],
            [1 / J3, -1 / J3, -(J1 - J2) / J3**2],
        ]
    )


def _parameter_remainder(lo: np.ndarray, hi: np.ndarray, J_g: np.ndarray) -> float:
    """Bound of ``|k(J) - k(J_g) - Dk(J_g) (J - J_g)|`` over the cell ``[lo, hi]``.

    ``k_1 = (J_2 - J_3) / J_1`` has second derivatives ``2 (J_2 - J_3) / J_1^3`` (twice in
    ``J_1``) and ``-+1 / J_1^2`` (``J_1`` with ``J_2``, ``J_3``), the others cyclic; Taylor
    with the Frobenius norm of the Hessian at its largest over the cell and ``|J - J_g|`` at
    most the farthest corner's distance.
    """
    reach = float(np.linalg.norm(np.maximum(hi - J_g, J_g - lo)))
    squares = 0.0
    for i in range(3):
        a, b = (i + 1) % 3, (i + 2) % 3
        spread = max(abs(hi[a] - lo[b]), abs(lo[a] - hi[b]))
        squares += (2 * spread / lo[i] ** 3) ** 2 + 4 / lo[i] ** 4
    return 0.5 * np.sqrt(squares) * reach**2


def _right_side(
    V: np.ndarray, g: np.ndarray, base: np.ndarray, coef: np.ndarray, c1: np.ndarray, c2: float
) -> np.ndarray:
    """Step 4's ``e^{alpha dt} (S + dt (c_1 U + c_2 U^2))`` with ``U = g + V``."""
    U = g + V
    return base + coef * (c1 * U + c2 * U**2)


def _pi(w: np.ndarray) -> np.ndarray:
    return np.stack([w[..., 1] * w[..., 2], w[..., 2] * w[..., 0], w[..., 0] * w[..., 1]], -1)


def _dpi(w: np.ndarray) -> np.ndarray:
    """``D pi(w)`` (..., 3, 3)."""
    out = np.zeros((*w.shape, 3))
    out[..., 0, 1], out[..., 0, 2] = w[..., 2], w[..., 1]
    out[..., 1, 0], out[..., 1, 2] = w[..., 2], w[..., 0]
    out[..., 2, 0], out[..., 2, 1] = w[..., 1], w[..., 0]
    return out


def _kernel_norms(Phi: np.ndarray) -> np.ndarray:
    """``|Phi(t_i) Phi(t_m)^-1|`` for ``m <= i`` (0 above), shape (K, T, T), from ``Phi`` (K, T,
    3, 3), with the relative allowance (step 4b)."""
    count, T = Phi.shape[:2]
    comps = np.ascontiguousarray(np.moveaxis(Phi, (2, 3), (0, 1)))  # (3, 3, K, T)
    inverse = np.ascontiguousarray(np.moveaxis(np.linalg.inv(Phi), (2, 3), (0, 1)))
    out = np.zeros((count, T, T))
    for i in range(T):
        a, b = comps[:, :, :, i, None], inverse[:, :, :, : i + 1]
        product = (
            a[:, 0, None] * b[None, 0] + a[:, 1, None] * b[None, 1] + a[:, 2, None] * b[None, 2]
        )
        out[:, i, : i + 1] = largest_of_components(product) * (1.0 + RELATIVE_ALLOWANCE)
    return out + RELATIVE_ALLOWANCE


def cell_drift(
    moments: np.ndarray,
    cell: tuple[np.ndarray, np.ndarray],
    axes: np.ndarray,
    R0: np.ndarray,
    w0: np.ndarray,
    times: np.ndarray,
    grasp_point: np.ndarray,
) -> np.ndarray:
    """Bound of ``|R(t; J) r - R(t; J_g) r|`` over the cell, per sample (step 5): the sum of
    :func:`drift_parts`. Parameters as there.

    Returns
    -------
    ndarray, shape (K, T)
        m; ``inf`` from where step 4 fails.
    """
    parts = drift_parts(moments, cell, axes, R0, w0, times, grasp_point)
    return parts.linear + parts.remainder


class DriftParts(NamedTuple):
    """The two terms of step 5, per sample and time (K, T), m."""

    linear: np.ndarray  # max over the cell of |hat(p_g) M Delta k| (first order in the cell)
    remainder: np.ndarray  # |r| (int rho + tau^2), ``inf`` from where step 4 fails


def drift_parts(
    moments: np.ndarray,
    cell: tuple[np.ndarray, np.ndarray],
    axes: np.ndarray,
    R0: np.ndarray,
    w0: np.ndarray,
    times: np.ndarray,
    grasp_point: np.ndarray,
) -> DriftParts:
    """The terms of step 5 for every sample: the first-order move and its remainder.

    Parameters
    ----------
    moments : ndarray, shape (3,)
        The grid inertia's principal moments ``J_g``, kg m^2.
    cell : (ndarray, ndarray), shapes (3,)
        Lower and upper principal moments of the cell (containing ``J_g``), kg m^2.
    axes : ndarray, shape (3, 3)
        Principal axes ``A`` (columns) in the body frame.
    R0 : ndarray, shape (K, 3, 3)
        Initial orientations (world from body).
    w0 : ndarray, shape (K, 3)
        Initial body rates, rad/s (the same for every inertia of the cell).
    times : ndarray, shape (T,)
        Increasing times from 0, s.
    grasp_point : ndarray, shape (3,)
        ``r``, body frame, m.

    Returns
    -------
    DriftParts
    """
    J_g = np.asarray(moments, float)
    lo, hi = (np.asarray(x, float) for x in cell)
    times = np.asarray(times, float)
    corners = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)], float)
    at_corners = euler_parameters(lo + corners * (hi - lo))
    k_g = euler_parameters(J_g)
    dk = np.abs(at_corners - k_g).max(axis=0)
    kappa = float(np.abs(at_corners).max())
    w_p = np.asarray(w0, float) @ axes  # principal-frame rates (rows: A^T w)
    R_p = np.asarray(R0, float) @ axes
    count = len(w_p)
    W = np.sqrt(np.einsum("ki,i,ki->k", w_p, J_g, w_p) / J_g.min())
    alpha = float(np.abs(k_g).max()) * _DPI_GAIN * W
    c1 = float(dk.max()) * _DPI_GAIN * W
    c2 = kappa / np.sqrt(3.0)

    def rows_times(B: np.ndarray, C: np.ndarray) -> np.ndarray:
        """``B C`` of 3x3 matrices laid out components first, (3, 3, K) each."""
        return B[:, 0, None] * C[None, 0] + B[:, 1, None] * C[None, 1] + B[:, 2, None] * C[None, 2]

    def field(_t: float, y: np.ndarray) -> np.ndarray:
        # Components first, samples last (39, K): long vector operations, not 3x3 products.
        y = y.reshape(39, count)
        w, R = y[:3], y[3:12].reshape(3, 3, count)
        p = np.stack([w[1] * w[2], w[2] * w[0], w[0] * w[1]])
        # A = diag(k_g) D pi(w): row i of A Z is k_i (sum of the two other rows of Z, weighted).
        W = np.zeros((3, 3, count))
        W[0, 1], W[0, 2] = k_g[0] * w[2], k_g[0] * w[1]
        W[1, 0], W[1, 2] = k_g[1] * w[2], k_g[1] * w[0]
        W[2, 0], W[2, 1] = k_g[2] * w[1], k_g[2] * w[0]
        out = np.empty_like(y)
        out[:3] = k_g[:, None] * p
        # R hat(w): row i is (row i of R) x w.
        dR = out[3:12].reshape(3, 3, count)
        dR[:, 0] = R[:, 1] * w[2] - R[:, 2] * w[1]
        dR[:, 1] = R[:, 2] * w[0] - R[:, 0] * w[2]
        dR[:, 2] = R[:, 0] * w[1] - R[:, 1] * w[0]
        G = y[12:21].reshape(3, 3, count)
        dG = rows_times(W, G)
        dG[0, 0] += p[0]
        dG[1, 1] += p[1]
        dG[2, 2] += p[2]
        out[12:21] = dG.reshape(9, count)
        out[21:30] = rows_times(R, G).reshape(9, count)
        out[30:] = rows_times(W, y[30:].reshape(3, 3, count)).reshape(9, count)
        return out.ravel()

    eye = np.broadcast_to(np.eye(3).reshape(9, 1), (9, count))
    y0 = np.concatenate(
        [w_p.T, np.moveaxis(R_p, 0, -1).reshape(9, count), np.zeros((18, count)), eye]
    )
    sol = solve_ivp(
        field,
        (0.0, float(times[-1])),
        y0.ravel(),
        method="DOP853",
        t_eval=times,
        rtol=1e-10,
        atol=1e-13,
    )
    if not sol.success:
        raise InvalidInputError(f"The inertia sensitivities failed to integrate: {sol.message}")
    Y = sol.y.reshape(39, count, len(times))

    def matrices(rows: slice) -> np.ndarray:  # (K, T, 3, 3) from the components-first layout
        return np.moveaxis(Y[rows].reshape(3, 3, count, len(times)), (0, 1), (2, 3))

    G, M, Phi = matrices(slice(12, 21)), matrices(slice(21, 30)), matrices(slice(30, 39))
    # The grasp of the grid motion, world frame: R_body r = R_p A^T r.
    r = np.asarray(grasp_point, float)
    grasp = matrices(slice(3, 12)) @ (axes.T @ r)
    size = float(np.linalg.norm(r))
    # Step 1: Delta k in the box |c_i| <= dk_i, and Delta k = Dk Delta J + q with Delta J in
    # the cell (its corners) and |q| <= q_max; each gives a bound of |B Delta k|, keep the less.
    box = (2 * corners - 1) * dk
    linear = (lo + corners * (hi - lo) - J_g) @ _parameter_jacobian(J_g).T
    q_max = _parameter_remainder(lo, hi, J_g)
    allowance = RELATIVE_ALLOWANCE * (1.0 + float(np.linalg.norm(dk)))

    def worst(B: np.ndarray) -> np.ndarray:
        by_box = np.linalg.norm(B @ box.T, axis=2).max(axis=-1)
        by_cell = np.linalg.norm(B @ linear.T, axis=2).max(axis=-1)
        by_cell = by_cell + np.linalg.norm(B, axis=(2, 3)) * q_max
        return np.minimum(by_box, by_cell) * (1 + RELATIVE_ALLOWANCE) + allowance

    g_G, g_M = worst(G), worst(so3._hat(grasp) @ M)

    T = len(times)
    kernel = _kernel_norms(Phi)  # (K, T, T): |Phi_g(t_i) Phi_g(t_m)^-1|, m <= i (step 4b)
    forcing = np.zeros((count, T))  # e^{alpha dt_m} dt_m (c_1 U_m + c_2 U_m^2), step 4b
    out = np.empty((count, T))
    S = np.zeros(count)
    tau = np.zeros(count)
    rho_int = np.zeros(count)
    dk_norm = float(np.linalg.norm(dk))
    with np.errstate(over="ignore", invalid="ignore"):
        for j in range(T):
            out[:, j] = size * (rho_int + tau**2)
            if j == T - 1:
                break
            dt = times[j + 1] - times[j]
            grow = np.exp(alpha * dt)
            g = grow * (g_G[:, j] + dt * dk_norm * W**2 / 2)

            args = (g, grow * S, grow * dt, c1, c2)
            V = _right_side(np.zeros(count), *args)
            for _ in range(_ITERATIONS):
                V = _right_side(V, *args)
            V = V * (1 + 1e-6) + 1e-300
            ok = _right_side(V, *args) < V
            V = np.where(ok, V, np.inf)
            U = g + V
            forcing[:, j] = grow * dt * (c1 * U + c2 * U**2)
            by_step = grow * (S + dt * (c1 * U + c2 * U**2))  # 4a
            by_kernel = np.einsum("km,km->k", kernel[:, j + 1, 1 : j + 2], forcing[:, : j + 1])
            # 4b where smaller (fmin ignores a NaN of 0 x inf); a failed step stays failed.
            S = np.fmin(by_step, by_kernel)
            S = np.where(np.isfinite(by_step), S, np.inf)
            tau = tau + U * dt
            rho_int = rho_int + V * dt
    return DriftParts(g_M, np.where(np.isnan(out), np.inf, out))
