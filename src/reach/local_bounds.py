r"""Second-order bounds of a torque-free body's grasp map that follow each sample's motion.

The global Gronwall gains of :mod:`~rgocp.reach.attitude_bounds` bound the second variation of
the orientation map over the whole momentum ball and grow like ``e^{2 beta t}``: on a world
rate of 0.3 rad/s over 60 s they give ``K_1 = 4.3e3`` where the computed first variation of
every sample stays below 8. This module computes the first *and second* variations exactly
along every sample's motion (integrated with the motion) and bounds only their change within a
cell of the cover, a term of first order in the cell size, by Volterra inequalities whose
kernel is the computed transition matrix of the sample, not a norm growth rate. The result
feeds the product-ball pad of :mod:`~rgocp.reach.product_pad`, so the orientation and rate
balls are covered jointly (no first-order rate term). Any inertia, triaxial included.

Setting
-------
World-frame momentum form: ``R' = hat(N h) R`` with ``N = R J^{-1} R^T`` and the world momentum
``h`` constant. Inputs ``x`` (blocks of 3: the orientation tangent ``xi`` and, with rate
uncertainty, the offset ``d``); ``R0 = Ro exp(hat(xi))``, ``h(x) = R0 J R0^T (omega + d)``
(world-frame rate) or ``R0 J (omega + d)`` (body frame). Spatial Jacobian
``d_v R = hat(P v) R``, second variation ``X[u, v] = d_u (P v)``, ``K = Dh`` (3 x n, constant in
time), ``DK[u, v] = d_u (K v)``, ``A = N hat(h)``. Norms Euclidean and spectral;
``J_min``, ``J_max``, ``Delta_J = J_max - J_min``, ``delta_J = 1/J_min - 1/J_max``,
``W = |omega| + omega_radius``.

Derivation
----------
1. **Variational equations** (differentiate ``R' = hat(N h) R``, ``d_u N = [hat(P u), N]``):
   ``(P v)' = A P v + N K v`` and

   .. math:: X[u, v]' = A X[u, v] + g[u, v], \quad
             g = [\widehat{Pu}, N](h \times Pv + Kv) + N (Ku \times Pv) + N\, DK[u, v].

   With ``[hat(p), N] w = p x N w - N (p x w)`` and ``W v = h x P v + K v`` (so
   ``(P v)' = N W v``) the right side is evaluated as ``X[u, v]' = N (h x X[u, v] + DK[u, v]
   - P u x W v + K u x P v) + P u x (P v)'``: one product with ``N`` for ``Phi``, ``P`` and
   ``X`` together, cross products laid out components first (long vector operations).
   Initial values: ``P(0) = (Ro J_l(xi), 0)`` (``J_l`` the left Jacobian of exp, the rate block
   0); ``X(0)[u, v] = Ro d_u (J_l(xi) v)`` on the orientation block, 0 elsewhere, with
   ``d_u (J_l(xi) v) = int_0^1 s exp(s hat(xi)) (J_r(s xi) u x v) ds`` (8-point Gauss-Legendre:
   the integrand is entire in ``s``, the rule's error is below rounding for ``|xi| < pi/2``).
   ``K``, ``DK`` are explicit: world frame ``K_xi = (G hat(w) - hat(h)) P0``, ``K_d = G``
   (``G = R0 J R0^T``, ``w = omega + d``), ``DK_xixi[u, v] = ([hat(X0[u, v]), G] +
   [hat(P0 v), C(u)]) w``, ``DK_xid[u, d] = C(u) d`` with ``C(u) = [hat(P0 u), G]``. These, with
   the motion and the transition matrix ``Phi_k`` of ``A_k`` (``Phi' = A Phi``), are integrated
   along every sample by ``scipy.integrate.solve_ivp`` (DOP853, ``rtol = 1e-10``); their error
   is step 1a's allowance.
1a. **Integration allowance (estimated, not derived).** DOP853 controls an *estimate* of its
   local error, so no bound of its global error follows from its tolerance; a fixed allowance
   (the constants :data:`RELATIVE_ALLOWANCE` and :data:`_ABSOLUTE_ALLOWANCE`, 1e-6 each, before)
   does not cover the unstable motions: measured against an independent longdouble
   extrapolation integrator (``tests/test_local_allowance.py``), the computed ``P`` is off by
   2.4e-6 rad/rad at 100 s on a body rate of 1 rad/s (``|P| = 100``) and 4.4e-6 at 30 s near the
   separatrix of the polhodes (``J = (sqrt 2 - 1, 1, sqrt 2)``, ``w0 = (1e-3, 1, 1e-3)``), above
   the absolute 1e-6 that ``sigma_min(P_xi)`` was lowered by, and at 100 s there ``P``, ``X``
   and the kernel are off by 1.4, 7.9 and 1.5 times the constants' allowance (where the Volterra
   checks of step 6 already refuse: from 8 s). So the allowance is estimated at run time:

   1. The batch is integrated a second time at ``rtol / 100`` (:data:`_FINE_FACTOR`), the same
      field and output times.
   2. *Assumption:* the error of the first integration is at most :data:`ESTIMATE_SAFETY`
      (10) times the two integrations' difference, in Frobenius norm, for ``R``, ``Phi``,
      ``Phi^-1``, ``P`` and ``X`` (the latter over its three components), per sample and time.
      Measured against that reference (body rates 0.07, 0.25 and 1 rad/s, the world rate 0.3
      rad/s over 60 s, 3 rad/s near an intermediate axis, 30 s near the separatrix; the tests
      pin the first, the third and the last), the true error is at most 1.26 times the
      difference, and 5.2 times (``R``; ``P`` 1.4, ``X`` 2.2) at 100 s near the separatrix,
      where the motion amplifies the rounding: the factor 10's margin shrinks there. At
      ``rtol / 10`` it is up to 4.2 times, at ``rtol * 10`` up to 3.5 (DOP853's error is not
      proportional to its tolerance), so neither is used. What this assumes is that the
      finer integration is the closer to the truth; it can fail where rounding, not
      truncation, dominates both (two integrations of one unstable motion that agree by
      chance), which no measurement excludes: it is not a proof.
   3. Each norm of steps 6 and 7 takes the allowance of the computed matrix it is a norm of:
      ``|P_s|`` (``s`` a block) at most the computed norm plus ``|P~ - P|``, ``sigma_min(P_xi)``
      at least the computed one less it (Weyl), ``|D f|`` plus ``|r| (|R~ - R| |P~| + |P~ -
      P|)``, the bilinear and quadratic norms of ``X`` plus ``|X~ - X|``, the kernel
      ``|Phi~_j Phi~_m^-1|`` plus ``e_j |Phi~_m^-1| + |Phi~_j| e'_m + e_j e'_m`` (``e``, ``e'``
      the allowances of ``Phi`` and ``Phi^-1``). Where that is within the constants'
      allowance (relative :data:`RELATIVE_ALLOWANCE` plus absolute :data:`_ABSOLUTE_ALLOWANCE`),
      the constants' expression is used unchanged (bit for bit the pads before on the hard
      rows measured, ``BENCHMARKS.md``); the constants are a floor, never lowered.
   4. *Where it fails:* an allowance above :data:`ALLOWANCE_LIMIT` (1e-3) of the size of what
      it bounds (``max(|P|, 1)``, ``max(|X|, 1)``, ``|Phi|``, ``|R| = 1``), or not finite,
      makes every norm of that sample infinite from that time on (``sigma_min`` ``-inf``): the
      Volterra checks of step 6 fail there and the caller falls back or refuses, as for a cell
      too large. A batch whose second integration fails raises, as the first.

   Cost: the second integration is 1.3 to 2.1 times the first (process CPU, eight hard
   motions), so a tube on this bound costs about twice the CPU it did (``lifted_tube(...,
   bound="local")``, 60 samples, 30 s: body rate radius 0.005 0.53 -> 1.10 s, world rate
   radius 0.01 with rho 0.35 17.2 -> 32.1 s; ``BENCHMARKS.md``).
2. **Global derivative bounds of h** (per block; ``|[hat(y), S]| <= spread(S) |y|`` for a
   symmetric ``S``, ``spread(G) = Delta_J``, ``|d_u J_l| <= 1/2`` and
   ``|d_u d_w J_l| <= int s^2 e^{s rho} ds <= e^rho / 3`` from the power series of exp):
   world frame ``|DK_xixi| <= 2.5 Delta_J W``, ``|DK_xid| <= Delta_J``, ``DK_dd = 0``; third
   derivatives ``(7 + e^rho / 3) Delta_J W`` (three ``xi``), ``2.5 Delta_J`` (one ``d``), 0
   (more). Body frame (step 8): the ``d``-only motion has ``K = J``, ``DK = 0``.
3. **A cell.** Fix a sample ``x_k`` and block lengths ``l``; ``C = {y : |y_alpha - x_k,alpha|
   <= l_alpha}`` intersected with the (convex) input set. For ``y`` in ``C``:
   ``|K_alpha(y)| <= kappa_alpha = |K_alpha(x_k)| + sum_beta |DK_beta alpha| l_beta``,
   ``|h(y) - h_k| <= eta = sum_alpha kappa_alpha l_alpha``, ``|h(y)| <= H = |h_k| + eta``,
   ``|K_alpha(y) - K_alpha(x_k)| <= sum_beta |DK_beta alpha| l_beta`` and the same with the
   third derivatives for ``DK`` (mean value inequality on the segment, which lies in ``C``).
   The orientations differ by an angle ``theta(t) <= sum_alpha q_alpha(t) l_alpha``, ``q`` bounding
   ``|P_alpha|`` on ``C`` (integrate ``d_v R`` along the segment), so ``|N(y) - N_k| <=
   delta_J theta`` (:mod:`~rgocp.reach.attitude_bounds`, step 2) and
   ``|A(y) - A_k| <= a = delta_J theta H + eta / J_min``.
4. **Deviation of P.** ``Delta P_alpha = P_alpha(y) - P_alpha(x_k)`` solves
   ``Delta P' = A_k Delta P + (A(y) - A_k) P(y) + N(y) K(y) - N_k K_k``, so
   ``Delta P(t) = Phi_k(t, 0) Delta P(0) + int_0^t Phi_k(t, s) F(s) ds`` with
   ``|F| <= phi_alpha = a q_alpha + delta_J theta kappa_alpha + |Delta K_alpha| / J_min``,
   ``q_alpha = |P_alpha,k| + D_alpha`` and ``|Delta P_xi(0)| <= l_xi / 2``. Its bound
   ``D_alpha`` is the solution of that Volterra inequality (step 6).
5. **Deviation of X.** ``Delta X = X(y) - X_k`` solves ``Delta X' = A_k Delta X + (A(y) -
   A_k) X(y) + g(y) - g_k``; splitting every product of ``g`` into differences of its factors
   (``h``, ``P``, ``K`` and ``DK`` by steps 3, 4; ``[hat(p), N(y) - N_k]`` at most ``2 |p|
   delta_J theta``) gives ``|g(y) - g_k| <= Delta g`` of first order in ``l`` (the expression is
   in :func:`_deviation_forcing`), and ``|Delta X(0)| <= l_xi e^rho / 3``.
6. **Volterra inequalities on the grid.** On an interval ``I_m = [t_m, t_{m+1}]`` the kernel
   grows at most by ``e_m = exp(beta_k dt_m)``, ``beta_k = delta_J |h_k| / 2`` the logarithmic
   norm of ``A_k`` (the part ``j hat(h)`` of ``N hat(h)``, ``j`` the spectral mid-point of
   ``N``, is skew), so ``|Phi_k(t, s)| <= |Phi_k(t, t_{m+1})| e_m`` for ``s`` in ``I_m`` and
   ``|P_k(s)| <= e_m (|P_k(t_m)| + dt_m |K_k| / J_min)``. At a grid time
   ``D(t_j) <= |Phi_k(t_j, 0)| D(0) + sum_{m < j} |Phi_k(t_j, t_{m+1})| e_m dt_m
   sup_{I_m} phi``, and on ``I_j`` the sup ``U`` of ``D`` satisfies
   ``U <= e_j (D(t_j) + dt_j phi(U))``, ``phi`` non-decreasing in ``U``. A value ``U`` with
   ``e_j (D(t_j) + dt_j phi(U)) < U`` (found by the iteration from ``e_j D(t_j)``, which rises
   to the fixed point; stopped where it moves by less than :data:`_SETTLED` relative,
   inflated by ten times that, then checked) bounds ``D`` on
   ``I_j``: at a first time where ``D`` reached ``U`` the right side, evaluated with ``D <= U``
   up to then, would be below ``U``. ``Delta X`` is the same with a forcing linear in it
   (solved in closed form where ``e_j a dt_j < 1``). ``Delta P`` is also the integral of ``X``
   along the segment, ``D_alpha <= sum_beta (sup |X_k,beta alpha| + sup |Delta X_beta alpha|)
   l_beta`` (``sup |X_k|`` on ``I_j`` as ``|P_k|`` above, from ``|g_k|``); the smaller of the
   two is used, at the grid times and in the envelope, and the first-crossing argument runs on
   the pair ``(D, Delta X)`` (both right sides are non-decreasing in both). Where a check fails
   (the cell is too large for the motion) the bounds are infinite from there on: the caller
   falls back to the Gronwall bound or refuses, naming ``samples``.

   Measured (world rate 0.3 rad/s, 60 s, chord 0.03 rad): the bound of ``Delta P`` at 60 s is
   21 against ``|X_k| l = 0.55``, and ``Delta X`` 1000 against ``|X_k| = 18``: the norms of a
   forcing that rotates with the precession add up where the true deviation averages out.
   At 1000 boundary samples (chord 0.014) it certifies (``Delta X`` 75), at 3000 (0.008) 31.
   On the paper's target (210 boundary samples, 30 s) the bound of ``Delta P`` is 4 % of
   ``|P_k|`` (0.066 against 1.5) and ``Delta X`` about ``|X_k|`` (0.56 against 0.63): the
   pad is half Gronwall's, mostly the gradient term ``Lambda c^2 / (2 rho)``.
7. **Segment bounds** (:class:`~rgocp.reach.product_pad.SegmentBounds`):
   ``q_alpha = |P_alpha,k| + D_alpha``,
   ``Lambda_alpha = min(|D_alpha f_k| + |r| (theta q_alpha + D_alpha), |r| q_alpha)``
   (``D_alpha f = -hat(R r) P_alpha``, chord <= angle), ``K_{beta alpha}`` from the
   symmetric part of ``X_k`` (its quadratic form per block, the two cross blocks together) plus
   ``Delta X``, and ``floor = sigma_min(P_xi,k) - D_xi`` (Weyl), or, where larger, the global
   separation gain ``l(t)`` of :mod:`~rgocp.reach.attitude_bounds` (step 5; it bounds
   ``|P_xi v| >= l(t) sigma_min(J_l(xi)) |v|``, ``sigma_min(J_l) >= sinc(rho / 2)``).
8. **Body-frame rates: the two balls apart.** Every orientation of one rate shares its body
   motion, ``R(t; xi, d) = R0(xi) Psi(t; d)`` (``Psi`` the motion from the identity with body
   rate ``omega + d``), so the grasp is ``f(xi, d) = Ro exp(hat(xi)) u(d)`` with
   ``u(d) = Psi(t; d) r`` on the sphere ``|u| = |r|``. The pad is the sum of two pads, each of
   one ball, and no segment of the product is needed:

   a. *Rate pad* ``eps_d``: steps 1 to 7 on the ``d``-only motions (``R0 = I``, ``h = J (omega
      + d)``, ``K = J``, ``P0 = 0``, ``X0 = 0``, ``DK = 0``; one per rate cover point ``d_j``)
      give the segment bounds of ``d -> u(d)`` near every ``d_j``, and
      :func:`~rgocp.reach.product_pad.worst_case` on that one ball (radius ``omega_radius``,
      its boundary chord and covering radius) gives, for every unit ``b``,
      ``sup_d b.u(d) <= max_j b.u(d_j) + eps_d``. A second ``eps_d`` of the same form comes
      from a finer cover of propagated rates that are not hull vertices, its own ``eps_d``
      plus the excess of its images over the hull of the ``u(d_j)``
      (:mod:`~rgocp.reach.refined_rates`, computed by the caller); the smaller is used.
   b. *Orientation pad* ``eps_xi``: for any fixed ``u`` of the sphere the map ``xi -> Ro
      exp(hat(xi)) u`` is the exact cap map, with ``P = Ro J_l(xi)``: ``q_xi = 1``,
      ``K_xixi = rho / 6 + rho^2 / 24`` (the quadratic form, which is all that
      :func:`~rgocp.reach.product_pad.worst_case` uses;
      :func:`~rgocp.reach.attitude_bounds.cap_curvature`, step 7), ``Lambda_xi = |r|`` and
      ``sigma_min(P) >= sinc(rho / 2) > 0`` (the rank-two case holds), constants that do not
      depend on ``u``; ``worst_case`` on the orientation ball gives, for every unit ``a`` and
      every such ``u``, ``sup_xi a.Ro exp(hat(xi)) u <= max_k a.Ro exp(hat(xi_k)) u +
      eps_xi``.
   c. *Sum.* For a unit ``a`` let ``(xi*, d*)`` attain ``sup a.f`` (compact) and ``b = (Ro
      exp(hat(xi*)))^T a``. By (a) some ``j`` has ``b.u(d*) <= b.u(d_j) + eps_d``, i.e.
      ``a.f(xi*, d*) <= a.Ro exp(hat(xi*)) u(d_j) + eps_d``, and by (b) with ``u = u(d_j)``
      that is at most ``max_k a.f(xi_k, d_j) + eps_xi + eps_d``. So the product of the two
      covers (every pair ``(xi_k, d_j)``) padded by ``eps_xi + eps_d`` contains the truth; the
      first-order pads add the same way (``|f(xi, d) - f(xi_k, d_j)| <= |u(d) - u(d_j)| +
      |r| |exp(hat(xi)) - exp(hat(xi_k))|``).

   Against the joint product argument this drops the cross terms (``K_xid = q_d``, the
   ``2 q_xi q_d l_xi l_d`` of ``(q.l)^2``) and costs one worst case over ``Kd`` rate samples
   instead of norms over all ``Kx Kd`` pairs, which is what makes dense rate covers
   affordable. Where it fails: a Volterra check of (a) fails (the rate cells are too large for
   the motion), the pad is infinite from there on and the caller refuses, naming
   ``omega_radius``.

   *Why not one remainder over cells of the product ball* (measured, branch joint28,
   ``python tools/body_pad_terms.py ROW``): with the segment bounds of a product cell taken
   from (a) and (b) (``D^2 f[v, v] = Ro (D^2 E[v_xi, v_xi] u + 2 DE[v_xi] Du[v_d] + E D^2
   u[v_d, v_d])``, so the mixed part is at most ``2 |v_xi| Lambda_d |v_d|``, sharper than the
   generic ``K_xid = q_d``), the cases of :func:`~rgocp.reach.product_pad.worst_case` reduce
   to two: rank two, and both balls on their spheres (with ``P_d`` invertible on the rate cells,
   its floor positive on these rows, ``lambda_d = 0`` forces ``a`` parallel to ``f``, hence
   ``lambda_xi = 0``, and conversely). The second is exactly the sum of the two one-ball
   boundary cases of (a) and (b) plus the mixed term ``l_xi Lambda_d l_d > 0``, and the first
   squares the sum of the two first-order distances where the sum adds their squares: the
   product argument can win only where the two one-ball pads come from different cases, and it
   does not anywhere measured (30 s: 13.40 against 11.91 mm on the axisymmetric
   row, 9.27 against 8.21 on "body, rate radius 0.005", 58.2 against 47.6 on 0.02, there its
   rank-two case, whose first-order distances add before squaring; the same order at 10 and
   20 s). The sum is the sharper certificate; the price it paid was in (a) (its pad 2.4x the
   rate hull's true miss on the axisymmetric row, 3.6x on 0.02), not in the addition (the
   product cover's hull misses the exact set, every rate's exact cap, by 4.8 to 4.9 mm there,
   0.75 of the two one-ball misses' sum). (a)'s second bound takes most of that price back
   (branch rate36, 30 s, :mod:`~rgocp.reach.refined_rates`): on 0.02 the rate pad is 16.0 mm
   (4.3 of its fine cover plus an excess of 11.7, about the rate hull's own miss) against
   32.3 (the default cover, the boundary case) and 42.6 (``(2, 120)``, the rank-two interior
   case, ``Lambda`` 41.2 at the covering radius 7.1e-3).

Assumptions: the inertia is exact (an inertia box is a grid of exact ones,
:func:`~rgocp.reach.lifted.lifted_tube`); the integrator's error is within step 1a's estimated
allowance (its assumption 2: measured, not derived).
What it does not use: no global gain at all except the derivative bounds of ``h`` (explicit,
polynomial) and ``beta_k`` over one grid interval.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.integrate import solve_ivp

from ..dynamics import RigidBody
from ..errors import InvalidInputError
from ..geometry import so3
from .attitude_bounds import cap_curvature, separation_gain
from .axisymmetric import ClosedFormPad
from .matrix_norms import largest_of_components, largest_singular_value, singular_extremes
from .product_pad import SegmentBounds, worst_case

__all__ = [
    "ALLOWANCE_LIMIT",
    "ESTIMATE_SAFETY",
    "RELATIVE_ALLOWANCE",
    "Allowance",
    "local_pad",
    "sample_variations",
]

#: Relative allowance on every norm computed from the integrated variations: the floor of the
#: run-time allowance (:class:`Allowance`), the constant used wherever the estimated error is
#: within it (DOP853 at ``rtol = 1e-10`` is accurate to about 1e-9 relative on the hard table's
#: motions, measured against an independent longdouble reference in the tests).
RELATIVE_ALLOWANCE = 1e-6

#: Absolute allowance, rad per rad, on the integrated Jacobians (as the Gronwall path's): the
#: other half of the floor.
_ABSOLUTE_ALLOWANCE = 1e-6

#: The second integration's tolerance is ``rtol / _FINE_FACTOR`` (step 1a).
_FINE_FACTOR = 100.0

#: The finest tolerance DOP853 takes (scipy raises smaller ones to about 2.2e-14): below it
#: there is no second integration, and no allowance (``Variations.error`` None).
_FINEST = 1e-13

#: The estimated error (the two integrations' difference) is trusted to within this factor
#: (step 1a's assumption): the allowance is ``ESTIMATE_SAFETY`` times the difference.
ESTIMATE_SAFETY = 10.0

#: Largest allowance, relative to the size of what it bounds (``|R| = 1``, ``|P|``, ``|X|``,
#: ``|Phi|``), that step 1a trusts; beyond it the bounds are infinite from there on.
ALLOWANCE_LIMIT = 1e-3

_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(8)

#: Fixed-point iterations per grid interval (step 6); the check afterwards decides.
_ITERATIONS = 60

#: Relative change of a fixed-point iteration of step 6 below which it stops (the envelopes are
#: then inflated by ten times this: 1e-5 relative, nothing next to the bounds' own slack).
_SETTLED = 1e-6


class Allowance(NamedTuple):
    """Step 1a's bounds, assumed, of the integration error of every sample at every time (K, T):
    Frobenius norms (at least the spectral norm of every block), infinite from the first time
    where one exceeds :data:`ALLOWANCE_LIMIT`."""

    R: np.ndarray  # |R~ - R|
    Phi: np.ndarray  # |Phi~ - Phi|
    Phi_inv: np.ndarray  # |Phi~^-1 - Phi^-1|
    P: np.ndarray  # |P~ - P| (3 x n)
    X: np.ndarray  # (sum_i |X~_i - X_i|^2)^(1/2), X_i the n x n matrix of component i


class Variations(NamedTuple):
    """Motions and variations of a batch of samples on the grid (step 1)."""

    R: np.ndarray  # (K, T, 3, 3)
    Phi: np.ndarray  # (K, T, 3, 3) transition of A_k from 0
    P: np.ndarray  # (K, T, 3, n)
    X: np.ndarray  # (K, T, 3, n, n), X[..., i, u, v] = d_u (P v)_i
    h: np.ndarray  # (K, 3)
    K: np.ndarray  # (K, 3, n)
    error: Allowance | None = None  # step 1a (None: not estimated, every bound infinite)


def _initial_second_variation(Ro: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """``X0[k, i, u, v] = (Ro d_u (J_l(xi_k) v))_i``, shape (K, 3, 3, 3) (step 1)."""
    eye = np.eye(3)
    out = np.zeros((len(xi), 3, 3, 3))
    for node, weight in zip(_GAUSS_NODES, _GAUSS_WEIGHTS, strict=True):
        s = 0.5 * (node + 1.0)
        E = so3._exp(s * xi)
        Jr = so3.right_jacobian(s * xi)
        # (J_r u) x v for every (u, v): (K, u, v, 3).
        cross = np.cross(np.swapaxes(Jr, 1, 2)[:, :, None, :], eye[None, None, :, :])
        out += 0.5 * weight * s * np.einsum("kij,kuvj->kiuv", E, cross)
    return np.einsum("ij,kjuv->kiuv", Ro, out)


def _commutator(y: np.ndarray, S: np.ndarray) -> np.ndarray:
    """``[hat(y), S]`` for batches ``y`` (..., 3) and ``S`` (..., 3, 3)."""
    H = so3._hat(y)
    return H @ S - S @ H


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` along the first axis (the components), broadcast over the others."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        np.multiply(a[j], b[k], out=out[i])
        out[i] -= a[k] * b[j]
    return out


def sample_variations(
    inertia: np.ndarray,
    R0: np.ndarray,
    h: np.ndarray,
    K: np.ndarray,
    P0: np.ndarray,
    X0: np.ndarray,
    DK: np.ndarray,
    times: np.ndarray,
    *,
    rtol: float = 1e-10,
    estimate: bool = True,
) -> Variations:
    """Integrate the motion, ``Phi``, ``P`` and ``X`` of every sample (step 1).

    Parameters
    ----------
    inertia : ndarray, shape (3, 3)
        Body frame, kg m^2.
    R0 : ndarray, shape (K, 3, 3)
        Initial orientations.
    h : ndarray, shape (K, 3)
        World momenta, kg m^2/s.
    K : ndarray, shape (K, 3, n)
        ``Dh`` per input, kg m^2/s per unit input.
    P0 : ndarray, shape (K, 3, n)
        Initial spatial Jacobians.
    X0 : ndarray, shape (K, 3, n, n)
        Initial second variations.
    DK : ndarray, shape (K, 3, n, n)
        Second derivatives of ``h``.
    times : ndarray, shape (T,)
        s, from 0.
    rtol : float, optional
        DOP853's relative tolerance (absolute: ``rtol / 100``).
    estimate : bool, optional
        Whether to integrate a second time at ``rtol /`` :data:`_FINE_FACTOR` for step 1a's
        allowance (``Variations.error``; without it, or where that tolerance is below
        :data:`_FINEST`, the norms of :func:`_block_norms` are infinite).

    Returns
    -------
    Variations
    """
    count, n = K.shape[0], K.shape[2]
    Jinv = np.linalg.inv(inertia)
    width = 6 + n + n * n
    # Components first, samples last (3, columns, K): every operation below is a few long
    # vector operations rather than thousands of 3x3 products (five times faster).
    hc = np.ascontiguousarray(h.T)[:, None]  # (3, 1, K)
    Kc = np.ascontiguousarray(np.moveaxis(K, 0, -1))  # (3, n, K)
    DKc = np.ascontiguousarray(np.moveaxis(DK.reshape(count, 3, n * n), 0, -1))

    def field(_t: float, y: np.ndarray) -> np.ndarray:
        y = y.reshape(3, width, count)
        R, P = y[:, :3], y[:, 6 : 6 + n]
        RJ = np.einsum("ijk,jm->imk", R, Jinv)
        N = (RJ[:, None] * R[None]).sum(2)  # R J^-1 R^T, (3, 3, K)
        # (P v)' = N (h x P v + K v); X[u, v]' = N (h x X[u, v] + DK[u, v] - P u x W v
        # + K u x P v) + P u x (P v)', W v = h x P v + K v (the g of step 1 with
        # [hat(p), N] w = p x N w - N (p x w)).
        Z = _cross(hc, y[:, 3:])  # h x (Phi, P, X)
        Z[:, 3 : 3 + n] += Kc
        W = Z[:, 3 : 3 + n]
        inner = Z[:, 3 + n :]
        inner += DKc
        inner -= _cross(P[:, :, None], W[:, None]).reshape(3, n * n, count)
        inner += _cross(Kc[:, :, None], P[:, None]).reshape(3, n * n, count)
        NZ = (N[:, :, None] * Z[None]).sum(1)
        dP = NZ[:, 3 : 3 + n]
        out = np.empty_like(y)
        out[:, :3] = _cross((N * hc[:, 0][None]).sum(1)[:, None], R)
        out[:, 3:] = NZ
        out[:, 6 + n :] += _cross(P[:, :, None], dP[:, None]).reshape(3, n * n, count)
        return out.ravel()

    y0 = np.concatenate(
        [R0, np.broadcast_to(np.eye(3), (count, 3, 3)), P0, X0.reshape(count, 3, n * n)], axis=2
    )
    y0 = np.moveaxis(y0, 0, -1).ravel()
    times = np.asarray(times, float)

    def solve(tolerance: float) -> tuple[np.ndarray, ...]:
        sol = solve_ivp(
            field,
            (0.0, float(times[-1])),
            y0,
            method="DOP853",
            t_eval=times,
            rtol=tolerance,
            atol=tolerance * 1e-2,
        )
        if not sol.success:
            raise InvalidInputError(f"The variational equations failed to integrate: {sol.message}")
        Y = np.moveaxis(sol.y.reshape(3, width, count, len(times)), (2, 3), (0, 1))
        return (
            Y[..., :3],
            Y[..., 3:6],
            Y[..., 6 : 6 + n],
            Y[..., 6 + n :].reshape(count, len(times), 3, n, n),
        )

    R, Phi, P, X = solve(rtol)
    error = None
    if estimate and rtol / _FINE_FACTOR >= _FINEST:
        error = _allowance((R, Phi, P, X), solve(rtol / _FINE_FACTOR))
    return Variations(R=R, Phi=Phi, P=P, X=X, h=h, K=K, error=error)


def _frobenius(M: np.ndarray, axes: tuple[int, ...]) -> np.ndarray:
    return np.sqrt(np.sum(M * M, axis=axes))


def _allowance(coarse: tuple[np.ndarray, ...], fine: tuple[np.ndarray, ...]) -> Allowance:
    """Step 1a: :data:`ESTIMATE_SAFETY` times the two integrations' differences, infinite from
    the first time where one exceeds :data:`ALLOWANCE_LIMIT` of its size."""
    (R, Phi, P, X), (Rf, Phif, Pf, Xf) = coarse, fine
    inv, invf = np.linalg.inv(Phi), np.linalg.inv(Phif)
    pairs = [(R, Rf), (Phi, Phif), (inv, invf), (P, Pf)]
    bounds = [ESTIMATE_SAFETY * _frobenius(a - b, (-2, -1)) for a, b in pairs]
    bounds.append(ESTIMATE_SAFETY * _frobenius(X - Xf, (-3, -2, -1)))
    sizes = [
        np.ones(R.shape[:2]),
        _frobenius(Phi, (-2, -1)),
        _frobenius(inv, (-2, -1)),
        np.maximum(_frobenius(P, (-2, -1)), 1.0),
        np.maximum(_frobenius(X, (-3, -2, -1)), 1.0),
    ]
    with np.errstate(invalid="ignore"):
        bad = np.any([~(b <= ALLOWANCE_LIMIT * z) for b, z in zip(bounds, sizes, strict=True)], 0)
    bad = np.maximum.accumulate(bad, axis=1)  # from the first failure on
    return Allowance(*(np.where(bad, np.inf, b) for b in bounds))


def _spectral(M: np.ndarray) -> np.ndarray:
    """Spectral norms of 3x3 matrices (..., 3, 3) with the relative allowance."""
    return largest_singular_value(M) * (1.0 + RELATIVE_ALLOWANCE)


def upper_with(
    value: np.ndarray, error: np.ndarray, absolute: float = _ABSOLUTE_ALLOWANCE
) -> np.ndarray:
    """Step 1a's upper bound of an exact norm from its computed upper bound ``value`` and the
    bound ``error`` of its integration error: the floor's ``value (1 + RELATIVE_ALLOWANCE) +
    absolute`` where ``error`` is within the floor (bit for bit the constants' bound), ``value
    + error`` elsewhere. ``absolute`` is the floor's absolute part in ``value``'s unit
    (:data:`_ABSOLUTE_ALLOWANCE` for a norm per radian, times ``|r|`` for one in metres)."""
    floor = value * (1.0 + RELATIVE_ALLOWANCE) + absolute
    with np.errstate(invalid="ignore"):
        within = error <= value * RELATIVE_ALLOWANCE + absolute
    return np.where(within, floor, value + error)


def lower_with(value: np.ndarray, error: np.ndarray) -> np.ndarray:
    """The lower bound of :func:`upper_with`: ``value (1 - RELATIVE_ALLOWANCE) -
    _ABSOLUTE_ALLOWANCE`` within the floor, ``value - error`` elsewhere."""
    floor = value * (1.0 - RELATIVE_ALLOWANCE) - _ABSOLUTE_ALLOWANCE
    with np.errstate(invalid="ignore"):
        within = error <= value * RELATIVE_ALLOWANCE + _ABSOLUTE_ALLOWANCE
    return np.where(within, floor, value - error)


def _nan_to_inf(x: np.ndarray) -> np.ndarray:
    """An allowance's products of an infinite bound and a zero size are infinite, not NaN."""
    return np.where(np.isnan(x), np.inf, x)


def allowance_of(var: Variations) -> Allowance:
    """``var.error``, or infinite bounds where it was not estimated (step 1a)."""
    if var.error is not None:
        return var.error
    inf = np.full(var.P.shape[:2], np.inf)
    return Allowance(inf, inf, inf, inf, inf)


def _block_norms(
    var: Variations, blocks: list[slice], size: float, grasp: np.ndarray
) -> dict[str, np.ndarray]:
    """Norms at the samples per block (step 7): ``P``, ``D f``, ``X`` (K, T, b[, b]), each with
    step 1a's allowance (:func:`upper_with`; the error of a block is at most the whole's)."""
    b = len(blocks)
    count, T = var.P.shape[:2]
    err = allowance_of(var)
    eP, eX = err.P[..., None], err.X[..., None, None]
    raw = np.stack([largest_singular_value(var.P[..., s]) for s in blocks], -1)
    Pn = upper_with(raw, eP)
    cross = so3._hat(-(var.R @ grasp))
    # |hat(R~ r) P~ - hat(R r) P| <= |r| (|R~ - R| |P~| + |P~ - P|).
    dfn = np.stack([largest_singular_value(cross @ var.P[..., s]) for s in blocks], -1)
    with np.errstate(invalid="ignore"):
        edf = _nan_to_inf(size * (err.R[..., None] * raw + eP))
    dfn = upper_with(dfn, edf, size * _ABSOLUTE_ALLOWANCE)
    _, smin = singular_extremes(var.P[..., blocks[0]])
    # smin is a lower bound of the computed value (matrix_norms), the exact one within the
    # error of P (Weyl): the floor's absolute allowance, or the error where larger.
    smin = smin - np.maximum(_ABSOLUTE_ALLOWANCE, err.P)
    # Quadratic-form bound of the symmetric part (curvature) and bilinear bound (forcing), per
    # block pair: sqrt(sum_i |M_i|^2) over the three components M_i (their errors: at most
    # err.X, symmetrised or not).
    quad = np.zeros((count, T, b, b))
    bil = np.zeros((count, T, b, b))
    for i, si in enumerate(blocks):
        for j, sj in enumerate(blocks):
            M = var.X[..., si, sj]  # (K, T, 3, 3, 3): component, u in block i, v in block j
            bil[..., i, j] = np.sqrt((_spectral(M) ** 2).sum(-1))
            if i == j:
                S = 0.5 * (M + np.swapaxes(M, -1, -2))
                quad[..., i, i] = np.sqrt((_spectral(S) ** 2).sum(-1))
            elif i < j:
                C = M + np.swapaxes(var.X[..., sj, si], -1, -2)  # u in i, v in j
                quad[..., i, j] = quad[..., j, i] = 0.5 * np.sqrt((_spectral(C) ** 2).sum(-1))
    # The floor: (1 + RELATIVE_ALLOWANCE) on every component (above) plus the absolute part;
    # where step 1a's bound is larger, it is added instead (to the floor's value: the relative
    # part stays, a little more than needed).
    within = eX <= bil / (1.0 + RELATIVE_ALLOWANCE) * RELATIVE_ALLOWANCE + _ABSOLUTE_ALLOWANCE
    bil = np.where(within, bil + _ABSOLUTE_ALLOWANCE, bil + eX)
    within = eX <= quad / (1.0 + RELATIVE_ALLOWANCE) * RELATIVE_ALLOWANCE + _ABSOLUTE_ALLOWANCE
    quad = np.where(within, quad + _ABSOLUTE_ALLOWANCE, quad + eX)
    kn = np.stack([_spectral(var.K[:, :, s]) for s in blocks], -1)  # (K, b), exact inputs
    # |Phi_k(t_j, t_m)| for m <= j (Phi_k(t_j, 0) = Phi_k(t_j)), the kernel of step 6.
    # Components first (3, 3, K, T): the products are long vector operations, per output time
    # so that the batch stays in cache.
    Phi = np.ascontiguousarray(np.moveaxis(var.Phi, (2, 3), (0, 1)))
    Phi_inv = np.ascontiguousarray(np.moveaxis(np.linalg.inv(var.Phi), (2, 3), (0, 1)))
    # |Phi~_j Phi~_m^-1 - Phi_j Phi_m^-1| <= e_j |Phi~_m^-1| + |Phi~_j| e'_m + e_j e'_m.
    size_phi = _frobenius(var.Phi, (-2, -1))
    size_inv = _frobenius(np.moveaxis(Phi_inv, (0, 1), (2, 3)), (-2, -1))
    kernel = np.zeros((count, T, T))
    for j in range(T):
        a, b = Phi[:, :, :, j, None], Phi_inv[:, :, :, : j + 1]
        M = a[:, 0, None] * b[None, 0] + a[:, 1, None] * b[None, 1] + a[:, 2, None] * b[None, 2]
        value = largest_of_components(M)
        e_j, e_m = err.Phi[:, j, None], err.Phi_inv[:, : j + 1]
        with np.errstate(invalid="ignore"):
            bound = _nan_to_inf(e_j * size_inv[:, : j + 1] + size_phi[:, j, None] * e_m + e_j * e_m)
            within = bound <= value * RELATIVE_ALLOWANCE
        kernel[:, j, : j + 1] = np.where(within, value * (1.0 + RELATIVE_ALLOWANCE), value + bound)
    return {"P": Pn, "df": dfn, "smin": smin, "quad": quad, "bil": bil, "K": kn, "kernel": kernel}


class _Constants(NamedTuple):
    """Global constants of steps 2 and 6."""

    j_min: float
    delta_j: float
    dk: np.ndarray  # (b, b) bounds of |DK_{beta alpha}|
    dk3: np.ndarray  # (b, b, b) bounds of the third derivatives of h
    dp0: np.ndarray  # (b,) |Delta P(0)| per unit of l_xi (block 0 only)
    dx0: float  # |Delta X_xixi(0)| per unit of l_xi


def _deviation_forcing(
    c: _Constants,
    lengths: np.ndarray,
    p: np.ndarray,
    D: np.ndarray,
    k: np.ndarray,
    h_k: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Forcing bounds of steps 4 and 5 on an interval, per sample.

    ``p`` (K, b) bounds ``|P_k|`` on the interval, ``D`` (K, b) ``|Delta P|``, ``k`` (K, b)
    ``|K_k|``, ``h_k`` (K,) ``|h_k|``. Returns ``phi`` (K, b), ``a`` (K,), ``Delta g``
    (K, b, b) and the bound of ``|g_k|`` (K, b, b) used for ``sup |X_k|``.
    """
    dj, jm = c.delta_j, c.j_min
    q = p + D
    theta = q @ lengths
    dK = lengths @ c.dk  # (b,) |Delta K_alpha|
    kappa = k + dK
    eta = kappa @ lengths
    H = h_k + eta
    a = dj * theta * H + eta / jm
    phi = a[:, None] * q + dj * theta[:, None] * kappa + dK / jm
    d2K = np.einsum("g,gba->ba", lengths, c.dk3)
    qa, pb, Db, Da = q[:, None, :], p[:, :, None], D[:, :, None], D[:, None, :]
    th, Hc, hk = theta[:, None, None], H[:, None, None], h_k[:, None, None]
    ka, kb = kappa[:, None, :], kappa[:, :, None]
    eta_c = eta[:, None, None]
    t1 = dj * Db * Hc * qa + 2 * dj * pb * th * Hc * qa + dj * pb * (eta_c * qa + hk * Da)
    t2 = dj * Db * ka + 2 * dj * pb * th * ka + dj * pb * dK[None, None, :]
    t3 = dj * th * kb * qa + (dK[None, :, None] * qa + k[:, :, None] * Da) / jm
    t4 = dj * th * c.dk[None] + d2K[None] / jm
    pa = p[:, None, :]
    g_k = dj * pb * (hk * pa + k[:, None, :]) + k[:, :, None] * pa / jm + c.dk[None] / jm
    return phi, a, t1 + t2 + t3 + t4, g_k


def _sweep(
    U: np.ndarray,
    c: _Constants,
    lengths: np.ndarray,
    p: np.ndarray,
    k: np.ndarray,
    h_k: np.ndarray,
    bil: np.ndarray,
    dt: float,
    e: np.ndarray,
    Xpt: np.ndarray,
    Dpt: np.ndarray,
) -> tuple[np.ndarray, ...]:
    """One evaluation of the right sides of step 6 on an interval, from ``sup |Delta P| <= U``.

    Returns the new ``U`` (the smaller of the Volterra bound and the integral of ``X`` along the
    segment), ``phi``, ``a``, ``Delta g``, ``sup |X_k|`` and the envelope of ``Delta X``.
    """
    phi, a, dg, g_k = _deviation_forcing(c, lengths, p, U, k, h_k)
    ek = e[:, :, None]
    x_k = ek * (bil + dt * g_k)  # sup |X_k| on the interval
    den = (1.0 - e[:, 0] * a * dt)[:, None, None]
    xbar = np.where(den > 0, ek * (Xpt + dt * (a[:, None, None] * x_k + dg)), np.inf)
    xbar = xbar / np.where(den > 0, den, 1.0)
    volterra = e * (Dpt + dt * phi)
    along = np.einsum("kba,b->ka", x_k + xbar, lengths)
    return np.minimum(volterra, along), phi, a, dg, x_k, xbar


def _envelopes(
    var: Variations,
    norms: dict[str, np.ndarray],
    c: _Constants,
    times: np.ndarray,
    lengths: np.ndarray,
    size: float,
) -> tuple[np.ndarray, ...]:
    """Step 6 for one pair of block lengths: ``q``, ``Lambda``, ``K``, ``floor``, ``D`` and the
    bound of ``|Delta X|`` (bilinear, per block pair).

    Shapes (K, T, b), (K, T, b), (K, T, b, b), (K, T), (K, T, b), (K, T, b, b); infinite where a
    check failed.
    """
    count, T, b = norms["P"].shape
    kernel = norms["kernel"]
    beta = 0.5 * c.delta_j * np.linalg.norm(var.h, axis=1)
    dts = np.diff(times)
    D0 = c.dp0 * lengths[0]
    X0 = np.zeros((b, b))
    X0[0, 0] = c.dx0 * lengths[0]
    Dpt = np.zeros((count, T, b))
    Xpt = np.zeros((count, T, b, b))
    cD = np.zeros((count, max(T - 1, 1), b))
    cX = np.zeros((count, max(T - 1, 1), b, b))
    k, h_k = norms["K"], np.linalg.norm(var.h, axis=1)
    with np.errstate(over="ignore", invalid="ignore"):
        for j in range(T):
            # |Phi_k(t_j, t_m)| for m = 0..j (Phi_k(t_j, 0) = Phi_k(t_j)).
            kern = kernel[:, j, : j + 1]
            Xpt[:, j] = kern[:, :1, None] * X0 + np.einsum("km,kmba->kba", kern[:, 1:], cX[:, :j])
            Dpt[:, j] = np.minimum(
                kern[:, :1] * D0 + np.einsum("km,kmb->kb", kern[:, 1:], cD[:, :j]),
                np.einsum("kba,b->ka", norms["bil"][:, j] + Xpt[:, j], lengths),
            )
            if j == T - 1:
                break
            dt, e = dts[j], np.exp(beta * dts[j])[:, None]
            p = e * (norms["P"][:, j] + dt * k / c.j_min)

            args = (c, lengths, p, k, h_k, norms["bil"][:, j], dt, e, Xpt[:, j], Dpt[:, j])
            U = e * Dpt[:, j]
            for _ in range(_ITERATIONS):
                new = _sweep(U, *args)[0]
                done = np.all(new <= U * (1 + _SETTLED))
                U = new
                if done:
                    break
            # Inflated past the fixed point (the iteration rises to it from below, settled to
            # _SETTLED): the check below then holds with a margin, or the bound is refused.
            U = U * (1 + 10 * _SETTLED) + 1e-300
            _, phi, a, dg, x_k, xbar = _sweep(U, *args)
            xbar = xbar * (1 + 10 * _SETTLED) + 1e-300
            ek = e[:, :, None]
            # The checks of step 6 with the inflated envelopes (strict inequalities).
            rhs_x = ek * (Xpt[:, j] + dt * (a[:, None, None] * (x_k + xbar) + dg))
            rhs_d = np.minimum(
                e * (Dpt[:, j] + dt * phi), np.einsum("kba,b->ka", x_k + xbar, lengths)
            )
            ok = np.all(rhs_d < U, axis=1) & np.all(rhs_x < xbar, axis=(1, 2))
            cD[:, j] = np.where(ok[:, None], e * dt * phi, np.inf)
            cX[:, j] = np.where(
                ok[:, None, None], ek * dt * (a[:, None, None] * (x_k + xbar) + dg), np.inf
            )
    q = norms["P"] + Dpt
    theta = q @ lengths
    lam = np.minimum(norms["df"] + size * (theta[..., None] * q + Dpt), size * q)
    sym = 0.5 * (Xpt + np.swapaxes(Xpt, -1, -2))
    K = norms["quad"] + sym
    floor = norms["smin"] - Dpt[..., 0]
    out = (q, lam, K, floor, Dpt, Xpt)
    return tuple(np.where(np.isnan(x), np.inf, x) for x in out)


def _world_inputs(
    body: RigidBody, Ro: np.ndarray, tangents: np.ndarray, offsets: np.ndarray, has_rate: bool
) -> tuple[np.ndarray, ...]:
    """Initial data of step 1 for every (orientation, rate) pair, world-frame rates."""
    Kx, Kd = len(tangents), len(offsets)
    J = body.inertia
    xi = np.repeat(tangents, Kd, 0)
    R0 = Ro @ so3._exp(xi)
    w = np.tile(offsets, (Kx, 1)) + body.omega
    G = R0 @ J @ np.swapaxes(R0, 1, 2)
    h = np.einsum("kij,kj->ki", G, w)
    Pxi = Ro @ so3.right_jacobian(-xi)
    Kxi = (G @ so3._hat(w) - so3._hat(h)) @ Pxi
    X0 = _initial_second_variation(Ro, xi)
    # C(u) = [hat(P0 u), G] per column u: (K, u, 3, 3).
    C = _commutator(np.swapaxes(Pxi, 1, 2), G[:, None])
    # DK_xixi[u, v] = ([hat(X0[u, v]), G] + [hat(P0 v), C(u)]) w.
    first = _commutator(np.moveaxis(X0, 1, -1), G[:, None, None])  # (K, u, v, 3, 3)
    second = _commutator(np.swapaxes(Pxi, 1, 2)[:, None, :, :], C[:, :, None])
    DKxx = np.einsum("kuvij,kj->kiuv", first + second, w)
    n = 6 if has_rate else 3
    P0 = np.zeros((len(xi), 3, n))
    P0[:, :, :3] = Pxi
    Kmat = np.zeros((len(xi), 3, n))
    Kmat[:, :, :3] = Kxi
    X0n = np.zeros((len(xi), 3, n, n))
    X0n[:, :, :3, :3] = X0
    DK = np.zeros((len(xi), 3, n, n))
    DK[:, :, :3, :3] = DKxx
    if has_rate:
        Kmat[:, :, 3:] = G
        DK[:, :, :3, 3:] = np.transpose(C, (0, 2, 1, 3))  # DK[i, u, j] = (C(u) e_j)_i
        DK[:, :, 3:, :3] = np.swapaxes(DK[:, :, :3, 3:], 2, 3)
    return R0, h, Kmat, P0, X0n, DK


def _single_ball(bounds: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
    """One block's ``(q, Lambda, K, floor)`` (K, T, 1[, 1]) as the two-block layout of
    :class:`~rgocp.reach.product_pad.SegmentBounds` (an empty second block)."""
    q, lam, K, floor = bounds
    zero = np.zeros((*q.shape[:2], 1))
    return (
        np.concatenate([q, zero], -1),
        np.concatenate([lam, zero], -1),
        np.pad(K, ((0, 0), (0, 0), (0, 1), (0, 1))),
        floor,
    )


def rate_variations(
    body: RigidBody, rates: np.ndarray, times: np.ndarray, grasp_point: np.ndarray
) -> tuple[Variations, _Constants, np.ndarray]:
    """The motions from the identity at body ``rates`` and their rate-only envelopes' inputs.

    Parameters
    ----------
    body : RigidBody
    rates : ndarray, shape (K, 3)
        Initial body rates, rad/s.
    times : ndarray, shape (T,)
    grasp_point : ndarray, shape (3,)
        Body-frame grasp point, m.

    Returns
    -------
    Variations, _Constants, ndarray
        :func:`sample_variations` of the ``K`` motions (orientation fixed at the identity, so
        only the rate block varies), the constants of the rate-only deviation forcing, and
        :func:`_block_norms` of the rate block.
    """
    K, J = len(rates), body.inertia
    moments = body.principal_moments
    j_min, j_max = float(moments.min()), float(moments.max())
    var = sample_variations(
        J,
        np.broadcast_to(np.eye(3), (K, 3, 3)).copy(),
        rates @ J.T,
        np.broadcast_to(J, (K, 3, 3)).copy(),
        np.zeros((K, 3, 3)),
        np.zeros((K, 3, 3, 3)),
        np.zeros((K, 3, 3, 3)),
        times,
    )
    c = _Constants(
        j_min, 1.0 / j_min - 1.0 / j_max, np.zeros((1, 1)), np.zeros((1, 1, 1)), np.zeros(1), 0.0
    )
    norms = _block_norms(var, [slice(0, 3)], float(np.linalg.norm(grasp_point)), grasp_point)
    return var, c, norms


def _body_frame_pad(
    body: RigidBody,
    offsets: np.ndarray,
    times: np.ndarray,
    grasp_point: np.ndarray,
    radii: tuple[float, float],
    chords: tuple[float, float],
    covering: tuple[float, float],
    boundary: tuple[np.ndarray, np.ndarray],
    points: np.ndarray,
    curved: np.ndarray | None = None,
    read_at: np.ndarray | None = None,
    rate_bound: np.ndarray | None = None,
) -> ClosedFormPad:
    """Step 8: the rate pad of the ``d``-only motions plus the exact cap's orientation pad.

    Arguments as in :func:`local_pad` (body-frame rates, ``omega_radius > 0``).
    """
    rho, wr = radii
    size = float(np.linalg.norm(grasp_point))
    Kd = len(offsets)
    read = np.arange(len(times)) if read_at is None else np.asarray(read_at)
    T = len(read)
    var, c, norms = rate_variations(body, offsets + body.omega, times, grasp_point)
    # (a)'s boundary case also from the exact second-order term at dense evaluation points
    # (rgocp.reach.rate_curvature, computed by the caller), where smaller than the norm bound.
    curved = np.full(len(times), np.inf) if curved is None else np.asarray(curved, float)
    cache: dict[float, tuple[np.ndarray, ...]] = {}

    def rate_segment(lengths: np.ndarray, i: int) -> SegmentBounds:
        key = float(lengths[0])
        if key not in cache:
            cache[key] = _single_ball(_envelopes(var, norms, c, times, lengths[:1], size)[:4])
        q, lam, K, floor = cache[key]
        return SegmentBounds(K[:, i], q[:, i], lam[:, i], floor[:, i])

    # (b): the exact cap's constants, the same at every orientation sample and every u.
    Kx = len(boundary[0])
    cap = SegmentBounds(
        np.broadcast_to(np.array([[cap_curvature(rho), 0.0], [0.0, 0.0]]), (Kx, 2, 2)),
        np.broadcast_to(np.array([1.0, 0.0]), (Kx, 2)),
        np.broadcast_to(np.array([size, 0.0]), (Kx, 2)),
        np.full(Kx, np.sinc(rho / (2 * np.pi))),
    )
    orientation = worst_case(
        lambda _lengths: cap,
        boundary[0],
        np.zeros(Kx, bool),
        has_rate=False,
        radii=(rho, 1.0),
        chords=(chords[0], 0.0),
        covering=(covering[0], 0.0),
        size=size,
    )
    pad2, pad1, grad_term, curv_term, rate2, rate1 = (np.empty(T) for _ in range(6))
    rank_two = np.zeros(T, bool)
    for n, i in enumerate(read):
        rate = worst_case(
            lambda lengths, i=i: rate_segment(lengths, i),
            boundary[1],
            np.zeros(Kd, bool),
            has_rate=False,
            radii=(wr, 1.0),
            chords=(chords[1], 0.0),
            covering=(covering[1], 0.0),
            size=size,
            boundary_miss=float(curved[i]),
        )
        # (a)'s second bound (rgocp.reach.refined_rates), where smaller, with either order
        # (fmin: a NaN of one bound is no certificate, the other one still is).
        other = np.inf if rate_bound is None else float(rate_bound[n])
        rate2[n], rate1[n] = np.fmin(rate.pad_second, other), np.fmin(rate.pad_first, other)
        pad2[n] = orientation.pad_second + rate2[n]
        pad1[n] = orientation.pad_first + rate1[n]
        grad_term[n] = orientation.gradient_term + rate.gradient_term
        curv_term[n] = orientation.curvature_term + rate.curvature_term
        rank_two[n] = orientation.rank_two and rate.rank_two
    return ClosedFormPad(
        points,
        np.full((T, 3), np.nan),
        np.where(np.isnan(pad2), np.inf, pad2),
        np.where(np.isnan(pad1), np.inf, pad1),
        grad_term,
        curv_term,
        np.full(T, orientation.lipschitz),
        np.full(T, orientation.hessian),
        rank_two,
        rate2,
        rate1,
    )


def local_pad(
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
    points: np.ndarray,
    rate_boundary_miss: np.ndarray | None = None,
    read_at: np.ndarray | None = None,
    rate_pad_bound: np.ndarray | None = None,
) -> ClosedFormPad:
    """Certified second- and first-order pads that follow each sample's motion.

    Derivation in the module docstring (steps 1 to 8), the pad itself by
    :func:`~rgocp.reach.product_pad.worst_case`. Infinite where a Volterra check failed.

    Parameters
    ----------
    body : RigidBody
        Torque-free, any inertia; with body-frame rates ``omega_radius > 0``.
    orientation_center : ndarray, shape (3, 3)
        ``Ro``.
    tangents : ndarray, shape (Kx, 3)
        Orientation samples, rad.
    offsets : ndarray, shape (Kd, 3)
        Rate cover, rad/s (one zero row without rate uncertainty).
    times : ndarray, shape (T,)
        s, from 0.
    grasp_point : ndarray, shape (3,)
        Body frame, m.
    radii, chords, covering : (float, float)
        As in :func:`~rgocp.reach.axisymmetric.closed_form_pad`.
    boundary : (ndarray of bool, ndarray of bool)
        Samples (Kx,) and rate points (Kd,) on their spheres.
    points : ndarray, shape (Kx Kd, T, 3)
        Grasp positions of the samples relative to the centre (orientation-major), m.
    rate_boundary_miss : ndarray, shape (T,), optional
        Body-frame rates: step 8 (a)'s boundary case by
        :func:`rgocp.reach.rate_curvature.boundary_case`, taken where smaller than the norm
        bound (the caller computes it: that module builds on this one's envelopes).
    read_at : ndarray of int, shape (A,), optional
        Indices of ``times`` at which the pads are wanted (default all): the envelopes of step
        6 step on every interval of ``times``, the worst cases are taken at these alone.
    rate_pad_bound : ndarray, shape (A,), optional
        Body-frame rates: a second bound of step 8 (a)'s rate pad at ``read_at``
        (:func:`rgocp.reach.refined_rates.refined_rate_pad`), taken where smaller.

    Returns
    -------
    ClosedFormPad
        ``points`` as given; ``nominal`` is NaN (the caller has it); per time at ``read_at``.
    """
    Kx, Kd = len(tangents), len(offsets)
    Ro = orientation_center
    rho, wr = radii
    has_rate = wr > 0
    size = float(np.linalg.norm(grasp_point))
    moments = body.principal_moments
    j_min, j_max = float(moments.min()), float(moments.max())
    delta_j = 1.0 / j_min - 1.0 / j_max
    spread = j_max - j_min
    W = float(np.linalg.norm(body.omega)) + wr
    times = np.asarray(times, float)
    read = np.arange(len(times)) if read_at is None else np.asarray(read_at)
    T = len(read)
    on_xi, on_d = np.repeat(boundary[0], Kd), np.tile(boundary[1], Kx)

    if body.omega_frame == "body":
        return _body_frame_pad(
            body, offsets, times, grasp_point, radii, chords, covering, boundary, points,
            rate_boundary_miss, read, rate_pad_bound,
        )  # fmt: skip
    R0, h, Kmat, P0, X0, DK = _world_inputs(body, Ro, tangents, offsets, has_rate)
    var = sample_variations(body.inertia, R0, h, Kmat, P0, X0, DK, times)
    blocks = [slice(0, 3), slice(3, 6)] if has_rate else [slice(0, 3)]
    b = len(blocks)
    dk = np.array([[2.5 * spread * W, spread], [spread, 0.0]])[:b, :b]
    dk3 = np.zeros((2, 2, 2))
    dk3[0, 0, 0] = (7.0 + np.exp(rho) / 3.0) * spread * W
    dk3[0, 0, 1] = dk3[0, 1, 0] = dk3[1, 0, 0] = 2.5 * spread
    c = _Constants(j_min, delta_j, dk, dk3[:b, :b, :b], np.eye(b)[0] * 0.5, np.exp(rho) / 3)
    norms = _block_norms(var, blocks, size, grasp_point)
    # A positive separation gain l(t) (attitude_bounds, step 5) makes every |P_xi v| at
    # least l(t) sigma_min(J_l(xi)) |v| >= l(t) sinc(rho / 2) |v| on the whole ball (same
    # rate offset): a second certificate of the rank-two case, where Weyl's is too weak.
    separation = separation_gain(moments, W, times, "world") * np.sinc(rho / (2 * np.pi))
    cache: dict[tuple[float, float], SegmentBounds] = {}

    def bounds(lengths: np.ndarray) -> tuple[np.ndarray, ...]:
        key = (float(lengths[0]), float(lengths[1]))
        if key not in cache:
            q, lam, K, floor = _envelopes(var, norms, c, times, lengths[:b], size)[:4]
            floor = np.maximum(floor, separation)
            cache[key] = (q, lam, K, floor) if has_rate else _single_ball((q, lam, K, floor))
        return cache[key]

    pad2, pad1, grad_term, curv_term, lip, hess = (np.empty(T) for _ in range(6))
    rank_two = np.zeros(T, bool)
    for n, i in enumerate(read):

        def segment(lengths: np.ndarray, i: int = i) -> SegmentBounds:
            q, lam, K, floor = bounds(lengths)
            return SegmentBounds(K[:, i], q[:, i], lam[:, i], floor[:, i])

        out = worst_case(
            segment,
            on_xi,
            on_d,
            has_rate=has_rate,
            radii=(rho, wr),
            chords=chords,
            covering=covering,
            size=size,
        )
        pad2[n], grad_term[n], curv_term[n], pad1[n] = out[:4]
        lip[n], hess[n], rank_two[n] = out.lipschitz, out.hessian, out.rank_two
    return ClosedFormPad(
        points, np.full((T, 3), np.nan), pad2, pad1, grad_term, curv_term, lip, hess, rank_two
    )
