r"""Certified target sets of an uncertain tumbling target, lifted to the grasp point first.

At every time ``t`` the grasp positions the target can have are enclosed in

.. math:: Y(t) = \mathrm{hull}\{p_k(t)\} \oplus B(\epsilon(t)), \qquad
          p_k(t) = c(t) + R_k(t)\, r,

``R_k`` the propagated orientation samples, ``r`` the grasp point (body frame), ``c`` the centre.
A convex set contains the truth iff its support function bounds the truth's in every unit
direction ``a``: ``h_Y(a) = max_k a.p_k + eps``. So ``eps`` must bound, uniformly in ``a``, how
far the best sample falls short of ``sup a.p`` over the true set. This module builds the samples
and that certified ``eps`` (:func:`lifted_tube`).

Derivation (norms Euclidean, operator norms for matrices; ``xi`` the tangent vector of the
initial orientation, ``R0(xi) = Ro exp(hat(xi))``, ``|xi| <= rho``):

1. **Cover the whole ball.** The map ``xi -> p(xi) = c + R(t; xi) r`` has rank at most 2 (``p``
   lies on the sphere ``|p - c| = |r|``) and its fibres are curves, so the maximum of ``a.p`` over
   the ball need not lie on the boundary (a cap's hull is not the hull of its rim). No
   injectivity is used: the samples cover the whole tangent ball, a dense boundary shell
   ``|xi_k| = rho`` (``samples`` points, covering chord ``c_b = 2 rho sin(theta/2)``, theta the
   exact covering angle of :func:`~rgocp.geometry.covers.sphere_cover`) plus coarser interior
   shells and the centre; ``delta_B`` is the certified covering radius of the whole ball
   (:func:`~rgocp.geometry.covers.ball_cover`). Both are chords of ``xi``: every bound below is
   a bound per unit of ``|xi - xi'|`` along the straight segment, which lies in the ball (convex).
2. **Rates first.** With rate uncertainty the input is a product. A realisation ``(xi, d)`` has a
   rate cover point ``d_j`` with ``|d - d_j| <= delta_omega``; at the same ``xi`` its grasp
   position moves by at most ``|r| L_omega(t) delta_omega`` (chord <= angle; ``L_omega`` of
   :func:`~rgocp.reach.attitude_bounds.drift_gains`, first order). With a world-frame rate
   ball (exact inertia) and a Gronwall pad beyond :data:`GRONWALL_ENOUGH` of ``|r|`` at
   some time, the smaller of that and the rate pad of
   :func:`~rgocp.reach.world_rates.world_rate_pad` is used at each time: for every ``xi`` and
   unit ``a``, ``sup_d a.p(xi, d) <= max_j a.p(xi, d_j) + eps_d``, of second order in the rate
   cover's chord, on the computed motions of a grid over the realisations' body rates
   (:attr:`LiftedTube.rate_bound` says which at the last time). Steps 3 to 7 are for one
   fixed rate ``d_j``, the samples ``(xi_k, d_j)``, and ``f(xi) = p(xi, d_j)``.
3. **Derivative bounds.** ``d_v R = hat(P v) R`` with the spatial Jacobian ``P = R S J_r(xi_k)``
   (``S`` from :meth:`~rgocp.dynamics.RigidBody.propagate_with_sensitivity`, computed at each
   sample). So ``Df v = (P v) x (R r)`` and
   ``D^2 f [u, v] = d_u(P v) x R r + P v x (P u x R r)``, whose second term is at most
   ``|P v| |Df u|``. With ``K_1`` bounding ``|d_u (P v)|``
   (:func:`~rgocp.reach.attitude_bounds.variation_bounds`; exact constants with body-frame
   rates), ``L_P = min(L_1, max_k |P_k| + K_1 delta)`` bounds ``|P|`` on a segment within
   ``delta`` of a sample, ``L_f`` bounds ``|Df|`` there and ``|r| K_1 + L_P L_f`` bounds
   ``|D^2 f|``. Since ``Df - Df_k`` is the integral of ``D^2 f`` along the segment,
   ``L_f <= max_k |Df_k| + delta (|r| K_1 + L_P L_f)``, a linear inequality in ``L_f`` solved
   where ``L_P delta < 1``:
   ``L_f = min(|r| L_P, (max_k |Df_k| + |r| K_1 delta) / (1 - L_P delta))``. Taylor's
   formula along a segment of direction ``v`` (steps 5 and 6) needs only the quadratic form
   ``D^2 f[v, v] = X[v, v] x f + P v x (P v x f)``, so there ``H = |r| K_q + L_P L_f`` with
   ``K_q <= K_1`` a bound of ``|d_v (P v)|`` on the ball (unit ``v``): the smaller of ``K_1``
   and :func:`~rgocp.reach.attitude_bounds.quadratic_variation_bound` (world-frame rates) or
   :func:`~rgocp.reach.attitude_bounds.cap_curvature` (body-frame rates).
   The computed sensitivities follow the actual motions: only ``K_1`` is a global (Gronwall)
   bound, computed with ``|h|`` bounded by the samples' momenta plus ``k_1 delta_B`` (and
   ``J_max delta_omega``). With ``sensitivities=False`` the computed Jacobians are not used:
   ``L_P = L_1``, ``L_f = |r| L_1``. With ``sensitivities="boundary"`` (an exact world rate)
   the boundary segments' ``L_P`` and ``L_f`` take, at the last time, upper bounds of
   ``max_k |P_k|`` and ``max_k |Df_k|`` over the boundary samples from
   :mod:`~rgocp.reach.boundary_jacobians` (two columns of each Jacobian exact in closed form,
   the third a difference quotient of one more motion with a certified error), the same
   inequalities as the computed sensitivities'. Where the interior case (step 6) then exceeds
   the boundary case at the last time, the same steps bound ``|P_k|`` at every interior sample
   too (nothing in them uses ``|xi_k| = rho``; their extra motions in a batch of their own,
   whose derived integrator allowance must be the floor), and the interior case's ``L_P`` is
   ``min(L_1, max_k |P_k| + K_1 delta_B)`` over all samples (every point of the ball is within
   ``delta_B`` of a sample of either kind); where that batch's allowance exceeds the floor, a
   step is refused or a bound is not finite, the interior case keeps ``L_1``
   (:attr:`LiftedTube.interior_jacobians` says which).
   With a world-frame rate known exactly and a Gronwall pad beyond its gate
   (:data:`GATE_SAMPLES`), ``L_P``, ``L_f`` and ``H`` are each the smaller
   of these and the bounds of :mod:`~rgocp.reach.world_orientation` (the computed motions of a
   grid over the body rates ``R0(xi)^T w0`` with Volterra envelopes on its cells; both bound
   the same derivatives on the whole ball), which also certify rank two (step 6) where their
   floor is positive. Those constants do not depend on the samples: where they hold but rank
   two is not certified at the last time and the interior case (``H delta_B^2 / 2``) exceeds
   the boundary one, the tube is built again on the closed form's denser interior cover
   (``ceil(rho / c_b) - 1`` shells at full density, so ``delta_B`` near ``c_b``) with the same
   constants, and the smaller pad at the last time is kept (both are certificates); not
   where the dense cover's own pad at the last time, foreseen from the same constants (a
   lower estimate), is not below this tube's with its refined cover of step 8 (that cover is
   tried first). The grid is computed within :data:`CAP_MAX_TURN` (and
   :data:`CAP_MAX_SWEEP`) as measured there, and beyond it (up to :data:`CAP_FAST_TURN`)
   where the sweep ``|omega| T rho`` is at most :data:`CAP_FAST_SWEEP`, then without the
   splits for rank two: (a) every cell's
   envelopes bound the derivatives on that cell whether or not a cell is split (splitting
   only replaces a cell by four that cover it, step 1 of :mod:`~rgocp.reach.world_orientation`),
   so the unsplit grid's ``L_P``, ``L_f``, ``H`` and floor are bounds on the whole ball as the
   split one's are, only looser; (b) where its floor is not positive, rank two is not
   claimed and the interior case is ``H delta_B^2 / 2``, as without the grid; (c) where a
   Volterra check still fails after the splits it forces, its constants are infinite from
   that time and Gronwall's stay there (the minimum), and step 8's refined cover takes
   those.
4. **The maximiser.** For a unit ``a`` let ``xi*`` maximise ``phi(xi) = a.f(xi)`` over the closed
   ball (compact). By the KKT conditions either ``grad phi(xi*) = 0`` (interior, or a boundary
   point with zero gradient), or ``|xi*| = rho`` and ``grad phi(xi*) = lambda xi*/rho`` with
   ``lambda >= 0``; in both cases ``lambda = |grad phi(xi*)| <= L_f``.
5. **Boundary case.** Take the boundary sample with ``|xi_k - xi*| <= c_b`` and
   ``v = xi_k - xi*``. Both lie on the sphere, so ``xi*.v = -|v|^2 / 2`` and Taylor's formula on
   the segment gives
   ``phi(xi_k) >= phi(xi*) + lambda xi*.v / rho - H |v|^2 / 2
   >= phi(xi*) - (L_f / rho + H) c_b^2 / 2``
   (Lew, Bonalli, Janson, Pavone, arXiv 2302.13970, with the chord in place of the arc).
   With a world-frame rate known exactly, :mod:`~rgocp.reach.boundary_curvature` bounds the
   same case from the exact second-order term along every boundary sample's motion (the
   gradient and Hessian terms as one computed vector, ``D^2 f[u, u] - Df x / rho^2``, plus a
   third-order remainder); the smaller is used at each time.
6. **Interior case** (``grad phi(xi*) = 0``), nearest sample within ``delta_B``: Taylor gives the
   miss ``<= H delta_B^2 / 2``. Better, where ``P(xi*)`` is certified invertible
   (``min_k sigma_min(P_k) > K_1 delta_B``, Weyl's inequality on the segment; or a positive
   :func:`~rgocp.reach.attitude_bounds.separation_gain`, which bounds ``|P v|`` from below on the
   whole ball; or body-frame rates, ``P = Ro J_l``; or, with a world-frame rate ball, the
   lower bound of step 6 of :mod:`~rgocp.reach.world_rates` on a grid over the body rates),
   ``Df(xi*) = -hat(R r) P`` has
   rank 2 and range the tangent plane at ``p* = f(xi*)``, so ``a^T Df(xi*) = 0`` makes ``a``
   normal: ``a = +-(p* - c)/|r|``. With ``+``, ``a.p_k = a.p* - |p_k - p*|^2 / (2 |r|)``; with
   ``-``, ``p*`` minimises ``a.p`` over the sphere while maximising it over the image, so the
   image is the point ``p*`` and the miss is 0. And ``|p_k - p*| <= |r| L_P delta_B`` (chord <=
   angle), so the miss is ``<= |r| (L_P delta_B)^2 / 2``.
7. **Second-order pad:** ``max(boundary miss, interior miss)``, uniformly in ``a``.
   **First-order pad:** every ``xi`` is within ``delta_B`` of a sample, so
   ``|f(xi) - f(xi_k)| <= |r| L_P delta_B`` and ``eps_1 = |r| L_P delta_B`` (no maximiser
   argument at all).
8. **Total:** ``eps = min(eps_1, eps_2) + rate term + |r| eps_num + center_radius``, the rate
   term of step 2,
   ``eps_num`` the integrator's error allowance in the orientation of the samples, derived at
   run time for the motions integrated
   (:func:`~rgocp.dynamics.integration_error.integration_allowance`, at least
   :data:`~rgocp.reach.target.INTEGRATION_ALLOWANCE`; it refuses, naming the integrator, where
   it would exceed 1e-2 rad, below :data:`GRONWALL_ENOUGH`); the computed
   sensitivities are trusted to an allowance derived the same way for the motions integrated
   (:func:`~rgocp.dynamics.sensitivity_error.sensitivity_allowance`, at least
   :data:`SENSITIVITY_ALLOWANCE`; it refuses above 1e-2 rad/rad), added to ``|P_k|``,
   ``|Df_k|`` (times ``|r|``) and subtracted from ``sigma_min``. The centre ball adds
   ``center_radius`` (support functions add). Where ``eps_1 < eps_2`` the first-order pad is
   used and ``pad_order`` says ``"first"``, with the reason in ``reasons``; ``order="first"``
   uses it everywhere.
   Where the body-rate grid's constants hold (an exact world-frame rate; the grid is computed
   only where Gronwall's pad exceeds its gate, :data:`GATE_SAMPLES`), steps 5 to 7 are
   repeated on a finer cover of the ball whose motions are propagated but are not hull
   vertices (:mod:`~rgocp.reach.refined_cover`: each cover point's image is within a computed
   gap of the samples' hull, and the chords are the finer cover's, with constants over the
   whole ball; at the last time a finer one still where its cover term exceeds the gap);
   the smaller orientation pad is used at each time (skipped where the finer cover's term
   alone reaches the pad at the last time).

With the rate known in the body frame every motion of one rate offset shares its body rate,
``R(t; xi) = R0(xi) Phi(t)``, so ``f`` is the exact cap map ``xi -> c + Ro exp(hat(xi)) Phi r``
and the constants of step 3 are exact (``L_P = 1``, ``K_1 = 1/2`` and, in ``H``, the quadratic
form ``rho / 6 + rho^2 / 24`` of :func:`~rgocp.reach.attitude_bounds.cap_curvature`,
``P = Ro J_l(xi)``
invertible); with no rate uncertainty either, ``pad_order`` is ``"exact"``.

For a body that is not axisymmetric with an uncertain motion, or any body with a body-frame
rate ball (``bound="auto"``), or any body with ``bound="local"``, steps 2 to 7 are replaced by
:mod:`rgocp.reach.local_bounds`: the first and second variations are integrated along every
sample and only their change within a cover cell is bounded (first order in the cell size, on
each sample's own transition matrix), with the rate ball covered jointly (world frame) or
bounded apart from the orientation ball, whose cap map is exact (body frame, its step 8).
For any other axisymmetric body (``bound="auto"``, or ``"closed_form"``) steps 2 to 7 are
replaced by
:mod:`rgocp.reach.axisymmetric`: the motion is in closed form, the derivatives of ``f`` are
computed at every sample and bounded near it by constants polynomial in time (``K_1`` grows
exponentially), and the rate ball is covered jointly with the orientation ball (no
``L_omega`` term). Inertia uncertainty (``inertia_tolerance``) adds a grid of inertias and the
cell drift of :func:`~rgocp.reach.inertia_bounds.cell_drift` (see :func:`lifted_tube`).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from ..checks import as_choice, as_finite_array, as_index, as_positive_int
from ..dynamics import RigidBody
from ..dynamics.integration_error import (
    ALLOWANCE_FLOOR,
    allowance_or_inf,
    integration_allowance,
)
from ..dynamics.sensitivity_error import SENSITIVITY_FLOOR, sensitivity_allowance
from ..errors import InvalidInputError
from ..geometry import so3
from ..geometry.covers import ball_cover, sphere_cover
from ..geometry.geodesic_ball import GeodesicBall
from ..geometry.target_set import TargetSet
from .attitude_bounds import (
    cap_curvature,
    drift_gains,
    inertia_drift,
    quadratic_variation_bound,
    separation_gain,
    variation_bounds,
)
from .axisymmetric import ClosedFormPad, symmetry
from .axisymmetric_taylor import axisymmetric_pad
from .boundary_curvature import (
    BoundaryCurvature,
    boundary_curvature_miss,
    third_variation_bound,
)
from .boundary_jacobians import (
    boundary_directions,
    boundary_jacobians,
    difference_step,
    sample_jacobian_bound,
)
from .inertia_bounds import cell_drift
from .local_bounds import local_pad
from .matrix_norms import largest_singular_value
from .matrix_norms import singular_extremes as _singular_extremes
from .rate_curvature import boundary_case
from .refined_cover import refined_pad
from .refined_rates import refined_rate_pad
from .target import check_target_inputs
from .world_orientation import CapBounds, cap_orientation_bounds
from .world_rates import world_rate_pad

__all__ = [
    "CAP_FAST_SWEEP",
    "CAP_FAST_TURN",
    "CAP_MAX_SWEEP",
    "CAP_MAX_TURN",
    "DEFAULT_RATE_COVER",
    "GATE_RADIUS",
    "GATE_SAMPLES",
    "GRONWALL_ENOUGH",
    "LOCAL_GRID_ANGLE",
    "LOCAL_MAX_TURN",
    "SENSITIVITY_ALLOWANCE",
    "LiftedTube",
    "lifted_tube",
]

#: Floor, rad per rad, of the derived allowance for the integrator's error in the computed
#: sensitivities ``S`` (:mod:`~rgocp.dynamics.sensitivity_error`; the constant it was before).
SENSITIVITY_ALLOWANCE = SENSITIVITY_FLOOR

#: With ``bound="auto"``, a Gronwall pad (without the centre ball) at most this fraction of
#: ``|r|`` at every time is kept without computing the local bound; with any bound, without
#: computing the world-frame rate pad of :mod:`~rgocp.reach.world_rates` either, nor (with an
#: exact world rate) the body-rate grid or the boundary curvature where the cover is no
#: finer than the paper's (:data:`GATE_SAMPLES`).
GRONWALL_ENOUGH = 0.02

#: The cover :data:`GRONWALL_ENOUGH` was set on (the paper's 250 boundary samples on a ball of
#: 0.17 rad, where Gronwall's pad is 2.8x the bare hull's miss). The boundary case's leading
#: term ``(L_f / rho) c_b^2 / 2`` and the bare hull's miss at the rim of the image (the
#: sagitta ``|r| c_b^2 / (8 rho)`` of neighbouring boundary images) both shrink like ``c_b^2 /
#: rho``, ``rho / samples`` (``c_b`` about ``rho sqrt(4 pi / samples)``; the terms in ``H``
#: faster still, like ``rho^2 / samples``), so a fixed fraction of ``|r|`` lets finer covers
#: through at many times their miss (rt35:
#: ``rho = 0.5`` at 1000 samples 15.2 mm, 8.4x its 1.80 mm, where the refined cover gives
#: 3.27; ``rho = 0.02``, 0.3 rad/s, 60 s, 1000 samples 10.05 mm, 31x its 0.32 mm, where the
#: boundary curvature gives 0.44). The orientation pad's costlier routes (an exact world
#: rate: the body-rate grid, the boundary curvature, the dense re-cover) are skipped only
#: where Gronwall's pad is within ``GRONWALL_ENOUGH |r| min(1, GATE_SAMPLES / samples)
#: min(1, rho / GATE_RADIUS)`` at every time (:func:`_gronwall_enough`): never looser
#: than the fixed fraction, tighter where the cover is finer (a larger ball is not given more
#: room: its pad grows faster than its miss, rt35's first case). A rate ball's pad does not
#: scale so: the world-frame rate pad keeps the fixed fraction.
GATE_SAMPLES = 250

#: The ball radius, rad, of :data:`GATE_SAMPLES`' calibration.
GATE_RADIUS = 0.17

#: With ``bound="auto"``, the local bound is not tried where the body can turn more than this
#: over the horizon, rad (``(|omega| + omega_radius) T``; the paper's case turns 2.1 rad).
LOCAL_MAX_TURN = 5.0

#: With an exact world-frame rate, the body-rate grid of :mod:`~rgocp.reach.world_orientation`
#: is not tried where the body turns more than this over the horizon, rad (``|omega| T``):
#: measured at 0.3 rad/s about the intermediate axis of the paper's body, 250 samples, its
#: cells on the sphere of body rates (tangent and normal blocks) certify 60 s (18 rad, refused
#: with Gronwall's constants alone); beyond that their cost (tens of seconds at 18 rad) grows
#: with the number of split cells.
CAP_MAX_TURN = 20.0

#: Nor where the turn times the orientation radius exceeds this, rad^2 (``|omega| T rho``):
#: the coarsest cells' Volterra checks fail near a turn of ``3.3 / rho`` to ``3.8 / rho``
#: (measured at 0.3 rad/s over 60 s: first failure at 59, 33, 24 and 9 s for ``rho`` = 0.17,
#: 0.35, 0.5 and 1.4), and each split (four times the cells) takes that less than twice as
#: far: beyond this the grid would cost minutes and end on Gronwall's constants anyway.
CAP_MAX_SWEEP = 6.0

#: Beyond :data:`CAP_MAX_TURN` the grid is still tried where the turn times the orientation
#: radius is at most this, rad^2, without the splits for rank two (cells are split only where
#: a Volterra check fails, which the coarsest cells pass up to about 3.3 rad^2, see
#: :data:`CAP_MAX_SWEEP`): its 97 coarsest cells then cost a fraction of a second, and the
#: refined cover that follows needs no rank two. Measured on the paper's body about its
#: intermediate axis, 250 samples: ``rho = 0.02`` (rt35's cases; Gronwall's pads 91.8 and
#: 203 mm), 0.7 rad/s over 30 s (0.42 rad^2) pad 1.37 mm in 2.2 s of CPU, 0.3 rad/s over 80 s
#: (0.48 rad^2) 1.78 mm in 33 s (most of it the refined cover's integrator allowance, step 4
#: of :mod:`~rgocp.reach.refined_cover`), with the splits 1.34 mm in 4.1 s and 1.73 mm in
#: 52 s (14.6 s the split grid alone, 4628 cells, rank two still not certified at 80 s);
#: 0.7 rad/s over 30 s at ``rho = 0.05`` (1.05 rad^2) 4.51 mm in 3.1 s (Gronwall's 582, the
#: bare hull's miss 2.69) and at ``rho = 0.1`` (2.1 rad^2) 38.5 mm in 8.9 s (Gronwall's
#: refused, 1.33 m); 0.3 rad/s over 80 s at ``rho = 0.05`` (1.2 rad^2) 5.32 mm in 49 s
#: (Gronwall's 967, miss 2.73). The largest sweep measured.
CAP_FAST_SWEEP = 2.2

#: Nor beyond this turn, rad (``|omega| T``): the refined cover's allowance (route 4 of
#: :mod:`~rgocp.dynamics.integration_error`, one variational step per step and cover motion)
#: grows with the turn, 33 s of the 36 at 24 rad above; not measured further.
CAP_FAST_TURN = 25.0

#: Longest turn, rad, of an interval of the grid on which the local bound's Volterra envelopes
#: step (:mod:`~rgocp.reach.local_bounds`, step 6), at the rate bound ``|omega| +
#: omega_radius``: the output intervals are cut to it (``_local_grid``), so the pad at a time
#: does not grow with coarser output times. Measured on "body, rate radius 0.02" (paper's
#: target, 30 s): the pad at 30 s is 34.9 mm on 1 s steps, 37.0 on 3 s, 137.7 on 10 s; 0.25
#: keeps every 1 s grid of ``python -m rgocp.bench hard`` (rates up to 0.234 rad/s) as it is.
LOCAL_GRID_ANGLE = 0.25

#: The rate ball's cover ``(shells, points)`` when ``omega_cover`` is not given, per frame of
#: the rate (see :func:`lifted_tube`). Body frame: 80 points on the inner shell (not the 30 of
#: ``(2, 120)``), because with the boundary case of :mod:`~rgocp.reach.rate_curvature` the rate
#: ball's rank-two interior case ``(Lambda delta)^2 / (2 |r|)`` decides otherwise (measured on
#: "body, rate radius 0.02", 30 s: pad 45.3 mm at ``(2, 120)``, 36.4 at ``(2, [60, 120])``,
#: 34.9 at ``(2, [80, 120])``, where the boundary case decides; the 0.005 rows unchanged).
#: With the finer cover of :mod:`~rgocp.reach.refined_rates` (branch rate36) the inner shells
#: no longer matter there: 18.7 mm at ``(1, 120)``, ``(2, 120)`` and the default alike, 13.7 at
#: ``(1, 200)`` (the default's 64521 grasp points).
DEFAULT_RATE_COVER = {"body": (2, [80, 120]), "world": (2, 120)}

#: Points of interior shell ``j`` (radius ``s_j``, unit ball) per boundary point: ``s_j^2`` times
#: this. With it and the default shell count the interior case (step 6) stayed at or below the
#: boundary case (step 5) on the paper's target for 100 to 2000 boundary samples under the global
#: bounds; with the boundary Jacobians (``sensitivities="boundary"``) it decides from about 300
#: boundary samples on (rttube34: 4.61 against 4.49 mm at 300, 1.07 against 0.63 mm at 2000),
#: where the interior samples' Jacobians (step 3) now lower it below the boundary case (1000
#: samples: 1.23 against 1.27 mm at 30 s, pad 1.86 -> 1.27 mm) at no new samples.
_INTERIOR_DENSITY = 0.5


@dataclass(frozen=True)
class LiftedTube:
    """Certified convex enclosures ``hull(points[:, i]) (+) B(pad[i])`` of the grasp positions.

    Attributes
    ----------
    times : ndarray, shape (T,)
        Times, s.
    points : ndarray, shape (K, T, 3)
        Grasp positions of the samples (orientation-major, then rate cover points), world, m.
    pad : ndarray, shape (T,)
        Certified ``eps(t)``, m: the orientation pad, ``center_radius`` and the allowances.
    pad_order : tuple of str
        Per time, ``"second"``, ``"first"`` or ``"exact"`` (body-frame rate known exactly: the
        derivative bounds are exact constants, the smaller of the two pads is used).
    reasons : tuple of str
        Per time, why the first-order pad was used, or ``""``.
    nominal : ndarray, shape (T, 3)
        Grasp position of the nominal motion (ball centre, nominal rate), m.
    samples : int
        Orientation samples (boundary and interior).
    boundary_samples : int
        Of them on the boundary sphere ``|xi| = rho``.
    boundary_chord : float
        Covering chord ``c_b`` of the boundary samples on the tangent sphere, rad.
    covering_radius : float
        Certified covering radius ``delta_B`` of the whole tangent ball, rad.
    omega_cover_size : int
        Rate cover points (1 without rate uncertainty).
    omega_cover_radius : float
        Covering radius of the rate cover, rad/s.
    pad_first, pad_second : ndarray, shape (T,)
        The first- and second-order orientation pads (before allowances and centre), m.
    boundary_miss, interior_miss : ndarray, shape (T,)
        The two cases of the second-order pad (steps 5 and 6), m.
    rate_pad : ndarray, shape (T,)
        The rate term of step 2, m: ``|r| L_omega delta_omega`` or, where smaller, the
        world-frame rate pad of :func:`~rgocp.reach.world_rates.world_rate_pad`.
    jacobian_bound : ndarray, shape (T,)
        ``L_P`` used on segments of length ``delta_B``, rad per rad.
    lipschitz : ndarray, shape (T,)
        ``L_f`` on the boundary segments, m per rad.
    hessian : ndarray, shape (T,)
        ``H`` on the boundary segments, m per rad^2: the bound of the quadratic form
        ``|D^2 f[v, v]|`` (step 3, ``|r| K_q + L_P L_f`` on the Gronwall route).
    second_variation : ndarray, shape (T,)
        ``K_1``, rad per rad^2.
    rank_two : ndarray of bool, shape (T,)
        Whether the interior case used the rank-2 bound (step 6) rather than ``H``.
    grasp_point : ndarray, shape (3,)
        Body frame, m.
    center : ndarray, shape (T, 3)
        Body origin, m.
    center_radius : float
        m.
    sensitivities : bool or str
        Whether the computed Jacobians at the samples entered the bounds (else ``L_1`` only):
        True (the variational equations, every sample and time), ``"boundary"`` (the boundary
        samples' at the last time, :mod:`~rgocp.reach.boundary_jacobians`) or False.
    interior_jacobians : bool
        Whether, with ``"boundary"``, the interior samples' ``|P_k|`` from one more motion each
        entered the interior case's ``L_P`` at the last time (step 3): only where that case
        exceeded the boundary case without them.
    bound : str
        ``"gronwall"`` (steps 1 to 8), ``"closed_form"`` (:mod:`rgocp.reach.axisymmetric`)
        or ``"local"`` (:mod:`rgocp.reach.local_bounds`); for the last two ``boundary_miss``
        is the worst second-order case, ``rate_pad`` is 0 because the rate ball's part is
        inside ``pad_first`` and ``pad_second`` (covered jointly with the orientation ball,
        or, for body-frame rate balls, bounded apart and added: ``local_bounds`` step 8, where
        ``lipschitz``, ``hessian`` and ``rank_two`` are the orientation cap's), and
        ``interior_miss``, ``jacobian_bound`` and ``second_variation`` are NaN: they have no
        counterpart.
    inertia_pad : ndarray, shape (T,), or None
        The inertia term with inertia uncertainty (included in :attr:`pad`), m: the largest
        cell drift of :mod:`~rgocp.reach.inertia_bounds`, or ``|r| theta_J`` (see
        :func:`lifted_tube`); the other per-time fields are then those of the grid inertia
        with the largest pad.
    inertia_grid : int
        Grid inertias whose samples :attr:`points` holds (1 without inertia uncertainty).
    rate_bound : str
        Which rate term of step 2 holds at the last time: ``"gronwall"`` (``|r| L_omega
        delta_omega``, also without rate uncertainty) or ``"world_rates"``
        (:func:`~rgocp.reach.world_rates.world_rate_pad`).
    orientation_bound : str
        ``"cap_grid"`` where the constants of :mod:`~rgocp.reach.world_orientation` (exact
        world-frame rate) lowered the orientation pad at the last time,
        ``"boundary_curvature"`` where the boundary case of
        :mod:`~rgocp.reach.boundary_curvature` (exact second-order term along the boundary
        samples) lowered it (after the grid's), ``"refined_cover"`` where the pad of a finer
        propagated cover against the same hull (:mod:`~rgocp.reach.refined_cover`, on the
        grid's constants) lowered it after both, else ``"gronwall"``.
    refined_pad : ndarray, shape (T,), or None
        That finer cover's orientation pad, m, where it was computed (``inf`` where it failed);
        :attr:`pad` takes the smaller of it and the samples' own at each time.
    nominal_orientation : tuple of ndarray or None
        ``(times (E,), R (E, 3, 3))``: the nominal motion's orientations at the extra times
        asked for with ``_nominal_times`` (:func:`lifted_tube`), from the samples' own
        integration; None where not asked for or not computed on this route.
    vertex_excess : ndarray, shape (T,), or None
        Where :func:`~rgocp.reach.thinning.thin_tube` kept only some samples: how far the
        dropped ones lie outside the kept ones' hull, m (included in :attr:`pad`; the other
        fields are the certificate of every sample).
    boundary_curvature : BoundaryCurvature or None
        The per-sample boundary case of :mod:`~rgocp.reach.boundary_curvature` where it
        entered :attr:`boundary_miss`, for the per-direction pads of
        :mod:`~rgocp.reach.facet_pad`; None on other routes.
    quadratic_variation : ndarray, shape (T,), or None
        ``K_q <= K_1``, the bound of the quadratic form ``|d_v (P v)|`` in :attr:`hessian`
        and in the interior case without rank two (step 3), rad per rad^2, on the Gronwall
        route; None elsewhere.
    """

    times: np.ndarray
    points: np.ndarray
    pad: np.ndarray
    pad_order: tuple[str, ...]
    reasons: tuple[str, ...]
    nominal: np.ndarray
    samples: int
    boundary_samples: int
    boundary_chord: float
    covering_radius: float
    omega_cover_size: int
    omega_cover_radius: float
    pad_first: np.ndarray
    pad_second: np.ndarray
    boundary_miss: np.ndarray
    interior_miss: np.ndarray
    rate_pad: np.ndarray
    jacobian_bound: np.ndarray
    lipschitz: np.ndarray
    hessian: np.ndarray
    second_variation: np.ndarray
    rank_two: np.ndarray
    grasp_point: np.ndarray
    center: np.ndarray
    center_radius: float
    sensitivities: bool
    bound: str = "gronwall"
    inertia_pad: np.ndarray | None = None
    inertia_grid: int = 1
    rate_bound: str = "gronwall"
    orientation_bound: str = "gronwall"
    refined_pad: np.ndarray | None = None
    nominal_orientation: tuple[np.ndarray, np.ndarray] | None = None
    vertex_excess: np.ndarray | None = None
    boundary_curvature: BoundaryCurvature | None = None
    quadratic_variation: np.ndarray | None = None
    interior_jacobians: bool = False

    #: The enclosure's name, as ``target.enclosure`` in a scenario.
    enclosure = "lifted"

    @property
    def nominal_grasp(self) -> np.ndarray:
        """Grasp position of the nominal motion, m, shape (T, 3) (:attr:`nominal`)."""
        return self.nominal

    @property
    def translation(self) -> np.ndarray:
        """Position of the body origin, m, shape (T, 3) (:attr:`center`)."""
        return self.center

    @property
    def translation_radius(self) -> float:
        """Radius of the position uncertainty ball, m (:attr:`center_radius`)."""
        return self.center_radius

    def summary(self) -> str:
        """One line on the enclosure at the last time, for a report."""
        thinned = (
            ""
            if self.vertex_excess is None
            else f" (thinned: +{1e3 * self.vertex_excess[-1]:.2f} mm for the dropped samples)"
        )
        return (
            f"lifted: {self.samples} orientation samples ({self.boundary_samples} on the "
            f"boundary), {len(self.target_set(-1).vertices)} hull vertices{thinned}, certified "
            f"pad {1e3 * self.pad[-1]:.2f} mm ({self.pad_order[-1]} order, {self.bound} bounds"
            + ("" if self.orientation_bound == "gronwall" else f", {self.orientation_bound}")
            + (", boundary Jacobians" if self.sensitivities == "boundary" else "")
            + (" (interior samples' too)" if self.interior_jacobians else "")
            + ")"
        )

    def certificate(self) -> dict[str, object]:
        """What certifies the enclosure at the last time, for ``result.json``."""
        return {
            "kind": self.enclosure,
            "samples": self.samples,
            "boundary_samples": self.boundary_samples,
            "pad_m": float(self.pad[-1]),
            "pad_order": self.pad_order[-1],
            "reason": self.reasons[-1],
            "boundary_chord": self.boundary_chord,
            "covering_radius": self.covering_radius,
            "lipschitz": float(self.lipschitz[-1]),
            "hessian": float(self.hessian[-1]),
            "sensitivities": self.sensitivities,
            "bound": self.bound,
            "rate_pad_m": float(self.rate_pad[-1]),
            "inertia_pad_m": 0.0 if self.inertia_pad is None else float(self.inertia_pad[-1]),
            "inertia_grid": self.inertia_grid,
            "rate_bound": self.rate_bound,
            "vertex_excess_m": 0.0 if self.vertex_excess is None else float(self.vertex_excess[-1]),
            "interior_jacobians": self.interior_jacobians,
        }

    def target_set(self, index: int = -1) -> TargetSet:
        """The certified set ``hull(points[:, index]) (+) B(pad[index])`` as a TargetSet.

        The points are grasp positions ``c + R_k r`` on the sphere of radius ``|r|`` about the
        body origin ``c``, so each is the largest in its own direction ``R_k r`` (strictly
        convex sphere): offered as the certificate that every point is a vertex (TargetSet's
        ``outward``, checked there; Qhull where it fails, the same vertices).
        """
        index = as_index(index, "index", len(self.times))
        points = self.points[:, index]
        return TargetSet(points, float(self.pad[index]), outward=points - self.center[index])

    def __repr__(self) -> str:
        return (
            f"LiftedTube({self.samples} samples, {len(self.times)} times to "
            f"{self.times[-1]:g} s, pad {1e3 * self.pad[-1]:.2f} mm at the end, "
            f"{self.pad_order[-1]} order)"
        )

    def support(self, directions: object, index: int = -1) -> np.ndarray:
        """Support function ``max_k a.p_k + pad`` at time index ``index``.

        Parameters
        ----------
        directions : array_like, shape (..., 3)
            Unit vectors.

        Returns
        -------
        ndarray, shape (...)
        """
        a = as_finite_array(directions, "directions", (3,), batched=True)
        return (a @ self.points[:, index].T).max(axis=-1) + self.pad[index]


def lifted_tube(
    body: RigidBody,
    orientation: GeodesicBall,
    times: object,
    grasp_point: object,
    *,
    center: object = (0.0, 0.0, 0.0),
    center_radius: float = 0.0,
    samples: int = 300,
    interior_shells: int | None = None,
    omega_cover: tuple[int, int | Sequence[int]] | None = None,
    order: Literal["first", "second"] = "second",
    sensitivities: bool | Literal["boundary"] = False,
    bound: Literal["auto", "gronwall", "closed_form", "local"] = "auto",
    inertia_tolerance: float | Sequence[float] = 0.0,
    inertia_grid: int = 3,
    rate_term: Literal["auto", "gronwall"] = "auto",
    orientation_term: Literal["auto", "curvature", "gronwall"] = "auto",
    _inertia_cell: tuple[np.ndarray, ...] | None = None,
    _nominal_times: object = None,
    _cap_bounds: CapBounds | None = None,
    _curved_miss: BoundaryCurvature | None = None,
    _checked: bool = False,
) -> LiftedTube:
    """Certified lifted target sets ``hull{c + R_k r} (+) B(eps)`` over a time grid.

    With inertia uncertainty the principal moments ``J_i`` lie in the box
    ``[(1 - tol_i) J_i, (1 + tol_i) J_i]`` (same principal axes), cut into ``inertia_grid``
    cells per axis, each with its centre ``J_g`` as a grid inertia whose motions from every
    (orientation, rate) sample ``x_k`` are sampled. With the Gronwall bounds (``bound``
    ``"auto"`` or ``"gronwall"``) the pad is certified in two moves, for every unit ``a``:

    a. *Orientation and rate, at the unknown inertia.* Let ``(x*, J*)`` attain ``sup a.f``;
       ``J*`` lies in the cell ``C_g`` of some ``J_g``. Steps 1 to 8 hold for the body of
       inertia ``J*`` with every constant taken over ``C_g`` (the gains use only the smallest
       and largest moment, ``|h| = |J w_B| <= |J_upper o A^T w_B|``), and without the
       computed Jacobians, so ``a.f(x*, J*) <= max_k a.f(x_k, J*) + eps_g``, ``eps_g`` the
       Gronwall pad at the constants of ``C_g``.
    b. *Inertia, at each sample.* From the same initial state ``|f(x_k, J*) - f(x_k, J_g)|
       <= d_k,g`` by :func:`~rgocp.reach.inertia_bounds.cell_drift` along the computed
       motion of ``(x_k, J_g)``.

    So the union of the grid's sample hulls padded by ``max_g (eps_g + max_k d_k,g)`` contains
    every realisation (measured on the paper's target at +-5 %, grid 3, 250 samples: 24.4 mm,
    of which 12.2 mm cell drift, against 188 mm for the route below; the cells cover the
    interior at full density with one shell more than the default, see
    ``_uncertain_inertia_tube``). Where that is refused (a
    cell drift fails, step 4 of ``inertia_bounds``, or a pad reaches ``|r|``) or with
    ``bound`` ``"local"`` or ``"closed_form"``, each grid inertia gets its own tube instead
    (exact constants), a realisation lies within that tube's pad of the motion with the same
    initial state and the nearest grid inertia, and within ``|r| theta_J(t)`` of that motion
    (:func:`~rgocp.reach.attitude_bounds.inertia_drift`, a global Gronwall bound, chord <=
    angle): the pad is ``max_g pad_g + |r| theta_J``.

    Parameters
    ----------
    body : RigidBody
        Torque-free dynamics with the nominal angular velocity, its frame and its uncertainty.
    orientation : GeodesicBall
        Uncertain initial orientation ``B(Ro, rho)``, ``rho > 0``.
    times : array_like, shape (T,)
        Increasing times, s, from 0.
    grasp_point : array_like, shape (3,)
        Body frame, m.
    center : array_like, shape (3,) or (T, 3), optional
        Body origin, m: fixed or a trajectory on the grid.
    center_radius : float, optional
        Radius of the centre's uncertainty ball, m (added to the pad).
    samples : int, optional
        Samples on the boundary sphere of the tangent ball, at least 4. The second-order pad
        shrinks like ``1 / samples``, the first-order one like ``1 / sqrt(samples)``.
    interior_shells : int, optional
        Interior shells of the whole-ball cover (radii ``s_j = j / (n + 1)`` times rho,
        ``ceil(samples s_j^2 / 2)`` points each, plus the centre); default
        ``max(1, round(samples^(1/3) / 3.3))``.
    omega_cover : (int, int or sequence of int), optional
        ``(shells, points)`` of the rate ball cover; unused without rate uncertainty. Default
        :data:`DEFAULT_RATE_COVER` of the rate's frame: ``(2, [80, 120])`` in the body frame,
        where the rate pad of the ``d``-only motions is cheap and the rate ball's boundary term
        dominated (rate radius 0.02 rad/s, 210 samples: pad 416 mm at ``(2, 24)``, 112 at
        ``(2, 60)``, 48 at ``(2, 120)`` in 1.0 s; with :mod:`~rgocp.reach.rate_curvature` its
        interior case decided at ``(2, 120)``: see :data:`DEFAULT_RATE_COVER`), and ``(2,
        120)`` in the world frame,
        where the rate term of step 2 is now of second order in the rate cover's chord
        (:mod:`~rgocp.reach.world_rates`; paper's target at ``rho = 0.35``, rate radius 0.01
        rad/s, centre radius 0.03 m, 210 samples: pad 162 mm and R_delta 1.19x its limit at
        ``(2, 24)``, 103 mm and 1.11x at ``(2, 60)``, 84.5 mm and 1.10x at ``(2, 120)``, in 3.0,
        3.8 and 11.6 s; ``python -m rgocp.bench hard``).
    order : {"first", "second"}, optional
        ``"second"`` uses the smaller of the two certified pads at each time.
    sensitivities : bool or "boundary", optional
        True: integrate the variational equations along the samples and use their computed
        Jacobians (step 3); False: the global bound ``L_1`` only (the default; the online
        loop's tubes); ``"boundary"`` (the scenarios' default): with a world-frame rate known
        exactly, not zero, and where the global bounds' pad stays within
        :data:`GRONWALL_ENOUGH` of ``|r|`` at every time (else as False: the costlier routes
        of ``orientation_term`` decide there, as without it), the boundary samples' Jacobians
        at the last time from one more motion each (:mod:`~rgocp.reach.boundary_jacobians`;
        the other times keep the global bounds: the RG-OCP and the online loop use the last
        target set only). On the paper's target (250 boundary samples, 30 s) the pad is
        5.454 mm against the variational route's 5.452 and the global bounds' 8.04, for about
        5 ms more reach CPU where the variational route costs about 40 (BENCHMARKS.md). With
        True, on the paper's target the Jacobians make the pad about 25 % smaller at the same
        samples but cost
        about 3.5 times the propagation, so for a given pad the global bounds with about 40 %
        more samples are faster (measured: 10.0 mm with 210 boundary samples in 22 ms against
        10.1 mm with 150 in 58 ms, ``python -m rgocp.bench.lifted``). With body-frame rates the
        Jacobians are exact constants and never integrated. Unused by the closed form.
    bound : {"auto", "gronwall", "closed_form", "local"}, optional
        Which derivative bounds certify the pad. ``"gronwall"``: steps 1 to 8 above (global
        Gronwall gains ``K_1``, ``L_omega``). ``"closed_form"``: an axisymmetric body's motion
        in closed form, its derivatives at every sample and polynomial-in-time second-order
        bounds, with the rate ball covered jointly with the orientation ball (no first-order
        rate term; :mod:`rgocp.reach.axisymmetric`); the interior shells then get the boundary's
        density, ``interior_shells`` defaulting to ``ceil(rho / c_b) - 1``. ``"local"``: any
        body; the first and second variations integrated exactly along every sample and only
        their change within a cover cell bounded, on each sample's own transition matrix
        (:mod:`rgocp.reach.local_bounds`), the rate ball covered jointly too. ``"auto"`` (the
        default) takes the local bound for every body-frame rate ball (axisymmetric bodies
        included; the closed form where it fails for one of them), the closed form for every
        other axisymmetric body (two principal moments equal in floating point) with an
        uncertain motion; for any other it computes the Gronwall bounds first and keeps
        them where their pad (without the centre ball) stays within :data:`GRONWALL_ENOUGH`
        of ``|r|`` at every time, else it computes the local bound too and keeps the smaller
        pad at the last time (Gronwall alone where the local bound fails: a Volterra check of
        :mod:`~rgocp.reach.local_bounds` or a pad beyond ``|r|``; a refusal then names both).
        Exceptions: the exact case (body-frame rate known exactly: steps 1 to 8 with exact
        constants), fast tumbles with world-frame rates (more than :data:`LOCAL_MAX_TURN`
        over the horizon: the cells' envelopes outgrow the exact variations there), a
        world-frame rate ball (Gronwall, with the second-order rate term of
        :mod:`~rgocp.reach.world_rates`: the joint local pad was larger there and 16 times
        slower) and inertia uncertainty (Gronwall over the box plus the
        cell drift, above). Measured with ``python -m rgocp.bench hard`` (2e4 independent
        realisations): on the paper's target at 250 boundary samples the local pad is 4.1 mm
        against Gronwall's 8.4 (8.0 since ``H`` takes ``K_q``, 5.45 with
        ``sensitivities="boundary"``, 2026-12-25; bare hull's miss 1.9 mm; 1.029x its limit
        with Gronwall's, 1.027x with ``K_q``, 1.019x with the boundary Jacobians)
        but costs 0.4 s against 21 ms (``lifted_tube`` alone, 2026-12-24), so ``"auto"`` keeps
        Gronwall there; a
        body-frame rate radius of 0.005 rad/s: 39 mm against 172 (1.09x against 1.46x; the
        step 8 of the local bound and the ``(2, 120)`` rate cover: see ``BENCHMARKS.md``); at
        ``rho = 0.5`` the Gronwall pad is the smaller (57 against 72 mm). On an axisymmetric
        body ``J = (30, 30, 50)`` at a world rate of 0.25 rad/s over 30 s, grasp
        ``(1, 1, 0)``, ``rho = 0.17``, 300 boundary samples: Gronwall refuses (pad 2.08 m),
        the closed form certifies 11.7 mm (:mod:`rgocp.reach.axisymmetric_taylor`; 50 mm by
        its product-rule bounds) against a bare hull's miss of 4.4 mm; with a
        body-frame rate ball of 0.005 rad/s (rate ``(0.05, 0.1, 0.2)``, 210 samples, rate
        cover ``(2, 24)``) the local bound certifies 58 mm in 0.5 s, the closed form 74 mm in
        3.4 s.
    inertia_tolerance : float or array_like, shape (3,), optional
        Relative half-width of the box of each principal moment (0.05 for +-5 %), in
        ``[0, 1)``. Every inertia of the box must be physical: ``(1 + tol_i) J_i <=
        (1 - tol_j) J_j + (1 - tol_k) J_k`` for every ``i`` (the triangle inequalities at the
        worst corner), else :class:`~rgocp.InvalidInputError`.
    inertia_grid : int, optional
        Grid points per principal moment (with a non-zero tolerance); the inertia term
        falls like ``1 / inertia_grid``, the cost grows like its cube.
    rate_term : {"auto", "gronwall"}, optional
        The rate term of step 2 with a world-frame rate ball: ``"auto"`` computes the rate pad
        of :mod:`~rgocp.reach.world_rates` where the Gronwall pad exceeds
        :data:`GRONWALL_ENOUGH` of ``|r|`` and takes the smaller term at each time;
        ``"gronwall"`` keeps ``|r| L_omega delta_omega`` (a tube in tens of milliseconds where
        the world-frame pad costs about a second: the online re-plans' budget).
    orientation_term : {"auto", "curvature", "gronwall"}, optional
        The constants of step 3 with a world-frame rate known exactly (``omega_radius = 0``)
        on the Gronwall route: ``"auto"`` also computes those of
        :mod:`~rgocp.reach.world_orientation` (the computed motions of a grid over the body
        rates ``R0(xi)^T w0``) where the Gronwall pad exceeds its gate (:data:`GATE_SAMPLES`)
        and the body turns at most :data:`CAP_MAX_TURN` over the horizon (and at most
        :data:`CAP_MAX_SWEEP` divided by the orientation radius), or beyond that turn (up to
        :data:`CAP_FAST_TURN`), without the splits for rank two, at most
        :data:`CAP_FAST_SWEEP` divided by it, and takes
        the smaller of each at each time (:attr:`LiftedTube.orientation_bound` says whether
        they lowered the pad at the last time; where rank two is still not certified the
        interior is re-covered densely, step 3); and, where the Gronwall pad exceeds its gate
        and the boundary case of step 5 is the larger at
        the last time, the boundary case of :mod:`~rgocp.reach.boundary_curvature` (the
        exact second-order term and quadratic model along every boundary sample's motion,
        about 0.5 s of CPU at 250 samples), taken where smaller; ``"curvature"`` as
        ``"auto"`` but that boundary case also where Gronwall's pad is within
        :data:`GRONWALL_ENOUGH` (the paper's target: pad 8.04 -> 5.16 mm, ``R_delta`` 1 %
        smaller, the reach about 25 times longer, BENCHMARKS.md); ``"gronwall"`` keeps
        Gronwall's alone (the online re-plans' budget: the grid costs seconds to a minute).
    _inertia_cell : tuple of ndarray, optional
        Internal (the inertia box's Gronwall tubes): principal axes (3, 3) and ``body``'s cell
        ``(lower, upper)`` of principal moments along those axes (``body``'s moments are the
        cell's centre); the Gronwall constants then hold for every inertia of the cell and
        the pad adds the cell drift of :func:`~rgocp.reach.inertia_bounds.cell_drift` at
        every sample.
    _nominal_times : array_like, shape (E,), optional
        Internal (the online loop's next priors): times in ``(0, times[-1])``, s, at which
        the nominal motion's orientations are wanted too (:attr:`LiftedTube.nominal_orientation`).
        They are output times of the samples' own integration, whose steps depend only on the
        last time, so the tube is the same with or without them (to rounding); given on the
        Gronwall route only (elsewhere the attribute is None).
    _cap_bounds : CapBounds, optional
        Internal (the dense re-cover of step 3): the body-rate grid's constants of
        :func:`~rgocp.reach.world_orientation.cap_orientation_bounds` for this body, ball,
        times and grasp point, used instead of computing them; the interior is then covered
        at full density.
    _curved_miss : BoundaryCurvature, optional
        Internal (the same re-cover for the boundary case of
        :mod:`~rgocp.reach.boundary_curvature`): that case (its ``miss``, per time) for this
        body, ball, boundary samples and times, with constants of a coarser cover (larger,
        so still bounds), used instead of computing it; the interior is then covered at full
        density.
    _checked : bool, optional
        Internal (the auto route's Gronwall tube, tried first): the inputs are the caller's,
        checked and converted there (times, grasp point, centres (T, 3), options; no inertia
        tolerance), and are not checked again (the online cycle's tubes take this route).

    Returns
    -------
    LiftedTube
    """

    def forwarded(**own: object) -> dict[str, object]:
        """The keywords passed on to the tubes this call builds (the inertia box's members,
        the auto route's Gronwall tube), with the checked centre, and ``own``."""
        return {
            "center": translation,
            "center_radius": center_radius,
            "samples": samples,
            "interior_shells": interior_shells,
            "omega_cover": omega_cover,
            "order": order,
            "sensitivities": sensitivities,
            "rate_term": rate_term,
            "orientation_term": orientation_term,
            **own,
        }

    if _checked:  # the auto route's own Gronwall tube: the values its caller checked
        r, translation = grasp_point, center
    else:
        times, r, translation, center_radius, samples = check_target_inputs(
            body, orientation, times, grasp_point, center, center_radius, samples
        )
        if _nominal_times is not None:
            extra = as_finite_array(_nominal_times, "_nominal_times", (None,))
            if np.any(extra <= 0) or np.any(extra >= times[-1]):
                raise InvalidInputError(
                    f"Expected `_nominal_times` within (0, {times[-1]:g}) s, got {extra.tolist()}."
                )
        tolerance = np.broadcast_to(as_finite_array(inertia_tolerance, "inertia_tolerance"), (3,))
        if np.any(tolerance < 0) or np.any(tolerance >= 1):
            raise InvalidInputError(
                f"Expected `inertia_tolerance` in [0, 1), got {np.asarray(inertia_tolerance)!r}."
            )
        if np.any(tolerance > 0):
            grid = as_positive_int(inertia_grid, "inertia_grid")
            return _uncertain_inertia_tube(
                body, orientation, times, r, tolerance, grid, **forwarded(bound=bound)
            )
        if not np.any(r):
            # Rotations do not move the origin: there is nothing to lift (the target set is the
            # centre ball); name it rather than build a degenerate set.
            raise InvalidInputError(
                "Expected `grasp_point` to be non-zero, got the origin: the target's position "
                "uncertainty is then its centre ball alone."
            )
        as_choice(order, "order", ("first", "second"))
        if not isinstance(sensitivities, (bool, np.bool_)) and sensitivities != "boundary":
            raise InvalidInputError(
                f"Expected `sensitivities` to be True, False or 'boundary', got {sensitivities!r}."
            )
        as_choice(rate_term, "rate_term", ("auto", "gronwall"))
        as_choice(orientation_term, "orientation_term", ("auto", "curvature", "gronwall"))
        as_choice(bound, "bound", ("auto", "gronwall", "closed_form", "local"))
    axisymmetric = symmetry(body) is not None
    if bound == "closed_form" and not axisymmetric:
        raise InvalidInputError(
            "Expected `bound='closed_form'` only for an axisymmetric body (two principal "
            f"moments equal), got principal moments {body.principal_moments}."
        )
    exact_case = body.omega_frame == "body" and body.omega_radius == 0
    # Body-frame rate balls go to the local bound under "auto", axisymmetric bodies included:
    # its rate pad of the d-only motions plus the exact cap's pad (local_bounds, step 8) was
    # the tighter and the cheaper (J = (30, 30, 50), rate radius 0.005, 210 samples, rate
    # cover (2, 24): 58 mm in 0.5 s against the closed form's 74 mm in 3.4 s).
    body_rates = body.omega_frame == "body" and body.omega_radius > 0
    closed = bound == "closed_form" or (
        bound == "auto" and axisymmetric and not exact_case and not body_rates
    )
    # World-frame rate balls stay on the Gronwall bounds under "auto", whose rate term is the
    # second-order pad of world_rates where smaller: covered jointly at the rate cover (2, 24)
    # the local pad was 452 mm on the hard case rho 0.35 + rate 0.01 (Gronwall with the world
    # rate pad: 132 mm, centre ball aside) and cost 15x the time (one 6-input variational
    # integration per pair); bound="local" still takes it.
    world_rates = body.omega_frame == "world" and body.omega_radius > 0
    # Nor does "auto" try it on fast tumbles (the body turns more than LOCAL_MAX_TURN over the
    # horizon): there the cells' Volterra envelopes outgrow the exact variations (0.3 rad/s
    # over 60 s: refused at 210 samples, 1.7x its limit at 1000) and the integration costs
    # seconds per tube.
    turn = (float(np.linalg.norm(body.omega)) + body.omega_radius) * float(times[-1])
    local = bound == "local" or (
        bound == "auto"
        and not closed
        and not exact_case
        and not world_rates
        and (body_rates or turn <= LOCAL_MAX_TURN)
    )
    if bound == "local" and exact_case:
        raise InvalidInputError(
            "Expected `bound='local'` only with an uncertain motion (world-frame rates or "
            "`omega_radius` > 0): with the body-frame rate known exactly the bounds are exact."
        )
    fallback = ""
    gronwall = None
    if local and bound == "auto" and not axisymmetric:
        # The Gronwall bounds first: they cost a few per cent of the local ones, and where
        # their pad is already small next to the grasp radius the local bound's few
        # millimetres are not worth 20 to 50 times the time (paper: 10.0 against 5.0 mm,
        # R_delta 1.04x against 1.02x its limit, 20 ms against 0.5 s). Tried before the
        # covers below are built, which only the local bound needs (the online cycle's
        # tubes return here; a bad `interior_shells` or `omega_cover` fails there too and
        # is then refused below with its own message).
        try:
            own = {"bound": "gronwall", "_nominal_times": _nominal_times, "_checked": True}
            gronwall = lifted_tube(body, orientation, times, r, **forwarded(**own))
        except InvalidInputError as exc:
            fallback = str(exc)
        else:
            if np.all(gronwall.pad - center_radius <= GRONWALL_ENOUGH * np.linalg.norm(r)):
                return gronwall

    rho = orientation.radius
    chord = float(2.0 * rho * np.sin(sphere_cover(samples)[1] / 2.0))
    default_shells = interior_shells is None
    # A dense interior (the closed form's) where the body-rate grid's constants hold but
    # rank two does not (_cap_bounds given: see the densify step below).
    dense = closed or _cap_bounds is not None or _curved_miss is not None
    if interior_shells is None:
        if dense:
            interior_shells = max(1, int(np.ceil(rho / chord)) - 1)
        else:
            interior_shells = _default_interior_shells(samples)
    interior_shells = as_positive_int(interior_shells, "interior_shells")
    # Full density on an inertia cell too: there rank two is not certified, and the interior
    # case's delta_B is set by the spacing within the shells (see _uncertain_inertia_tube).
    density = 1.0 if dense or _inertia_cell is not None else _INTERIOR_DENSITY
    radii = np.arange(1, interior_shells + 2) / (interior_shells + 1)
    counts = [max(4, int(np.ceil(density * samples * s * s))) for s in radii[:-1]]
    unit, unit_radius, turns = _tangent_cover(interior_shells + 1, (*counts, samples), rho)
    tangents = rho * unit
    boundary = np.zeros(len(unit), bool)
    boundary[-samples:] = True
    delta_b = rho * unit_radius

    if body.omega_radius > 0:
        if omega_cover is None:
            omega_cover = DEFAULT_RATE_COVER[body.omega_frame]
        try:
            shells, points = omega_cover
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(
                f"Expected `omega_cover` to be a pair (shells, points), got {omega_cover!r}."
            ) from exc
        rate_unit, rate_radius = ball_cover(shells, points)
        omega_offsets = body.omega_radius * rate_unit
        delta_omega = body.omega_radius * rate_radius
        outer = points if isinstance(points, (int, np.integer)) else list(points)[-1]
        rate_chord = float(2.0 * body.omega_radius * np.sin(sphere_cover(outer)[1] / 2.0))
        rate_boundary = np.isclose(np.linalg.norm(rate_unit, axis=1), 1.0, rtol=0, atol=1e-12)
    else:
        omega_offsets, delta_omega, rate_chord = np.zeros((1, 3)), 0.0, 0.0
        rate_boundary = np.zeros(1, bool)
    n_rates = len(omega_offsets)
    # The arguments of a product-ball tube after its kind (closed form or local).
    product = (
        body,
        orientation,
        times,
        r,
        translation,
        center_radius,
        tangents,
        boundary,
        omega_offsets,
        rate_boundary,
        (chord, rate_chord),
        (delta_b, delta_omega),
        samples,
        order,
    )
    if closed:
        return _product_ball_tube("closed_form", *product)

    if local:  # the local bound, kept where its pad is the smaller (Gronwall's tried above)
        try:
            tube = _product_ball_tube("local", *product)
        except InvalidInputError as exc:
            if gronwall is not None:
                return gronwall
            if bound == "auto" and axisymmetric:
                # A body-frame rate ball the local cells cannot certify: the closed form.
                return _product_ball_tube("closed_form", *product)
            if bound == "local" or fallback:
                raise InvalidInputError(
                    f"{exc}" + (f" The Gronwall bounds refused too: {fallback}" if fallback else "")
                ) from exc
            raise
        # Both are certificates: keep the smaller pad at the last time.
        if gronwall is not None and gronwall.pad[-1] < tube.pad[-1]:
            return gronwall
        return tube

    # The nominal motion first, then every (orientation, rate) pair, orientation-major.
    R0 = orientation.center @ turns
    pairs_R0 = np.concatenate([R0[:1], np.repeat(R0[1:], n_rates, 0)])
    rates = _pair_rates(body, R0, pairs_R0, omega_offsets)
    # With body-frame rates P = Ro J_l(xi) exactly (step 3): the computed Jacobians add nothing;
    # over an inertia box they would hold at one inertia only.
    world_frame = body.omega_frame == "world" and _inertia_cell is None
    variational = sensitivities is not None and not isinstance(sensitivities, str)
    variational = variational and bool(sensitivities) and world_frame
    # The integrator's error allowance for these motions (the floor on slow tumbles), on the
    # step grids of the batch below that gives the samples' orientations: the variational
    # batch may fall back to the short step alone.
    allowance = integration_allowance(body, rates, times, sensitivity=variational)
    omega_max = float(np.linalg.norm(body.omega)) + body.omega_radius
    moments = body.principal_moments
    if _inertia_cell is None:
        momenta = np.linalg.norm(np.einsum("kij,jl,kl->ki", pairs_R0, body.inertia, rates), axis=1)
    else:
        # Every inertia of the cell: the gains take its extreme moments (they use only the
        # smallest and the largest), |h| = |J w_B| its largest over the cell, at the corner of
        # the largest moments.
        axes, cell_lower, cell_upper = _inertia_cell
        moments = np.array([cell_lower.min(), cell_upper.max()])
        momenta = np.linalg.norm(cell_upper * (rates @ axes), axis=1)
    # |h| over the input set: the samples' momenta plus h's Lipschitz bounds in xi (step 7 of
    # attitude_bounds, k_1) and in the rate (J_max), over the covering radii.
    j_max, j_min = float(moments.max()), float(moments.min())
    momentum_max = (
        float(momenta.max()) + (j_max - j_min) * omega_max * delta_b + j_max * delta_omega
    )
    l_1, k_1 = variation_bounds(moments, omega_max, times, body.omega_frame, momentum_max)

    _, gain_omega = drift_gains(moments, omega_max, times, body.omega_frame)
    size = float(np.linalg.norm(r))
    # H needs only the quadratic form of the second variation (Taylor along the segment); with
    # body-frame rates P = Ro J_l(xi) and that form is cap_curvature(rho) (attitude_bounds,
    # step 7), not the bilinear 1/2; with world-frame rates its own Gronwall bound K_q
    # (attitude_bounds, step 11: the same comparison from cap_curvature(rho), not 1/2).
    if body.omega_frame == "body":
        k_quad = np.minimum(k_1, cap_curvature(rho))
    else:
        k_quad = np.minimum(
            k_1, quadratic_variation_bound(moments, omega_max, times, rho, momentum_max)
        )
    separation = separation_gain(moments, omega_max, times, body.omega_frame)
    # "boundary": the boundary samples' Jacobians from one more motion each (boundary_jacobians;
    # an exact world rate, not zero; not with the online loop's _nominal_times), only where
    # the global bounds' pad stays within GRONWALL_ENOUGH of |r| at every time, where on
    # covers no finer than the paper's no costlier route follows (the paper's target; on finer
    # ones the scaled gate below may still take them, after these Jacobians): elsewhere the
    # routes and their gates are today's (a lower Gronwall pad would skip the boundary
    # curvature or the body-rate grid, whose pads are the smaller there: 100 samples, 14.9
    # against 8.1 mm).
    directions = None
    if (
        sensitivities == "boundary"
        and world_frame
        and body.omega_radius == 0
        and order == "second"  # the first-order pad takes no L_f
        # boundary_jacobians' difference quotient takes the allowance's floor as its error
        and np.all(allowance == ALLOWANCE_FLOOR)
        and _global_pad(
            (l_1, k_1, k_quad), separation, size * gain_omega * delta_omega, (rho, chord, delta_b),
            size, order, body.omega_frame,
        ) <= GRONWALL_ENOUGH * size
    ):  # fmt: skip
        step = difference_step(float(k_1[-1]))
        if np.any(body.omega) and step <= delta_b and _nominal_times is None:
            directions = boundary_directions(
                body, pairs_R0[1:][boundary], tangents[boundary], rates[1:][boundary], step
            )
            # The samples are integrated below in one batch with these motions, whose energy
            # may set another step grid: the allowance taken above must hold for that batch
            # (and the difference quotient needs it at the floor), else the plain batch stays.
            every = np.concatenate([pairs_R0, directions.starts])
            joint = allowance_or_inf(body, body._initial_body_rates(every), times)
            if not np.all(joint == ALLOWANCE_FLOOR):
                directions = None
    nominal_orientation = None
    if variational:
        R, _, S, _ = body.propagate_with_sensitivity(pairs_R0, rates, times)
        grasp = R @ r  # (K + 1, T, 3), relative to the centre
    elif directions is not None:
        # The samples and the extra motions in one batch (``every``, above): the grasp points
        # of the former, the quaternions of the boundary samples and the extra motions.
        grasp, quaternions = body._turned_points(
            every, body._initial_body_rates(every), times, r, quaternions=len(pairs_R0)
        )
    elif _nominal_times is not None and len(omega_offsets) == 1:
        extra = np.asarray(_nominal_times, dtype=float)  # checked on entry
        grasp, R_extra = _sample_grasps(
            body, pairs_R0, rates, R0, omega_offsets, times, r, extra=extra
        )
        nominal_orientation = (extra, R_extra)
    else:
        grasp = _sample_grasps(body, pairs_R0, rates, R0, omega_offsets, times, r)
    nominal, grasp = grasp[0], grasp[1:]

    if variational:
        # Body form of P (same singular values): Sigma_k = S_k J_r(xi_k), |Df_k| = |hat(r) Sigma_k|.
        jr = np.repeat(so3.right_jacobian(tangents), n_rates, 0)
        sigma = S[1:] @ jr[:, None]
        s_big, s_small = _singular_extremes(sigma)  # (K, T) each
        df = largest_singular_value(so3._hat(r) @ sigma)
        on_boundary = np.repeat(boundary, n_rates)
        # The error of the computed S, derived for these motions (the floor on slow tumbles).
        trust = sensitivity_allowance(body, rates, times, floor=SENSITIVITY_ALLOWANCE)
        p_max = s_big.max(axis=0) + trust
        p_max_b = s_big[on_boundary].max(axis=0) + trust
        df_max_b = df[on_boundary].max(axis=0) + trust * np.linalg.norm(r)
        s_min = s_small.min(axis=0) - trust
    else:
        # Only the global bounds: |P| <= L_1 below; invertibility from the separation gain.
        p_max, p_max_b, df_max_b = np.full((3, len(times)), np.inf)  # three arrays
        s_min = np.full(len(times), -np.inf)
    if directions is not None:
        # The boundary samples' |P_k| and |Df_k| (boundary_jacobians, steps 1 to 6) at the last
        # time, the only one the RG-OCP and the online loop use (elsewhere the global bounds
        # stay: their evaluation at all 31 times cost more than the extra motions): the
        # boundary case's L_P and L_f there; the interior case keeps L_1 (interior samples are
        # not differenced), rank two the separation gain's.
        count, last = len(pairs_R0), [len(times) - 1]
        try:
            bounds = boundary_jacobians(
                body,
                directions,
                quaternions[1:count, last][boundary],
                quaternions[count:, last],
                grasp[:, last][boundary],
                times[last],
                r,
                l_1[last],
                k_1[last],
                SENSITIVITY_ALLOWANCE,
            )
        except InvalidInputError:  # the difference step's angles too large: global bounds
            bounds = (np.inf, np.inf)
        # Where a bound is not finite (overflow), the global bounds stay (inf is no bound).
        p_max_b[last], df_max_b[last] = (np.where(np.isfinite(b), b, np.inf) for b in bounds)
        # The tube claims the boundary Jacobians only where one of their bounds entered it.
        if not (np.all(np.isfinite(p_max_b[last])) or np.all(np.isfinite(df_max_b[last]))):
            directions = None
    # Step 3 on the boundary segments (length <= chord) and on the ball's (<= delta_B).
    jac_b = np.minimum(l_1, p_max_b + k_1 * chord)
    # L_f <= |Df_k| + c (|r| K_1 + L_P L_f), solved for L_f where L_P c < 1, else |r| L_P.
    lip_b = _segment_lipschitz(df_max_b, size, k_1, jac_b, chord)
    hess_b = size * k_quad + jac_b * lip_b
    jac = np.minimum(l_1, p_max + k_1 * delta_b)
    boundary_miss = (lip_b / rho + hess_b) * chord**2 / 2.0
    # P(xi*) is invertible if a sample's is and the segment cannot close the gap (Weyl), or
    # wherever the global lower gain of attitude_bounds (step 5) certifies it for the whole ball.
    rank_two = (s_min - k_1 * delta_b > 0) | (separation > 0) | (body.omega_frame == "body")
    without = size * (k_quad + jac**2) * delta_b**2 / 2.0  # the interior case without rank two
    interior_jacobians = False
    if (
        directions is not None
        and np.isfinite(p_max_b[-1])
        and np.any(~boundary)
        and np.where(rank_two, size * (jac * delta_b) ** 2 / 2.0, without)[-1] > boundary_miss[-1]
    ):
        # The interior case decides at the last time (the paper's target from about 300
        # boundary samples on): every sample's |P_k| from one more motion each (step 3; the
        # boundary samples' bound above, the interior ones' by the same steps of
        # boundary_jacobians in a batch of their own, only here: it costs their motions again).
        # L_P on the ball's segments (length <= delta_B from a sample of either kind) is then
        # max_k |P_k| + K_1 delta_B, as with the computed sensitivities.
        inner = ~boundary
        inside = sample_jacobian_bound(
            body,
            pairs_R0[1:][inner],
            tangents[inner],
            quaternions[1 : len(pairs_R0), -1][inner],
            times,
            float(l_1[-1]),
            float(k_1[-1]),
            directions.step,
            SENSITIVITY_ALLOWANCE,
        )
        if np.isfinite(inside):
            p_max[-1] = max(float(p_max_b[-1]), inside)
            jac = np.minimum(l_1, p_max + k_1 * delta_b)
            without = size * (k_quad + jac**2) * delta_b**2 / 2.0
            interior_jacobians = True

    rate_pad = size * gain_omega * delta_omega
    rate_bound = "gronwall"
    world_term = None
    # Gronwall's pad alone (the orientation pad as below, with the rank two known so far).
    interior_g = np.where(rank_two, size * (jac * delta_b) ** 2 / 2.0, without)
    first_g = size * jac * delta_b
    own_g = np.minimum(np.maximum(boundary_miss, interior_g), first_g)
    gronwall_pad = (first_g if order == "first" else own_g) + rate_pad
    # The gate of the orientation pad's costlier routes below (the body-rate grid, the boundary
    # curvature, the dense re-cover), scaled to the cover's fineness (GATE_SAMPLES); they run
    # on an exact world rate only, where gronwall_pad is the orientation pad.
    enough = _gronwall_enough(gronwall_pad, size, samples, rho)
    if (
        body.omega_frame == "world"
        and body.omega_radius > 0
        and _inertia_cell is None
        and rate_term == "auto"
        and not np.all(gronwall_pad <= GRONWALL_ENOUGH * size)
    ):
        # Step 2 at second order (world_rates): the rate move at a fixed orientation is a body
        # rate ball's, bounded on the computed motions of a grid over the body rates. Its
        # step 6 certifies rank two from the same grid; the grid is refined for it only where
        # that case would otherwise exceed the boundary case. Not tried where Gronwall's pad
        # stays within GRONWALL_ENOUGH of |r| (it costs seconds: the online cycle's tubes).
        try:
            world = world_rate_pad(
                body,
                orientation.center,
                rho,
                times,
                r,
                chord=rate_chord,
                covering=delta_omega,
                refine=bool(np.any(~rank_two & (without > boundary_miss))),
            )
        except InvalidInputError:  # its variations failed to integrate: Gronwall's term alone
            world = None
        if world is not None:
            own = world.first if order == "first" else np.minimum(world.first, world.second)
            world_term = own
            if own[-1] < rate_pad[-1]:
                rate_bound = "world_rates"
            rate_pad = np.minimum(rate_pad, own)
            rank_two = rank_two | (world.orientation_floor > 0)
    orientation_bound = "gronwall"
    cap = None
    densify = False
    spin = float(np.linalg.norm(body.omega)) * float(times[-1])  # |omega| T, rad
    # Within CAP_MAX_TURN the grid as measured there (its splits for rank two included);
    # beyond it, only a small sweep (CAP_FAST_SWEEP) up to CAP_FAST_TURN, without those splits.
    within_turn = spin <= CAP_MAX_TURN and spin * rho <= CAP_MAX_SWEEP
    if _cap_bounds is not None or (
        body.omega_frame == "world"
        and body.omega_radius == 0
        and np.any(body.omega)
        and _inertia_cell is None
        and orientation_term != "gronwall"
        and (within_turn or (spin * rho <= CAP_FAST_SWEEP and spin <= CAP_FAST_TURN))
        and not enough
    ):
        # Step 3 on the computed motions of a grid over the body rates R0(xi)^T w0 of an exact
        # world rate (world_orientation): L_P, L_f and H over the whole ball, used where
        # smaller than Gronwall's (both bound the same derivatives). Not tried where
        # Gronwall's pad stays within GRONWALL_ENOUGH of |r| (the grid costs seconds). Its
        # cells are split for the rank-two case (step 6) only where, at the last time, that
        # case is not certified and the interior bound exceeds the boundary one: splitting
        # costs tens of seconds (0.3 rad/s, 30 s: 3100 cells, pad 208 -> 38 mm).
        try:
            cap = _cap_bounds or cap_orientation_bounds(
                body,
                orientation.center,
                rho,
                times,
                r,
                split=within_turn and bool(~rank_two[-1] & (without[-1] > boundary_miss[-1])),
            )
        except InvalidInputError:  # its variations failed to integrate: Gronwall's alone
            cap = None
        if cap is not None:
            before = _orientation_pad(boundary_miss, rank_two, jac, without, delta_b, size)
            jac_b = np.minimum(jac_b, cap.jacobian)
            lip_b = np.minimum(lip_b, cap.lipschitz)
            hess_b = np.minimum(hess_b, cap.hessian)
            boundary_miss = np.minimum(boundary_miss, (lip_b / rho + hess_b) * chord**2 / 2.0)
            jac = np.minimum(jac, cap.jacobian)
            without = np.minimum(without, cap.hessian * delta_b**2 / 2.0)
            rank_two = rank_two | (cap.floor > 0)
            after = _orientation_pad(boundary_miss, rank_two, jac, without, delta_b, size)
            if after[-1] < before[-1]:
                orientation_bound = "cap_grid"
            # Rank two not certified at the last time and the interior case the larger: the
            # same constants on a denser interior cover (below; they do not depend on it).
            densify = (
                _cap_bounds is None
                and default_shells
                and order == "second"
                and not rank_two[-1]
                and without[-1] > boundary_miss[-1]
            )
    # H with L_f <= |r| L_P without rank two.
    interior_miss = np.where(rank_two, size * (jac * delta_b) ** 2 / 2.0, without)
    curvature = _curved_miss
    curved = None if curvature is None else curvature.miss
    if curved is not None or (
        body.omega_frame == "world"
        and body.omega_radius == 0
        and _inertia_cell is None
        and order == "second"
        and boundary_miss[-1] > interior_miss[-1]
        and (orientation_term == "curvature" or (orientation_term == "auto" and not enough))
    ):
        # Step 5 from the exact second-order term along every boundary sample's motion
        # (boundary_curvature): the gradient and Hessian terms as one computed vector, only
        # its change over the cell bounded. Where it fails, Gronwall's boundary case stays.
        if curved is None:
            curvature = _curved_boundary_miss(
                body,
                orientation,
                tangents[boundary],
                times,
                r,
                chord,
                (l_1, jac_b),
                lip_b,
                k_1,
                momentum_max,
            )
            curved = None if curvature is None else curvature.miss
        if curved is not None:
            before = max(boundary_miss[-1], interior_miss[-1])
            boundary_miss = np.minimum(boundary_miss, curved)
            if max(boundary_miss[-1], interior_miss[-1]) < before:
                orientation_bound = "boundary_curvature"
            # The interior case now the larger at the last time: the same bound on the dense
            # interior cover (as for the grid above; the boundary samples are the same). Not
            # where Gronwall's pad stays within GRONWALL_ENOUGH of |r| (the paper's target:
            # more samples cost build and solve time for a pad already within 3x its miss).
            densify = densify or (
                _curved_miss is None
                and default_shells
                and interior_miss[-1] > boundary_miss[-1]
                and not enough
            )
    pad_second = np.maximum(boundary_miss, interior_miss)
    pad_first = size * jac * delta_b

    if _inertia_cell is None:
        inertia_pad = None
        inertia_term = np.zeros(len(times))
    else:
        inertia_pad = inertia_term = cell_drift(
            (cell_lower + cell_upper) / 2,
            (cell_lower, cell_upper),
            axes,
            pairs_R0[1:],
            rates[1:],
            times,
            r,
        ).max(axis=0)
    exact = body.omega_frame == "body" and body.omega_radius == 0
    use_second = (pad_second <= pad_first) if order == "second" else np.zeros(len(times), bool)
    orientation_pad = np.where(use_second, pad_second, pad_first)
    pad = orientation_pad + rate_pad + inertia_term + size * allowance + center_radius
    second_name = "exact" if exact else "second"
    pad_order = tuple(second_name if s else "first" for s in use_second)
    if order == "first":
        reasons = tuple("order='first' requested" for _ in use_second)
    else:
        reasons = tuple(
            ""
            if s
            else f"second-order pad {b:.3g} m >= first-order {a:.3g} m"
            + ("" if ok else " (rank 2 not certified inside the ball)")
            for s, a, b, ok in zip(use_second, pad_first, pad_second, rank_two, strict=True)
        )
    total = orientation_pad + rate_pad + inertia_term
    refined = None
    if cap is not None and order == "second":
        # Steps 5 to 7 again on a finer cover of propagated motions (refined_cover): its chords
        # shrink, the hull does not grow. Only constants over the whole ball enter (Gronwall's
        # L_1, K_1 and the grid's), not the sample-local L_P of step 3. It costs seconds (1e4
        # motions and their gaps to the hull), tried wherever the body-rate grid was (which
        # costs more) and skipped by refined_pad where its cover term alone reaches this pad
        # at the last time; tried before the dense re-cover below, which it can make needless
        # (0.3 rad/s, 60 s, 1000 boundary samples: 4.5 mm on 1440 samples, where the dense
        # re-cover gave 19.0 mm on 4852 and, with the old gate, no refined cover: 19.0 mm is
        # within GRONWALL_ENOUGH of |r|).
        jac_w = np.minimum(l_1, cap.jacobian)
        lip_w = np.minimum(size * jac_w, cap.lipschitz)
        hess_w = np.minimum(size * k_1 + jac_w * lip_w, cap.hessian)
        refined = refined_pad(
            body,
            orientation.center,
            rho,
            times,
            r,
            grasp,
            (jac_w, lip_w, hess_w),
            rank_two,
            ceiling=orientation_pad,
            allowance=allowance,  # the cover's own batch must be within the samples' (step 4)
        ).pad
        lower = refined < orientation_pad
        if lower[-1]:
            orientation_bound = "refined_cover"
        orientation_pad = np.where(lower, refined, orientation_pad)
        pad_order = tuple("second" if w else o for w, o in zip(lower, pad_order, strict=True))
        reasons = tuple("" if w else s for w, s in zip(lower, reasons, strict=True))
        pad = orientation_pad + rate_pad + inertia_term + size * allowance
        pad = pad + center_radius
        total = orientation_pad + rate_pad + inertia_term
        if not np.any(np.isfinite(refined)):
            refined = None  # not tried (its cover term reached this pad at the last time)
    if densify and np.all(total < size) and not variational:
        # The dense re-cover's own pad at the last time, before its refined cover, is
        # foreseen here: the same boundary case (none where boundary_curvature is still to be
        # tried: there it may be smaller), and the interior case and the first-order pad at
        # the dense cover's delta_B (its constants do not depend on the cover; the interior
        # case without rank two scales as delta_B^2; not with the computed Jacobians, whose
        # L_P and rank two change with delta_B). Built only where that is below this pad.
        dense_shells = max(1, int(np.ceil(rho / chord)) - 1)
        dense_radii = np.arange(1, dense_shells + 2) / (dense_shells + 1)
        dense_counts = [max(4, int(np.ceil(samples * s * s))) for s in dense_radii[:-1]]
        dense_delta = rho * _tangent_cover(dense_shells + 1, (*dense_counts, samples), rho)[1]
        inside = np.where(
            rank_two[-1],
            size * (jac[-1] * dense_delta) ** 2 / 2.0,
            without[-1] * (dense_delta / delta_b) ** 2,
        )
        edge = boundary_miss[-1] if curvature is not None else 0.0
        foreseen = min(max(edge, inside), size * jac[-1] * dense_delta)
        densify = foreseen < orientation_pad[-1]
    if densify:
        # Both are certificates: keep the smaller pad at the last time (or the only one).
        try:
            denser = lifted_tube(
                body,
                orientation,
                times,
                r,
                center=translation,
                center_radius=center_radius,
                samples=samples,
                omega_cover=omega_cover,
                order=order,
                sensitivities=sensitivities,
                bound="gronwall",  # the path this one took
                rate_term=rate_term,
                orientation_term=orientation_term,
                _cap_bounds=cap,
                _nominal_times=_nominal_times,
                _curved_miss=curvature,
            )
        except InvalidInputError:
            denser = None
        if denser is not None and (not np.all(total < size) or denser.pad[-1] < pad[-1]):
            return denser
    if size > 0 and not np.all(total < size):
        worst = int(np.argmax(np.where(np.isnan(total), np.inf, total)))
        if inertia_term[worst] >= orientation_pad[worst] + rate_pad[worst]:
            raise InvalidInputError(
                f"The inertia cell drift (rgocp.reach.inertia_bounds) of the lifted target "
                f"reaches {inertia_term[worst]:.3g} m at t = {times[worst]:g} s, with the "
                f"grasp radius |r| = {size:.3g} m: raise `inertia_grid`, shrink "
                "`inertia_tolerance` or shorten the horizon (`times`; `N` x `dt` in a scenario)."
            )
        raise InvalidInputError(
            _refusal(
                times[worst],
                size,
                orientation_pad[worst],
                rate_pad[worst],
                f"{pad_order[worst]}-order orientation pad (Hessian term H = "
                f"{hess_b[worst]:.3g} m/rad^2 with the global Gronwall gain of the second "
                f"variation's quadratic form K_q = {k_quad[worst]:.3g} rad/rad^2; its bilinear "
                f"gain K_1 = {k_1[worst]:.3g} rad/rad^2 in L_P = {jac[worst]:.3g} and L_f = "
                f"{lip_b[worst]:.3g} m/rad"
                + (
                    ""
                    if cap is None
                    else f"; the body-rate grid's H = {cap.hessian[worst]:.3g} m/rad^2"
                )
                + ")",
                _rate_words(
                    None if world_term is None else float(world_term[worst]),
                    gain_omega[worst],
                    delta_omega,
                ),
                samples,
            )
        )
    return LiftedTube(
        times=times,
        points=grasp + translation,
        pad=pad,
        pad_order=pad_order,
        reasons=reasons,
        nominal=nominal + translation,
        samples=len(tangents),
        boundary_samples=samples,
        boundary_chord=chord,
        covering_radius=delta_b,
        omega_cover_size=n_rates,
        omega_cover_radius=delta_omega,
        pad_first=pad_first,
        pad_second=pad_second,
        boundary_miss=boundary_miss,
        interior_miss=interior_miss,
        rate_pad=rate_pad,
        jacobian_bound=jac,
        lipschitz=lip_b,
        hessian=hess_b,
        second_variation=k_1,
        quadratic_variation=k_quad,
        rank_two=rank_two,
        grasp_point=r,
        center=translation,
        center_radius=center_radius,
        sensitivities="boundary" if directions is not None else variational,
        inertia_pad=inertia_pad,
        rate_bound=rate_bound,
        orientation_bound=orientation_bound,
        refined_pad=refined,
        nominal_orientation=nominal_orientation,
        boundary_curvature=curvature if curved is not None else None,
        interior_jacobians=interior_jacobians,
    )


def _curved_boundary_miss(
    body: RigidBody,
    orientation: GeodesicBall,
    tangents: np.ndarray,
    times: np.ndarray,
    r: np.ndarray,
    chord: float,
    jacobians: tuple[np.ndarray, np.ndarray],
    lipschitz: np.ndarray,
    second_variation: np.ndarray,
    momentum_max: float,
) -> BoundaryCurvature | None:
    """Step 5 by :func:`~rgocp.reach.boundary_curvature.boundary_curvature_miss` (its
    ``miss``, m per time, infinite where its constants overflowed), or None where its
    variations fail to integrate. ``jacobians``: ``L_1`` (the global bound, continuous in
    time, which the third variation's Gronwall argument needs between the grid times) and
    ``L_P`` on the boundary cells at the grid times; ``lipschitz`` bounds ``|Df|`` there, so
    ``|r| K_1 + L_P L_f`` bounds the bilinear ``|D^2 f|``."""
    rho = orientation.radius
    omega_max = float(np.linalg.norm(body.omega))
    global_jacobian, jacobian = jacobians
    size = float(np.linalg.norm(r))
    try:
        with np.errstate(over="ignore", invalid="ignore"):  # long horizons: K_2 overflows
            third = third_variation_bound(
                body.principal_moments,
                omega_max,
                rho,
                times,
                global_jacobian,
                second_variation,
                momentum_max,
            )
            miss = boundary_curvature_miss(
                body,
                orientation.center,
                tangents,
                times,
                r,
                rho=rho,
                chord=chord,
                jacobian=jacobian,
                second_variation=second_variation,
                third_variation=third,
                hessian=size * second_variation + jacobian * lipschitz,
                momentum_max=momentum_max,
            )
    except InvalidInputError:
        return None
    # No bound where the constants overflowed.
    return miss._replace(miss=np.where(np.isnan(miss.miss), np.inf, miss.miss))


def _rate_words(world: float | None, gain: float, delta_omega: float) -> str:
    """The rate term of step 2 in a refusal: Gronwall's first-order term and, where computed,
    the world-frame rate pad (``world``, m, infinite where its Volterra check failed)."""
    words = (
        f"first-order rate term |r| L_omega delta_omega (Gronwall gain L_omega = {gain:.3g} rad "
        f"per rad/s, delta_omega = {delta_omega:.3g} rad/s)"
    )
    if world is None:
        return words
    if not np.isfinite(world):
        detail = "not certified there: a Volterra check of its grid failed"
    else:
        detail = f"{world:.3g} m"
    return f"rate term, the smaller of the {words} and the world-frame rate pad ({detail})"


def _segment_lipschitz(
    df_max: np.ndarray,
    size: float,
    second_variation: np.ndarray,
    jacobian: np.ndarray,
    chord: float,
) -> np.ndarray:
    """``L_f`` of step 3: a bound on ``|Df|`` on every segment of length at most ``chord`` from
    a sample, m per rad, per time.

    Parameters
    ----------
    df_max : ndarray, shape (T,)
        ``max_k |Df_k|`` over the samples, m per rad (``inf`` without computed Jacobians).
    size : float
        ``|r|``, m.
    second_variation : ndarray, shape (T,)
        ``K_1``, rad per rad^2.
    jacobian : ndarray, shape (T,)
        ``L_P`` on those segments, rad per rad.
    chord : float
        The segments' length ``c``, rad.

    Returns
    -------
    ndarray, shape (T,)

    Notes
    -----
    Let ``M`` be the largest ``|Df|`` on all these segments.

    1. ``Df v = (P v) x (R r)``, so ``M <= |r| L_P`` always.
    2. ``Df - Df_k`` is the integral of ``D^2 f`` along the segment and ``|D^2 f| <= |r| K_1 +
       L_P M`` (step 3), so ``M <= max_k |Df_k| + c (|r| K_1 + L_P M)``.
    3. Where ``L_P c < 1`` that solves to ``M <= (max_k |Df_k| + |r| K_1 c) / (1 - L_P c)``;
       the smaller of it and step 1's bound holds.
    4. Where ``L_P c >= 1`` the inequality of step 2 holds for every ``M >= 0`` (its right side
       minus its left is at least ``max_k |Df_k| + |r| K_1 c >= 0``), so it bounds nothing and
       step 1's bound alone is used: the quotient of step 3 is then negative, or infinite at
       ``L_P c = 1``, and no bound. With ``df_max`` infinite step 3 gives no bound either (its
       quotient is infinite) and step 1's is used.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        solved = (df_max + size * second_variation * chord) / (1.0 - jacobian * chord)
    return np.where(jacobian * chord < 1.0, np.minimum(size * jacobian, solved), size * jacobian)


def _global_pad(
    gains: tuple[np.ndarray, np.ndarray, np.ndarray],
    separation: np.ndarray,
    rate_pad: np.ndarray,
    cover: tuple[float, float, float],
    size: float,
    order: str,
    frame: str,
) -> float:
    """The largest over time of the Gronwall pad (steps 3 to 7, and the rate term) with the
    global bounds alone (no computed Jacobians: ``L_P = L_1``, ``L_f = |r| L_1``), m.

    Parameters: ``(L_1, K_1, K_q)`` per time, the separation gain, the rate term (m),
    ``(rho, chord, delta_B)``, ``|r|``, the pad order and the rate's frame.
    """
    l_1, k_1, k_quad = gains
    rho, chord, delta_b = cover
    lip = _segment_lipschitz(np.full(len(l_1), np.inf), size, k_1, l_1, chord)  # |r| L_1
    boundary = (lip / rho + size * k_quad + l_1 * lip) * chord**2 / 2.0
    rank_two = (separation > 0) | (frame == "body")
    interior = np.where(
        rank_two, size * (l_1 * delta_b) ** 2 / 2.0, size * (k_quad + l_1**2) * delta_b**2 / 2.0
    )
    first = size * l_1 * delta_b
    own = first if order == "first" else np.minimum(np.maximum(boundary, interior), first)
    return float(np.max(own + rate_pad))


def _orientation_pad(
    boundary_miss: np.ndarray,
    rank_two: np.ndarray,
    jac: np.ndarray,
    without: np.ndarray,
    delta_b: float,
    size: float,
) -> np.ndarray:
    """Steps 5 to 7: the smaller of the second-order pad (the larger of its two cases) and the
    first-order pad ``|r| L_P delta_B``, per time, m."""
    interior = np.where(rank_two, size * (jac * delta_b) ** 2 / 2.0, without)
    return np.minimum(np.maximum(boundary_miss, interior), size * jac * delta_b)


@functools.lru_cache(maxsize=32)
def _tangent_cover(
    shells: int, counts: tuple[int, ...], rho: float
) -> tuple[np.ndarray, float, np.ndarray]:
    """The whole-ball cover of step 1 (:func:`~rgocp.geometry.covers.ball_cover` with the
    radii ``j / shells``): unit points (n, 3), certified unit covering radius, and the
    rotations ``exp(hat(rho xi))`` of the identity and every point (n + 1, 3, 3).

    A pure function of its arguments, cached (read-only arrays): the online loop builds a
    tube of the same radius ``eps_R`` and sample count at every measurement.
    """
    radii = np.arange(1, shells + 1) / shells
    unit, unit_radius = ball_cover(shells, list(counts), radii=radii)
    turns = so3._exp(np.concatenate([np.zeros((1, 3)), rho * unit]))
    unit.setflags(write=False)
    turns.setflags(write=False)
    return unit, unit_radius, turns


def _gronwall_enough(pad: np.ndarray, size: float, samples: int, rho: float) -> bool:
    """Whether Gronwall's pad (T,), m, is small enough at every time to skip the costlier
    routes: at most :data:`GRONWALL_ENOUGH` ``|r|`` scaled to the cover's fineness (see
    :data:`GATE_SAMPLES`). Either answer leaves a certified pad: this only trades time."""
    fineness = min(1.0, GATE_SAMPLES / samples) * min(1.0, rho / GATE_RADIUS)
    return bool(np.all(pad <= GRONWALL_ENOUGH * fineness * size))


def _default_interior_shells(samples: int) -> int:
    """Interior shells of the Gronwall and local covers when not given (see lifted_tube)."""
    return max(1, round(samples ** (1 / 3) / 3.3))


def _pair_rates(
    body: RigidBody, R0: np.ndarray, pairs_R0: np.ndarray, omega_offsets: np.ndarray
) -> np.ndarray:
    """Initial body rates of the nominal and every (orientation, rate) pair, (K + 1, 3)."""
    if body.omega_radius == 0:  # a known rate (the online tubes): no offsets to add or check
        return body._initial_body_rates(pairs_R0)
    offsets = np.concatenate([np.zeros((1, 3)), np.tile(omega_offsets, (len(R0) - 1, 1))])
    if body.omega_frame == "body":
        # They do not depend on the orientation: checked once per rate cover point, not once
        # per pair (tens of thousands of orientations to validate with a dense rate cover).
        unique = body.initial_body_rates(
            np.broadcast_to(np.eye(3), (len(omega_offsets), 3, 3)), omega_offsets
        )
        return np.concatenate([body.omega[None], np.tile(unique, (len(R0) - 1, 1))])
    return body._initial_body_rates(pairs_R0, offsets)  # rotations by construction


def _sample_grasps(
    body: RigidBody,
    pairs_R0: np.ndarray,
    rates: np.ndarray,
    R0: np.ndarray,
    omega_offsets: np.ndarray,
    times: np.ndarray,
    r: np.ndarray,
    extra: np.ndarray | None = None,
):
    """Grasp positions (relative to the centre) of the nominal and every (orientation, rate)
    pair, (K + 1, T, 3); with ``extra`` (E,) times (one rate, no cover) also the nominal's
    orientations (E, 3, 3) there, from the same integration (output times of its steps)."""
    if extra is not None:
        merged = np.union1d(times, extra)
        return body._turned_points(
            pairs_R0,
            rates,
            merged,
            r,
            np.searchsorted(merged, times),
            np.searchsorted(merged, extra),
        )
    if body.omega_frame == "body" and len(omega_offsets) > 1:
        # Body-frame rates: R = R0 Phi(t; w) with Phi shared by every orientation of one rate,
        # so integrate the nominal and each rate cover point once and compose: R0 (Phi r), one
        # matrix product over all pairs and times (not a 3x3 product per pair and time).
        unique = body.omega + np.concatenate([np.zeros((1, 3)), omega_offsets])
        Phi, _ = body.propagate(np.broadcast_to(np.eye(3), (len(unique), 3, 3)), unique, times)
        u = Phi @ r  # (Kd + 1, T, 3)
        pairs = np.tensordot(R0[1:], u[1:], axes=([2], [2]))  # (Kx, 3, Kd, T)
        return np.concatenate(
            [
                (pairs_R0[:1, None] @ u[:1, :, :, None])[..., 0],
                np.moveaxis(pairs, 1, -1).reshape(-1, len(times), 3),
            ]
        )
    return body._turned_points(pairs_R0, rates, times, r)  # valid by construction


def _uncertain_inertia_tube(
    body: RigidBody,
    orientation: GeodesicBall,
    times: np.ndarray,
    r: np.ndarray,
    tolerance: np.ndarray,
    grid: int,
    **options: object,
) -> LiftedTube:
    """The tube over a box of principal moments (see :func:`lifted_tube`)."""
    moments, axes = body.principal_moments, body.principal_axes
    lower, upper = moments * (1 - tolerance), moments * (1 + tolerance)
    excess = upper - (lower.sum() - lower)  # worst corner: J_i high, J_j and J_k low
    if np.any(excess > 0):
        raise InvalidInputError(
            "Expected `inertia_tolerance` to keep every inertia of the box physical "
            "(J_i <= J_j + J_k), got a box from "
            f"{np.round(lower, 6).tolist()} to {np.round(upper, 6).tolist()} kg m^2 whose "
            f"corner violates it by {float(excess.max()):.3g} kg m^2."
        )
    index = np.arange(grid)
    cell_lo = [lo + (hi - lo) * index / grid for lo, hi in zip(lower, upper, strict=True)]
    cell_hi = [lo + (hi - lo) * (index + 1) / grid for lo, hi in zip(lower, upper, strict=True)]
    grid_axes = [np.meshgrid(*x, indexing="ij") for x in (cell_lo, cell_hi)]
    cells = [np.stack(x, -1).reshape(-1, 3) for x in grid_axes]  # per member: lower, upper
    centres = (cells[0] + cells[1]) / 2

    def member(J: np.ndarray) -> RigidBody:
        return RigidBody(
            axes @ np.diag(J) @ axes.T,
            body.omega,
            omega_frame=body.omega_frame,
            omega_radius=body.omega_radius,
        )

    if options.get("bound") in ("auto", "gronwall"):
        # Order of the moves (see lifted_tube): orientation and rate first, at the unknown
        # inertia (Gronwall constants of its cell), then the inertia within the cell at each
        # sample (inertia_bounds.cell_drift, along the sample's computed motion).
        box_options = {**options, "bound": "gronwall"}
        if box_options.get("interior_shells") is None:
            # At a cell's constants the separation gain no longer certifies the rank-two
            # interior case, whose H delta_B^2 / 2 then decides. delta_B is set by the spacing
            # within the interior shells more than by their number, so the cells cover the
            # interior at full density (lifted_tube) with one shell more than the default
            # (measured, paper +-5 %, grid 3, 250 samples, interior case of the worst cell at 30
            # s: four, six or eight shells at half density 14.87, 13.60, 12.98 mm on 10827,
            # 13122, 15417 samples; two or three at full density 13.33, 10.11 mm on 10557,
            # 12717; the boundary case 12.2 mm).
            box_options["interior_shells"] = _default_interior_shells(options["samples"]) + 1
        try:
            tubes = [
                lifted_tube(
                    member(J),
                    orientation,
                    times,
                    r,
                    **box_options,
                    _inertia_cell=(axes, lo, hi),
                )
                for J, lo, hi in zip(centres, *cells, strict=True)
            ]
        except InvalidInputError:
            tubes = []
        if tubes:
            pads = np.stack([tube.pad for tube in tubes])
            worst = tubes[int(np.argmax(pads[:, -1]))]
            return replace(
                worst,
                points=np.concatenate([tube.points for tube in tubes]),
                pad=pads.max(axis=0),
                samples=sum(tube.samples for tube in tubes),
                inertia_pad=np.stack([tube.inertia_pad for tube in tubes]).max(axis=0),
                inertia_grid=len(tubes),
            )
        options = {**options, "bound": "gronwall"}
    # Each grid inertia's own tube and the global drift of attitude_bounds.inertia_drift from
    # the nearest one (any bound; the fallback of the above).
    half_spacing = (upper - lower) / (2 * grid)
    tubes = [lifted_tube(member(J), orientation, times, r, **options) for J in centres]
    omega_max = float(np.linalg.norm(body.omega)) + body.omega_radius
    size = float(np.linalg.norm(r))
    inertia_pad = size * inertia_drift(lower, upper, half_spacing, omega_max, times)
    pads = np.stack([tube.pad for tube in tubes])
    worst = tubes[int(np.argmax(pads[:, -1]))]
    if np.any(pads.max(axis=0) - float(options["center_radius"]) + inertia_pad >= size):
        i = int(np.argmax(inertia_pad))
        raise InvalidInputError(
            f"The certified pad of the lifted target reaches {pads.max(axis=0)[i]:.3g} + "
            f"{inertia_pad[i]:.3g} m (inertia term) at t = {times[i]:g} s, beyond the grasp "
            f"radius |r| = {size:.3g} m: the enclosure would say nothing. Raise "
            f"`inertia_grid` (now {grid}), shrink `inertia_tolerance` or shorten the horizon."
        )
    return replace(
        worst,
        points=np.concatenate([tube.points for tube in tubes]),
        pad=pads.max(axis=0) + inertia_pad,
        samples=sum(tube.samples for tube in tubes),
        inertia_pad=inertia_pad,
        inertia_grid=len(tubes),
        # One member's per-sample boundary case is not the union's (facet_pad would pair it
        # with the last member's boundary points): the union keeps its uniform pad only.
        boundary_curvature=None,
    )


def _refusal(
    t: float,
    size: float,
    orientation_pad: float,
    rate_pad: float,
    orientation_bound: str,
    rate_bound: str,
    samples: int,
) -> str:
    """A refusal that says which bound fails and what to change (scenario keys in backquotes)."""
    if rate_pad > orientation_pad:
        culprit = (
            f"the {rate_bound} is {rate_pad:.3g} m: shrink `omega_radius`, refine the rate "
            "cover (`omega_cover`) or shorten the horizon (`times`; `N` x `dt` in a scenario)"
        )
    else:
        culprit = (
            f"the {orientation_bound} is {orientation_pad:.3g} m: raise `samples` (now "
            f"{samples}; the second-order pad falls like 1/samples), shrink `orientation_radius` "
            "(the radius of the `orientation` ball) or shorten the horizon (`times`; `N` x "
            "`dt` in a scenario)"
        )
    return (
        f"The certified pad of the lifted target reaches {orientation_pad + rate_pad:.3g} m at "
        f"t = {t:g} s, beyond the grasp radius |r| = {size:.3g} m: the enclosure would say "
        f"nothing. The largest term: {culprit}."
    )


def _product_ball_tube(
    kind: str,
    body: RigidBody,
    orientation: GeodesicBall,
    times: np.ndarray,
    r: np.ndarray,
    translation: np.ndarray,
    center_radius: float,
    tangents: np.ndarray,
    boundary: np.ndarray,
    omega_offsets: np.ndarray,
    rate_boundary: np.ndarray,
    chords: tuple[float, float],
    covering: tuple[float, float],
    samples: int,
    order: str,
) -> LiftedTube:
    """The lifted tube of a product-ball pad that follows each sample's motion.

    ``kind`` ``"closed_form"`` (:func:`axisymmetric_pad`, axisymmetric bodies): the samples are
    the closed-form motions of every (orientation, rate) pair of the product cover (the closed
    form's rounding is within the integration allowance). ``kind`` ``"local"``
    (:func:`~rgocp.reach.local_bounds.local_pad`): the samples are propagated by
    :meth:`RigidBody.propagate` (the integration allowance), the pad from the variations
    integrated along each of them.
    """
    common = {
        "radii": (orientation.radius, body.omega_radius),
        "chords": chords,
        "covering": covering,
        "boundary": (boundary, rate_boundary),
    }
    args = (body, orientation.center, tangents, omega_offsets, times, r)
    if kind == "closed_form":
        out = axisymmetric_pad(*args, **common)
        allowance = np.full(len(times), ALLOWANCE_FLOOR)  # closed-form motions, not the kernel
    else:
        n_rates = len(omega_offsets)
        R0 = orientation.center @ so3._exp(np.concatenate([np.zeros((1, 3)), tangents]))
        pairs_R0 = np.concatenate([R0[:1], np.repeat(R0[1:], n_rates, 0)])
        rates = _pair_rates(body, R0, pairs_R0, omega_offsets)
        grasp = _sample_grasps(body, pairs_R0, rates, R0, omega_offsets, times, r)
        allowance = integration_allowance(body, rates, times, sensitivity=False)
        # The local bound's Volterra envelopes step on the grid they are given (local_bounds,
        # step 6): on the output times alone a coarse output grid made the pad at the last
        # time grow (rate radius 0.02, 30 s: 137.7 mm with 4 output times, 37.0 with 11, 34.9
        # with 31). So they run on the output times with every interval cut into equal parts
        # of at most LOCAL_GRID_ANGLE of turn, and are read at the output times.
        grid, at = _local_grid(times, float(np.linalg.norm(body.omega)) + body.omega_radius)
        curved = refined = None
        if body.omega_frame == "body" and body.omega_radius > 0:
            count = int(np.count_nonzero(rate_boundary))
            # A second rate pad from a finer cover of propagated rates (refined_rates); the
            # boundary case's evaluation points are that cover's outer shell, whose variations
            # it has integrated already (1000 points against 8 per boundary sample, 960 on the
            # default cover: a second batch of DOP853 runs saved).
            fine = refined_rate_pad(body, omega_offsets, grid, r, at)
            refined = fine.pad
            curved = boundary_case(body, grid, r, chords[1], count, fine.sphere)
        grid_args = (body, orientation.center, tangents, omega_offsets, grid, r)
        pad = local_pad(
            *grid_args, **common, points=grasp[1:], rate_boundary_miss=curved, read_at=at,
            rate_pad_bound=refined,
        )  # fmt: skip
        out = replace(pad, nominal=grasp[0])
    return _product_tube(
        out,
        kind,
        allowance,
        times,
        r,
        translation,
        center_radius,
        tangents,
        omega_offsets,
        chords,
        covering,
        samples,
        order,
    )


def _local_grid(times: np.ndarray, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """The local bound's grid: ``times`` (T,) with every interval cut into the fewest equal
    parts of at most :data:`LOCAL_GRID_ANGLE` / ``rate`` s (``rate`` a bound of the body rate,
    rad/s), and the indices of ``times`` in it (T,).

    The output times stay grid times, so a grid whose intervals are short enough already
    (the bench's 1 s steps at up to 0.25 rad/s) is the output grid itself, unchanged.
    """
    if rate <= 0 or len(times) < 2:
        return times, np.arange(len(times))
    parts = np.maximum(1, np.ceil(np.diff(times) * rate / LOCAL_GRID_ANGLE - 1e-12)).astype(int)
    pieces = [
        t0 + (t1 - t0) * np.arange(m) / m
        for t0, t1, m in zip(times[:-1], times[1:], parts, strict=True)
    ]
    grid = np.concatenate([*pieces, times[-1:]])
    return grid, np.concatenate([[0], np.cumsum(parts)])


def _product_tube(
    out: ClosedFormPad,
    name: str,
    allowance: np.ndarray,
    times: np.ndarray,
    r: np.ndarray,
    translation: np.ndarray,
    center_radius: float,
    tangents: np.ndarray,
    omega_offsets: np.ndarray,
    chords: tuple[float, float],
    covering: tuple[float, float],
    samples: int,
    order: str,
) -> LiftedTube:
    """A tube from a product-ball pad (:mod:`rgocp.reach.product_pad`): the smaller of the
    certified second- and first-order pads (or the first-order one with ``order="first"``),
    plus ``|r|`` times the integration allowance (T,) and the centre radius."""
    size = float(np.linalg.norm(r))
    if order == "second":
        use_second = out.pad_second <= out.pad_first
    else:
        use_second = np.zeros(len(times), bool)
    orientation_pad = np.where(use_second, out.pad_second, out.pad_first)
    if not np.all(np.isfinite(orientation_pad)):
        first = int(np.argmin(np.isfinite(orientation_pad)))
        raise InvalidInputError(
            f"The {name} pad of the lifted target cannot be certified from t = "
            f"{times[first]:g} s: the cells of the cover are too large for the motion (a "
            "Volterra check of rgocp.reach.local_bounds, step 6, fails). Raise `samples` (now "
            f"{samples}) or the rate cover's points (`omega_cover`, with a rate ball), shrink "
            "`orientation_radius` (the radius of the `orientation` ball) or `omega_radius`, "
            "refine the time grid (`times`; `dt` in a scenario) or shorten the horizon."
        )
    if not np.all(orientation_pad < size):
        i = int(np.argmax(orientation_pad))
        if use_second[i]:
            terms = (
                f"second order: boundary term {out.gradient_term[i]:.3g} m, curvature term "
                f"{out.curvature_term[i]:.3g} m"
            )
        else:
            terms = f"first order, below the second order's {out.pad_second[i]:.3g} m"
        if out.rate_second is None:  # the product of the balls covered jointly
            split = (orientation_pad[i], 0.0)
            words = (f"{name} pad over the product of the orientation and rate balls ({terms})", "")
        else:  # bounded apart (step 8): name the ball that fails
            rate = (out.rate_second if use_second[i] else out.rate_first)[i]
            split = (orientation_pad[i] - rate, rate)
            words = (f"{name} orientation pad ({terms}, both balls)", f"{name} rate pad")
        raise InvalidInputError(_refusal(times[i], size, *split, *words, samples))
    pad = orientation_pad + size * allowance + center_radius
    reasons = tuple(
        "order='first' requested"
        if order == "first"
        else ("" if s else f"second-order pad {b:.3g} m >= first-order {a:.3g} m")
        for s, a, b in zip(use_second, out.pad_first, out.pad_second, strict=True)
    )
    nan = np.full(len(times), np.nan)
    return LiftedTube(
        times=times,
        points=out.points + translation,
        pad=pad,
        pad_order=tuple("second" if s else "first" for s in use_second),
        reasons=reasons,
        nominal=out.nominal + translation,
        samples=len(tangents),
        boundary_samples=samples,
        boundary_chord=chords[0],
        covering_radius=covering[0],
        omega_cover_size=len(omega_offsets),
        omega_cover_radius=covering[1],
        pad_first=out.pad_first,
        pad_second=out.pad_second,
        boundary_miss=out.gradient_term + out.curvature_term,
        interior_miss=nan,
        rate_pad=np.zeros(len(times)),
        jacobian_bound=nan,
        lipschitz=out.lipschitz,
        hessian=out.hessian,
        second_variation=nan,
        rank_two=out.rank_two,
        grasp_point=r,
        center=translation,
        center_radius=center_radius,
        sensitivities=False,
        bound=name,
    )
