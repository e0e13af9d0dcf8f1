r"""Closed-form motion of an axisymmetric body and a certified second-order pad that follows it.

For a body with two equal principal moments the torque-free motion is elementary, so the grasp
position is an explicit map of the uncertain inputs whose derivatives grow polynomially in time.
This replaces the global Gronwall gain of :mod:`~rgocp.reach.attitude_bounds` (which grows
exponentially and refuses the hard cases) wherever the body is axisymmetric.

Closed form
-----------
Let ``J = a I + (c - a) n n^T`` in the body frame (``a`` the transverse moment, ``c`` the axial
one, ``n`` the unit symmetry axis), ``R0`` the initial orientation, ``w0`` the initial body rate,
``h = R0 J w0`` the world angular momentum and ``s = n.w0`` the spin. Then

.. math:: R(t) = \exp\big(\tfrac{t}{a}\widehat{h}\big)\, R_0\,
          \exp\big(t \mu \hat n\big), \qquad \mu = s \frac{a - c}{a}.

Proof: write ``E1, E2`` for the two exponentials and ``w := J^{-1} R^T h``. Then
``R' = hat(h/a) R + R mu hat(n) = R hat(R^T h / a + mu n)``. Here
``R^T h / a = J w / a = w + (c - a)/a (n.w) n``, and ``n.w = (R n).h / c = (E1 R0 n).h / c =
(R0 n).h / c = s`` (``E2 n = n``; ``E1`` rotates about ``h``), so ``R' = R hat(w)``. And
``R J w = h`` is constant, which is Euler's equation. ``R(0) = R0`` and ``w(0) = w0``: by
uniqueness this is the motion. With ``R0 = I`` and ``h = J w0`` it is the body-frame motion
``Phi(t; w0)``, and ``R = R0 Phi(t; w0)`` (conjugation: ``exp(t hat(R0 J w0)/a) R0 =
R0 exp(t hat(J w0)/a)``).

Inputs
------
``x = (xi, d)``: the tangent vector of the initial orientation, ``R0 = Ro exp(hat(xi))``,
``|xi| <= rho``, and the rate offset, ``|d| <= omega_radius`` (block ``d`` absent without rate
uncertainty). The initial rate is ``w0 = R0^T (omega + d)`` (world frame) or ``omega + d``
(body frame), and ``f(x) = R(t; x) r`` (the centre is added afterwards). Norms are Euclidean,
block norms ``|v_xi|``, ``|v_d|``; ``W = |omega| + omega_radius`` bounds ``|omega + d|``,
``Delta = |c - a|``, ``J_max = max(a, c)``.

Derivation of the pad (:func:`closed_form_pad`)
-----------------------------------------------
1. **Product of three rotations.** World frame: ``F = A B C`` with ``A = exp(hat(v))``,
   ``v = t h / a``, ``h = G (omega + d)``, ``G = R0 J R0^T``; ``B = R0``;
   ``C = exp(theta hat(n))``, ``theta = t (a - c)/a s``, ``s = (R0 n).(omega + d)``.
   Body frame: ``A = R0``, ``B = exp(hat(v))`` with ``v = t J (omega + d) / a`` (body
   coordinates), ``C`` as before with ``s = n.(omega + d)``.
   Each factor ``X`` has a spatial Jacobian ``d_u X = hat(P_X u) X``: ``P = J_l(v) Dv`` for
   ``exp(hat(v))`` (``J_l`` the left Jacobian, ``|J_l| <= 1`` for every ``v``),
   ``P = Ro J_l(xi)`` on the ``xi`` block for ``R0``, ``P = n D theta`` for ``C``. The product
   has ``d_u F = hat(Q u) F`` with ``Q = P_A + A P_B + A B P_C``, so
   ``Df u = -hat(F r) Q u`` and ``D^2 f[u, u] = hat(d_u(Q u)) F r + hat(Q u)^2 F r``:

   .. math:: |D^2 f[u, u]| \le |r| \big(|d_u (Q u)| + |Q u|^2\big).

   ``Q`` is computed exactly at every sample (these formulas, no integration).
2. **Second derivative of Q.** Differentiating ``Q u`` along ``w`` (product rule, ``|A| = 1``):
   ``|d_w(Q u)| <= K_A(w, u) + L_A(w) L_B(u) + K_B(w, u) + (L_A(w) + L_B(w)) L_C(u) +
   K_C(w, u)``, with ``L_X(u) >= |P_X u|`` and ``K_X(w, u) >= |d_w(P_X u)|``. For
   ``exp(hat(v))``: ``L = |Dv u|``, ``K = |Dv w| |Dv u| / 2 + |D^2 v[w, u]|`` (the derivative of
   ``J_l`` is at most 1/2 per unit, :mod:`~rgocp.reach.attitude_bounds` step 6, for every
   ``v``); for ``R0``: ``L = |u_xi|``, ``K = |w_xi| |u_xi| / 2``; for ``C``: ``L = |D theta u|``,
   ``K = |D^2 theta[w, u]|``. Per block (``K(beta, alpha)``: derivative along block ``beta`` of
   ``Q`` on block ``alpha``) these are constants ``K_{beta alpha}``.
3. **Derivatives of v and theta** (global, over the whole input set, per unit of each block;
   ``kappa = t / a``, ``tau = t Delta / a``). World frame, from ``d_u G = [hat(P0 u), G]`` and
   ``|[hat(y), G]| <= Delta |y|`` (:mod:`~rgocp.reach.attitude_bounds` step 7):
   ``|D_xi v| <= kappa Delta W``, ``|D_d v| <= kappa J_max``, ``|D_xi^2 v| <= 2.5 kappa Delta W``,
   ``|D_xi D_d v| <= kappa Delta``, ``D_d^2 v = 0``; ``D_xi s = (R0 n x w)^T P0`` so
   ``|D_xi theta| <= tau W``, ``|D_d theta| <= tau``, ``|D_xi^2 theta| <= 1.5 tau W``,
   ``|D_xi D_d theta| <= tau``, ``D_d^2 theta = 0``. Body frame: ``v`` and ``theta`` depend on
   ``d`` only, linearly: ``|D_d v| <= kappa J_max``, ``|D_d theta| <= tau``, second derivatives
   0 (and ``A = R0`` carries the ``xi`` block: ``L = |u_xi|``, ``K = 1/2``). All are
   polynomial in ``t``: no Gronwall. At the samples the first derivatives ``|D_alpha v|``,
   ``|D_alpha theta|`` are computed exactly and the global second ones bound their change
   along a segment (step 4), so the ``L`` of step 2 are local; only ``D^2 v``, ``D^2 theta``
   and the ``J_l`` terms are global.
4. **Near a sample.** On a segment from the sample ``x_k`` of block lengths at most
   ``(l_xi, l_d)`` (it stays in the convex input set), ``|Q_alpha - Q_alpha(x_k)| <=
   sum_beta K_{beta alpha} l_beta`` (the mean value inequality with step 2), so
   ``q_alpha = |Q_alpha(x_k)| + sum_beta K_{beta alpha} l_beta`` bounds ``|Q_alpha|`` there, and
   ``Lambda_alpha = min(|D_alpha f(x_k)| + |r| sum_beta (K_{beta alpha} + q_beta q_alpha)
   l_beta, |r| q_alpha)`` bounds ``|D_alpha f|`` there (step 1 with ``u`` and ``w`` in two
   blocks; and ``|D_alpha f| = |hat(F r) Q_alpha| <= |r| q_alpha``).
5. **The maximiser.** For a unit ``a`` let ``x* = (xi*, d*)`` maximise ``phi = a.f`` over the
   product of the two closed balls (compact). The constraints ``|xi|^2 <= rho^2`` and
   ``|d|^2 <= omega_radius^2`` act on separate blocks, so the KKT conditions hold per block:
   ``grad_alpha phi(x*) = lambda_alpha x*_alpha / r_alpha`` with ``lambda_alpha >= 0``, zero
   unless ``|x*_alpha| = r_alpha`` (``r_xi = rho``, ``r_d = omega_radius``; the constraint
   gradients ``2 x_alpha`` are non-zero where active and lie in separate blocks, so the
   constraints are qualified); and ``lambda_alpha = |grad_alpha phi| <= Lambda_alpha``.
6. **One sample per case.** In block ``alpha``, if ``lambda_alpha > 0`` take the boundary sample
   of that block within the covering chord ``c_alpha`` of ``x*_alpha`` (both on the sphere, so
   ``x*_alpha . v_alpha = -|v_alpha|^2 / 2`` with ``v = x_k - x*``, and
   ``grad_alpha phi . v_alpha = -lambda_alpha |v_alpha|^2 / (2 r_alpha)``); if
   ``lambda_alpha = 0`` take any sample within the block's covering radius ``delta_alpha`` (the
   gradient term vanishes). The cover is the full product, so the pair exists. Taylor's formula
   on the segment with step 1 and 4:

   .. math:: \phi(x_k) \ge \phi(x^*) - \sum_\alpha [\lambda_\alpha > 0]
             \frac{\Lambda_\alpha l_\alpha^2}{2 r_\alpha}
             - \frac{|r|}{2}\Big(\sum_{\alpha\beta} K_{\beta\alpha} l_\beta l_\alpha
             + \big(\textstyle\sum_\alpha q_\alpha l_\alpha\big)^2\Big),

   ``l_alpha = c_alpha`` or ``delta_alpha`` by the case. ``x_k`` is unknown, so the bound takes
   the largest value over the samples that can serve (boundary samples of the block for
   ``c_alpha``, all for ``delta_alpha``), and the pad is the largest of the (two or four)
   cases: ``max_k a.p_k >= h_truth(a) - pad`` uniformly in ``a``.
   **Rank two** (replaces the cases with ``lambda_xi = 0`` where it applies): if
   ``sigma_min(Q_xi(x_k)) > sum_beta K_{beta xi} delta_beta`` at every sample (Weyl's
   inequality with step 4), ``Q_xi`` is invertible wherever ``lambda_xi = 0`` can occur, so
   ``0 = a^T D_xi f(x*) = -a^T hat(F r) Q_xi`` gives ``a^T hat(F r) = 0``: ``a = +-(p* - c) /
   |r|``. With ``+``, every sample on the grasp sphere has ``a.p_k = a.p* - |p_k - p*|^2 /
   (2 |r|)`` and the nearest one is within ``|p_k - p*| <= sum_alpha Lambda_alpha delta_alpha``;
   with ``-``, ``p*`` maximises ``a.p`` over the image and minimises it over the sphere, so the
   image is ``{p*}`` and the miss is 0. That case's miss is ``(sum_alpha Lambda_alpha
   delta_alpha)^2 / (2 |r|)``, with no curvature constant at all.
7. **First order** (also certified): every ``x`` is within ``(delta_xi, delta_d)`` of a sample,
   so ``|f(x) - f(x_k)| <= sum_alpha Lambda_alpha delta_alpha`` (step 4 with ``l = delta``).
   The smaller of the two is used.

Assumptions and failure: the moments ``a`` (twice) and ``c`` are exact and the closed form is
exact (two principal moments equal in floating point; otherwise :func:`symmetry` returns None
and the caller keeps the Gronwall bounds: a rotated axisymmetric matrix whose computed moments
differ in the last bit is not claimed). The samples are evaluated by the same closed form, so
their error is rounding (covered by the caller's integration allowance); the computed spectral
norms are upper bounds and the smallest singular values lower bounds
(:func:`~rgocp.reach.matrix_norms.singular_extremes_of_components`, step 3). The interior
shells should have the boundary's density (the caller's default), else the ``lambda_xi = 0``
cases dominate. Where the pad reaches the grasp radius the caller refuses with these numbers.
Measured on the world-rate case of :func:`~rgocp.reach.lifted.lifted_tube`: the certified
curvature constant is about 17 times the measured second-order remainder
(tests/test_axisymmetric.py), most of it the product-rule split of the precession and the spin
(they partly cancel in the true motion). With the rate exact and in the world frame the tubes
therefore take :mod:`~rgocp.reach.axisymmetric_taylor`'s pad: the exact Taylor polynomial of
order 4 at each sample plus a fifth-order remainder (11.7 against 49.9 mm on the hard case of
:mod:`~rgocp.bench.hard_tumbles`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..dynamics import RigidBody
from ..geometry import so3
from .matrix_norms import largest_singular_value
from .matrix_norms import singular_extremes as _singular_extremes
from .product_pad import SegmentBounds, worst_case

__all__ = ["ClosedFormPad", "closed_form_pad", "closed_form_rotations", "symmetry"]


def symmetry(body: RigidBody) -> tuple[float, float, np.ndarray] | None:
    """``(a, c, n)`` of an axisymmetric body, or None.

    ``a`` the transverse (twice repeated) principal moment, ``c`` the axial one, kg m^2, and
    ``n`` the symmetry axis in the body frame, shape (3,). Two moments must be equal in floating
    point: the closed form is exact only then. A spherical body gives ``c = a``.
    """
    m, axes = body.principal_moments, body.principal_axes
    for i, j, k in ((0, 1, 2), (1, 2, 0), (0, 2, 1)):
        if m[i] == m[j]:
            return float(m[i]), float(m[k]), axes[:, k].copy()
    return None


class _Motion(NamedTuple):
    """The closed form at one time for a batch of pairs (step 1); world-frame extras or None."""

    F: np.ndarray  # (K, 3, 3) orientations
    v: np.ndarray  # (K, 3) argument of the precession factor
    E1: np.ndarray  # (K, 3, 3) exp(hat(v))
    s: np.ndarray  # (K,) spin n.w0
    G: np.ndarray | None  # (K, 3, 3) R0 J R0^T
    h: np.ndarray | None  # (K, 3) world momentum
    m: np.ndarray | None  # (K, 3) symmetry axis in the world at t = 0


def _motion(body: RigidBody, R0: np.ndarray, rates: np.ndarray, t: float) -> _Motion:
    """The closed form at time ``t`` for pairs ``(R0[k], rates[k])``, ``rates = omega + d`` in
    :attr:`RigidBody.omega_frame`."""
    a, c, n = symmetry(body)  # type: ignore[misc]
    J = body.inertia
    spin = t * (a - c) / a
    if body.omega_frame == "world":
        G = R0 @ J @ np.swapaxes(R0, -1, -2)
        h = np.einsum("kij,kj->ki", G, rates)
        m = R0 @ n
        s = np.einsum("ki,ki->k", m, rates)
        v = (t / a) * h
        E1 = so3._exp(v)
        F = E1 @ R0 @ so3._exp((spin * s)[:, None] * n)
        return _Motion(F, v, E1, s, G, h, m)
    v = (t / a) * rates @ J.T
    s = rates @ n
    E1 = so3._exp(v)
    F = R0 @ E1 @ so3._exp((spin * s)[:, None] * n)
    return _Motion(F, v, E1, s, None, None, None)


def closed_form_rotations(
    body: RigidBody, R0: np.ndarray, rates: np.ndarray, times: np.ndarray
) -> np.ndarray:
    """Orientations ``R(t)`` of an axisymmetric body by the closed form, shape (K, T, 3, 3).

    Parameters
    ----------
    body : RigidBody
        Axisymmetric (:func:`symmetry` not None).
    R0 : ndarray, shape (K, 3, 3)
        Initial orientations, world-from-body.
    rates : ndarray, shape (K, 3)
        ``omega + d`` in the body's :attr:`~RigidBody.omega_frame`, rad/s.
    times : ndarray, shape (T,)
        s.
    """
    return np.stack([_motion(body, R0, rates, float(t)).F for t in times], axis=1)


@dataclass(frozen=True)
class ClosedFormPad:
    """The pieces of :func:`closed_form_pad`, per time (m; shape (T,) unless said).

    Attributes
    ----------
    points : ndarray, shape (K, T, 3)
        Grasp positions of the samples relative to the centre, orientation-major, m.
    nominal : ndarray, shape (T, 3)
        Grasp position of the nominal motion relative to the centre, m.
    pad_second, pad_first : ndarray
        Certified second-order (steps 5, 6) and first-order (step 7) pads, m.
    gradient_term, curvature_term : ndarray
        The boundary (``Lambda l^2 / 2 r``) and curvature parts of the worst case, m.
    lipschitz : ndarray
        Largest ``Lambda_xi`` on the boundary segments, m/rad.
    hessian : ndarray
        Largest ``|r| (K_xixi + q_xi^2)`` on the boundary segments, m/rad^2.
    rank_two : ndarray of bool
        Whether the interior case used step 6's rank-2 argument.
    rate_second, rate_first : ndarray or None
        Where the two balls are bounded apart (body-frame rate balls,
        :mod:`~rgocp.reach.local_bounds` step 8): the rate ball's share of ``pad_second`` and
        of ``pad_first``; ``lipschitz``, ``hessian`` and ``rank_two`` are then the orientation
        cap's. None where the product of the balls is covered jointly.
    """

    points: np.ndarray
    nominal: np.ndarray
    pad_second: np.ndarray
    pad_first: np.ndarray
    gradient_term: np.ndarray
    curvature_term: np.ndarray
    lipschitz: np.ndarray
    hessian: np.ndarray
    rank_two: np.ndarray
    rate_second: np.ndarray | None = None
    rate_first: np.ndarray | None = None


def _second_constants(body: RigidBody, t: float, W: float) -> tuple[np.ndarray, np.ndarray]:
    """Global bounds of ``|D^2 v|`` and ``|D^2 theta|`` per block pair (step 3), (2, 2) each."""
    a, c, _ = symmetry(body)  # type: ignore[misc]
    delta = abs(c - a)
    kappa, tau = t / a, t * delta / a
    if body.omega_frame == "world":
        V2 = np.array([[2.5 * kappa * delta * W, kappa * delta], [kappa * delta, 0.0]])
        T2 = np.array([[1.5 * tau * W, tau], [tau, 0.0]])
        return V2, T2
    return np.zeros((2, 2)), np.zeros((2, 2))


def _local_K(
    frame: str, V: np.ndarray, T1: np.ndarray, V2: np.ndarray, T2: np.ndarray
) -> np.ndarray:
    """``K[k, beta, alpha]`` of step 2 from bounds ``V``, ``T1`` (K, 2) of ``|Dv|``, ``|D theta|``.

    ``K_A + L_A(beta) L_B(alpha) + K_B + (L_A + L_B)(beta) L_C(alpha) + K_C`` with the factor
    bounds of step 2 (``L_C = T1``, ``K_C = T2``).
    """
    one = np.broadcast_to(np.array([1.0, 0.0]), V.shape)
    half = np.array([[0.5, 0.0], [0.0, 0.0]])
    VV = np.einsum("kb,ka->kba", V, V) / 2
    if frame == "world":  # A = exp(hat v), B = R0, C = exp(theta hat n)
        LA, KA, LB, KB = V, VV + V2, one, half
    else:  # A = R0, B = exp(hat v) with v linear in d, C = exp(theta hat n)
        LA, KA, LB, KB = one, half, V, VV
    return KA + np.einsum("kb,ka->kba", LA, LB) + KB + np.einsum("kb,ka->kba", LA + LB, T1) + T2


def _segment_bounds(
    lengths: np.ndarray,
    frame: str,
    at_samples: tuple[np.ndarray, ...],
    V2: np.ndarray,
    T2: np.ndarray,
    mask: np.ndarray,
    size: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps 2 to 4 on segments of block lengths ``lengths`` (2,) from every sample.

    First derivatives at the samples (``|Q_alpha|``, ``|D_alpha f|``, ``|D_alpha v|``,
    ``|D_alpha theta|``, each (K, 2)) plus the global second ones times the length. Returns
    ``K`` (K, 2, 2), ``q`` (K, 2) and ``Lambda`` (K, 2).
    """
    q0, df0, V0, T0 = at_samples
    V = V0 + lengths @ V2
    T1 = T0 + lengths @ T2
    K = _local_K(frame, V, T1, V2, T2) * np.outer(mask, mask)
    drift = np.einsum("b,kba->ka", lengths, K)
    q = q0 + drift
    lam = np.minimum(df0 + size * (drift + q * (q @ lengths)[:, None]), size * q)
    return K, q, lam


def _segment(lengths: np.ndarray, common: tuple, s_min: np.ndarray) -> SegmentBounds:
    """:func:`_segment_bounds` for every sample, with step 6's floor of ``sigma_min(Q_xi)``."""
    K, q, lam = _segment_bounds(lengths, *common)
    # Weyl with step 4: sigma_min(Q_xi) >= its value at the sample minus the drift.
    return SegmentBounds(K, q, lam, s_min - K[:, :, 0] @ lengths)


def closed_form_pad(
    body: RigidBody,
    orientation_center: np.ndarray,
    tangents: np.ndarray,
    offsets: np.ndarray,
    times: np.ndarray,
    grasp_point: np.ndarray,
    *,
    radii: tuple[float, float],
    chords: tuple[float, float],
    covering: tuple[float, float],
    boundary: tuple[np.ndarray, np.ndarray],
) -> ClosedFormPad:
    """Certified second- and first-order pads of the lifted set of an axisymmetric body.

    Derivation in the module docstring (steps 1 to 7). With the rate exact and in the world
    frame (``omega_radius = 0``) the tubes take
    :func:`~rgocp.reach.axisymmetric_taylor.taylor_pad` instead
    (:func:`~rgocp.reach.axisymmetric_taylor.axisymmetric_pad` chooses): exact derivatives at
    the samples, a remainder of fifth order (J = (30, 30, 50), world rate 0.25 rad/s, 300
    boundary samples, 30 s: 11.7 against this docstring's 49.9 mm, the measured miss 4.45 mm).

    Parameters
    ----------
    body : RigidBody
        Axisymmetric (:func:`symmetry` not None), torque-free.
    orientation_center : ndarray, shape (3, 3)
        ``Ro``.
    tangents : ndarray, shape (Kx, 3)
        Orientation samples ``xi_k``, rad (boundary and interior).
    offsets : ndarray, shape (Kd, 3)
        Rate cover ``d_j``, rad/s (one zero row without rate uncertainty).
    times : ndarray, shape (T,)
        s.
    grasp_point : ndarray, shape (3,)
        Body frame, m.
    radii, chords, covering : (float, float)
        ``(rho, omega_radius)``, the boundary covering chords ``(c_xi, c_d)`` and the covering
        radii of the whole balls ``(delta_xi, delta_d)`` (rad and rad/s); ``omega_radius = 0``
        drops the rate block.
    boundary : (ndarray of bool, ndarray of bool)
        Which orientation samples (Kx,) and rate cover points (Kd,) lie on their spheres.

    Returns
    -------
    ClosedFormPad
        Samples orientation-major (``k * Kd + j``).
    """
    Kx, Kd = len(tangents), len(offsets)
    Ro = orientation_center
    R0 = np.repeat(Ro @ so3._exp(tangents), Kd, 0)
    P0 = np.repeat(Ro @ so3.right_jacobian(-tangents), Kd, 0)  # spatial Jacobian of xi -> R0
    rates = np.tile(offsets, (Kx, 1)) + body.omega
    size = float(np.linalg.norm(grasp_point))
    rho, wr = radii
    has_rate = wr > 0
    W = float(np.linalg.norm(body.omega)) + wr
    a, c, n = symmetry(body)  # type: ignore[misc]
    J = body.inertia
    ratio = (a - c) / a
    on_xi, on_d = np.repeat(boundary[0], Kd), np.tile(boundary[1], Kx)
    mask = np.array([1.0, 1.0 if has_rate else 0.0])  # drops the rate block without one
    T = len(times)
    points = np.empty((Kx * Kd, T, 3))
    nominal = np.empty((T, 3))
    pad2, pad1, grad_term, curv_term, lip, hess = (np.empty(T) for _ in range(6))
    rank_two = np.zeros(T, bool)
    if body.omega_frame == "body":
        # Q_xi = P0 for ever and |Q_d| depends on the rate only (Q_d = R0 M(rate)): once.
        q_xi0 = _norm2(P0)
        _, s_small0 = _singular_extremes(P0)
        one = slice(0, Kd)  # orientation 0 with every rate
    for i, t in enumerate(np.asarray(times, float)):
        mo = _motion(body, R0, rates, t)
        points[:, i] = mo.F @ grasp_point
        nominal[i] = _motion(body, Ro[None], body.omega[None], t).F[0] @ grasp_point
        Jl = so3.right_jacobian(-mo.v)
        if body.omega_frame == "world":
            Dv_xi = (t / a) * (mo.G @ so3._hat(rates) - so3._hat(mo.h)) @ P0
            Dv_d = (t / a) * mo.G
            Dth_xi = t * ratio * np.einsum("ki,kij->kj", np.cross(mo.m, rates), P0)
            Dth_d = t * ratio * mo.m
            E1m = np.einsum("kij,kj->ki", mo.E1, mo.m)
            Q_xi = Jl @ Dv_xi + mo.E1 @ P0 + E1m[:, :, None] * Dth_xi[:, None, :]
            Q_d = Jl @ Dv_d + E1m[:, :, None] * Dth_d[:, None, :]
        else:
            Dv_xi, Dv_d = np.zeros_like(P0), np.broadcast_to((t / a) * J, P0.shape)
            Dth_xi, Dth_d = np.zeros((len(R0), 3)), np.broadcast_to(t * ratio * n, (len(R0), 3))
            E1n = np.einsum("kjl,l->kj", mo.E1, n)
            M = Jl @ Dv_d + E1n[:, :, None] * Dth_d[:, None, :]
            Q_xi = P0
            Q_d = R0 @ M
        cross = so3._hat(-points[:, i])  # Df u = (Q u) x F r = -hat(F r) Q u
        if body.omega_frame == "body":
            q_d = np.tile(_norm2(M[one]), Kx)
            q0 = np.stack([q_xi0, q_d], axis=1) * mask  # (K, 2)
        else:
            q0 = np.stack([_norm2(Q_xi), _norm2(Q_d)], axis=1) * mask  # (K, 2)
        df0 = np.stack([_norm2(cross @ Q_xi), _norm2(cross @ Q_d)], axis=1) * mask
        V0 = np.stack([_norm2(Dv_xi), _norm2(Dv_d)], axis=1) * mask
        T0 = np.stack([np.linalg.norm(Dth_xi, axis=1), np.linalg.norm(Dth_d, axis=1)], 1) * mask
        V2, T2 = _second_constants(body, t, W)
        V2, T2 = V2 * np.outer(mask, mask), T2 * np.outer(mask, mask)

        common = (body.omega_frame, (q0, df0, V0, T0), V2, T2, mask, size)
        # A lower bound of the exact smallest singular value (matrix_norms, step 3).
        s_min = s_small0 if body.omega_frame == "body" else _singular_extremes(Q_xi)[1]
        out = worst_case(
            functools.partial(_segment, common=common, s_min=s_min),
            on_xi,
            on_d,
            has_rate=has_rate,
            radii=(rho, wr),
            chords=chords,
            covering=covering,
            size=size,
        )
        pad2[i], grad_term[i], curv_term[i], pad1[i] = (
            out.pad_second,
            out.gradient_term,
            out.curvature_term,
            out.pad_first,
        )
        lip[i], hess[i], rank_two[i] = out.lipschitz, out.hessian, out.rank_two
    return ClosedFormPad(points, nominal, pad2, pad1, grad_term, curv_term, lip, hess, rank_two)


def _norm2(M: np.ndarray) -> np.ndarray:
    """Upper bounds of the spectral norms of 3x3 matrices, shape (..., 3, 3) -> (...)
    (:func:`~rgocp.reach.matrix_norms.largest_singular_value`, rounding included)."""
    return largest_singular_value(M)
