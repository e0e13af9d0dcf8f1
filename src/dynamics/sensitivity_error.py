"""A run-time allowance for the error of the computed orientation sensitivities ``S``.

:meth:`~rgocp.dynamics.RigidBody.propagate_with_sensitivity` integrates the variational
equations with the motion by the Taylor kernel of :mod:`.rigid_body`; the lifted tube
(:func:`~rgocp.reach.lifted.lifted_tube`) trusts the computed ``S`` (rad/rad, spectral norm) to
an allowance that was the constant ``1e-6``. Measured against an independent longdouble Taylor
integration of the variational equations (``tests/test_sensitivity_error.py``), the kernel's
``S`` is off by at most 1.3e-12 on the hard table's motions (1 rad/s over 100 s, world frame,
``|S|`` up to 55; 0.3 rad/s over 60 s; axisymmetric 0.25 rad/s) and near an intermediate axis
for a while (``J = (1, 2, 2.5)``, 3 rad/s, 5 s: 1.3e-12, ``|S|`` 750), but by 2.9e-8 at 30 s
and **5.4e-5 rad/rad** at 100 s near the separatrix of the polhodes (``J = (sqrt 2 - 1, 1,
sqrt 2)``, ``w0 = (1e-3, 1, 1e-3)`` rad/s, ``|S|`` 1.4e4): 54 times the constant. (scipy's
DOP853 at ``rtol = 1e-13`` is no reference here: it is 10 to 1000 times further off than the
kernel.) So :func:`sensitivity_allowance` derives the allowance for the motions integrated,
with :data:`SENSITIVITY_FLOOR` (the old constant) as its floor: where the derived bound is
below it the tubes do not change by a bit.

Derivation
----------
Notation as in :mod:`.integration_error`: steps ``t_j = j h`` (``h = t_end / N_s``), rate bound
``W``, growth rate ``lambda = 2 beta_c W'``, step 1's relative rounding ``delta`` of a step and
its local state errors ``(e_theta, e_w)``. A sensitivity column ``z = (eta, dw)`` (body-frame
attitude tangent, rad/rad, and body rate, rad/s per rad, in the principal frame; ``S`` is the
three ``eta`` columns) obeys the variational equation along the motion, linear in ``z``:
``eta' = -hat(w) eta + dw``, ``dw' = 2 B(w, dw)`` (``B`` of :mod:`.integration_error`, step 3).

1. *What is computed.* Over a step the kernel's recursion for ``z`` is linear in ``z`` with the
   coefficients of the step's computed rates, so the computed column at ``t_{j+1}`` is
   ``Phi~_j z~_j + l_j``: ``Phi~_j`` the step's exact transition along the exact motion from the
   *computed* start (rates off by ``E_j`` from the true ones at ``t_j``), ``z~_j`` the computed
   column, ``l_j`` the step's rounding. The exact column is ``Phi_j z_j``, ``Phi_j`` the exact
   motion's step transition.
2. *Rounding.* Every component of a step's result is assumed within ``delta`` (step 1 of
   :mod:`.integration_error` at :data:`~rgocp.dynamics.rigid_body._MAX_ORDER`, the most orders
   the kernel takes) of its column's size: ``|l_eta| <= sqrt 3 delta |eta~_j|``, ``|l_dw| <=
   sqrt 3 delta |dw~_j|``, the truncation negligible (the kernel's test, as there). This is an
   assumption as in :mod:`.integration_error`: the variational majorants carry a factor
   polynomial in the order, covered by taking the largest order.
3. *The coefficients' error* ``(Phi~_j - Phi_j) z~_j``: its difference ``d`` along the step
   obeys ``d' = A(w) d + (A(w~) - A(w)) z^``, ``z^`` the column along the motion from the
   computed start, ``|w~ - w| <= E_j G`` on the step (``G = exp(lambda h)``, step 3 of
   :mod:`.integration_error`), ``|dw^| <= y G``, ``|eta^| <= x + y h G`` (``x = |eta~_j|``,
   ``y = |dw~_j|``; ``-hat(w)`` is skew, so ``|eta|`` grows at most by ``|dw|``). The forcing
   is ``2 B(w~ - w, dw^)`` on the rate (at most ``2 beta_c E_j G y G``) and ``-hat(w~ - w)
   eta^`` on the attitude. With the same gains, ``|d_dw(h)| <= c = 2 beta_c E_j y h G^3`` and
   ``|d_eta(h)| <= h c + h E_j G (x + y h G)``.
4. *Propagation.* The error ``eps_j = z~_j - z_j`` obeys ``eps_{j+1} = Phi_j eps_j + (Phi~_j
   - Phi_j) z~_j + l_j``, so ``eps_m = sum_{j < m} Phi(t_m, t_{j+1}) (3 + 2)_j`` with the
   exact transitions of the linearised flow, the same 6 x 6 matrices as
   :mod:`.integration_error`'s route 4 (computed from the computed starts, the block norms
   Frobenius; trusted to the first figure, as there). The rate errors ``E_j`` are that route's
   own at the steps' ends (its local errors propagated by the same matrices), the column sizes
   ``x``, ``y`` the products of the computed step transitions applied to ``z(0)`` (``eta(0) =
   e_i``, ``dw(0) = hat(w0)`` e_i in the world frame, 0 in the body frame), raised by
   :data:`_SIZE_MARGIN`. An output time ``tau`` into step ``m`` adds steps 2 and 3 over ``tau``
   from ``t_m`` and takes the errors at ``t_m`` over ``tau`` by step 3's gains (``a + b (G_tau
   - 1) / lambda`` on the attitude).
5. *The allowance.* ``|S~ - S|`` (spectral) is at most the Frobenius norm of the three columns'
   attitude errors; the largest over the motions at each time, raised to
   :data:`SENSITIVITY_FLOOR`.
6. *Without integration first.* The same sums with :mod:`.integration_error`'s certified gains
   (route 3) in place of the computed transitions, over the whole horizon: ``E <= E_T`` (the
   route-3 rate error at the last time, the largest), ``|dw(s)| <= y_0 e^{lambda s}``,
   ``|eta(s)| <= 1 + y_0 s e^{lambda s}``, and the sum over the ``N_s`` steps bounded by ``N_s``
   times its largest term; where that is within the floor at the last time (it grows with
   ``t``) the floor is returned without integrating (the paper's tubes: about 1e-12).
7. *Where it fails.* Above :data:`SENSITIVITY_LIMIT` (or not finite) the linearisation of 3 and
   4 is not trusted: :func:`sensitivity_allowance` raises
   :class:`~rgocp.errors.InvalidInputError` naming the sensitivities and what to change (a
   shorter horizon, or ``target.sensitivities`` ``"boundary"`` or false, whose bounds do not
   use the variational equations).

Cost and tightness (process CPU at load 17 to 20 on 2 cores): step 6 alone on the paper's 322
motions, 0.03 ms; step 4 on 322 world-frame motions of 0.3 rad/s over 60 s (the floor again),
1.0 s, and of 1 rad/s over 100 s, 12 s (the sensitivities themselves 0.5 s): it is
quadratic in the steps. Where the state's rounding dominates, the bound is 860 to 2200 times
the measured error (the same worst-case sums as :mod:`.integration_error`); near the separatrix
step 3's term (the state's error through the coefficients, bounded by norms of products of
gains) is 1e9 times the measured error and refuses at 30 s, where the true error is 2.9e-8: a
tighter route there needs the second variation along the motion, which the kernel does not
integrate.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InvalidInputError
from . import integration_error as _ie
from . import rigid_body as _rb

__all__ = ["SENSITIVITY_FLOOR", "SENSITIVITY_LIMIT", "sensitivity_allowance"]

#: The allowance's floor, rad/rad: the constant the lifted tube added before it was derived.
SENSITIVITY_FLOOR = 1e-6

#: Largest allowance, rad/rad, the linearised propagation (steps 3 and 4) is trusted for.
SENSITIVITY_LIMIT = 1e-2

#: Relative margin on the column sizes from the products of computed step transitions (they
#: differ from the kernel's columns by the error bounded here, below the limit).
_SIZE_MARGIN = 1.0 + 2.0 * SENSITIVITY_LIMIT

#: Motions per batch of step 4 (its arrays grow with motions x steps).
_CHUNK = 32

_SQRT3 = math.sqrt(3.0)


def _beta_c(body: _rb.RigidBody) -> float:
    c = body._c
    return max(abs(float(c[0])), abs(float(c[1])), abs(float(c[2]))) / math.sqrt(2.0)


def _a_priori_last(body: _rb.RigidBody, W: float, t_end: float, y0: float) -> float:
    """Step 6 at the last time, rad/rad (both step grids, the larger)."""
    lam = _ie._growth_rate(body, W)
    beta = _beta_c(body)
    worst = 0.0
    angles = (_rb._LONG_STEP_ANGLE, _rb._STEP_ANGLE)  # the order of _ie._grids
    for angle, (h, steps, errors) in zip(angles, _ie._grids(body, W, t_end), strict=True):
        if lam * t_end > 700:
            return math.inf
        grow_T = math.exp(lam * t_end)
        # Route 3's rate error at the last time: every step's e_w grown by at most G_T.
        E = errors[1] * steps * grow_T
        delta = _ie._relative_error(_rb._MAX_ORDER, angle)
        x, y = 1.0 + y0 * t_end * grow_T, y0 * grow_T  # the column sizes' bounds
        G = math.exp(lam * h)
        c = 2 * beta * E * y * h * G**3
        e_eta = h * c + h * E * G * (x + y * h * G) + _SQRT3 * delta * x
        e_dw = c + _SQRT3 * delta * y
        # Each step's error carried to t_end by route 3's gains (attitude a + b t e^{lam t}).
        per_step = e_eta + e_dw * t_end * grow_T
        worst = max(worst, (steps + 1) * per_step)
    return _SQRT3 * worst * (1 + 1e-6)


def _blocks(matrices: np.ndarray) -> np.ndarray:
    """Frobenius norms (..., 2, 2) of the four 3 x 3 blocks of (..., 6, 6) matrices."""
    shaped = matrices.reshape(*matrices.shape[:-2], 2, 3, 2, 3)
    return np.sqrt((shaped**2).sum(axis=(-3, -1)))


def _columns_start(wp: np.ndarray, world: bool) -> np.ndarray:
    """``z(0)`` of the three columns (K, 6, 3): ``eta = I``, ``dw = hat(w0)`` (world) or 0."""
    K = wp.shape[0]
    z = np.zeros((K, 6, 3))
    z[:, :3, :] = np.eye(3)
    if world:
        z[:, 3:, :] = _rb._hat(wp)
    return z


def _computed_on(
    body: _rb.RigidBody, wp: np.ndarray, times: np.ndarray, W: float, angle: float
) -> np.ndarray | None:
    """Steps 1 to 5 on the step grid of ``angle`` (T,), rad/rad; None where the plain state
    does not converge on it."""
    t_end = float(times[-1])
    K = wp.shape[0]
    scale = np.ones(_rb._SIZE_PLAIN)
    scale[_rb._W] = max(W, 1e-300)
    grid = _ie._step_transitions(body, wp, t_end, W, scale, angle)
    if grid is None:
        return None
    ends, _, phi = grid  # phi: (K, N_s, 6, 6)
    steps = len(ends) - 1
    h = float(ends[1])
    lam = _ie._growth_rate(body, W)
    beta = _beta_c(body)
    e_theta, e_w = _ie._local_errors(_rb._MAX_ORDER, angle, W)
    delta = _ie._relative_error(_rb._MAX_ORDER, angle)
    n = steps + 1
    # Step 4's rate errors E_m at every end: sum over i = 1..m of Phi(t_m, t_i) (e_theta, e_w)
    # (the local error of the step ending at t_i), by lags m - i as in integration_error.
    E = np.zeros((K, n))
    M = np.broadcast_to(np.eye(6), (K, n, 6, 6)).copy()  # Phi(t_m, t_{m - lag})
    by_lag = []  # the block norms of Phi(t_m, t_{m - lag}), m > lag, kept for the second sum
    for lag in range(n - 1):
        m = np.arange(lag + 1, n)  # i = m - lag >= 1
        blk = _blocks(M[:, m])
        by_lag.append(blk)
        E[:, m] += blk[..., 1, 0] * e_theta + blk[..., 1, 1] * e_w
        M[:, m] = M[:, m] @ phi[:, m - lag - 1]
    # The columns at the ends, Phi(t_m, 0) z(0), their attitude and rate norms (K, n, 3).
    cols = np.empty((K, n, 6, 3))
    cols[:, 0] = _columns_start(wp, body.omega_frame == "world")
    for j in range(steps):
        cols[:, j + 1] = phi[:, j] @ cols[:, j]
    x = np.linalg.norm(cols[:, :, :3], axis=2) * _SIZE_MARGIN
    y = np.linalg.norm(cols[:, :, 3:], axis=2) * _SIZE_MARGIN

    def local(span: np.ndarray | float, Ej: np.ndarray, xj: np.ndarray, yj: np.ndarray):
        """Steps 2 and 3 over a span from a step's start: (eta, dw) errors."""
        g = np.exp(lam * np.asarray(span))
        c = 2 * beta * Ej * yj * span * g**3
        eta = span * c + span * Ej * g * (xj + yj * span * g) + _SQRT3 * delta * xj
        return eta, c + _SQRT3 * delta * yj

    # Each step's local errors (K, N_s, 3) from its start t_j, carried to every later end:
    # eps at t_m is the sum over j < m of Phi(t_m, t_{j+1}) l_j, by lags m - j - 1.
    l_eta, l_dw = local(h, E[:, :-1, None], x[:, :-1], y[:, :-1])
    a = np.zeros((K, n, 3))
    b = np.zeros((K, n, 3))
    for lag in range(n - 1):
        m = np.arange(lag + 1, n)  # j + 1 = m - lag >= 1
        blk = by_lag[lag][..., None]  # (K, m, 2, 2, 1)
        j = m - lag - 1
        a[:, m] += blk[:, :, 0, 0] * l_eta[:, j] + blk[:, :, 0, 1] * l_dw[:, j]
        b[:, m] += blk[:, :, 1, 0] * l_eta[:, j] + blk[:, :, 1, 1] * l_dw[:, j]
    # Output times: step m, tau into it.
    m = np.searchsorted(ends, times, side="right") - 1
    m = np.minimum(m, steps)
    m[times >= t_end] = steps
    tau = np.maximum(times - ends[m], 0.0)
    p_eta, _ = local(tau[None, :, None], E[:, m, None], x[:, m], y[:, m])
    partial = (np.expm1(lam * tau) / lam if lam > 0 else tau)[None, :, None]
    eta_err = a[:, m] + b[:, m] * partial + np.where(tau[None, :, None] > 0, p_eta, 0.0)
    return np.sqrt((eta_err**2).sum(axis=2)).max(axis=0)


def sensitivity_allowance(
    body: _rb.RigidBody,
    w0_body: np.ndarray,
    times: np.ndarray,
    floor: float = SENSITIVITY_FLOOR,
) -> np.ndarray:
    """The allowance, rad/rad, on the spectral norm of the error of the computed ``S`` of
    :meth:`RigidBody.propagate_with_sensitivity` at every output time (module docstring).

    Parameters
    ----------
    body : RigidBody
        The body integrated (its rate frame sets ``dw(0)``).
    w0_body : ndarray, shape (K, 3)
        Initial body rates of the batch integrated together, rad/s.
    times : ndarray, shape (T,)
        Output times, s, from 0, increasing.
    floor : float
        The allowance's floor, rad/rad.

    Returns
    -------
    ndarray, shape (T,)
        At least ``floor``, at least the derived bound of every motion of the batch.

    Raises
    ------
    InvalidInputError
        Where the derived bound exceeds :data:`SENSITIVITY_LIMIT` (step 7).
    """
    times = np.asarray(times, dtype=float)
    w0 = np.asarray(w0_body, dtype=float).reshape(-1, 3)
    if times.size < 2:
        return np.full(times.size, floor)
    t_end = float(times[-1])
    wp, W = _ie._kernel_grid(body, w0)
    y0 = (
        math.sqrt(float(np.einsum("ki,ki->k", wp, wp).max()))
        if body.omega_frame == "world"
        else 0.0
    )
    if _a_priori_last(body, W, t_end, y0) <= floor:
        return np.full(times.size, floor)
    unique = np.unique(wp, axis=0)
    bound = np.zeros(times.size)
    for angle in (_rb._LONG_STEP_ANGLE, _rb._STEP_ANGLE):  # either grid the batch may take
        for start in range(0, len(unique), _CHUNK):
            on = _computed_on(body, unique[start : start + _CHUNK], times, W, angle)
            if on is None and angle != _rb._STEP_ANGLE:
                continue  # the kernel falls back to the short grid, taken next
            if on is None:  # pragma: no cover - the kernel itself would have failed
                raise InvalidInputError(
                    "The attitude integrator did not converge on these motions."
                )
            bound = np.maximum(bound, on)
    if not np.all(np.isfinite(bound)) or np.any(bound > SENSITIVITY_LIMIT):
        worst = int(np.argmax(np.where(np.isfinite(bound), bound, np.inf)))
        raise InvalidInputError(
            "The computed orientation sensitivities' error allowance "
            f"(rgocp.dynamics.sensitivity_error) reaches {bound[worst]:.3g} rad/rad at t = "
            f"{times[worst]:g} s, beyond the {SENSITIVITY_LIMIT:g} its linearised propagation "
            "is trusted for: the motion amplifies the integrator's rounding. Shorten the "
            'horizon (`N` x `dt`) or set `target.sensitivities` to "boundary" or false.'
        )
    return np.maximum(bound, floor)
