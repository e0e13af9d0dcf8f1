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
"""

from __future__ import annotations

import numpy as np

__all__ = ["drift_gains", "separation_gain"]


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
