r"""A second bound of the body-frame rate pad from a finer cover of propagated rates.

With the rate known in the body frame the pad is a rate pad ``eps_d`` plus the exact cap's pad
(:mod:`~rgocp.reach.local_bounds`, step 8). ``eps_d`` is second order in the rate cover's
chord and covering radius with constants of the cover's own cells: on "body, rate radius
0.02" (30 s) 32.3 mm with the default rate cover ``(2, [80, 120])`` (the boundary case of
:mod:`~rgocp.reach.rate_curvature`) and 42.6 mm with ``(2, 120)`` (the rank-two interior case
``(Lambda delta)^2 / (2 |r|)``, ``Lambda`` 41.2 m per rad/s, ``delta`` 7.1e-3 rad/s), where the
rate cover's hull misses the rate-only truth by about 12.4 mm. More rate samples would shrink
it, but every rate sample multiplies the orientation samples: it is a column of hull vertices.
Here, as :mod:`~rgocp.reach.refined_cover` does for the orientation ball, the cells shrink on
a finer cover of rates whose motions are propagated (one motion each: every orientation shares
its rate's body motion) but which are not hull vertices; the hull of the product cover does
not change.

Budget of step 8 (a) at 30 s (the bench rows, 321 orientation samples; branch rate36,
``/tmp``-only scripts over :func:`~rgocp.reach.local_bounds.rate_variations`):

- "body, rate radius 0.02", rate cover ``(2, 120)`` (151 rates, chord 4.75e-3, covering radius
  7.08e-3 rad/s): first order ``Lambda delta`` 292 mm (``Lambda`` 41.2 m per rad/s on the
  interior cells against 30.2 at the samples: the Volterra envelopes add 36 %, squared in the
  rank-two case); rank two certified (the floor of ``P_d`` 8.5 > 0), its interior case
  ``(Lambda delta)^2 / (2 |r|)`` 42.6 mm **decides**; the boundary case 44.9 mm by norms
  (gradient ``Lambda c^2 / (2 w_r)`` 20.7 with ``Lambda`` 36.8, curvature ``|r| (K + q^2)
  c^2 / 2`` 24.2 with ``K`` 790, ``q^2`` 1358), 32.3 by
  :mod:`~rgocp.reach.rate_curvature`. The allowances (relative 1e-6 on every norm, 1e-6 on
  ``|P|``) are below 1e-4 mm. The cap pad is 2.7 mm; the tube's pad 45.3 mm.
- The default ``(2, [80, 120])`` (201 rates, covering radius 6.33e-3): interior case 31.8 mm,
  the boundary case 32.3 decides (the same outer shell); the tube 34.9 mm.
- "body, rate radius 0.005": the boundary case 5.25 mm (interior 1.32), cap 2.7, tube 7.94;
  "axisymmetric, body rate radius 0.005": 6.94 (interior 1.86), cap 3.8, tube 10.7.
- Against the rate cover's hull's own miss (about 12 mm on 0.02, 2.8 on 0.005, step 3's
  excess being a lower estimate of it): every term is a norm bound of second order on a cell
  of the coarse cover; this module takes them on cells about three times smaller (chord
  1.64e-3, covering radius 2.40e-3 at ``w_r = 0.02``) and pays the coarse hull's miss itself,
  computed (step 3), instead.

Derivation (``u(d) = Psi(t; d) r``, the grasp point of the body motion from the identity at body
rate ``omega + d``, ``|d| <= w_r``; ``d_j`` the rate cover of the tube, ``d'_i`` the finer
cover; ``u`` the true motions, ``u~`` the computed ones):

1. **The fine pad.** Steps 1 to 7 of :mod:`~rgocp.reach.local_bounds` on the ``d``-only motions
   of the fine cover (its envelopes and :func:`~rgocp.reach.product_pad.worst_case` on the rate
   ball, with the fine cover's boundary chord ``c'`` and covering radius ``delta'``, exactly as
   step 8 (a) on the tube's cover) give, for every unit ``b``,
   ``sup_d b.u(d) <= max_i b.u(d'_i) + eps'``.
2. **The computed motions.** The coarse and the fine rates are propagated together from the
   identity by the integrator of the tube (:meth:`~rgocp.dynamics.RigidBody._turned_points`);
   the batch's derived allowance ``e(t)``
   (:func:`~rgocp.dynamics.integration_error.integration_allowance`, rad) bounds the angle
   between every computed and true orientation, so ``|u~ - u| <= |r| e`` for every rate of
   the batch (a chord is at most its angle).
3. **The excess.** ``g`` is an upper bound of ``max_i dist(u~(d'_i), hull{u~(d_j)})``
   (:func:`~rgocp.reach.refined_cover.largest_hull_gap`, whose every bound is a distance to a
   triangle of hull points, plus :data:`~rgocp.reach.refined_cover.ROUNDING` ``|r|``): for every
   unit ``b``, ``b.u~(d'_i) <= max_j b.u~(d_j) + g``.
4. **The chain.** For a unit ``b``: ``sup_d b.u(d) <= max_i b.u(d'_i) + eps'`` (1) ``<= max_i
   b.u~(d'_i) + |r| e + eps'`` (2) ``<= max_j b.u~(d_j) + g + |r| e + eps'`` (3) ``<= max_j
   b.u(d_j) + g + 2 |r| e + eps'`` (2 again). So ``eps_d' = eps' + g + 2 |r| e`` is a rate pad
   of the tube's own rate cover in the sense of step 8 (a): for every unit ``b`` some ``j``
   has ``sup_d b.u(d) <= b.u(d_j) + eps_d'``. Step 8 (c) uses (a) only in that form (the
   maximiser's ``b = (Ro exp(hat(xi*)))^T a``, then the cap pad at ``u = u(d_j)``), so the
   smaller of ``eps_d`` and ``eps_d'`` is a certificate at each time, added to either order of
   the cap pad.

Where it fails: a Volterra check of a fine cell fails (``eps'`` infinite from there on), the
batch's allowance is refused (:func:`~rgocp.dynamics.integration_error.allowance_or_inf`) or
Qhull fails on a time's coarse images: the bound is ``inf`` there and step 8 (a)'s pad stays
(never a smaller uncertified one). The price is one propagated motion per fine rate (with its
first and second variations, 18 numbers) and a hull distance per fine rate and time. The outer
shell's variations serve again as the evaluation points of
:mod:`~rgocp.reach.rate_curvature` (:attr:`RefinedRatePad.sphere`).

Measured (branch rate36, 30 s, the rows' cap pads unchanged; the fine pad ``eps'`` plus the
excess ``g``): "body, rate radius 0.02" with the ``(2, 120)`` or the default rate cover: fine
``(4, 600)`` (1127 rates) 7.36 + 11.07 mm, ``(6, 1000)`` (2531) 4.29 + 11.74, ``(8, 2000)``
(6379) 2.08 + 12.22, against 42.6 and 32.3 mm; "body, rate radius 0.005" ``(6, 1000)``
0.63 + 2.79 against 5.25 mm; the axisymmetric body rate 0.005 0.91 + 3.22 against 6.94 mm. The
excess ``g`` rises towards the coarse hull's true miss as the fine cover grows, ``eps'`` falls
like its chord squared; :data:`FINE_RATE_COVER` takes the middle one (1.1 s of CPU for its
variations, 0.02 s per time for the excess). The tubes' pads at 30 s: 0.02 18.7 mm with
either rate cover (45.3 with ``(2, 120)``, 34.9 with the default, before), 0.005 6.11 (7.94),
the axisymmetric row 7.93 (10.7); the reach CPU doubles (BENCHMARKS.md).

Assumptions: exact inertia, a body-frame rate ball ``w_r > 0``, the allowances of
:mod:`~rgocp.reach.local_bounds` for its variations.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..dynamics import RigidBody
from ..dynamics.integration_error import allowance_or_inf
from ..geometry.covers import ball_cover, sphere_cover
from .local_bounds import _envelopes, _single_ball, rate_variations
from .product_pad import SegmentBounds, worst_case
from .refined_cover import ROUNDING, largest_hull_gap

__all__ = ["FINE_RATE_COVER", "RefinedRatePad", "refined_rate_pad"]

#: The finer rate cover ``(shells, boundary points)`` of step 1 (2531 rates; the inner shells
#: get ``ceil(points s_j^2)`` points).
FINE_RATE_COVER = (6, 1000)


class RefinedRatePad(NamedTuple):
    """The second bound of the rate pad per read time, m (shape (T,) each)."""

    pad: np.ndarray  # eps' + g + 2 |r| e, inf where a step failed
    fine_pad: np.ndarray  # eps' (step 1)
    gap: np.ndarray  # g (step 3)
    allowance: np.ndarray  # 2 |r| e (step 2)
    points: int  # rates of the fine cover
    # The fine cover's outer shell, ``sphere_cover(boundary points)`` of the rate sphere: its
    # count and the rate_variations of those rates (their rows of the fine batch), for
    # rgocp.reach.rate_curvature's evaluation points (a second integration saved).
    sphere: tuple[int, tuple] | None = None


def refined_rate_pad(
    body: RigidBody,
    offsets: np.ndarray,
    grid: np.ndarray,
    grasp_point: np.ndarray,
    read_at: np.ndarray | None = None,
    cover: tuple[int, int] = FINE_RATE_COVER,
) -> RefinedRatePad:
    """Steps 1 to 4: the rate pad ``eps_d'`` of the tube's rate cover from a finer one.

    Parameters
    ----------
    body : RigidBody
        Body-frame rates, ``omega_radius > 0``, an exact inertia.
    offsets : ndarray, shape (Kd, 3)
        The tube's rate cover (offsets from ``body.omega``), rad/s.
    grid : ndarray, shape (G,)
        The local bound's time grid, s, from 0 (its envelopes step on every interval).
    grasp_point : ndarray, shape (3,)
        Body frame, m.
    read_at : ndarray of int, shape (T,), optional
        Indices of ``grid`` at which the pad is wanted (default all).
    cover : (int, int), optional
        The fine cover ``(shells, boundary points)``.

    Returns
    -------
    RefinedRatePad
    """
    wr = float(body.omega_radius)
    r = np.asarray(grasp_point, float)
    size = float(np.linalg.norm(r))
    grid = np.asarray(grid, float)
    read = np.arange(len(grid)) if read_at is None else np.asarray(read_at)
    shells, outer = cover
    unit, unit_radius = ball_cover(shells, outer)
    fine = wr * unit
    chord = float(2.0 * wr * np.sin(sphere_cover(outer)[1] / 2.0))
    on_sphere = np.isclose(np.linalg.norm(unit, axis=1), 1.0, rtol=0, atol=1e-12)

    # Step 1: the fine cover's own rate pad (step 8 (a) of local_bounds on its cells).
    var, c, norms = rate_variations(body, fine + body.omega, grid, r)
    cache: dict[float, tuple[np.ndarray, ...]] = {}

    def segment(lengths: np.ndarray, i: int) -> SegmentBounds:
        key = float(lengths[0])
        if key not in cache:
            cache[key] = _single_ball(_envelopes(var, norms, c, grid, lengths[:1], size)[:4])
        q, lam, K, floor = cache[key]
        return SegmentBounds(K[:, i], q[:, i], lam[:, i], floor[:, i])

    fine_pad = np.empty(len(read))
    for n, i in enumerate(read):
        out = worst_case(
            lambda lengths, i=i: segment(lengths, i),
            on_sphere,
            np.zeros(len(fine), bool),
            has_rate=False,
            radii=(wr, 1.0),
            chords=(chord, 0.0),
            covering=(wr * unit_radius, 0.0),
            size=size,
        )
        fine_pad[n] = np.fmin(out.pad_second, out.pad_first)  # a NaN certifies nothing
    fine_pad = np.where(np.isnan(fine_pad), np.inf, fine_pad)

    # Step 2: the coarse and fine motions in one batch, with the batch's own allowance.
    times = grid[read]
    rates = body.omega + np.concatenate([offsets, fine])
    allowance = 2.0 * size * allowance_or_inf(body, rates, times)
    eye = np.broadcast_to(np.eye(3), (len(rates), 3, 3))
    images = body._turned_points(eye, rates, times, r)  # (Kd + n, T, 3)
    coarse, queries = images[: len(offsets)], images[len(offsets) :]

    # Step 3: the fine images' excess over the coarse images' hull, where it can matter.
    gap = np.full(len(read), np.inf)
    for n in range(len(read)):
        if np.isfinite(fine_pad[n]) and np.isfinite(allowance[n]):
            gap[n] = largest_hull_gap(coarse[:, n], queries[:, n]) + ROUNDING * size
    pad = fine_pad + gap + allowance
    # The outer shell is sphere_cover(outer) itself (ball_cover's last shell at radius 1.0),
    # so its rows are the motions at wr sphere_cover(outer) + omega, bit for bit; each row's
    # variations, allowance and norms are its own sample's (every quantity is per sample).
    rows = np.flatnonzero(on_sphere)
    sphere = None
    if len(rows) == outer and np.array_equal(unit[rows], sphere_cover(outer)[0]):
        sub = var._replace(
            **{f: getattr(var, f)[rows] for f in ("R", "Phi", "P", "X", "h", "K")},
            error=None if var.error is None else type(var.error)(*(e[rows] for e in var.error)),
        )
        sphere = (outer, (sub, c, {k: v[rows] for k, v in norms.items()}))
    return RefinedRatePad(
        np.where(np.isnan(pad), np.inf, pad), fine_pad, gap, allowance, len(fine), sphere
    )
