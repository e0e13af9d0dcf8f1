r"""The body-frame rate ball's boundary case from the exact second-order term at dense points.

With the rate known in the body frame the pad is a rate pad plus the exact cap's pad
(:mod:`~rgocp.reach.local_bounds`, step 8). The rate pad's boundary case bounds how far the best
boundary rate sample falls short of ``sup_d b.u(d)``, ``u(d) = Psi(t; d) r``, by ``Lambda c^2 /
(2 omega_radius) + |r| (K + q^2) c^2 / 2``: norms of the gradient and of the Hessian, added, at
the Volterra envelopes of each sample's cell. On "body, rate radius 0.02" that is 44.9 mm at 30
s where the rate cover's hull misses the rate-only truth by 12.4 mm. Along the rate sphere the
two terms are one vector, as for the orientation sphere (:mod:`~rgocp.reach.boundary_curvature`,
steps 3 and 4); this module bounds that vector everywhere on the sphere from its exact value at
*evaluation points*, a cover of the sphere much denser than the samples' (their motions are
integrated, but they are not hull points), plus its change over an evaluation point's small cell.

Derivation (``d`` the rate offset, ``|d| <= w_r`` the ball, ``u(d)`` the grasp point of the body
motion from the identity at body rate ``omega + d``, ``d_v R = hat(P v) R``, ``X[u, v] = d_u (P
v)``; norms Euclidean and operator norms on unit vectors):

1. **The boundary case.** For a unit ``b`` let ``d*`` maximise ``b.u`` over the ball with
   ``|d*| = w_r``, and ``d_k`` a boundary sample within the covering chord ``c`` of ``d*``
   (arc ``s* <= ell = 2 w_r asin(c / (2 w_r))``). On the great circle ``gamma`` of the sphere from
   ``d_k`` through ``d*`` (unit speed), ``psi(s) = b.u(gamma(s))`` has an interior maximum at
   ``s*``, so ``psi(s*) - psi(0) = -int_0^{s*} s psi''(s) ds`` (by parts, ``psi'(s*) = 0``) and
   ``psi'' = b.Gamma(gamma(s), gamma'(s))`` with ``Gamma(y, tau) = D^2 u(y)[tau, tau] - Du(y) y
   / w_r^2`` (``gamma'' = -gamma / w_r^2``). Hence the boundary case is at most ``G* ell^2 / 2``
   for any ``G* >= |Gamma(y, tau)|`` over the points ``y`` of the sphere and unit tangents
   ``tau`` there, uniformly in ``b``.
2. **The exact value at an evaluation point** ``e`` (``sphere_cover`` of :data:`EVALUATION_FACTOR`
   times the boundary samples, covering angle ``theta_E``, chord ``c_E = 2 w_r sin(theta_E /
   2)``, arc ``ell_E = w_r theta_E``): ``G_2,e = max_tau |Gamma(e, tau)|`` on the tangent circle
   from the integrated ``P_e``, ``X_e`` (:func:`~rgocp.reach.boundary_curvature
   .tangent_curvature`: a phase grid plus its Lipschitz term plus the integration allowance),
   with ``B_e = |r| (|X_e| + |P_e|^2)`` (bilinear, ``|D^2 u_e[a, b]| <= B_e |a| |b|``), ``C_e``
   the norm of ``tau -> D^2 u_e[e / w_r, tau]`` on the tangent plane and ``|Du_e|``.
3. **From ``e`` to a nearby point.** Let ``y`` be within chord ``c_E`` of ``e`` (arc ``sigma <=
   ell_E``) and ``tau`` a unit tangent at ``y``. Write ``tau = alpha gamma_e'(sigma) + beta n``
   along the great circle ``gamma_e`` from ``e`` to ``y`` (``n`` its plane's unit normal, tangent
   at both ends) and ``tau_e = alpha u_0 + beta n`` (``u_0 = gamma_e'(0)``), a unit tangent at
   ``e``. Then ``Gamma(y, tau) - Gamma(e, tau_e)`` splits into three differences; with
   ``D``, ``Delta X`` the Volterra envelopes of ``|P(y) - P_e|`` and ``|X(y) - X_e|`` on the
   cell ``|y - e| <= ell_E`` (:mod:`~rgocp.reach.local_bounds`, step 6, rate-only motion; the
   segment from ``e`` to ``y`` lies in the ball), ``q = |P_e| + D``, ``Lambda`` its bound of
   ``|Du|`` there and ``|u(y) - u_e| <= delta_u = Lambda c_E``:

   a. ``D^2 u(y)[tau, tau] - D^2 u_e[tau, tau]``, from ``D^2 u[v, v] = X[v, v] x u + P v x (P v
      x u)``: at most ``T_1 = |r| (Delta X + D (q + |P_e|)) + (|X_e| + |P_e|^2) delta_u``
      (``a x (a x u) - b x (b x u_e) = (a - b) x (a x u) + b x ((a - b) x u) + b x (b x (u -
      u_e))``, ``a = P(y) tau``, ``b = P_e tau``);
   b. ``D^2 u_e[tau, tau] - D^2 u_e[tau_e, tau_e]``: with ``gamma_e'(sigma) = cos u_0 - sin
      x_hat`` (angle ``sigma / w_r``, ``x_hat = e / w_r``), ``tau - tau_e = alpha ((cos - 1) u_0
      - sin x_hat)``, so the difference is ``2 S[tau_e, tau - tau_e] + S[tau - tau_e, tau -
      tau_e]`` (``S = D^2 u_e``, ``tau_e`` tangent at ``e``), at most ``2 (1 - cos) B_e + 2 sin C_e
      + 2 (1 - cos) B_e``, hence ``T_2 = 2 (ell_E / w_r)^2 B_e + 2 (ell_E / w_r) C_e``;
   c. ``(Du(y) y - Du_e e) / w_r^2``, from ``Du(y) v - Du_e v = (P(y) - P_e) v x u(y) + P_e v x
      (u(y) - u_e)`` and ``|y| = w_r``, ``|y - e| <= c_E``: at most ``T_3 = ((|r| D + |P_e|
      delta_u) w_r + |Du_e| c_E) / w_r^2``.

   So ``|Gamma(y, tau)| <= G_2,e + T_1 + T_2 + T_3``, and every point of the sphere is within
   ``c_E`` of some ``e``: ``G* = max_e (G_2,e + T_1 + T_2 + T_3)``.
4. **The miss** ``G* ell^2 / 2`` bounds the rate pad's boundary case; it replaces the norm bound
   of :func:`~rgocp.reach.product_pad.worst_case` where smaller (both bound the same case; the
   interior cases are unchanged).

Assumptions: exact inertia, the rate ball in the body frame (the ``d``-only motions of step 8 of
:mod:`~rgocp.reach.local_bounds`), and the integration allowances of that module (its step
1a, estimated at run time, not derived: relative
:data:`~rgocp.reach.local_bounds.RELATIVE_ALLOWANCE` on every norm, plus an absolute allowance on
``P``, ``X`` and ``u / |r|`` in ``G_2,e``, or step 1a's bound where larger; the tests compare
the bound with ``solve_ivp``).
Where it fails: a Volterra check of an evaluation point's cell fails (its cell too large for
the motion), and ``G*`` is infinite from there on: the norm bound is kept; the integration fails:
an error, and :func:`~rgocp.reach.local_bounds.local_pad` keeps the norm bound.

Measured ("body, rate radius 0.02", 250 samples, rate cover (2, 120), 30 s, this module's
steps at 500, 1000 and 2000 evaluation points, branch tube31): ``max G_2,e`` 2130
m/(rad/s)^2 against the norm version ``|Du_k| / w_r + |r| (quad_k + |P_k|^2)`` of 2835 at the
rate samples; ``G*`` 3162, 2833, 2612 and the boundary case 35.8, 32.1, 29.5 mm (the norm
bound 44.9 mm), for 0.9, 1.6, 3.1 s of CPU. The exact term of the nearest evaluation point
alone is exceeded by up to 1.7x by ``|Gamma|`` measured on ``solve_ivp`` motions at random
points (120 evaluation points), the full bound reached to 0.74 (``tests/test_rate_curvature.py``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..dynamics import RigidBody
from ..errors import InvalidInputError
from ..geometry.covers import sphere_cover
from .boundary_curvature import tangent_curvature
from .local_bounds import RELATIVE_ALLOWANCE, _envelopes, allowance_of, rate_variations

__all__ = ["EVALUATION_FACTOR", "RateBoundaryMiss", "boundary_case", "rate_boundary_miss"]

#: Evaluation points (step 2) per boundary rate sample: 8 puts ``ell_E`` near a third of the
#: samples' arc (measured on "body, rate radius 0.02": the table in the module docstring).
#: The lifted tube takes instead the outer shell of the fine rate cover of
#: :mod:`~rgocp.reach.refined_rates` (1000 points, 960 at 8 per sample of the default cover),
#: whose variations that module has integrated: step 2 needs only that the evaluation points
#: be a ``sphere_cover`` of the rate sphere with their own variations, not a batch of their
#: own (every bound of steps 1 to 4 is per evaluation point). Measured (branch cost36): the
#: hard table's three body-rate rows' pads bit for bit, this module's CPU 0.66 -> 0.07 s.
EVALUATION_FACTOR = 8


class RateBoundaryMiss(NamedTuple):
    """Step 4's bound and its parts per time, and the evaluation points' constants."""

    miss: np.ndarray  # (T,) G* ell^2 / 2, m
    bound: np.ndarray  # (T,) G*, m per (rad/s)^2
    exact: np.ndarray  # (E, T) G_2,e
    deviation: np.ndarray  # (E, T) T_1 + T_2 + T_3
    arc: float  # ell, rad/s
    evaluation_arc: float  # ell_E, rad/s


def rate_boundary_miss(
    body: RigidBody,
    times: np.ndarray,
    grasp_point: np.ndarray,
    *,
    chord: float,
    points: int,
    variations: tuple | None = None,
) -> RateBoundaryMiss:
    """Steps 1 to 4: the rate ball's boundary case from ``points`` evaluation points.

    Parameters
    ----------
    body : RigidBody
        Body-frame rate, ``omega_radius > 0``.
    times : ndarray, shape (T,)
        s, from 0.
    grasp_point : ndarray, shape (3,)
        Body frame, m.
    chord : float
        Covering chord of the boundary rate samples on the rate sphere, rad/s.
    points : int
        Evaluation points on the rate sphere (step 2).
    variations : (Variations, _Constants, dict), optional
        :func:`~rgocp.reach.local_bounds.rate_variations` of exactly the evaluation rates
        ``omega_radius sphere_cover(points) + omega`` on ``times`` (in that order), e.g. their
        rows of a larger batch (every quantity is per sample); computed here by default.

    Returns
    -------
    RateBoundaryMiss
    """
    radius = float(body.omega_radius)
    if body.omega_frame != "body" or not radius > 0:
        raise InvalidInputError(
            "Expected a body-frame rate ball (`omega_frame='body'`, `omega_radius > 0`), got "
            f"{body.omega_frame!r} and {body.omega_radius!r}."
        )
    if not 0 < chord < 2 * radius:
        raise InvalidInputError(f"Expected `chord` in (0, 2 omega_radius), got {chord!r}.")
    r = np.asarray(grasp_point, float)
    size = float(np.linalg.norm(r))
    times = np.asarray(times, float)
    unit, angle = sphere_cover(int(points))
    chord_e = 2.0 * radius * np.sin(angle / 2.0)
    arc_e = radius * angle
    if variations is None:
        variations = rate_variations(body, radius * unit + body.omega, times, r)
    var, c, norms = variations
    if var.P.shape[:2] != (len(unit), len(times)):
        raise InvalidInputError(
            f"Expected `variations` of {len(unit)} evaluation rates at {len(times)} times, got "
            f"{var.P.shape[:2]}."
        )
    p = norms["P"][..., 0]  # |P_e| with the allowances of local_bounds
    x = norms["bil"][..., 0, 0]  # bilinear |X_e|, the same
    # The integration error of P, X and u / |r| in norm, absolute (local_bounds' relative
    # allowance on the largest of them plus its absolute one).
    eps = RELATIVE_ALLOWANCE * (1.0 + np.maximum(p, x))
    # Where step 1a's bound of the error of P, X or u / |r| (at most |R~ - R|) is larger.
    err = allowance_of(var)
    worst = np.maximum(np.maximum(err.P, err.X), err.R)
    with np.errstate(invalid="ignore"):
        eps = np.where(worst <= eps, eps, worst)
    g2, mixed, df = tangent_curvature(var.P, var.X, var.R @ r, unit, radius, size, eps)
    q, lam, _, _, D, dX = _envelopes(var, norms, c, times, np.array([arc_e]), size)
    q, lam, D, dX = q[..., 0], lam[..., 0], D[..., 0], dX[..., 0, 0]
    moved = lam * chord_e  # |u(y) - u_e|
    bilinear = size * (x + p**2)
    t1 = size * (dX + D * (q + p)) + (x + p**2) * moved
    t2 = 2.0 * (arc_e / radius) ** 2 * bilinear + 2.0 * (arc_e / radius) * mixed
    t3 = ((size * D + p * moved) * radius + df * chord_e) / radius**2
    deviation = t1 + t2 + t3
    total = np.where(np.isnan(deviation), np.inf, g2 + deviation)
    bound = total.max(axis=0)
    arc = 2.0 * radius * np.arcsin(chord / (2.0 * radius))
    return RateBoundaryMiss(bound * arc**2 / 2.0, bound, g2, deviation, float(arc), float(arc_e))


def boundary_case(
    body: RigidBody,
    times: np.ndarray,
    grasp_point: np.ndarray,
    chord: float,
    boundary: int,
    evaluation: tuple[int, tuple] | None = None,
) -> np.ndarray:
    """The boundary case of :func:`rate_boundary_miss` at :data:`EVALUATION_FACTOR` evaluation
    points per boundary rate sample (``boundary`` of them), m, shape (T,); infinite where it
    does not apply (its inputs refused), so that the norm bound of
    :func:`rgocp.reach.local_bounds.local_pad` stands. ``evaluation`` ``(points, variations)``
    takes instead ``points`` evaluation points whose variations are given (the fine rate
    cover's outer shell, :attr:`rgocp.reach.refined_rates.RefinedRatePad.sphere`)."""
    points, variations = (
        (EVALUATION_FACTOR * int(boundary), None) if evaluation is None else evaluation
    )
    try:
        return rate_boundary_miss(
            body, times, grasp_point, chord=chord, points=points, variations=variations
        ).miss
    except InvalidInputError:
        return np.full(len(times), np.inf)
