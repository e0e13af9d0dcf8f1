r"""Orientation-pad constants of an exactly known world-frame rate, from a grid over its body rates.

With the rate known exactly in the world frame, ``w0``, each initial orientation ``R0(xi) = Ro
exp(hat(xi))`` (``|xi| <= rho``) has its own body rate ``nu(xi) = R0(xi)^T w0``, so the
orientation and the body motion vary jointly:

.. math:: f(\xi) = R_0(\xi)\, \Psi(t; \nu(\xi))\, r,

``Psi(t; nu)`` the motion from the identity at initial body rate ``nu`` (inertia ``J``; the
library's convention ``R(t) = R0 Psi(t; R0^T w0)``, :meth:`~rgocp.dynamics.RigidBody.propagate`).
The Gronwall constants of :mod:`~rgocp.reach.lifted` (its step 3: ``L_P``, ``K_1``) bound the
derivatives of ``f`` by a global gain growing like ``e^{2 beta t}``; on a world rate of 0.3
rad/s over 60 s that gain refuses the default samples. This module bounds the same derivatives
by the computed motions of a grid over the body rates that occur, ``{nu(xi)}``, each with the
Volterra envelopes of :mod:`~rgocp.reach.local_bounds` on its cell (the rate-only motions of
:mod:`~rgocp.reach.world_rates` with a rate radius of 0), and hands them to steps 4 to 7 of
:mod:`~rgocp.reach.lifted` unchanged (boundary case, interior case, first-order pad).

Derivation (norms Euclidean and spectral; ``v`` a unit vector of the tangent space):

1. **The body rates.** ``nu(xi) = exp(-hat(xi)) v0``, ``v0 = Ro^T w0``, lies on the cap ``C``
   of angular radius ``rho`` about ``v0`` on the sphere ``|nu| = |w0|`` (a rotation by
   ``|xi| <= rho`` turns ``v0`` by at most ``|xi|``), for every ``xi`` of the ball, so on every
   segment of the ball that steps 5 and 6 of :mod:`~rgocp.reach.lifted` use (the ball is
   convex). :func:`~rgocp.reach.world_rates.grid_cells` with ``omega_radius = 0`` covers ``C``
   by cells of radius ``delta_V`` about grid points ``nu_m`` (step 2 of
   :mod:`~rgocp.reach.world_rates`) and bounds, on each cell, ``q_m >= |Q|`` (``d_e Psi =
   hat(Q e) Psi``, ``Q`` the spatial Jacobian in ``nu``), ``K_m >= |X[e, e]|`` for unit ``e``
   (``X[e, e'] = d_e (Q e')``, the quadratic form) and ``lower_m <= sigma_min(I + Q hat(nu))
   <= |I + Q hat(nu)| <= upper_m`` (steps 3 and 6 there: the variations at ``nu_m`` plus the
   cell's Volterra envelope ``D_m >= |Q - Q_m|``, Weyl's inequality both ways). Their maxima
   over ``m`` (``lower``: the minimum) ``q, K, M, lower`` hold on all of ``C``, per time.
2. **First variation.** With ``E = R0(xi)``, ``d_v E = hat(y) E``, ``y = Ro J_l(xi) v``, ``z =
   E^T y = J_r(xi) v`` (``J_l = exp(hat(xi)) J_r``), ``d_v nu = -E^T hat(y) w0 = hat(nu) z``,
   and ``E hat(s) Psi = hat(E s) E Psi``, the spatial Jacobian of ``R = E Psi`` in ``xi`` is
   ``P v = E (I + Q hat(nu)) z``. ``|z| <= |J_r| |v| <= 1``, so ``|P| <= M =: L_P`` and
   ``|Df| <= |r| M =: L_f`` (``Df v = (P v) x R r``).
3. **Second variation along a line** (``xi + s v``; Taylor's formula in steps 5 and 6 needs only
   this quadratic form). Write ``P v = E w``, ``w = z + Q(nu) hat(nu) z``. Then
   ``d_v (P v) = hat(y) E w + E d_v w`` and, with ``e = d_v nu = hat(nu) z``,
   ``d_v w = (I + Q hat(nu)) d_v z + X[e, e] + Q hat(e) z`` (the argument of ``Q`` moves by
   ``e`` and ``hat(nu) z = e``). Bounds: ``|hat(y) E w| <= |y| |w| <= M``; ``|d_v z| = |d_v
   (J_l(-xi) v)| <= kappa = rho / 6 + rho^2 / 24``
   (:func:`~rgocp.reach.attitude_bounds.cap_curvature`, at ``-xi``, also in the ball);
   ``|e| <= |nu| = |w0|``, so ``|X[e, e]| <= K |w0|^2`` and ``|Q hat(e) z| <= q |w0|``.
   Hence ``|d_v (P v)| <= K_xi := M (1 + kappa) + K |w0|^2 + q |w0|``, and with ``D^2 f [v, v]
   = d_v (P v) x R r + P v x (P v x R r)``, ``|D^2 f [v, v]| <= H := |r| (K_xi + M^2)``.
4. **Rank two.** ``P = E (I + Q hat(nu)) E^T Ro J_l(xi)`` has ``sigma_min(P) >= lower
   sinc(rho / 2)`` (``sigma_min(J_l(xi)) = sinc(|xi| / 2)``), :attr:`CapBounds.floor`: where it
   is positive ``P(xi*)`` is invertible at every orientation, the rank-two interior case of
   :mod:`~rgocp.reach.lifted` (step 6) holds.
5. **Use** (:func:`~rgocp.reach.lifted.lifted_tube`): ``L_P``, ``L_f`` and ``H`` enter steps 4
   to 7 of :mod:`~rgocp.reach.lifted` in place of Gronwall's where smaller, per time: both are
   bounds of the same derivatives over the whole ball, so their minimum is one too; the pads
   follow: boundary ``(L_f / rho + H) c_b^2 / 2``, interior ``|r| (L_P delta_B)^2 / 2`` (rank
   two) or ``H delta_B^2 / 2``, first order ``|r| L_P delta_B``. Every term but the cells'
   envelopes is exact, and those are of first order in ``delta_V``: the pad is of second order
   in the cover's chord with constants that follow the computed motions.

Measured (the paper's body ``J = (29.2, 30, 38.4)``, world rate 0.3 rad/s about its
intermediate axis, ``rho = 0.17``, grasp ``(1, 0, 0)``, 250 boundary samples; ``python -m
rgocp.bench hard``): over 30 s the cells' bounds at ``delta_V = 0.0077`` give ``M = 4.9``
against the samples' computed ``|P| <= 3.9``, ``H = 129`` against Gronwall's 171, and the
rank-two floor is negative at 30 s; split twice where it is not positive (3100 cells,
``delta_V = 0.0019``) the floor is positive at every time and ``H = 74``, so the interior case
becomes the rank-two one and the pad falls from 208 to 38 mm (R_delta 1.43x -> 1.08x its limit)
at a cost of 5.1 to 5.6 s (``scenario.build``, quiet machine; Gronwall's 0.05 s). At 60 s the
same cells give ``M = 85`` (computed ``|P| <= 7.8``), ``H = 1.9e4`` (Gronwall's constants are
smaller there) and a floor of -77: the envelopes of the cells' deviations, which integrate
norms of a forcing that rotates with the motion, grow faster than the motion's own variations
(``|X|`` 924 at the grid points at 60 s, its envelope 2100 at ``delta_V = 5e-4`` and 9800 at
``2e-3``), so :func:`~rgocp.reach.lifted.lifted_tube` does not try the grid beyond
:data:`~rgocp.reach.lifted.CAP_MAX_TURN` radians turned over the horizon.

Where it fails: a cell's Volterra check fails (the cell is too large for the motion); such
cells are split into eight (step 2 of :mod:`~rgocp.reach.world_rates`), up to
:data:`SPLIT_LEVELS` times, and where a check still fails the constants are infinite from that
time on: the caller keeps Gronwall's there
(and refuses, as before, only where Gronwall's pad reaches ``|r|`` too). The variations failing
to integrate is an :class:`~rgocp.InvalidInputError`, upon which the caller keeps Gronwall's
constants. Assumptions: the inertia is exact, the rate exact and in the world frame, the
integrator's error within the allowances of :mod:`~rgocp.reach.local_bounds`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..dynamics import RigidBody
from .attitude_bounds import cap_curvature
from .world_rates import grid_cells

__all__ = ["CAP_GRID_FRACTION", "SPLIT_LEVELS", "CapBounds", "cap_orientation_bounds"]

#: The grid's covering radius ``delta_V`` as a fraction of the cap's angular extent times the
#: speed, ``|w0| rho``, when not given (step 1).
CAP_GRID_FRACTION = 0.15

#: How many times a cell whose Volterra check fails is split (step 1).
SPLIT_LEVELS = 2


class CapBounds(NamedTuple):
    """Bounds of :func:`cap_orientation_bounds` per time over the whole orientation ball."""

    jacobian: np.ndarray  # (T,) L_P = M >= |P|, rad per rad (step 2)
    lipschitz: np.ndarray  # (T,) L_f = |r| M, m per rad
    curvature: np.ndarray  # (T,) K_xi, rad per rad^2 (step 3)
    hessian: np.ndarray  # (T,) H, m per rad^2
    floor: np.ndarray  # (T,) lower bound of sigma_min(P) (step 4)
    grid: int  # cells used (grid points, split ones replaced by their children)
    grid_radius: float  # delta_V, rad/s


def cap_orientation_bounds(
    body: RigidBody,
    orientation_center: np.ndarray,
    rho: float,
    times: np.ndarray,
    grasp_point: np.ndarray,
    *,
    grid_radius: float | None = None,
    split: bool = False,
) -> CapBounds:
    """Steps 1 to 4 of the module docstring: derivative bounds of ``xi -> f(xi)`` per time.

    Parameters
    ----------
    body : RigidBody
        World-frame rate ``w0 != 0`` known exactly (``omega_radius = 0``), exact inertia.
    orientation_center : ndarray, shape (3, 3)
        ``Ro``.
    rho : float
        Orientation radius, rad.
    times : ndarray, shape (T,)
        s, from 0.
    grasp_point : ndarray, shape (3,)
        Body frame, m.
    grid_radius : float, optional
        ``delta_V``, rad/s; default :data:`CAP_GRID_FRACTION` times ``|w0| rho``.
    split : bool, optional
        Also split the cells whose rank-two lower bound (step 4) is not positive at some time
        (cells whose Volterra check failed are split in any case).

    Returns
    -------
    CapBounds
        Infinite (``floor``: ``-inf``) from a time where a Volterra check failed.
    """
    if body.omega_frame != "world" or body.omega_radius != 0:
        raise ValueError("cap_orientation_bounds needs an exact world-frame rate")
    speed = float(np.linalg.norm(body.omega))
    if speed == 0 or rho <= 0:
        raise ValueError("cap_orientation_bounds needs a non-zero rate and orientation radius")
    times = np.asarray(times, float)
    size = float(np.linalg.norm(grasp_point))
    delta_v = CAP_GRID_FRACTION * speed * rho if grid_radius is None else float(grid_radius)
    v0 = orientation_center.T @ body.omega
    cells = grid_cells(body, v0, rho, 0.0, delta_v, times, grasp_point, split, SPLIT_LEVELS)
    q, _, K, _, lower, upper = cells
    count = len(q)
    q, K, M = q.max(axis=0), K.max(axis=0), upper.max(axis=0)
    curvature = M * (1.0 + cap_curvature(rho)) + K * speed**2 + q * speed
    with np.errstate(invalid="ignore"):
        hessian = size * (curvature + M**2)
    floor = lower.min(axis=0) * np.sinc(rho / (2 * np.pi))
    # A failed check is infinite from its time on (local_bounds, step 6).
    failed = np.maximum.accumulate(~np.isfinite(hessian) | ~np.isfinite(M))
    inf = np.where(failed, np.inf, 0.0)
    return CapBounds(
        M + inf,
        size * M + inf,
        curvature + inf,
        hessian + inf,
        np.where(failed, -np.inf, floor),
        count,
        delta_v,
    )
