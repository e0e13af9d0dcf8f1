r"""Certified Jacobians of the boundary samples' motions at the price of one more motion each.

With the rate known exactly in the world frame (``omega_radius = 0``), the lifted tube's
boundary case (:mod:`~rgocp.reach.lifted`, steps 3 and 5) needs at each time bounds of the
largest ``|P_k|`` and ``|Df_k|`` over the boundary samples, ``P_k = R_k S_k J_r(xi_k)`` the
spatial Jacobian of the orientation map at sample ``k`` and ``Df_k = -hat(R_k r) P_k``. The
variational equations give them (:meth:`~rgocp.dynamics.RigidBody.propagate_with_sensitivity`,
18 more states per sample, about 7 times the cost of the motions); here two of the three
columns of ``R_k S_k`` are exact in closed form and the third is the difference quotient of one
more motion, whose error is bounded.

Derivation (norms Euclidean, operator norms for matrices; body rates in the body frame;
``b = R0_k^T omega`` the sample's initial body rate, ``omega`` the world rate, ``w(t)`` its body
rate and ``R_k(t) = R0_k Phi(t)`` its orientation). A perturbation of the initial orientation
``R0_k exp(s hat(u))`` starts at the body rate ``exp(-s hat(u)) b`` (the world rate is what is
known), and to first order in ``s`` moves as ``R_k(t) exp(s hat(eta(t)))``,
``w(t) + s dw(t)``, with ``eta' = -w x eta + dw``, ``dw`` the linearised Euler equation, and
``(eta, dw)(0) = (u, b x u)``; ``S_k u = eta(t)``.

1. **Exact solutions of the linearised equations.** The torque-free motions are invariant
   under three operations, whose derivatives solve the variational equations exactly:
   (a) turning the start, ``R0 -> exp(s hat(e)) R0`` with the same body rate:
   ``(eta, dw) = (Phi(t)^T e', 0)`` for the body vector ``e' = R0_k^T e``;
   (b) shifting time, ``R_k(t + s)``: ``(eta, dw) = (w(t), w'(t))``;
   (c) scaling, ``R_k((1 + s) t)`` with the body rate ``(1 + s) w((1 + s) t)`` (Euler's
   equation is homogeneous quadratic): ``(eta, dw) = (t w(t), w(t) + t w'(t))``.
   Check: each satisfies ``eta' = -w x eta + dw`` and the linearised Euler equation.
2. **Column 0.** ``u_0 = b / |b|`` has ``b x u_0 = 0``: solution (a) with ``e' = u_0``, so
   ``R_k S_k u_0 = R0_k u_0 = omega / |omega|`` at every time.
3. **Column a.** With ``w'_0 = J^-1 ((J b) x b)``, ``c = b.w'_0 / |b|^2`` and the part
   ``w_perp = w'_0 - c b`` normal to ``b``, the direction ``u = w_perp x b / |b|^2`` (normal to
   ``b``) has ``b x u = w_perp``. The combination (b) ``- c`` (c) ``+`` (a) with ``e' = u - b``
   starts at ``(b + 0 + u - b, w'_0 - c b) = (u, b x u)``, so
   ``R_k S_k u = R0_k (u - b) + (1 - c t) omega_W(t)`` with the world angular velocity
   ``omega_W = R_k w = R_k J^-1 R_k^T h``, ``h = R0_k J b``. Scaled to the unit ``u_a = alpha
   u``, ``alpha = 1 / |u|``. Where ``alpha`` exceeds :data:`ALPHA_MAX` (``b`` near a
   principal axis, where ``w_perp`` vanishes) the rounding of the difference would be
   amplified: there ``u_a`` is any unit normal to ``b`` and column a is a difference quotient
   as column b.
4. **Column b**, ``u_b = u_0 x u_a``: the motion from ``R0_k exp(step hat(u_b))`` is integrated
   with the samples. The curve ``g(s) = R(t; R0_k exp(s hat(u_b)))`` has spatial velocity
   ``g' = hat(o(s)) g`` with ``o(0) = R_k S_k u_b`` and ``|o'(s)| <= K_1(t)``: ``K_1`` of
   :func:`~rgocp.reach.attitude_bounds.variation_bounds` bounds the second variation in the
   chart ``zeta -> R0_k exp(hat(zeta))`` as in the tube's own (its derivation holds about any
   centre and for any radius, given the momentum bound, which holds for ``|zeta| <= step <=
   delta_B``, the momentum moving by at most ``k_1 |zeta|``; see the tube's step 3).
   The angle between ``g(s)`` and ``exp(s hat(o(0))) g(0)`` grows at most at the speed
   ``|o(s) - o(0)| <= K_1 s`` (attitude_bounds, step 1), so ``d(g(step) g(0)^T, exp(step
   hat(o(0)))) <= K_1 step^2 / 2``. The computed orientations are within ``eps`` =
   :data:`~rgocp.reach.target.INTEGRATION_ALLOWANCE` of the true ones (bi-invariant metric:
   their relative rotation within ``2 eps``, plus :data:`_ROUNDING` for the starts' and the
   quaternions' rounding), and the logarithm is Lipschitz with constant ``(p / 2) /
   sin(p / 2)`` (the norm of the inverse Jacobian of ``exp`` at angle ``p``) along the geodesic
   between two rotations of angles at most ``p``. So with ``theta`` the computed rotation
   vector of ``g(step) g(0)^T``:

   .. math:: |\theta / \mathrm{step} - R_k S_k u_b| \le e_b = C (K_1\, \mathrm{step} / 2
             + (2 \epsilon + \mathrm{rounding}) / \mathrm{step}), \quad
             C = \frac{p/2}{\sin(p/2)},

   ``p = step L_1 + K_1 step^2 / 2 + 2 eps + rounding`` (``|o(0)| <= L_1``). The step
   ``2 sqrt(eps / K_1(T))`` minimises ``e_b`` at the last time ``T`` (``e_b`` about
   ``2 sqrt(K_1 eps)``: 5e-4 on the paper's target at 30 s, where ``|P_k|`` is about 1.6).
5. **Column a's error.** The computed ``R_k`` is within ``eps`` of the true one, so ``omega_W``
   moves by at most ``eps delta_J |h|`` (attitude_bounds, step 2; ``delta_J = 1/J_min -
   1/J_max``) and the column by ``e_a = alpha (|1 - c t| eps delta_J |h| + rounding)``.
6. **Assembly.** ``R_k S_k = [c_0, c_a, c_b] U^T`` with the orthonormal ``U = [u_0, u_a,
   u_b]``, so ``P_k = [c_0, c_a, c_b] U^T J_r(xi_k)`` and the computed ``P^_k`` is off by a
   matrix of norm at most ``e_k = sqrt(e_a^2 + e_b^2)`` (two columns, Frobenius; ``|U^T| =
   1``, ``|J_r| <= 1``). Hence ``|P_k| <= |P^_k| + e_k`` and ``|Df_k| <= |hat(R^_k r) P^_k| +
   |r| (e_k + eps (|P^_k| + e_k))`` (the computed grasp direction within ``|r| eps``), the
   largest singular values by :func:`~rgocp.reach.matrix_norms.largest_of_components`
   (upper bounds). Those per-time maxima over the boundary samples are what the tube's step 3
   takes from the variational equations, there trusted to ``SENSITIVITY_ALLOWANCE``; here
   :data:`~rgocp.reach.lifted.SENSITIVITY_ALLOWANCE` is added as well.

Any sample, not only the boundary's: nothing in steps 1 to 6 uses ``|xi_k| = rho``. The exact
solutions of step 1 hold along every motion, ``J_r(xi_k)`` has norm at most 1 at any ``xi_k``
(step 6), and step 4's ``K_1`` needs the momentum bound on the segment from the sample to its
extra start, which the tube's ``momentum_max`` (every sample's momentum plus ``k_1 delta_B``)
gives for any sample as long as ``step <= delta_B``. So :func:`sample_jacobian_bound` applies
the same steps to the interior samples (the tube's interior case, :mod:`~rgocp.reach.lifted`
steps 3 and 6), with its extra motions in a batch of their own whose integrator allowance is
derived for that batch (:func:`~rgocp.dynamics.integration_error.integration_allowance`) and
must be the floor, the ``eps`` of step 4.

Where it fails: a world rate of zero or a rate ball (no column 0, or no single world rate per
sample): :func:`boundary_directions` raises :class:`~rgocp.InvalidInputError` and
:func:`~rgocp.reach.lifted.lifted_tube` does not take this route; a step beyond ``delta_B``
(the momentum bound of step 4 would not cover the extra motion): the tube does not take it
either; angles of step 4 at or beyond ``pi / 2``: :func:`boundary_columns` raises and the
tube keeps the global bounds; a bound that is not finite (overflow): the tube keeps the
global bounds there. A certificate either way, never a silent uncertified answer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dynamics import RigidBody
from ..dynamics.integration_error import ALLOWANCE_FLOOR, allowance_or_inf
from ..errors import InvalidInputError
from ..geometry import so3
from .matrix_norms import largest_of_components
from .target import INTEGRATION_ALLOWANCE

__all__ = [
    "ALPHA_MAX",
    "BoundaryDirections",
    "boundary_columns",
    "boundary_directions",
    "boundary_jacobians",
    "difference_step",
    "sample_jacobian_bound",
]

#: Largest scale ``alpha`` of column a's closed form (step 3), s: beyond it column a is a
#: difference quotient too. Its rounding is then at most ``alpha`` times a few unit roundoffs
#: of ``|omega|`` (about 1e-12 of ``|P|``), far inside ``SENSITIVITY_ALLOWANCE``.
ALPHA_MAX = 1e4

#: Absolute rounding allowance, rad, of a start ``R0_k exp(step hat(u))``, of the relative
#: quaternions and of their logarithm (each a few unit roundoffs of quantities of size 1).
_ROUNDING = 1e-14


@dataclass(frozen=True)
class BoundaryDirections:
    """The directions of steps 2 to 4 for each boundary sample and the extra motions' starts.

    Attributes
    ----------
    u : ndarray, shape (K, 3, 3)
        ``U = [u_0, u_a, u_b]`` per sample, body frame at the start (orthonormal columns).
    basis : ndarray, shape (K, 3, 3)
        ``U^T J_r(xi_k)`` (step 6).
    start : ndarray, shape (K, 3, 3)
        ``R0_k A``, world from the principal frame (``A`` the principal axes).
    alpha : ndarray, shape (K,)
        Column a's scale of step 3, s (0 where column a is a difference quotient).
    offset : ndarray, shape (K, 3)
        ``alpha R0_k (u - b)`` of step 3 (world frame), rad.
    c : ndarray, shape (K,)
        ``c = b.w'_0 / |b|^2`` of step 3, 1/s.
    momentum : ndarray, shape (K, 3)
        ``J b`` in the principal frame, kg m^2/s.
    turns : ndarray, shape (K + D, 3)
        The extra motions' start turns ``R0_k u`` in the world frame (``u_b`` for every
        sample, then ``u_a`` where ``differenced``).
    differenced : ndarray of int, shape (D,)
        The samples whose column a is a difference quotient (its extra motion is row
        ``K + i`` of the extra motions for the ``i``-th of them).
    starts : ndarray, shape (K + D, 3, 3)
        Initial orientations of the extra motions, ``R0_k exp(step hat(u))``.
    step : float
        The difference step, rad.
    """

    u: np.ndarray
    basis: np.ndarray
    start: np.ndarray
    alpha: np.ndarray
    offset: np.ndarray
    c: np.ndarray
    momentum: np.ndarray
    turns: np.ndarray
    differenced: np.ndarray
    starts: np.ndarray
    step: float


def difference_step(second_variation: float) -> float:
    """The step of step 4 that minimises its error at ``K_1`` = ``second_variation``
    (rad per rad^2): ``2 sqrt(eps / K_1)``, rad."""
    return float(2.0 * np.sqrt(INTEGRATION_ALLOWANCE / max(second_variation, 1e-300)))


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` along the last axis (numpy.cross costs several times more on small batches)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _right_jacobian_rows(U: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """``U^T J_r(xi)`` per sample, shapes (K, 3, 3) and (K, 3) -> (K, 3, 3).

    ``J_r = I - b hat(xi) + c hat(xi)^2`` (:func:`~rgocp.geometry.so3.right_jacobian`) with
    ``hat(xi)^2 = xi xi^T - t^2 I`` and ``u^T hat(xi) = (u x xi)^T``, so row ``i`` is
    ``(1 - c t^2) u_i - b (u_i x xi) + c (u_i . xi) xi``, ``t = |xi|``.
    """
    t = np.linalg.norm(xi, axis=1)
    small = t < 1e-4
    ts = np.where(small, 1.0, t)
    b = np.where(small, 0.5 - t**2 / 24.0, (1.0 - np.cos(ts)) / ts**2)[:, None, None]
    c = np.where(small, 1.0 / 6.0 - t**2 / 120.0, (ts - np.sin(ts)) / ts**3)[:, None, None]
    rows = np.swapaxes(U, 1, 2)  # rows[k, i] = u_i
    x = xi[:, None, :]
    along = np.einsum("kij,kj->ki", rows, xi)[:, :, None]
    return (1.0 - c * (t**2)[:, None, None]) * rows - b * _cross_rows(rows, x) + c * along * x


def boundary_directions(
    body: RigidBody, R0: np.ndarray, tangents: np.ndarray, rates: np.ndarray, step: float
) -> BoundaryDirections:
    """Steps 2 to 4's directions for boundary samples and the starts of their extra motions.

    Parameters
    ----------
    body : RigidBody
        World-frame rate known exactly, non-zero.
    R0 : ndarray, shape (K, 3, 3)
        The samples' initial orientations (rotations), world from body.
    tangents : ndarray, shape (K, 3)
        Their tangent vectors ``xi_k`` (``R0_k = Ro exp(hat(xi_k))``), rad.
    rates : ndarray, shape (K, 3)
        Their initial body rates ``R0_k^T omega``, rad/s.
    step : float
        The difference step, rad (:func:`difference_step`).
    """
    if body.omega_frame != "world" or body.omega_radius != 0 or not np.any(body.omega):
        raise InvalidInputError(
            "Expected a world-frame rate known exactly and non-zero for the boundary "
            f"Jacobians, got omega = {body.omega.tolist()} ({body.omega_frame} frame, radius "
            f"{body.omega_radius:g})."
        )
    J = body.inertia
    b = rates
    b2 = np.einsum("ki,ki->k", b, b)
    u0 = b / np.sqrt(b2)[:, None]
    momentum = b @ J  # J b (J symmetric)
    accel = _cross_rows(momentum, b) @ np.linalg.inv(J)  # w'_0 = J^-1 ((J b) x b), as rows
    c = np.einsum("ki,ki->k", b, accel) / b2
    raw = _cross_rows(accel - c[:, None] * b, b) / b2[:, None]  # b x raw = the normal part
    size = np.linalg.norm(raw, axis=1)
    closed = size * ALPHA_MAX >= 1.0
    alpha = np.where(closed, 1.0 / np.where(closed, size, 1.0), 0.0)
    ua = raw * alpha[:, None]
    differenced = np.flatnonzero(~closed)
    if len(differenced):
        # Where the closed form is not used, any unit normal to b: u0 x e for the axis e least
        # aligned with b.
        u = u0[differenced]
        normal = _cross_rows(u, np.eye(3)[np.argmin(np.abs(u), axis=1)])
        ua[differenced] = normal / np.linalg.norm(normal, axis=1)[:, None]
    ub = _cross_rows(u0, ua)
    U = np.stack([u0, ua, ub], axis=-1)
    moved = np.concatenate([ub, ua[differenced]])
    origin = np.concatenate([R0, R0[differenced]])
    return BoundaryDirections(
        u=U,
        basis=_right_jacobian_rows(U, tangents),
        start=body._to_principal(R0),
        alpha=alpha,
        offset=alpha[:, None] * np.einsum("kij,kj->ki", R0, raw - b),
        c=c,
        momentum=body.principal_moments * (b @ body.principal_axes),
        turns=np.einsum("kij,kj->ki", origin, moved),
        differenced=differenced,
        starts=origin @ so3._exp(step * moved),
        step=float(step),
    )


def _product(p: tuple, q: tuple) -> tuple:
    """Hamilton products of quaternions given by components ``(scalar, x, y, z)``."""
    p0, p1, p2, p3 = p
    q0, q1, q2, q3 = q
    return (
        p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3,
        p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2,
        p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1,
        p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0,
    )


def _rotate(q: tuple, v: tuple) -> tuple:
    """``v`` turned by the unit quaternions ``q = (s, w)``: ``v + s t + w x t``, ``t = 2 w x v``."""
    s, w0, w1, w2 = q
    t0, t1, t2 = (2.0 * (w1 * v[2] - w2 * v[1]), 2.0 * (w2 * v[0] - w0 * v[2]),
                  2.0 * (w0 * v[1] - w1 * v[0]))  # fmt: skip
    return (
        v[0] + s * t0 + (w1 * t2 - w2 * t1),
        v[1] + s * t1 + (w2 * t0 - w0 * t2),
        v[2] + s * t2 + (w0 * t1 - w1 * t0),
    )


def _apply(M: np.ndarray, v: tuple) -> tuple:
    """``M_k v`` for matrices given components first, (3, 3, K, 1), and components (K, T)."""
    return tuple(M[i, 0] * v[0] + M[i, 1] * v[1] + M[i, 2] * v[2] for i in range(3))


def _rotation_vector(q: tuple) -> tuple:
    """Rotation vectors of unit quaternions, angles in ``[0, pi]``."""
    sign = np.where(q[0] < 0, -1.0, 1.0)
    norm = np.sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    s = sign * q[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = sign * np.where(norm > 0, 2.0 * np.arctan2(norm, s) / norm, 2.0 / s)
    return (factor * q[1], factor * q[2], factor * q[3])


def _quotients(directions: BoundaryDirections, base: tuple, moved: tuple, turns: np.ndarray,
               start: np.ndarray) -> np.ndarray:  # fmt: skip
    """Step 4's quotients ``theta / step``, world frame, (3, K, T), of motions ``moved`` against
    ``base`` (quaternion components (K, T) each), their start turns ``turns`` (K, 3) and
    ``start`` (3, 3, K, 1)."""
    conjugate = (base[0], -base[1], -base[2], -base[3])
    relative = _product(moved, conjugate)  # principal frame of the start
    world = (relative[0], *_apply(start, relative[1:]))
    half = directions.step / 2.0
    initial = (np.cos(half), *(np.sin(half) * turns.T[:, :, None]))
    return np.stack(_rotation_vector(_product(initial, world))) / directions.step


def boundary_columns(
    body: RigidBody,
    directions: BoundaryDirections,
    q: np.ndarray,
    q_extra: np.ndarray,
    times: np.ndarray,
    l_1: np.ndarray,
    k_1: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The computed ``P^_k`` of step 6 and the bound ``e_k`` of its error, per sample and time.

    Parameters
    ----------
    body : RigidBody
    directions : BoundaryDirections
        Of :func:`boundary_directions` for these samples.
    q, q_extra : ndarray, shapes (K, T, 4) and (K + D, T, 4)
        The relative principal-frame quaternions of the samples' and the extra motions
        (``RigidBody._turned_points`` with ``quaternions=True``) at the times wanted.
    times : ndarray, shape (T,)
        Those times, s.
    l_1, k_1 : ndarray, shape (T,)
        ``L_1`` and ``K_1`` of :func:`~rgocp.reach.attitude_bounds.variation_bounds` there,
        for momenta up to at least the samples' plus ``k_1 step``.

    Returns
    -------
    P : ndarray, shape (3, 3, K, T)
        ``P^_k(t)``, components first, rad/rad.
    error : ndarray, shape (K, T)
        ``e_k(t) >= |P_k(t) - P^_k(t)|``, rad/rad.
    """
    step = directions.step
    eps = INTEGRATION_ALLOWANCE
    noise = 2.0 * eps + _ROUNDING
    angle = step * l_1 + k_1 * step**2 / 2.0 + noise
    if step <= 0 or not np.all(angle < np.pi / 2):
        raise InvalidInputError(
            f"Expected the difference step's angles below pi / 2, got {float(angle.max()):.3g}."
        )
    e_b = (angle / 2.0) / np.sin(angle / 2.0) * (k_1 * step / 2.0 + noise / step)  # step 4
    K = len(directions.alpha)
    base = tuple(np.moveaxis(q, -1, 0))
    extra = np.moveaxis(q_extra, -1, 0)
    start = np.moveaxis(directions.start, 0, -1)[..., None]  # (3, 3, K, 1)
    columns = np.empty((3, 3, *q.shape[:2]))  # [column, component, K, T]
    columns[0] = (body.omega / np.linalg.norm(body.omega))[:, None, None]  # step 2
    # Step 4 for column b of every sample and column a of the differenced ones, in one batch.
    index = directions.differenced
    rows = np.concatenate([np.arange(K), index])
    quotients = _quotients(
        directions,
        tuple(x[rows] for x in base),
        tuple(extra),
        directions.turns,
        start[:, :, rows],
    )
    columns[2] = quotients[:, :K]
    moments = body.principal_moments
    inverse = (base[0], -base[1], -base[2], -base[3])
    inside = _rotate(inverse, tuple(directions.momentum.T[:, :, None]))
    omega_w = np.stack(
        _apply(start, _rotate(base, tuple(x / m for x, m in zip(inside, moments, strict=True))))
    )
    alpha = directions.alpha[:, None]
    scale = 1.0 - directions.c[:, None] * times[None]  # (K, T)
    columns[1] = directions.offset.T[:, :, None] + alpha * scale * omega_w
    delta_j = 1.0 / moments.min() - 1.0 / moments.max()
    momentum = np.linalg.norm(directions.momentum, axis=1)[:, None]
    error_a = alpha * (
        np.abs(scale) * eps * delta_j * momentum
        + _ROUNDING * float(np.linalg.norm(body.omega)) * (1.0 + np.abs(scale))
    )
    columns[1][:, index] = quotients[:, K:]  # column a by step 4 where not closed
    error_a[index] = e_b
    error = np.sqrt(error_a**2 + e_b**2)  # step 6
    # P^_k = [c_0, c_a, c_b] U^T J_r(xi_k), components first.
    P = np.einsum("cikt,kcj->ijkt", columns, directions.basis)
    return P, error


def boundary_jacobians(
    body: RigidBody,
    directions: BoundaryDirections,
    q: np.ndarray,
    q_extra: np.ndarray,
    grasp: np.ndarray,
    times: np.ndarray,
    r: np.ndarray,
    l_1: np.ndarray,
    k_1: np.ndarray,
    allowance: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Upper bounds of ``max_k |P_k|`` and ``max_k |Df_k|`` over the boundary samples, per time
    (step 6), rad/rad and m/rad, shapes (T,) twice.

    Parameters as :func:`boundary_columns`, and

    grasp : ndarray, shape (K, T, 3)
        The samples' computed grasp points relative to the centre, ``R_k r``, m, at the times.
    r : ndarray, shape (3,)
        The grasp point, body frame, m.
    allowance : float
        Added to the error bound (the tube's ``SENSITIVITY_ALLOWANCE``), rad/rad.
    """
    P, error = boundary_columns(body, directions, q, q_extra, times, l_1, k_1)
    error = error + allowance
    n = np.moveaxis(grasp, -1, 0)  # R_k r, (3, K, T)
    both = np.empty((3, 3, 2, *P.shape[2:]))  # P, then n x (P v) column by column (-Df v)
    both[:, :, 0] = P
    both[0, :, 1] = n[1] * P[2] - n[2] * P[1]
    both[1, :, 1] = n[2] * P[0] - n[0] * P[2]
    both[2, :, 1] = n[0] * P[1] - n[1] * P[0]
    p_norm, df_norm = largest_of_components(both)  # (K, T) each
    size = float(np.linalg.norm(r))
    eps = INTEGRATION_ALLOWANCE
    p_bound = (p_norm + error).max(axis=0)
    df_bound = (df_norm + size * (error + eps * (p_norm + error))).max(axis=0)
    return p_bound, df_bound


def sample_jacobian_bound(
    body: RigidBody,
    R0: np.ndarray,
    tangents: np.ndarray,
    q: np.ndarray,
    times: np.ndarray,
    l_1: float,
    k_1: float,
    step: float,
    allowance: float,
) -> float:
    """An upper bound of ``max_k |P_k|`` over any samples at the last time (steps 1 to 6 on
    samples anywhere in the ball, see the module docstring), rad/rad; ``inf`` where no bound
    is certified (the extra motions' allowance above the floor, a refused step, overflow).

    Parameters
    ----------
    body : RigidBody
        World-frame rate known exactly, non-zero.
    R0 : ndarray, shape (K, 3, 3)
        The samples' initial orientations (rotations), world from body.
    tangents : ndarray, shape (K, 3)
        Their tangent vectors ``xi_k``, rad.
    q : ndarray, shape (K, 4)
        Their relative principal-frame quaternions at the last time, from the tube's batch
        (whose allowance the caller checked to be the floor).
    times : ndarray, shape (T,)
        The tube's output times, s (the extra motions are integrated on the same grid).
    l_1, k_1 : float
        ``L_1`` and ``K_1`` at the last time, for momenta up to the samples' plus ``k_1 step``.
    step : float
        The difference step, rad (:func:`difference_step`), at most the tube's ``delta_B``.
    allowance : float
        Added to the error bound (the tube's ``SENSITIVITY_ALLOWANCE``), rad/rad.
    """
    rates = body._initial_body_rates(R0)
    directions = boundary_directions(body, R0, tangents, rates, step)
    extra_rates = body._initial_body_rates(directions.starts)
    # Step 4's eps is the floor: the extra batch's own derived allowance must not exceed it.
    if not np.all(allowance_or_inf(body, extra_rates, times) <= ALLOWANCE_FLOOR):
        return float("inf")
    last = np.array([len(times) - 1])
    _, q_extra = body._turned_points(
        directions.starts, extra_rates, times, np.zeros(3), at=last, quaternions=0
    )
    try:
        P, error = boundary_columns(
            body, directions, q[:, None], q_extra, times[last], np.array([l_1]), np.array([k_1])
        )
    except InvalidInputError:  # the difference step's angles too large
        return float("inf")
    bound = float((largest_of_components(P) + error + allowance).max())
    return bound if np.isfinite(bound) else float("inf")
