r"""The boundary case of the orientation pad from the exact second-order term along each sample.

The boundary case of :mod:`~rgocp.reach.lifted` (its step 5) bounds how far the best boundary
sample falls short of ``sup a.f`` by ``(L_f / rho + H) c_b^2 / 2``: a norm bound of the
gradient term and a norm bound of the Hessian over the whole ball, added. On the paper's target
that is 8.0 mm (with ``K_q`` in ``H``) where the bare hull misses the truth by 1.9 mm. Along
the sphere the two terms are one vector, the second derivative of the grasp point along a
great circle of the orientation sphere, ``D^2 f[u, u] - Df x / rho^2``, and on the paper's
samples its norm is 7.0
m/rad^2 against ``L_f / rho + H = 20.7``. This module computes that vector exactly at every
boundary sample (the second variation integrated along the sample's motion) and bounds only its
change over the cell, a term of third order in the cell size. With the rate known exactly in
the world frame and the inertia exact (the only case it is used for).

Derivation (norms Euclidean, operator norms for matrices and multilinear maps on unit vectors;
``f(x) = R(t; x) r`` the grasp point relative to the centre, ``x = xi`` the orientation tangent,
``|x| <= rho``; ``d_v R = hat(P v) R``, ``X[u, v] = d_u (P v)``, ``Y[w, u, v] = d_w X[u, v]``):

1. **Derivatives of f.** ``Df v = P v x f``, ``D^2 f[u, v] = X[u, v] x f + P v x (P u x f)`` and
   ``D^3 f[w, u, v] = Y x f + X[u, v] x (P w x f) + X[w, v] x (P u x f) + P v x (X[w, u] x f) +
   P v x (P u x (P w x f))``, so with ``|P| <= L_P``, ``|X| <= K_1``, ``|Y| <= K_2`` on a set,
   ``|D^3 f| <= M_3 = |r| (K_2 + 3 K_1 L_P + L_P^3)`` there; ``M_2`` denotes a bound of the
   bilinear ``|D^2 f|`` (the Gronwall ``H`` of :mod:`~rgocp.reach.lifted`, step 3, is one:
   ``|r| K_1 + L_P L_f`` with bilinear ``K_1``).
2. **A bound of the third variation** (:func:`third_variation_bound`; the notation of
   :mod:`~rgocp.reach.attitude_bounds`, steps 7 to 9: ``A = N hat(h)``, ``k v = d_v h``,
   ``beta = delta_J h_max / 2``, ``k_1 = (J_max - J_min) omega_max``, ``L_1``, ``K_1``).
   Differentiating ``X' = A X + g[u, v]`` (its step 9) along ``w``:
   ``Y' = A Y + (d_w A) X[u, v] + d_w g[u, v]``, with ``d_w N = [hat(P w), N]`` (symmetric, of
   norm ``<= delta_J L_1`` and spread at most twice that), ``d_w A = [hat(P w), N] hat(h) + N
   hat(k w)``, ``|d_w A| <= delta_J L_1 h_max + k_1 / J_min``, and, term by term of ``g``,

   - ``d_w [hat(P u), N] = [hat(X[w, u]), N] + [hat(P u), d_w N]``: ``<= delta_J K_1 +
     2 delta_J L_1^2``, times ``|h x P v + k v| <= h_max L_1 + k_1``;
   - ``[hat(P u), N] (k w x P v + h x X[w, v] + d_w (k v))``: ``<= delta_J L_1 (k_1 L_1 +
     h_max K_1 + 2.5 k_1)``;
   - ``d_w [N (k u x P v)]``: ``<= delta_J L_1^2 k_1 + (2.5 k_1 L_1 + k_1 K_1) / J_min``;
   - ``d_w [N d_u (k v)]``: ``<= 2.5 delta_J L_1 k_1 + k_3 / J_min``, ``k_3 = (7 + e^rho / 3)
     k_1`` the third derivatives of ``h`` (:mod:`~rgocp.reach.local_bounds`, step 2).

   The logarithmic norm of ``A`` is at most ``beta`` (its step 8), so ``|Y|' <= beta |Y| +
   g_3(t)`` with ``g_3`` the sum above plus ``|d_w A| K_1``, increasing in ``t`` (``L_1``, ``K_1``
   are), and ``|Y(0)| = |d_w d_u (J_l v)| <= e^rho / 3``. Hence
   ``|Y(t)| <= K_2(t) = (e^rho / 3) e^{beta t} + int_0^t e^{beta (t - s)} g_3(s) ds``, by an
   upper sum (``g_3`` at each grid interval's right end, the exponential integrated exactly).
   On the cell of a sample (``|y - x_k| <= ell``, convex: the segment from ``x_k`` to ``y``
   lies in it) the same argument holds with ``L_1`` and ``K_1`` in ``g_3`` replaced by bounds
   of ``|P(y)|`` and ``|X(y)|`` there. On a grid interval ``I_m = [t_m, t_{m+1}]`` the
   sample's own values are bounded by its computed values at both ends carried by steps 8
   and 9 of :mod:`~rgocp.reach.attitude_bounds` along its motion, forward from ``t_m`` and
   backward from ``t_{m+1}`` (``-A`` has the same bound ``beta`` of its logarithmic norm: the
   part ``j hat(h)`` is skew, the rest of norm ``<= beta``): at ``s`` from ``t_m``,
   ``|P_k| <= min(e^{beta s} (a + s c), e^{beta (dt - s)} (b + (dt - s) c))``, ``a``, ``b``
   the computed ``|P_k|`` at the ends, ``c = k_1 / J_min``; over the interval ``p_m = e^{beta
   dt} min(a + dt c, (a + b + dt c) / 2)`` (the smaller of the two is at most their mean).
   The same for ``|X_k|`` with ``c = g``, the forcing of step 9 there at ``|P| <= p_m``:
   ``x_m``.

   a. *The global constants on the cell*: ``|P(y)| <= p_m + ell K_1``, ``|X(y)| <= min(K_1,
      x_m + ell K_2)`` (mean value inequalities on the segment, ``K_2`` the global bound
      above), and the upper sum as above.
   b. *The cell's own envelope*: let ``V(t) = max over the cell of |Y(y, t)|`` (continuous:
      ``Y`` is continuous on the compact cell times ``I_m``). On each of :data:`_SUBSTEPS`
      equal parts ``[s_0, s_1]`` of ``I_m`` (below, ``I_m`` stands for the part and ``p_m``,
      ``x_m`` for the two-ended bounds at ``s_1`` forward and ``s_0`` backward, capped by the
      interval's). By the mean value inequality at
      the same time, ``|X(y, t)| <= x_m + ell V(t)`` and ``|P(y, t)| <= p_m + ell |X|``, each
      also capped by 2a's value, so for every ``y`` in the cell ``|Y(y)|' <= beta |Y(y)| +
      G(V(t))``, ``G(U) = g_3`` at those bounds with ``V <= U``, non-decreasing in ``U`` (every
      term of ``g_3`` is increasing in ``L`` and ``K``) and at most 2a's forcing ``G_a``.
      Given ``V(t_m) <= V_m`` (``V_0 = e^rho / 3``), a ``U`` with ``e_m V_m + w_m G(U) < U``
      (``e_m = e^{beta dt}``, ``w_m = (e^{beta dt} - 1) / beta``) bounds ``V`` on ``I_m``:
      ``V(t_m) < U``, and at a first time ``tau`` with ``V(tau) = U`` the comparison on
      ``[t_m, tau]``, where ``V <= U``, gives ``V(tau) <= e_m V_m + w_m G(U) < U``. Then
      ``V_{m+1} = e_m V_m + w_m G(U)``. ``U`` is found by the iteration ``U <- e_m V_m +
      w_m G(U)`` from ``U = e_m V_m`` (below every fixed point; non-decreasing, bounded by
      ``e_m V_m + w_m G_a``: it rises to the least fixed point; stopped where it moves by
      less than :data:`_SETTLED` relative), inflated by ten times that and checked; where
      the check fails ``U = (e_m V_m + w_m G_a) (1 + 10 settle)`` passes (``G <= G_a``).
      The coupling ``ell V`` is what 2a pays
      for with the global ``K_2``: on a world rate of 0.3 rad/s over 30 s (250 boundary
      samples, ``lifted_tube``'s constants) the cell's ``K_2`` at 30 s is 447, against 1341
      by 2a with one-ended bounds on whole intervals (this module before 2b) and 2774
      globally; 528 by 2b with one-ended bounds on whole intervals.

   The smallest of the global ``K_2``, 2a and 2b is used; with it, ``|X| <= min(K_1, |X_k| +
   ell K_2)`` and ``|P| <= min(L_P, |P_k| + ell |X|)`` on the cell in step 5.
3. **The maximiser on the sphere.** For a unit ``a`` let ``x*`` maximise ``phi = a.f`` over the
   ball and suppose ``|x*| = rho`` (the interior case is step 6 of :mod:`~rgocp.reach.lifted`,
   unchanged). Let ``x_k`` be a boundary sample within the covering chord ``c_b`` of ``x*``,
   ``gamma`` the unit-speed great circle of the sphere from ``x_k`` (``s = 0``) through ``x*``
   (``s = s* <= ell = 2 rho asin(c_b / (2 rho))``, the arc of the chord), ``u_0 = gamma'(0)``
   (a unit tangent at ``x_k``) and ``psi(s) = phi(gamma(s))``. The circle lies in the ball and
   passes through ``x*`` inside its parameter range, so ``psi`` has an interior maximum there:
   ``psi'(s*) = 0``, and integrating by parts,
   ``psi(s*) - psi(0) = -int_0^{s*} s psi''(s) ds``.
4. **The exact second-order term.** ``gamma'' = -gamma / rho^2``, so
   ``psi''(s) = a.g''(s)`` with ``g'' = D^2 f(gamma)[gamma', gamma'] - Df(gamma) gamma / rho^2``,
   and at ``s = 0``: ``|psi''(0)| <= G_2,k = max over unit tangents u of |D^2 f_k[u, u] -
   Df_k x_k / rho^2|``, ``Df_k``, ``D^2 f_k`` from the motion, ``P`` and ``X`` integrated
   along the sample (:func:`~rgocp.reach.local_bounds.sample_variations`). With ``u = cos(t)
   e_1 + sin(t) e_2`` (``e_1``, ``e_2`` a tangent frame) ``Q(u) = D^2 f_k[u, u] - Df_k x_k /
   rho^2 = A + B cos(2 t) + C sin(2 t)`` (``A``, ``B``, ``C`` from the three values of the
   symmetric form on the frame); ``|Q|^2`` is evaluated on :data:`TANGENT_DIRECTIONS` phases
   ``2 t`` of a full turn, every phase is within ``pi / m`` of one of them, and ``|B dc + C
   ds| <= sqrt(|B|^2 + |C|^2) |(dc, ds)|`` with ``|(dc, ds)| <= pi / m``: the grid's maximum
   plus ``sqrt(|B|^2 + |C|^2) pi / m``. ``B_k = |r| (|X_k| + |P_k|^2)`` denotes the bilinear
   bound of ``D^2 f_k``.
5. **Its change along the arc.** ``gamma(s) - x_k`` is at most ``s`` long; with
   ``|Df(y) - Df_k| <= M_2 |y - x_k|`` and ``|D^2 f(y) - D^2 f_k| <= M_3 |y - x_k|`` (the
   segment lies in the ball), splitting ``g''(s) - g''(0)`` into the changes of ``D^2 f``,
   of the tangent in ``D^2 f_k[., .]``, of ``Df`` and of ``gamma`` in ``Df_k gamma``,
   ``|g''(s) - g''(0)| <= s G_3,k``, ``G_3,k = M_3 + (2 C_k + 2 B_k ell / rho + M_2) / rho +
   |Df_k| / rho^2``: with ``S = D^2 f_k`` (symmetric), ``x_hat = x_k / rho`` and the tangent
   ``u_s = cos(s / rho) u_0 - sin(s / rho) x_hat``, ``S[u_s, u_s] - S[u_0, u_0] =
   -sin^2 S[u_0, u_0] - sin(2 s / rho) S[x_hat, u_0] + sin^2 S[x_hat, x_hat]``, at most
   ``(s / rho)^2 2 B_k + 2 (s / rho) C_k``, ``C_k`` the norm of the computed mixed form ``u ->
   S[x_hat, u]`` on the tangent plane (exact, a 3 x 2 matrix), and ``s <= ell``. The constants
   are those of the cell ``|y - x_k| <= ell`` (mean value inequalities on the segment from
   ``x_k``): ``|X| <= min(K_1, |X_k| + ell K_2)``, ``|P| <= min(L_P, |P_k| + ell |X|)``,
   ``M_3`` of step 1 with these, and ``M_2 <= min(M_2, B_k + ell M_3)``.
6. **The boundary miss.** By steps 3 to 5,
   ``phi(x*) - phi(x_k) <= int_0^{s*} s (G_2,k + s G_3,k) ds <= G_2,k ell^2 / 2 + G_3,k
   ell^3 / 3``. ``x_k`` is unknown: the largest value over the boundary samples bounds the
   boundary case uniformly in ``a``. It replaces ``(L_f / rho + H) c_b^2 / 2`` where smaller
   (both are bounds of the same case).
7. **Each sample's own cell and the change at each distance** (:func:`cell_arcs`,
   :func:`arc_deviation`; used where smaller than step 6, per sample and time). Step 5 takes
   every constant at the cell's full arc ``ell`` and the change of ``g''`` as ``s G_3,k``; the
   integrand of step 6 weighs the change at arc ``s`` by ``s``, so its size near ``s = 0``
   matters as much as at ``ell``.

   a. *The cell's arc.* ``x_k`` is taken as the boundary sample nearest to ``x*``, which is
      within ``ell`` of it (the covering chord) and within ``ell_k`` of it, ``ell_k = rho``
      times the largest angle between ``x_k / rho`` and the outward normal of a facet of the
      samples' directions' convex hull with ``x_k`` as a vertex: those normals are the
      vertices of ``x_k``'s spherical Voronoi cell, and the cell lies within its largest
      vertex angle of ``x_k`` (the cone argument of
      :func:`~rgocp.geometry.covers.covering_angle`, applied to one cell). So ``s* <=
      min(ell, ell_k)`` (no claim where the hull is degenerate or leaves out the origin).
   b. *Constants at a distance.* A point ``y`` of the segment from ``x_k`` at distance
      ``tau <= ell`` lies in the cell of step 5, so ``|X(y)| <= x(tau) = min(K_1, |X_k| + tau
      K_2)``, ``|P(y)| <= p(tau) = min(L_P, |P_k| + tau x(tau))`` (``K_2`` the cell's) and
      ``|D^3 f(y)| <= M_3(tau) = |r| (K_2 + 3 x(tau) p(tau) + p(tau)^3)``, non-decreasing in
      ``tau``; so ``|D^2 f(y) - S| <= I_3(tau) = min(int_0^tau M_3, M_2 + B_k)``.
   c. *The change of ``g''``* at arc ``s`` (``a = s / rho <= pi / 2``, ``w = gamma(s) - x_k =
      rho ((cos a - 1) x_hat + sin a u_0)``, ``|w| <= s``), term by term as in step 5:

      - ``D^2 f(gamma(s)) - S`` on ``u_s``: at most ``I_3(s)``;
      - the tangent's turn in ``S``: ``2 B_k a^2 + 2 C_k a`` (step 5);
      - ``(Df(gamma(s)) - Df_k) gamma(s) / rho^2 = int_0^1 D^2 f(x_k + theta w)[w, gamma(s)]
        d theta / rho^2``: with ``D^2 f = S + (D^2 f - S)``, ``S[w, gamma(s)] / rho^2 = sin a
        (2 cos a - 1) S[x_hat, u_0] + (cos a - 1) cos a S[x_hat, x_hat] + sin^2 a S[u_0,
        u_0]``, at most ``C_k a + 1.5 B_k a^2`` (``|2 cos a - 1| <= 1`` for ``a <= pi / 2``),
        and the rest at most ``(|w| / rho) int_0^1 I_3(theta |w|) d theta <= J_3(s) / rho``,
        ``J_3(s) = int_0^s I_3``; also at most ``(B_k a + J_3(s) / rho)`` and ``M_2 a``
        (step 5's norms): the smallest of the three;
      - ``Df_k w / rho^2``: at most ``(s |Df_k|_T + s a |Df_k x_hat| / 2) / rho^2`` with
        ``|Df_k|_T`` the norm of ``Df_k`` on the tangent plane at ``x_k`` (``sin a <= a``,
        ``1 - cos a <= a^2 / 2``), or ``s |Df_k| / rho^2``.

      Their sum ``E_k(s)`` bounds ``|g''(s) - g''(0)|`` and is non-decreasing in ``s`` (each
      term is: minima of non-decreasing functions).
   d. *The miss.* ``phi(x*) - phi(x_k) <= int_0^{ell'} s (G_2,k + E_k(s)) ds`` with ``ell'
      = min(ell, ell_k)``: ``G_2,k ell'^2 / 2`` plus an upper sum of the increasing ``s
      E_k(s)`` (and of ``M_3``, ``I_3`` inside it) on :data:`_ARC_PARTS` equal parts, each
      part's integrand taken at its right end, so a bound, not an approximation. The
      smaller of this and step 6 is each sample's miss.

   Measured on ``world, rho 0.5`` (250 boundary samples, 30 s; ``python -m rgocp.bench
   hard``): boundary case 24.4 -> 20.8 mm (remainder 13.7 -> 10.3, the exact term 10.8 ->
   10.7 from the cells' own arcs). What is left of the remainder there: the cell's ``K_2``
   (4.4 mm), ``3 |X| |P|`` (2.1), the tangent's turn (1.0), the chord term (0.9), the
   gradient term (0.6), ``|P|^3`` (0.8).
8. **The sample's quadratic model along the whole arc** (:func:`model_curvature`,
   :func:`model_remainder`; used where smaller than step 7, per sample and time). The turn,
   gradient and chord terms of step 7 are norms of parts of one computed vector. Let
   ``f_2(y) = f_k + Df_k (y - x_k) + S[y - x_k, y - x_k] / 2`` be the sample's exact
   quadratic model and ``g_2(s) = f_2(gamma(s))`` along the circle of step 3 (``gamma' =
   u_s``, ``gamma'' = -gamma / rho^2``):

   a. ``g_2''(s) = -Df_k gamma(s) / rho^2 + S[u_s, u_s] - S[w, gamma(s)] / rho^2``, and
      with ``gamma = rho (cos a x_hat + sin a u_0)``, ``u_s = cos a u_0 - sin a x_hat``,
      ``w = rho ((cos a - 1) x_hat + sin a u_0)``, ``a = s / rho``:
      ``g_2'' = -(cos a Df_k x_hat + sin a Df_k u_0) / rho + cos 2a S[u_0, u_0] + sin a (1 -
      4 cos a) S[u_0, x_hat] + (sin^2 a + cos a - cos^2 a) S[x_hat, x_hat]``, at ``a = 0``
      step 4's ``Q(u_0)``. With ``u_0 = cos(theta) e_1 + sin(theta) e_2`` it is a
      trigonometric polynomial of degree 2 in ``theta`` whose five vector coefficients are
      computed from ``S[e_i, e_j]`` and ``Df_k e_i`` (exact, at the sample).
   b. ``g'' - g_2'' = (D^2 f(gamma) - S)[u_s, u_s] - (Df(gamma) - Df_k - S[w, .]) gamma /
      rho^2``; by step 7b the first is at most ``I_3(s)``, the second ``int_0^1 (D^2 f(x_k +
      theta w) - S)[w, gamma] d theta / rho^2``, at most ``J_3(s) / rho`` and ``(M_2 + B_k)
      a``. So ``|g''(s)| <= |g_2''(s; u_0)| + I_3(s) + min(J_3(s) / rho, (M_2 + B_k) a)``,
      and by step 3 the miss is at most ``max over u_0 of int_0^{ell'} s |g_2''(s; u_0)| ds``
      plus ``int_0^{ell'} s (I_3 + min(J_3 / rho, (M_2 + B_k) s / rho)) ds`` (an upper sum,
      as in 7d).
   c. *Along the arc.* ``|d g_2'' / ds| <= L_s = ((a |Df_k x_hat| + |Df_k|_T) / rho + 9 a B_k
      + (3 + 8 a^2) C_k) / rho`` on ``[0, ell']`` (``a = ell' / rho``; term by term of 8a's
      derivative: ``|2 sin 2a| <= 4 a``, ``|cos a - 4 cos 2a| <= 3 + 8 a^2``, ``|2 sin 2a -
      sin a| <= 5 a``), so on each of :data:`_MODEL_PARTS` equal parts ``|g_2''(s)|`` is at
      most the mean of its values at the part's ends plus ``L_s`` times half the part, and
      ``int s ds`` over the part is exact: a weighted sum of ``|g_2''|`` at the ends.
   d. *Over the tangent circle.* That sum ``F(theta)`` is evaluated on
      :data:`_MODEL_PHASES` phases; ``|d g_2'' / d theta| <= L_theta = |(D, E)| + 2 |(B,
      C)|`` and ``|d^2 g_2'' / d theta^2| <= |(D, E)| + 4 |(B, C)|`` (``(D, E)``, ``(B, C)``
      the coefficients of the first and second harmonics, ``|(D, E)| = sqrt(|D|^2 +
      |E|^2)``). Every phase is within ``pi / m`` of the grid, so ``max F`` is at most the
      grid's maximum plus ``pi / m`` times the weighted ``L_theta``; or, where no ``g_2''``
      of the sum vanishes on the circle (its grid minimum less ``pi / m L_theta`` is
      positive, so ``F`` is smooth), plus ``(pi / m)^2 / 2`` times the weighted ``|d^2 g_2''
      / d theta^2|``, which bounds ``-F''`` (for ``V != 0``, ``-|V|'' = -(V.V'' + |V'|^2) /
      |V| + (V.V')^2 / |V|^3 <= |V''|`` by Cauchy-Schwarz): at the maximiser ``F' = 0``, the
      nearest phase is within ``pi / m`` and ``F`` there is at least ``max F - (pi / m)^2 /
      2 sup(-F'')``. The smaller is used. The integration allowance: six times step 4's (in
      8a the coefficients of the three ``S`` terms sum to at most 3 in size on ``a <= pi /
      2``, those of the two ``Df_k`` terms to at most ``sqrt 2``).

   Measured on ``world, rho 0.5`` (same command): boundary case 20.8 -> 18.6 mm (the model
   integral 10.95 mm, 10.78 by a dense quadrature, against 13.1 for step 7's exact term and
   its turn, gradient and chord terms; the remainder 7.7). With 8 parts and 32 phases the
   grid's slack is about 1 % there (18.3 mm at 32 parts and 256 phases, four times the
   cost). Steps 7 and 8 together cost about 0.3 s of CPU at 250 samples and 31 times (the
   variations' integration about 0.2 s).

The motion's integration error (DOP853, ``rtol`` :data:`RTOL`) is an allowance: every
computed ``|P|``, ``|X|`` and ``|f|`` is trusted to :data:`ALLOWANCE` absolute (the test
compares the motion with an independent ``solve_ivp`` and the variations with the same
equations at ``rtol = 1e-12``: about 3e-9 on the paper's target).
Where it fails: the variational integration fails (an error; :func:`~rgocp.reach.lifted
.lifted_tube` then keeps the Gronwall boundary case); a large cell or a long horizon make
``G_3 ell`` large next to ``G_2`` (``K_2`` grows like ``K_1`` times ``e^{beta t}``), and the
Gronwall case is then the smaller and is kept. Assumptions: exact inertia, the rate exact in
the world frame, no centre offset inside ``f`` (the centre ball adds outside).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from ..dynamics import RigidBody
from ..errors import InvalidInputError
from .local_bounds import _world_inputs, sample_variations
from .matrix_norms import largest_singular_value

__all__ = [
    "ALLOWANCE",
    "RTOL",
    "TANGENT_DIRECTIONS",
    "ArcTerms",
    "BoundaryCurvature",
    "arc_deviation",
    "boundary_curvature_miss",
    "cell_arcs",
    "third_variation_bound",
]

#: Relative tolerance of the variational integration (DOP853).
RTOL = 1e-8

#: Absolute allowance on the norms of the errors of every computed ``P``, ``X`` (rad per rad,
#: per rad^2) and of ``R r`` per unit ``|r|``: over 1000 times the error measured at
#: :data:`RTOL` on the paper's target.
ALLOWANCE = 1e-5

#: Phases ``2 theta`` of the tangent circle on which ``G_2`` is maximised (step 4).
TANGENT_DIRECTIONS = 64

#: Relative change below which the fixed-point iteration of step 2b stops (its value is then
#: inflated by ten times this and checked).
_SETTLED = 1e-6

#: Iterations of step 2b at most per interval (the check decides, not the count).
_MAX_ITERATIONS = 60

#: Parts of ``[0, ell_k]`` of the upper sums of step 7.
_ARC_PARTS = 64

#: Parts of ``[0, ell_k]`` and phases of the tangent circle of step 8's model integral.
_MODEL_PARTS = 8
_MODEL_PHASES = 32

#: Relative margin on the computed cell arcs and tangent norms of step 7 for their rounding.
_ARC_ROUNDING = 1e-9

#: Parts of every grid interval on which step 2b runs (the sample's values bounded from both
#: ends of the interval are smaller on each part than on the whole).
_SUBSTEPS = 4


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a x b`` along the last axis, broadcast (faster than ``np.cross`` on small batches)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _frame_forms(P: np.ndarray, X: np.ndarray, f: np.ndarray, unit: np.ndarray) -> dict:
    """``S = D^2 f_k`` and ``Df_k`` on a tangent frame ``(e_1, e_2, x_hat)`` at each sample
    (steps 4, 5 and 8), (K, T, 3) each."""
    helper = np.where(np.abs(unit[:, :1]) < 0.9, np.eye(3)[0], np.eye(3)[1])
    e1 = np.cross(unit, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(unit, e1)
    frame = np.stack([e1, e2, unit], axis=-1)[:, None, None]  # (K, 1, 1, 3, 3): columns
    Pe = (P @ frame[:, :, 0]).swapaxes(-1, -2)  # (K, T, 3 directions, 3)
    Xe = frame.swapaxes(-1, -2) @ X @ frame  # (K, T, i, 3, 3)
    df = _cross(Pe, f[:, :, None])  # Df e_j, (K, T, 3, 3)
    names = {0: "1", 1: "2", 2: "x"}
    forms = {"d" + names[j]: df[:, :, j] for j in range(3)}
    for i, j in ((0, 0), (1, 1), (0, 1), (0, 2), (1, 2), (2, 2)):
        forms[names[i] + names[j]] = 0.5 * (
            _cross(Xe[..., i, j] + Xe[..., j, i], f)
            + _cross(Pe[:, :, j], df[:, :, i])
            + _cross(Pe[:, :, i], df[:, :, j])
        )
    return forms


class ArcTerms(NamedTuple):
    """The per-sample quantities of step 7, (K, T) arrays unless said."""

    size: float  # |r|, m
    rho: float
    k_2: np.ndarray  # the cell's K_2
    x_k: np.ndarray  # |X_k| (bilinear, with the allowance)
    p_k: np.ndarray  # |P_k|
    k_1: np.ndarray  # (T,) K_1 on the ball
    l_p: np.ndarray  # (T,) L_P on the boundary cells
    hessian: np.ndarray  # (T,) M_2 on the boundary cells
    bilinear: np.ndarray  # B_k
    mixed: np.ndarray  # C_k
    df_tangent: np.ndarray  # |Df_k| on the tangent plane
    df_radial: np.ndarray  # |Df_k x_hat|
    df_norm: np.ndarray  # |Df_k|


class BoundaryCurvature(NamedTuple):
    """The boundary miss of step 6 and its parts, per time (m), and the per-sample constants."""

    miss: np.ndarray  # (T,) step 7's, at most step 6's max_k (G_2,k ell^2 / 2 + G_3,k ell^3 / 3)
    second_order: np.ndarray  # (T,) max_k G_2,k ell_k^2 / 2
    remainder: np.ndarray  # (T,) the largest excess of a sample's miss over that term
    curvature: np.ndarray  # (Kb, T) G_2,k, m/rad^2
    third: np.ndarray  # (Kb, T) G_3,k, m/rad^3
    arc: float  # ell, rad
    cell_third_variation: np.ndarray  # (Kb, T) the K_2 of step 5 on each sample's cell, rad^3
    cell_arcs: np.ndarray | None = None  # (Kb,) ell_k of step 7, rad (None: step 7 not run)
    arc_terms: ArcTerms | None = None  # step 7's per-sample quantities (arc_deviation)
    model_integral: np.ndarray | None = None  # (Kb, T) step 8's model_curvature at ell_k, m
    # For the per-direction pads of rgocp.reach.facet_pad: each sample's miss (the smallest
    # of steps 6 to 8, (Kb, T), m) and step 8's forms, slack and model remainder (None where
    # step 8 was not run).
    sample_miss: np.ndarray | None = None
    forms: dict | None = None
    model_slack: np.ndarray | None = None
    model_rest: np.ndarray | None = None


def third_variation_bound(
    principal_moments: np.ndarray,
    omega_max: float,
    rho: float,
    times: np.ndarray,
    first: np.ndarray,
    second: np.ndarray,
    momentum_max: float | None = None,
) -> np.ndarray:
    """``K_2(t)`` of step 2: ``|d_w d_u (P v)| <= K_2`` on the ball, world-frame rate.

    Parameters
    ----------
    principal_moments : ndarray, shape (3,)
        kg m^2.
    omega_max : float
        Bound of the initial world-frame rate's norm, rad/s.
    rho : float
        Orientation radius, rad.
    times : ndarray, shape (T,)
        Increasing, from 0, s.
    first, second : ndarray, shape (T,)
        ``L_1`` and ``K_1`` of :func:`~rgocp.reach.attitude_bounds.variation_bounds` at
        ``times`` (non-decreasing; the upper sum takes each interval's right end).
    momentum_max : float, optional
        A bound of ``|h|`` tighter than ``J_max omega_max``, kg m^2/s.

    Returns
    -------
    ndarray, shape (T,)
        rad per rad^3.
    """
    times = np.asarray(times, float)
    c = _constants(principal_moments, omega_max, rho, momentum_max)
    # L_1 and K_1 at the right end of each interval bound them on it (both non-decreasing).
    L = np.maximum.accumulate(np.asarray(first, float))[1:]
    K = np.maximum.accumulate(np.asarray(second, float))[1:]
    return _upper_sum(times, c, np.exp(rho) / 3.0, _third_forcing(L, K, c))


class _Constants(NamedTuple):
    j_min: float
    delta_j: float
    h: float  # bound of |h|, kg m^2/s
    k_1: float
    k_3: float
    beta: float


def _constants(moments: np.ndarray, omega_max: float, rho: float, momentum_max: float | None):
    j_min, j_max = float(np.min(moments)), float(np.max(moments))
    delta_j = 1.0 / j_min - 1.0 / j_max
    h = j_max * omega_max if momentum_max is None else min(j_max * omega_max, momentum_max)
    k_1 = (j_max - j_min) * omega_max
    return _Constants(j_min, delta_j, h, k_1, (7.0 + np.exp(rho) / 3.0) * k_1, 0.5 * delta_j * h)


def _third_forcing(L: np.ndarray, K: np.ndarray, c: _Constants) -> np.ndarray:
    """``g_3`` of step 2 with ``|P| <= L`` and ``|X| <= K`` (increasing in both)."""
    dj, h, k_1 = c.delta_j, c.h, c.k_1
    return (
        (dj * L * h + k_1 / c.j_min) * K
        + (dj * K + 2 * dj * L**2) * (h * L + k_1)
        + dj * L * (k_1 * L + h * K + 2.5 * k_1)
        + dj * L**2 * k_1
        + (2.5 * k_1 * L + k_1 * K) / c.j_min
        + 2.5 * dj * L * k_1
        + c.k_3 / c.j_min
    )


def _third_forcing_polynomial(c: _Constants) -> tuple[float, ...]:
    """The coefficients of ``g_3`` (:func:`_third_forcing`) collected by monomial:
    ``g_3 = K (c_LK L + c_K) + L (L (c_L3 L + c_L2) + c_L) + c_0``, every one non-negative
    (fewer array operations in step 2b's iteration)."""
    dj, h, k_1, j = c.delta_j, c.h, c.k_1, c.j_min
    return (
        3 * dj * h,  # L K: |d_w A| K_1, the commutator's X term, h x X[w, v]
        2 * k_1 / j + dj * k_1,  # K
        2 * dj * h,  # L^3
        4 * dj * k_1,  # L^2
        5 * dj * k_1 + 2.5 * k_1 / j,  # L
        c.k_3 / j,  # 1
    )


def _upper_sum(times: np.ndarray, c: _Constants, start: float, g3: np.ndarray) -> np.ndarray:
    """``(e^rho / 3) e^{beta t} + int e^{beta (t - s)} g_3``, ``g_3`` (..., T - 1) each interval's
    bound (its right end): shape (..., T)."""
    dts = np.diff(times)
    growth = np.exp(c.beta * dts)
    weight = dts if c.beta == 0.0 else np.expm1(c.beta * dts) / c.beta
    out = np.empty((*g3.shape[:-1], len(times)))
    out[..., 0] = value = start
    for i in range(len(dts)):
        value = growth[i] * value + g3[..., i] * weight[i]
        out[..., i + 1] = value
    return out


def _sample_between_grid_times(
    c: _Constants, times: np.ndarray, p_sample: np.ndarray, x_sample: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The sample's ``|P_k|`` and ``|X_k|`` between the grid times, bounded from both ends of
    every interval (step 2): ``p_sup``, ``x_sup`` (K, T - 1) over each interval and
    ``p_part``, ``x_part`` (K, (T - 1) n) over each of its :data:`_SUBSTEPS` equal parts,
    from ``p_sample``, ``x_sample`` (K, T) the computed values at the grid times."""
    dts = np.diff(times)
    e = np.exp(c.beta * dts)
    # From both ends of the interval (forward and backward in time, step 2): the smaller of
    # e (a + dt c) and e (a + b + dt c) / 2, a and b the values at its ends.
    p_sup = e * np.minimum(
        p_sample[:, :-1] + dts * c.k_1 / c.j_min,
        0.5 * (p_sample[:, :-1] + p_sample[:, 1:] + dts * c.k_1 / c.j_min),
    )
    g = c.delta_j * p_sup * (c.h * p_sup + c.k_1) + (c.k_1 * p_sup + 2.5 * c.k_1) / c.j_min
    x_sup = e * np.minimum(
        x_sample[:, :-1] + dts * g, 0.5 * (x_sample[:, :-1] + x_sample[:, 1:] + dts * g)
    )
    # On [s_0, s_1] (offsets from t_m) the sample's |P_k| <= min(e^{beta s_1} (a + s_1 c),
    # e^{beta (dt - s_0)} (b + (dt - s_0) c)), the same for |X_k| with the interval's
    # forcing g (both ends, as above).
    n = _SUBSTEPS
    frac = np.arange(n + 1) / n
    lo, hi = dts[:, None] * frac[None, :-1], dts[:, None] * frac[None, 1:]  # (M, n)
    back = dts[:, None] - lo

    def part(a, b, rate):
        ahead = np.exp(c.beta * hi) * (a[..., None] + hi * rate[..., None])
        behind = np.exp(c.beta * back) * (b[..., None] + back * rate[..., None])
        return np.minimum(ahead, behind).reshape(len(a), -1)  # (K, M n)

    p_part = part(p_sample[:, :-1], p_sample[:, 1:], np.full_like(p_sup, c.k_1 / c.j_min))
    x_part = part(x_sample[:, :-1], x_sample[:, 1:], g)
    x_part = np.minimum(x_part, np.repeat(x_sup, n, axis=1))
    p_part = np.minimum(p_part, np.repeat(p_sup, n, axis=1))
    return p_sup, x_sup, p_part, x_part


def _cell_third_variation(
    c: _Constants,
    rho: float,
    times: np.ndarray,
    ell: float,
    p_sample: np.ndarray,
    x_sample: np.ndarray,
    second: np.ndarray,
    third: np.ndarray,
) -> np.ndarray:
    """Step 2 on the cell of every sample (K, T), the cell's ``|X|`` and ``|P|`` from its own
    bound of ``|Y|`` (step 2b): ``p_sample``, ``x_sample`` (K, T) the sample's computed
    ``|P_k|``, ``|X_k|`` at the grid times, bounded between them from both ends (step 2).
    Never above ``third`` (global) or step 2a's cell bound."""
    p_sup, x_sup, p_part, x_part = _sample_between_grid_times(c, times, p_sample, x_sample)
    dts = np.diff(times)
    # Step 2a: |P| and |X| on the cell from the global K_1 and K_2.
    L_a = p_sup + ell * second[None, 1:]
    K_a = np.minimum(second[None, 1:], x_sup + ell * third[None, 1:])
    start = np.exp(rho) / 3.0
    n = _SUBSTEPS
    K1 = np.repeat(second[1:], n)[None]
    K2 = np.repeat(third[1:], n)[None]
    L_b = p_part + ell * K1
    K_b = np.minimum(K1, x_part + ell * K2)
    sub = np.repeat(dts / n, n)
    e_sub = np.exp(c.beta * sub)
    w_sub = sub if c.beta == 0.0 else np.expm1(c.beta * sub) / c.beta
    c_lk, c_k, c_l3, c_l2, c_l, c_0 = _third_forcing_polynomial(c)
    # Step 2a's forcing on every part: G(U) <= G_a for every U (the caps below).
    G_a = K_b * (c_lk * L_b + c_k) + L_b * (L_b * (c_l3 * L_b + c_l2) + c_l) + c_0
    out = np.empty_like(p_sample)
    out[:, 0] = value = np.full(len(p_sample), start)
    for m in range(len(sub)):
        # U bounds |Y| on the cell over the part if e V + w G(U) < U, G the forcing with
        # |X| <= x + ell U and |P| <= p + ell |X| (capped by step 2a's on the part).
        base = e_sub[m] * value
        x_m, p_m, k_a, l_a, w = x_part[:, m], p_part[:, m], K_b[:, m], L_b[:, m], w_sub[m]

        def step(U, x_m=x_m, p_m=p_m, k_a=k_a, l_a=l_a, w=w, base=base):
            K = np.minimum(k_a, x_m + ell * U)
            L = np.minimum(l_a, p_m + ell * K)
            return base + w * (K * (c_lk * L + c_k) + L * (L * (c_l3 * L + c_l2) + c_l) + c_0)

        U = step(base)  # from below the least fixed point (U >= base there): it rises to it
        for _ in range(_MAX_ITERATIONS):
            nxt = step(U)
            done = np.all(nxt - U <= _SETTLED * nxt)
            U = nxt
            if done:
                break
        U = U * (1.0 + 10.0 * _SETTLED)
        new = step(U)
        # Where the check fails (no fixed point near), step 2a's forcing: G(U) <= G_a for
        # every U, so (base + w G_a) (1 + 10 settle) passes.
        fallback = (base + w * G_a[:, m]) * (1.0 + 10.0 * _SETTLED)
        passed = new < U
        value = np.where(passed, new, step(fallback)) if not np.all(passed) else new
        if (m + 1) % n == 0:
            out[:, (m + 1) // n] = value
    local_a = _upper_sum(times, c, start, _third_forcing(L_a, K_a, c))
    # fmin: where 2b overflowed (NaN, long horizons) the other two bounds stand.
    return np.minimum(third[None], np.fmin(local_a, out))


def tangent_curvature(
    P: np.ndarray,
    X: np.ndarray,
    f: np.ndarray,
    unit: np.ndarray,
    radius: float,
    size: float,
    eps: float | np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps 4 and 5's computed values at points of a sphere of radius ``radius``.

    Parameters
    ----------
    P : ndarray, shape (K, T, 3, 3)
        Spatial Jacobians of the motion at each point (per unit input).
    X : ndarray, shape (K, T, 3, 3, 3)
        Second variations, ``X[..., i, u, v] = d_u (P v)_i``.
    f : ndarray, shape (K, T, 3)
        Grasp points relative to the centre, m.
    unit : ndarray, shape (K, 3)
        The points' unit directions (``x_k / radius``).
    radius : float
        The sphere's radius (input units).
    size : float
        ``|r|``, m.
    eps : float or ndarray broadcasting to (K, T)
        Absolute allowance on the errors of ``P``, ``X`` and ``f / |r|`` in norm.

    Returns
    -------
    g2 : ndarray, shape (K, T)
        ``G_2,k`` of step 4: the largest ``|D^2 f_k[u, u] - Df_k x_k / radius^2|`` over unit
        tangents ``u``, m per input^2.
    mixed : ndarray, shape (K, T)
        ``C_k`` of step 5: the norm of ``u -> D^2 f_k[x_hat, u]`` on the tangent plane.
    df_norm : ndarray, shape (K, T)
        ``|Df_k|``, m per input.
    """
    p_norm = largest_singular_value(P) + eps
    x_bil = np.sqrt((largest_singular_value(X) ** 2).sum(-1)) + eps  # over the components
    # The tangent circle at every sample, u = cos(theta) e1 + sin(theta) e2, and
    # Q(u) = S[u, u] - Df_k x_k / radius^2 = A + B cos(2 theta) + C sin(2 theta) (step 4).
    forms = _frame_forms(P, X, f, unit)
    d11, d22 = forms["11"], forms["22"]
    A = 0.5 * (d11 + d22) - forms["dx"] / radius
    B, C = 0.5 * (d11 - d22), forms["12"]
    phase = 2 * np.pi * np.arange(TANGENT_DIRECTIONS) / TANGENT_DIRECTIONS
    cos, sin = np.cos(phase), np.sin(phase)
    # |Q|^2 at every phase from the six dot products of A, B, C (no (K, T, m, 3) array).
    aa, bb, cc = (A * A).sum(-1), (B * B).sum(-1), (C * C).sum(-1)
    ab, ac, bc = (A * B).sum(-1), (A * C).sum(-1), (B * C).sum(-1)
    square = (
        (aa + 0.5 * (bb + cc))[..., None]
        + (2 * ab)[..., None] * cos
        + (2 * ac)[..., None] * sin
        + (0.5 * (bb - cc))[..., None] * np.cos(2 * phase)
        + bc[..., None] * np.sin(2 * phase)
    )
    on_grid = np.sqrt(np.maximum(square.max(axis=2), 0.0))
    # Between grid phases (at most pi / m away): |B dx + C dy| <= sqrt(|B|^2 + |C|^2) |(dx, dy)|.
    between = np.sqrt(bb + cc) * np.pi / TANGENT_DIRECTIONS
    # Integration allowance on Q: each computed factor within eps in norm (P, X, f / |r|):
    # X[u, u] x f and P u x (P u x f) move by |r| eps (1 + |X| + 2 |P| + eps + |P|^2), the
    # radial term P x_hat x f / radius by |r| eps (1 + |P|) / radius.
    slack = size * eps * (2.0 + x_bil + 2.0 * p_norm + p_norm**2 + (1.0 + p_norm) / radius)
    g2 = on_grid + between + slack
    dfe = np.stack([forms["d1"], forms["d2"], forms["dx"]], axis=2)  # Df e_j, (K, T, 3, 3)
    df_norm = largest_singular_value(dfe.swapaxes(-1, -2)) + size * eps * (1 + p_norm)
    # The mixed form u -> D^2 f_k[x_hat, u] on the tangent plane (3 x 2, step 5): its norm.
    mixed = [forms["1x"], forms["2x"]]
    g11, g22 = (mixed[0] ** 2).sum(-1), (mixed[1] ** 2).sum(-1)
    g12 = (mixed[0] * mixed[1]).sum(-1)
    radial_tangent = np.sqrt(0.5 * (g11 + g22) + np.sqrt(0.25 * (g11 - g22) ** 2 + g12**2))
    radial_tangent = radial_tangent + size * eps * (2.0 + x_bil + 2.0 * p_norm + p_norm**2)
    return g2, radial_tangent, df_norm


def cell_arcs(units: np.ndarray, radius: float) -> np.ndarray:
    """Each point's own cell arc on the sphere of radius ``radius`` (step 7), shape (K,).

    ``units`` (K, 3) are unit directions; the arc of point ``k`` bounds the geodesic distance
    (on that sphere) from ``x_k`` to every point of the sphere whose nearest point of the set
    is ``x_k``: ``radius`` times the largest angle between ``x_k`` and the outward normal of a
    facet of the points' convex hull that has ``x_k`` as a vertex. Where the hull is
    degenerate, fewer than 4 points are given or the origin is not strictly inside the hull,
    every arc is ``inf`` (no claim: the caller's covering arc stands).
    """
    inf = np.full(len(units), np.inf)
    if len(units) < 4:
        return inf
    try:
        hull = ConvexHull(units)
    except QhullError:
        return inf
    if float(np.max(hull.equations[:, 3])) >= -1e-12:  # the origin not strictly inside
        return inf
    normals = hull.equations[:, :3]
    corners = units[hull.simplices]  # (F, 3 vertices, 3)
    sines = np.linalg.norm(np.cross(normals[:, None], corners), axis=-1)
    angles = np.arctan2(sines, np.einsum("fi,fji->fj", normals, corners))  # (F, 3)
    cell = np.zeros(len(units))
    for j in range(3):
        np.maximum.at(cell, hull.simplices[:, j], angles[:, j])
    # Rounding of the hull and of the angles: far below this relative margin.
    return radius * cell * (1.0 + _ARC_ROUNDING)


def _tangent_and_radial_norms(
    P: np.ndarray, f: np.ndarray, unit: np.ndarray, size: float, eps: float, p_norm: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``|Df_k|`` on the tangent plane at ``x_k`` and ``|Df_k x_hat|`` (step 7), (K, T) each,
    with the integration allowance of ``df_norm`` in :func:`tangent_curvature`."""
    helper = np.where(np.abs(unit[:, :1]) < 0.9, np.eye(3)[0], np.eye(3)[1])
    e1 = np.cross(unit, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(unit, e1)
    d1, d2, dr = (_cross((P @ e[:, None, :, None])[..., 0], f) for e in (e1, e2, unit))
    g11, g22, g12 = (d1 * d1).sum(-1), (d2 * d2).sum(-1), (d1 * d2).sum(-1)
    largest = 0.5 * (g11 + g22) + np.sqrt(0.25 * (g11 - g22) ** 2 + g12**2)
    slack = size * eps * (1 + p_norm)
    return np.sqrt(largest) * (1.0 + _ARC_ROUNDING) + slack, np.linalg.norm(dr, axis=-1) + slack


def _arc_parts(c: ArcTerms, arcs: np.ndarray) -> tuple[np.ndarray, ...]:
    """Step 7b on the right ends ``tau`` (K, 1, n) of :data:`_ARC_PARTS` equal parts of
    ``[0, arcs_k]``: ``tau``, the part's length (K, 1, 1), upper bounds of ``I_3`` and ``J_3``
    at ``tau`` (K, T, n), ``a = tau / rho``, and the bounds ``x(tau)`` of ``|X(y)|`` and
    ``p(tau)`` of ``|P(y)|`` at distance ``tau`` from the sample (K, T, n; returned for the
    test, which checks them against the motions)."""
    n = _ARC_PARTS
    step = (arcs / n)[:, None, None]  # (K, 1, 1)
    tau = step * np.arange(1, n + 1)  # right ends, (K, 1, n)
    k_2, x_k, p_k = c.k_2[..., None], c.x_k[..., None], c.p_k[..., None]
    x = np.minimum(c.k_1[:, None], x_k + tau * k_2)
    p = np.minimum(c.l_p[:, None], p_k + tau * x)
    m_3 = c.size * (k_2 + 3 * x * p + p**3)  # |D^3 f| at distance tau, increasing
    b, h = c.bilinear[..., None], c.hessian[:, None]
    i_3 = np.minimum(np.cumsum(m_3, axis=-1) * step, h + b)  # |D^2 f - S| within tau
    j_3 = np.cumsum(i_3, axis=-1) * step
    return tau, step, i_3, j_3, tau / c.rho, x, p


def arc_deviation(
    c: ArcTerms, arcs: np.ndarray, parts: tuple[np.ndarray, ...] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Step 7's ``E_k`` on ``[0, arcs_k]``: the right ends ``s_i`` of :data:`_ARC_PARTS`
    equal parts, (K, 1, n), and ``E_k(s_i)``, (K, T, n), which bounds ``|g''(s) - g''(0)|``
    for every ``s`` in ``(s_{i-1}, s_i]`` (``arcs_k`` at most the cell's arc; ``parts``:
    :func:`_arc_parts` of the same, if computed already)."""
    tau, _, i_3, j_3, a, *_ = _arc_parts(c, arcs) if parts is None else parts
    b, h = c.bilinear[..., None], c.hessian[:, None]
    turn = 2 * b * a**2 + 2 * c.mixed[..., None] * a  # the tangent's turn in S
    gradient = np.minimum(
        h * a,
        np.minimum(b * a, c.mixed[..., None] * a + 1.5 * b * a**2) + j_3 / c.rho,
    )  # (Df - Df_k) gamma / rho^2
    chord = (
        np.minimum(
            c.df_norm[..., None] * tau,
            c.df_tangent[..., None] * tau + c.df_radial[..., None] * tau * a / 2,
        )
        / c.rho**2
    )  # Df_k (gamma - x_k) / rho^2
    return tau, i_3 + turn + gradient + chord


def _arc_remainder(
    c: ArcTerms, arcs: np.ndarray, parts: tuple[np.ndarray, ...] | None = None
) -> np.ndarray:
    """``int_0^{arcs_k} s E_k(s) ds`` of step 7 by an upper sum (``s E_k(s)`` increases), (K, T)."""
    tau, e = arc_deviation(c, arcs, parts)
    return (tau * e).sum(-1) * (arcs / _ARC_PARTS)[:, None]


def model_remainder(
    c: ArcTerms, arcs: np.ndarray, parts: tuple[np.ndarray, ...] | None = None
) -> np.ndarray:
    """Step 8's ``int_0^{arcs_k} s (I_3(s) + min(J_3(s) / rho, (M_2 + B_k) s / rho)) ds`` by an
    upper sum, (K, T)."""
    tau, step, i_3, j_3, a, *_ = _arc_parts(c, arcs) if parts is None else parts
    rest = np.minimum(j_3 / c.rho, (c.hessian[:, None] + c.bilinear[..., None]) * a)
    return (tau * (i_3 + rest)).sum(-1) * step[..., 0]


def model_curvature(
    forms: dict[str, np.ndarray], c: ArcTerms, arcs: np.ndarray, slack: np.ndarray
) -> np.ndarray:
    """Step 8's ``max over unit tangents u_0 of int_0^{arcs_k} s |g_2''(s; u_0)| ds``, (K, T).

    ``forms`` holds the computed ``S[e_i, e_j]`` (keys ``"11"``, ``"22"``, ``"12"``, ``"1x"``,
    ``"2x"``, ``"xx"``) and ``Df_k e_i`` (``"d1"``, ``"d2"``, ``"dx"``) in the tangent frame
    ``(e_1, e_2, x_hat)`` of each sample, (K, T, 3) each; ``slack`` (K, T) bounds the
    integration error of ``g_2''`` (six times that of ``Q``, step 8d).
    """
    q, m = _MODEL_PARTS, _MODEL_PHASES
    phase = 2 * np.pi * np.arange(m) / m
    basis = np.stack(
        [np.ones(m), np.cos(phase), np.sin(phase), np.cos(2 * phase), np.sin(2 * phase)]
    )
    products = (basis[:, None] * basis[None]).reshape(25, m)  # phi_i phi_j on the phases
    rho = c.rho
    step = arcs / q  # (K,)
    s_uu0 = 0.5 * (forms["11"] + forms["22"])
    s_uu2, s_12 = 0.5 * (forms["11"] - forms["22"]), forms["12"]
    a_max = (arcs / rho)[:, None]
    # |d g_2'' / ds| on the whole arc (step 8c), m per input^3.
    lip_s = (
        (a_max * c.df_radial + c.df_tangent) / rho
        + 9 * a_max * c.bilinear
        + (3 + 8 * a_max**2) * c.mixed
    ) / rho
    # Weights of |g_2''(s_j)| in the trapezoid-like bound of step 8d: the part (s_{j-1},
    # s_j] has int s ds = c_j = (s_j^2 - s_{j-1}^2) / 2, shared by its two ends.
    ends = np.arange(q + 1)
    parts = 0.5 * np.diff(ends**2.0)  # c_j / step^2, j = 1..q
    weights = 0.5 * (np.append(parts, 0.0) + np.insert(parts, 0, 0.0))  # (q + 1,)
    integral = np.zeros((*forms["11"].shape[:2], m))
    first = np.zeros(forms["11"].shape[:2])  # sum_j w_j L_theta,j
    second = np.zeros(forms["11"].shape[:2])  # sum_j w_j |d^2 g_2'' / d theta^2|_j
    for j in ends:
        s = (j * step)[:, None, None]  # (K, 1, 1)
        a = s / rho
        ca, sa, c2a = np.cos(a), np.sin(a), np.cos(2 * a)
        radial = sa - 2 * np.sin(2 * a)  # sin a (1 - 4 cos a)
        harmonics = np.stack(
            [
                -ca * forms["dx"] / rho + (sa**2 + ca - ca**2) * forms["xx"] + c2a * s_uu0,
                radial * forms["1x"] - sa * forms["d1"] / rho,
                radial * forms["2x"] - sa * forms["d2"] / rho,
                c2a * s_uu2,
                c2a * s_12,
            ],
            axis=-2,
        )  # g_2''(s_j; theta) = sum_i harmonics_i phi_i(theta), (K, T, 5, 3)
        gram = (harmonics[..., :, None, :] * harmonics[..., None, :, :]).sum(-1)
        gram = gram.reshape((*gram.shape[:2], 25))
        norm = np.sqrt(np.maximum(gram @ products, 0.0))  # |g_2''| on the phases, (K, T, m)
        w = (weights[j] * step**2)[:, None]  # (K, 1), m... rad^2
        integral += w[..., None] * norm
        sq = (harmonics**2).sum(-1)  # (K, T, 5)
        one, two = np.sqrt(sq[..., 1] + sq[..., 2]), np.sqrt(sq[..., 3] + sq[..., 4])
        lip_theta, curve_theta = one + 2 * two, one + 4 * two  # |d/dtheta|, |d^2/dtheta^2|
        floor = norm.min(axis=-1) - np.pi / m * lip_theta  # |g_2''| >= floor on the circle
        second += w * np.where(floor > 0, curve_theta, np.inf)  # -|V|'' <= |V''| where V != 0
        first += w * lip_theta
    span = (arcs**2 / 2.0)[:, None]  # int_0^ell s ds
    # Between phases: first order (Lipschitz), or second order around the maximiser, where
    # the derivative of the (smooth) bound vanishes.
    phases = np.minimum(np.pi / m * first, (np.pi / m) ** 2 / 2 * second)
    return integral.max(axis=-1) + phases + (lip_s * step[:, None] / 2 + slack) * span


def boundary_curvature_miss(
    body: RigidBody,
    orientation_center: np.ndarray,
    tangents: np.ndarray,
    times: np.ndarray,
    grasp_point: np.ndarray,
    *,
    rho: float,
    chord: float,
    jacobian: np.ndarray,
    second_variation: np.ndarray,
    third_variation: np.ndarray,
    hessian: np.ndarray,
    momentum_max: float | None = None,
) -> BoundaryCurvature:
    """The boundary case of step 6 on the boundary samples' computed motions.

    Parameters
    ----------
    body : RigidBody
        World-frame rate, ``omega_radius = 0``.
    orientation_center : ndarray, shape (3, 3)
        ``Ro``.
    tangents : ndarray, shape (Kb, 3)
        The boundary samples, ``|xi_k| = rho``, rad.
    times : ndarray, shape (T,)
        s, from 0.
    grasp_point : ndarray, shape (3,)
        Body frame, m.
    rho : float
        Orientation radius, rad.
    chord : float
        Covering chord of the boundary samples on the sphere, rad.
    jacobian, second_variation, third_variation : ndarray, shape (T,)
        ``L_P``, ``K_1``, ``K_2`` on the ball (rad per rad, rad^2, rad^3).
    hessian : ndarray, shape (T,)
        ``M_2``, a bound of the bilinear ``|D^2 f|`` on the boundary cells, m/rad^2.
    momentum_max : float, optional
        A bound of ``|h|`` over the ball tighter than ``J_max |omega|``, kg m^2/s (the one
        ``second_variation`` and ``third_variation`` were computed with).

    Returns
    -------
    BoundaryCurvature
    """
    if body.omega_frame != "world" or body.omega_radius != 0:
        raise InvalidInputError(
            "Expected a body with an exact world-frame rate (`omega_frame='world'`, "
            f"`omega_radius=0`), got {body.omega_frame!r} and {body.omega_radius!r}."
        )
    if not 0 < chord < 2 * rho:
        raise InvalidInputError(f"Expected `chord` in (0, 2 rho), got {chord!r} (rho {rho!r}).")
    r = np.asarray(grasp_point, float)
    size = float(np.linalg.norm(r))
    times = np.asarray(times, float)
    R0, h, Kmat, P0, X0, DK = _world_inputs(
        body, orientation_center, tangents, np.zeros((1, 3)), False
    )
    var = sample_variations(
        body.inertia, R0, h, Kmat, P0, X0, DK, times, rtol=RTOL, estimate=False
    )  # its own allowance, ALLOWANCE
    eps = ALLOWANCE
    f = var.R @ r  # (K, T, 3)
    P, X = var.P, var.X  # (K, T, 3, 3), (K, T, 3, 3, 3)
    p_norm = largest_singular_value(P) + eps
    x_bil = np.sqrt((largest_singular_value(X) ** 2).sum(-1)) + eps  # over the components
    bilinear = size * (x_bil + p_norm**2)  # B_k, step 4
    g2, radial_tangent, df_norm = tangent_curvature(P, X, f, tangents / rho, rho, size, eps)
    ell = 2.0 * rho * np.arcsin(chord / (2.0 * rho))
    # Step 5 on the cell (every point within ell of x_k, the segment in the ball): |P| and |X|
    # from the sample's values and the next variation's bound, then M_3 and M_2 there.
    c = _constants(body.principal_moments, float(np.linalg.norm(body.omega)), rho, momentum_max)
    k_2 = _cell_third_variation(
        c, rho, times, ell, p_norm, x_bil, second_variation, third_variation
    )
    x_cell = np.minimum(second_variation[None], x_bil + ell * k_2)
    p_cell = np.minimum(jacobian[None], p_norm + ell * x_cell)
    m3 = size * (k_2 + 3 * x_cell * p_cell + p_cell**3)
    m2 = np.minimum(hessian[None], bilinear + ell * m3)
    g3 = m3 + (2 * radial_tangent + 2 * bilinear * ell / rho + m2) / rho + df_norm / rho**2
    # Step 7: each sample's own cell arc and the arc-dependent constants, where smaller
    # (the expansions of step 7 need the arc's angle below pi / 2).
    arcs = np.minimum(cell_arcs(tangents / rho, rho), ell) if ell < np.pi / 2 * rho else None
    df_tangent, df_radial = _tangent_and_radial_norms(P, f, tangents / rho, size, eps, p_norm)
    terms = ArcTerms(
        size, rho, k_2, x_bil, p_norm, second_variation, jacobian, hessian, bilinear,
        radial_tangent, np.minimum(df_norm, df_tangent), df_radial, df_norm,
    )  # fmt: skip
    total = g2 * ell**2 / 2.0 + g3 * ell**3 / 3.0
    exact = g2 * ell**2 / 2.0
    model = forms = model_slack = model_rest = None
    if arcs is not None:
        exact = g2 * arcs[:, None] ** 2 / 2.0
        parts = _arc_parts(terms, arcs)
        total = np.fmin(total, exact + _arc_remainder(terms, arcs, parts))  # NaN: no claim
        # Step 8: the quadratic model along the arc, where smaller.
        slack = size * eps * (2.0 + x_bil + 2.0 * p_norm + p_norm**2 + (1.0 + p_norm) / rho)
        forms, model_slack = _frame_forms(P, X, f, tangents / rho), 6 * slack
        model = model_curvature(forms, terms, arcs, model_slack)
        model_rest = model_remainder(terms, arcs, parts)
        model_total = model + model_rest
        exact = np.where(model_total < total, model, exact)
        total = np.fmin(total, model_total)
    rest = total - exact
    worst = np.argmax(total, axis=0)
    pick = np.arange(len(times))
    return BoundaryCurvature(
        total[worst, pick],
        exact.max(axis=0),
        rest.max(axis=0),
        g2,
        g3,
        float(ell),
        k_2,
        arcs,
        terms,
        model,
        total,
        forms,
        model_slack,
        model_rest,
    )
