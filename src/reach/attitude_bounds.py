r"""A certified bound on how far two torque-free rigid-body motions can drift apart.

Used to pad the enclosing ball of a finite cover so that it encloses the continuous set of
orientations, not only the propagated samples.

Derivation (all norms Euclidean, angles in radians). Let two motions have orientations
``R_1(t), R_2(t)`` (world-from-body), world angular momenta ``h_i`` (constant: no torque) and world
angular velocities ``Omega_i = N_i h_i`` with ``N_i = R_i J^{-1} R_i^T``. Write ``theta(t)`` for
the angle of ``Q = R_2 R_1^T``, the geodesic distance ``d(R_1, R_2)``.

1. ``dQ/dt = hat(Omega_2 - Q Omega_1) Q``, and the angle of a rotation changes at the component
   of its spatial angular velocity along its axis ``n``; since ``Q n = n``,
   ``d theta/dt = n . (Omega_2 - Omega_1) <= |Omega_2 - Omega_1|``.
2. For symmetric ``M`` and a rotation ``Q`` of angle ``theta``,
   ``||Q M Q^T - M|| <= 2 ||Q - I|| ||M - c I|| <= theta (lambda_max(M) - lambda_min(M))``, with
   ``c`` the mid-point of the spectrum and ``||Q - I|| = 2 sin(theta/2) <= theta``.
3. Hence ``|Omega_2 - Omega_1| <= |h_2 - h_1| / J_min + h_max (1/J_min - 1/J_max) theta``, and by
   Gronwall's inequality
   ``theta(t) <= theta(0) e^{b t} + |h_2 - h_1| (e^{b t} - 1) / (b J_min)``,
   ``b = h_max (1/J_min - 1/J_max)``.
4. The momenta differ by ``|h_2 - h_1| <= c_theta theta(0) + J_max |omega_2 - omega_1|`` where the
   initial rates ``omega_i`` are given in the world frame (``h = R J R^T omega``, step 2:
   ``c_theta = (J_max - J_min) omega_max``) or in the body frame (``h = R J omega``:
   ``c_theta = J_max omega_max``); ``omega_max`` bounds ``|omega|`` over the uncertainty set and
   ``h_max = J_max omega_max`` bounds ``|h|``.

So ``theta(t) <= L_theta(t) theta(0) + L_omega(t) |omega_2 - omega_1|`` with the two gains of
:func:`drift_gains`, valid for every pair of initial conditions in the uncertainty set.

5. The same steps bound the angle from below, ``d theta/dt >= -|Omega_2 - Omega_1|``: for two
   motions with the same rate offset (``|omega_2 - omega_1| = 0``),
   ``theta(t) >= theta(0) [e^{-b t} - c_theta (1 - e^{-b t}) / (b J_min)]``
   (:func:`separation_gain`). While the bracket is positive, distinct initial orientations stay
   distinct: the map from initial to current orientation is injective, hence open on the
   interior of the ball (invariance of domain), which is what lets a cover of the ball's boundary
   bound the farthest orientation.

Derivatives of the orientation map (:func:`variation_bounds`). Fix a rate offset and let the
initial orientation be ``R0(xi) = Ro exp(hat(xi))``, ``|xi| <= rho``, with the initial rate known
in the world frame (``h(xi) = G(xi) omega``, ``G = R0 J R0^T``, ``omega`` the world rate, of norm
``<= omega_max``). Write the derivatives of ``xi -> R(t; xi)`` in the spatial (right-trivialised)
form ``d_v R = hat(P v) R``: ``P(t; xi)`` is a 3x3 matrix, ``|P|`` bounds the speed of ``R`` in the
angle metric per unit of ``xi``, and ``P = R S J_r(xi)`` with the body sensitivity ``S`` of
:meth:`~rgocp.dynamics.RigidBody.propagate_with_sensitivity` and the right Jacobian ``J_r`` of exp.
Let ``N = R J^{-1} R^T``, so that ``R' = hat(N h) R``; ``j`` is the mid-point of the spectrum of
``N``, ``|N - j I| = delta_J / 2`` with ``delta_J = 1/J_min - 1/J_max``.

6. At ``t = 0``: ``P = R0 J_r(xi) = Ro J_l(xi)`` with the left Jacobian
   ``J_l(xi) = exp(hat(xi)) J_r(xi) = int_0^1 exp(s hat(xi)) ds``, so ``|P| <= 1`` and
   ``|d_u (P v)| = |(d_u J_l) v| <= |u| |v| / 2``: the derivative of ``exp(s hat(xi))`` along
   ``u`` is ``exp(s hat(xi)) hat(J_r(s xi) s u)``, of norm ``<= s |u|``, and
   ``int_0^1 s ds = 1/2``.
7. ``k v := d_v h = [hat(P0 v), G] omega``, constant in time;
   ``|[hat(y), G]| <= (J_max - J_min) |y|`` (shift ``G`` by its spectral mid-point), so
   ``|k| <= k_1 = (J_max - J_min) omega_max``; and ``|d_u (k v)| <= (1/2 + 2) k_1`` (step 6 for
   ``d_u (P0 v)``, plus ``[hat(P0 v), [hat(P0 u), G]] omega``: ``[hat(q), G]`` is symmetric of
   norm ``<= (J_max - J_min) |q|``, and a commutator with it at most twice that).
   With the rate given in the body frame, every motion of one rate offset shares its body rate,
   ``R(t; xi) = R0(xi) Phi(t)``, so ``P = Ro J_l(xi)`` for ever: ``|P| <= 1`` and
   ``|d_u (P v)| <= 1/2`` exactly (no Gronwall).

   The quadratic form is smaller (:func:`cap_curvature`): ``d_v (J_l(xi) v) = int_0^1 s
   exp(s hat(xi)) ((J_r(s xi) v - v) x v) ds`` (the form of step 6 with ``u = v``, since
   ``v x v = 0``), and ``J_r(y) - I = -((1 - cos t) / t^2) hat(y) + ((t - sin t) / t^3)
   hat(y)^2`` (``t = |y|``) has norm ``<= (1 - cos t) / t + (t - sin t) / t <= t / 2 + t^2 /
   6``; with ``t <= s rho``, ``|d_v (J_l v)| <= int_0^1 s (s rho / 2 + s^2 rho^2 / 6) ds |v|^2
   = (rho / 6 + rho^2 / 24) |v|^2`` (0.0295 at ``rho = 0.17``, where sampling finds 0.0283,
   against the bilinear 1/2). Taylor's formula along a segment needs only this form; bounds
   on ``|P(y) - P(x)|`` need the bilinear one.
8. First variation: differentiating ``R' = hat(N h) R`` gives ``(P v)' = N hat(h) P v + N k v``.
   Split ``N = (N - j I) + j I``: ``j hat(h)`` is skew and does not change ``|P v|``, so
   ``|P v|' <= beta |P v| + k_1 |v| / J_min`` with ``beta = delta_J h_max / 2``,
   ``h_max = J_max omega_max``:

   .. math:: |P(t)| \le L_1(t) = e^{\beta t} + \frac{k_1}{J_{min}} \frac{e^{\beta t} - 1}{\beta}.

9. Second variation: ``X = d_u (P v)`` solves
   ``X' = N hat(h) X + [hat(P u), N] (h x P v + k v) + N (k u x P v) + N d_u(k v)``, and
   ``|[hat(y), N]| <= delta_J |y|``, so ``|X|' <= beta |X| + g(t)`` with
   ``g = delta_J L_1 (h_max L_1 + k_1) + (k_1 L_1 + 2.5 k_1) / J_min``, increasing in t:

   .. math:: |X(t)| \le K_1(t) = \tfrac12 e^{\beta t} + \int_0^t e^{\beta (t - s)} g(s)\, ds,

   evaluated by an upper sum (``g`` at the right end of each sub-interval, the exponential
   integrated exactly), so the returned value is a bound, not an approximation.
11. The quadratic form of the second variation (:func:`quadratic_variation_bound`), rate
   known in the world frame, ``|xi| <= rho``. Taylor's formula along a segment of direction
   ``v`` needs only ``X[v, v] = d_v (P v)``, not the bilinear ``X``. Step 9 with ``u = v``:
   ``X[v, v]' = N hat(h) X[v, v] + [hat(P v), N] (h x P v + k v) + N (k v x P v) + N d_v (k
   v)``, a linear equation in ``X[v, v]`` alone (fixed ``v``). Two of its bounds are smaller
   than step 9's: ``|X[v, v](0)| = |d_v (J_l(xi) v)| <= c_q = rho / 6 + rho^2 / 24`` (step 7's
   quadratic form, ``P0 = Ro J_l``) instead of ``1/2``, and ``d_v (k v) = [hat(d_v (P0 v)),
   G] omega + [hat(P0 v), [hat(P0 v), G]] omega`` has norm ``<= (c_q + 2) k_1`` instead of
   ``2.5 k_1`` (step 7's two terms). The same comparison gives

   .. math:: |X[v, v](t)| \le K_q(t) = c_q e^{\beta t} + \int_0^t e^{\beta (t - s)}
             g_q(s)\, ds,

   ``g_q = delta_J L_1 (h_max L_1 + k_1) + (k_1 L_1 + (2 + c_q) k_1) / J_min``, by the same
   upper sum. It holds for ``|xi| <= rho`` only (``c_q`` is the ball's; ``K_1`` holds for any
   radius). On the paper's target (30 s, ``rho = 0.17``) ``K_q = 4.41`` against ``K_1 =
   5.38``: of ``K_1``, ``0.65`` is the initial ``1/2`` carried by ``e^{beta t}`` and about
   ``0.4`` the ``d_u (k v)`` forcing.
"""

from __future__ import annotations

import numpy as np

from ..errors import InvalidInputError

__all__ = [
    "cap_curvature",
    "drift_gains",
    "inertia_drift",
    "quadratic_variation_bound",
    "separation_gain",
    "variation_bounds",
]


def cap_curvature(rho: float) -> float:
    """``rho / 6 + rho^2 / 24``: the bound of ``|d_v (J_l(xi) v)|`` over ``|xi| <= rho`` and
    unit ``v`` (step 7 above), the cap map's quadratic form of the second variation, rad/rad^2."""
    return rho / 6.0 + rho**2 / 24.0


def drift_gains(
    principal_moments: np.ndarray,
    omega_max: float,
    times: np.ndarray,
    omega_frame: str,
) -> tuple[np.ndarray, np.ndarray]:
    """Gains bounding the drift between two torque-free motions.

    Parameters
    ----------
    principal_moments : ndarray, shape (3,)
        Eigenvalues of the inertia matrix, kg m^2.
    omega_max : float
        Upper bound of the initial angular speed over the uncertainty set, rad/s.
    times : ndarray, shape (T,)
        Times since the start, s (non-negative).
    omega_frame : {"world", "body"}
        Frame in which the initial angular velocity is known.

    Returns
    -------
    L_theta : ndarray, shape (T,)
        Gain on the initial orientation distance (rad per rad).
    L_omega : ndarray, shape (T,)
        Gain on the initial angular-velocity distance (rad per rad/s).
    """
    j_min, j_max = float(np.min(principal_moments)), float(np.max(principal_moments))
    h_max = j_max * omega_max
    b = h_max * (1.0 / j_min - 1.0 / j_max)
    times = np.asarray(times, dtype=float)
    growth = np.exp(b * times)
    # (e^{bt} - 1) / b, continuous at b = 0 (a spherical body or a body at rest).
    integral = times * np.ones_like(times) if b == 0.0 else np.expm1(b * times) / b
    c_theta = (j_max - j_min) * omega_max if omega_frame == "world" else j_max * omega_max
    return growth + c_theta * integral / j_min, j_max * integral / j_min


def separation_gain(
    principal_moments: np.ndarray,
    omega_max: float,
    times: np.ndarray,
    omega_frame: str,
) -> np.ndarray:
    """Lower gain ``l(t)`` with ``d(R_1(t), R_2(t)) >= l(t) d(R_1(0), R_2(0))`` (step 5).

    For two motions with the same rate offset; parameters as in :func:`drift_gains`. A
    non-positive value means the bound can no longer exclude that two orientations meet.

    Returns
    -------
    ndarray, shape (T,)
    """
    j_min, j_max = float(np.min(principal_moments)), float(np.max(principal_moments))
    b = j_max * omega_max * (1.0 / j_min - 1.0 / j_max)
    times = np.asarray(times, dtype=float)
    c_theta = (j_max - j_min) * omega_max if omega_frame == "world" else j_max * omega_max
    # (1 - e^{-bt}) / b, continuous at b = 0.
    integral = times * np.ones_like(times) if b == 0.0 else -np.expm1(-b * times) / b
    return np.exp(-b * times) - c_theta * integral / j_min


#: Sub-intervals per output interval in the upper sum of :func:`variation_bounds`.
_UPPER_SUM_STEPS = 16


def variation_bounds(
    principal_moments: np.ndarray,
    omega_max: float,
    times: np.ndarray,
    omega_frame: str,
    momentum_max: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the first and second derivatives of the orientation map (steps 6 to 9).

    For one rate offset and every ``xi`` of the tangent ball (any radius),
    ``|P(t; xi)| <= L_1(t)`` and ``|d_u (P(t; xi) v)| <= K_1(t) |u| |v|``, ``P`` the spatial
    Jacobian of ``xi -> R(t; xi)``.

    Parameters
    ----------
    principal_moments : ndarray, shape (3,)
        Eigenvalues of the inertia matrix, kg m^2.
    omega_max : float
        Upper bound of the initial angular speed over the uncertainty set, rad/s.
    times : ndarray, shape (T,)
        Increasing times from 0, s.
    omega_frame : {"world", "body"}
        Frame in which the initial angular velocity is known.
    momentum_max : float, optional
        A bound of ``|h|`` over the uncertainty set tighter than ``h_max = J_max omega_max``
        (e.g. from samples plus their Lipschitz bound ``k_1``), kg m^2/s; used in place of
        ``h_max`` when smaller.

    Returns
    -------
    L_1 : ndarray, shape (T,)
        Bound of ``|P|``, rad per rad.
    K_1 : ndarray, shape (T,)
        Bound of the derivative of ``P``, rad per rad^2.
    """
    times = np.asarray(times, dtype=float)
    if omega_frame == "body":
        return np.ones_like(times), np.full_like(times, 0.5)
    return _variations(principal_moments, omega_max, times, momentum_max, 0.5, 2.5)


def quadratic_variation_bound(
    principal_moments: np.ndarray,
    omega_max: float,
    times: np.ndarray,
    rho: float,
    momentum_max: float | None = None,
) -> np.ndarray:
    """``K_q(t)`` of step 11: ``|d_v (P(t; xi) v)| <= K_q(t) |v|^2`` for every ``|xi| <= rho``,
    the rate known in the world frame (the quadratic form of :func:`variation_bounds`' ``K_1``).

    Parameters
    ----------
    principal_moments, omega_max, times, momentum_max
        As in :func:`variation_bounds`.
    rho : float
        Radius of the tangent ball, rad.

    Returns
    -------
    ndarray, shape (T,)
        rad per rad^2, at most :func:`variation_bounds`' ``K_1`` (its bilinear bound).
    """
    if not (isinstance(rho, (int, float, np.floating, np.integer)) and 0 < rho < np.pi / 2):
        raise InvalidInputError(f"Expected `rho` in (0, pi/2) rad, got {rho!r}.")
    c_q = cap_curvature(float(rho))
    times = np.asarray(times, dtype=float)
    _, k_q = _variations(principal_moments, omega_max, times, momentum_max, c_q, 2.0 + c_q)
    return k_q


def _variations(
    principal_moments: np.ndarray,
    omega_max: float,
    times: np.ndarray,
    momentum_max: float | None,
    start: float,
    rate_curvature: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``L_1`` and the second variation's bound of steps 8 and 9 (``start = 1/2``,
    ``rate_curvature = 2.5``: the bilinear ``K_1``) or 11 (``c_q``, ``2 + c_q``: ``K_q``);
    world-frame rate."""
    j_min, j_max = float(np.min(principal_moments)), float(np.max(principal_moments))
    delta_j = 1.0 / j_min - 1.0 / j_max
    h_max = j_max * omega_max
    if momentum_max is not None:
        h_max = min(h_max, float(momentum_max))
    k_1 = (j_max - j_min) * omega_max
    beta = 0.5 * delta_j * h_max

    def first(t: np.ndarray) -> np.ndarray:
        integral = t if beta == 0.0 else np.expm1(beta * t) / beta
        return np.exp(beta * t) + k_1 * integral / j_min

    def forcing(t: np.ndarray) -> np.ndarray:
        L = first(t)
        return delta_j * L * (h_max * L + k_1) + (k_1 * L + rate_curvature * k_1) / j_min

    # I(t) = int_0^t e^{beta (t - s)} g(s) ds by the upper sum I <- e^{beta h} I + g(s+h) E(h),
    # E(h) = int_0^h e^{beta s} ds: exact for the exponential, g taken at its largest (g grows).
    fractions = np.arange(1, _UPPER_SUM_STEPS + 1) / _UPPER_SUM_STEPS
    lengths = np.diff(times) / _UPPER_SUM_STEPS
    ends = (times[:-1, None] + np.diff(times)[:, None] * fractions).ravel()
    g = forcing(ends).tolist()
    growth = np.exp(beta * lengths).tolist()
    weight = (lengths if beta == 0.0 else np.expm1(beta * lengths) / beta).tolist()
    integral = np.zeros_like(times)
    value = 0.0
    for i in range(times.size - 1):
        for n in range(i * _UPPER_SUM_STEPS, (i + 1) * _UPPER_SUM_STEPS):
            value = growth[i] * value + g[n] * weight[i]
        integral[i + 1] = value
    return first(times), start * np.exp(beta * times) + integral


def inertia_drift(
    lower: np.ndarray,
    upper: np.ndarray,
    half_spacing: np.ndarray,
    omega_max: float,
    times: np.ndarray,
) -> np.ndarray:
    r"""Angle between two motions from the same initial state whose inertias differ (step 10).

    10. Two bodies with the same principal axes, principal moments ``J_1``, ``J_2`` in the box
        ``[lower, upper]`` with ``|J_2,i - J_1,i| <= s_i`` (``s`` = ``half_spacing``), start
        from the same orientation and the same initial rate (either frame: the body rates are
        then equal too). Their momenta differ by ``|h_2 - h_1| = |R0 (J_2 - J_1) w0| <=
        s_max W`` (``W = omega_max``). With ``N_i = R_i J_i^{-1} R_i^T``, the world rates
        ``Omega_i = N_i h_i`` differ by
        ``R_2 (J_2^{-1} - J_1^{-1}) R_2^T h_2 + (R_2 J_1^{-1} R_2^T - N_1) h_2 + N_1 (h_2 - h_1)``,
        of norm at most ``e + b theta`` with (step 2 for the middle term)
        ``e = h_max max_i s_i / lower_i^2 + s_max W / J_min`` (mean value theorem for
        ``1/J``), ``b = h_max (1/J_min - 1/J_max)``, ``h_max = J_max W``, ``J_min``, ``J_max``
        over the box. By step 1 and Gronwall from ``theta(0) = 0``:

        .. math:: \theta(t) \le e\, \frac{e^{b t} - 1}{b}.

    Parameters
    ----------
    lower, upper : ndarray, shape (3,)
        The box of principal moments, kg m^2.
    half_spacing : ndarray, shape (3,)
        Largest difference per moment between a realisation and its nearest grid inertia.
    omega_max : float
        Bound of ``|omega + d|`` over the rate set, rad/s.
    times : ndarray, shape (T,)
        s.

    Returns
    -------
    ndarray, shape (T,)
        Bound of the angle, rad.
    """
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    s = np.asarray(half_spacing, float)
    j_min, j_max = float(lower.min()), float(upper.max())
    h_max = j_max * omega_max
    b = h_max * (1.0 / j_min - 1.0 / j_max)
    e = h_max * float(np.max(s / lower**2)) + float(s.max()) * omega_max / j_min
    times = np.asarray(times, dtype=float)
    integral = times.copy() if b == 0.0 else np.expm1(b * times) / b
    return e * integral
