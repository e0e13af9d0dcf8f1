r"""A certified pad per direction: the lifted set as a polytope of shifted supporting planes.

:mod:`~rgocp.reach.lifted` encloses the grasp positions in ``hull{p_k} (+) B(eps)``: one pad
``eps`` for every direction, the worst boundary cell's miss in the worst direction. Where few
samples carry the certificate that worst case is far from most directions' own: on ``paper,
20 samples`` the uniform pad is 59.8 mm while the realisations' largest miss along a facet
normal of the hull is 6.0 mm. This module bounds the miss in each direction ``a`` of a set
``D`` separately, ``m(a) >= sup_truth a.p - max_k a.p_k``, and returns the polytope

.. math:: Y_D = \{x : a.x \le h(a) + m(a),\ a \in D\}, \qquad h(a) = \max_k a.p_k,

which contains the truth whenever every ``m(a)`` is certified (every true point satisfies
every row). ``D`` is the hull's facet normals and a sphere cover (:data:`SPHERE_DIRECTIONS`),
so where ``m(a)`` is the uniform pad the polytope is within ``eps (1 / cos(theta / 2) - 1)``
of ``hull (+) B(eps)`` (``theta`` the cover's angle).

Derivation (the notation of :mod:`~rgocp.reach.lifted` and
:mod:`~rgocp.reach.boundary_curvature`; ``a`` a unit vector, ``c`` the body origin, ``f(x) =
R(t; x) r`` for the orientation tangent ``x``, ``|x| <= rho``):

1. **The sphere.** Every true grasp position is ``c + dc + R r`` with ``R`` a rotation and
   ``|dc| <= center_radius``, so ``a.p <= a.c + |r| + center_radius``: ``m_S(a) = a.c + |r| +
   center_radius - h(a)`` holds with no assumption on the motion (``c`` is the given centre,
   exact).
2. **The uniform pad.** ``m(a) <= eps`` (the lifted pad, certified there) holds in every
   direction; so does each of its parts below, case by case.
3. **The boundary case, per sample and direction.** For a maximiser ``x*`` of ``phi = a.f``
   over the ball that lies on the sphere ``|x| = rho`` and the boundary sample ``x_k``
   nearest to it, steps 3 and 8 of
   :mod:`~rgocp.reach.boundary_curvature` give ``phi(x*) - phi(x_k) = -int_0^{s*} s psi''(s)
   ds`` along the great circle from ``x_k`` (``s* <= ell_k``, the cell's arc), with ``psi'' =
   a.g''`` and ``|g'' - g_2''| <= e_k(s) = I_3(s) + min(J_3(s) / rho, (M_2 + B_k) s / rho)``.
   So ``phi(x*) - phi(x_k) <= int_0^{ell_k} s (max(0, -a.g_2''(s; u_0)) + e_k(s)) ds``,
   maximised over the unknown unit tangent ``u_0``; the second part is step 8's model
   remainder, the first a scalar trigonometric polynomial of degree 2 in the phase ``theta``
   of ``u_0`` with the five coefficients ``a.V_i`` of step 8a.

   a. *Along the arc:* ``q(s) = max(0, -a.g_2'')`` is Lipschitz in ``s`` with the vector
      bound ``L_s`` of step 8c (``|a.v'| <= |v'|``), so on each of :data:`DIRECTION_PARTS`
      equal parts of ``[0, ell_k]`` ``q <= `` the mean of its end values ``+ L_s`` times half
      the part, and ``int s ds`` is exact on each part: step 8c's weighted sum of the end
      values, plus ``L_s step / 2`` times ``ell_k^2 / 2``.
   b. *Over the phases:* ``|dq / dtheta| <= |(a.D, a.E)| + 2 |(a.B, a.C)|`` (the first and
      second harmonics), so the weighted sum is at most its maximum on
      :data:`DIRECTION_PHASES` equally spaced phases (every phase within ``pi / m`` of one)
      plus ``pi / m`` times the weighted derivative bound.
   c. *Integration error:* the computed ``g_2''`` is trusted to step 8d's slack (six times
      step 4's), times ``ell_k^2 / 2``.

   Call this ``b_k(a)``; also ``b_k(a) <= b_k``, the sample's uniform miss of steps 6 to 8
   there, and ``<= `` the tube's uniform boundary case (Gronwall's or the body-rate grid's,
   for any sample within the covering chord, so for the nearest): all bound the same
   ``phi(x*) - phi(x_k)`` in every direction. Then
   ``phi(x*) <= a.f(x_k) + b_k(a)`` for the unknown nearest ``k``, so the boundary case is at
   most ``B(a) = max_k (a.p_k + b_k(a)) - h(a)`` over the boundary samples (``p_k = c +
   f(x_k)`` computed; its integration error is the allowance ``|r| eps_num`` of the lifted
   pad). Only samples with ``a.p_k + b_k > h(a)`` can attain the maximum (``b_k(a) >= 0``
   and the facet's own sample gives ``h(a)``), so ``b_k(a)`` is computed for those alone.
4. **The interior case** is kept as the lifted tube bounds it (uniform, step 6 there), and
   the first-order pad too: the orientation part of ``m(a)`` is ``min(eps_1, max(B(a),
   I))`` where the tube used the second-order pad, else ``eps_1``.
5. **Total:** ``m(a) = min(m_S(a), eps - o + min(o, o(a)))``, ``o`` the orientation pad that
   entered ``eps`` (the second-order pad, or :mod:`~rgocp.reach.refined_cover`'s where it
   replaced it: ``eps - o`` is then the rate, inertia, allowance and centre terms, added
   unchanged) and ``o(a)`` step 4's, both certified for the orientation part in ``a``. Taking
   ``o`` as the second-order pad where the refined cover had lowered ``eps`` would subtract
   more than entered: the pads were 3.8 mm under the truth (CI, stop 33).

Measured (``python tools/facet_pad_limit.py CASE``, cases of ``python -m rgocp.bench hard``,
2e4 realisations, 25 Dec 2026; ``R_delta`` over the limit): ``paper, 20 samples`` 1.217x
with the uniform pad (59.8 mm) against 1.187x here (pads up to 55.0 mm; since the refined
cover, 28.1 mm uniform and 1.097x with the hull, which a scenario then keeps); 30, 40 and 60
boundary samples (``orientation_term = "curvature"``) 1.121, 1.077, 1.049x against 1.096,
1.060, 1.036x for 0.1 to 0.2 s of CPU; ``world, rho 0.35`` (250 boundary samples) 1.019x
against 1.016x for 1.1 s. What is left: each sample's third-order remainder (step 8b, 13 to
18 mm at 20 samples, uniform in ``a``) and the largest ``b_k(a)`` over the several candidate
samples near the support point. The realisations' exact misses on the same directions give
1.000x, and on the facet normals alone 1.038x (20 samples) but 1.112x on a 20-vertex thinned
set (a coarse polytope's shifted facets meet far out: hence the sphere cover).

Where it fails or does not apply: without the per-sample data of
:mod:`~rgocp.reach.boundary_curvature` (other routes, thinned tubes) step 3 is skipped and
``B(a)`` is the uniform boundary case, so ``m(a) = min(m_S(a), eps)``: never above the
uniform pad, never uncertified. Where Qhull cannot intersect the planes (a degenerate hull)
:func:`direction_pad_set` returns None and the caller keeps ``hull (+) B(eps)``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

from ..checks import as_index, as_positive_int
from ..geometry.covers import sphere_cover
from ..geometry.target_set import TargetSet
from .boundary_curvature import BoundaryCurvature

__all__ = [
    "FACET_PAD_MAX_SAMPLES",
    "SPHERE_DIRECTIONS",
    "DirectionPadSet",
    "chosen_target_set",
    "direction_pad_set",
    "direction_pads",
    "directional_sample_miss",
]

#: Directions of the sphere cover added to the hull's facet normals (the module docstring).
SPHERE_DIRECTIONS = 400

#: Parts of the arc and phases of the tangent circle of step 3 (finer than step 8's: only the
#: few candidate pairs at one time are evaluated).
DIRECTION_PARTS = 32
DIRECTION_PHASES = 64

#: :func:`chosen_target_set` uses the per-direction polytope on tubes with at most this many
#: boundary samples (measured, ``tools/facet_pad_limit.py`` and the module docstring: at 20 to
#: 60 samples it lowers ``R_delta`` by 1.3 to 2.5 % for 0.1 to 0.2 s of CPU; at 250 by 0.3 %
#: or not at all, for about 1 s and four times the program's vertices).
FACET_PAD_MAX_SAMPLES = 100

#: Pairs (sample, direction) evaluated at once in step 3 (memory: 9 parts x 32 phases each).
_CHUNK = 4096


def directional_sample_miss(
    curvature: BoundaryCurvature, samples: np.ndarray, directions: np.ndarray, index: int
) -> np.ndarray:
    """Step 3's ``b_k(a)`` (before the minimum with ``b_k``) for pairs, m, shape (n,).

    Parameters
    ----------
    curvature : BoundaryCurvature
        With step 8's data (``forms``, ``arc_terms``, ``cell_arcs``, ``model_slack``,
        ``model_rest``).
    samples : ndarray of int, shape (n,)
        Boundary sample of each pair (rows of ``curvature``).
    directions : ndarray, shape (n, 3)
        Unit direction of each pair.
    index : int
        Time index.
    """
    c, arcs, forms = curvature.arc_terms, curvature.cell_arcs, curvature.forms
    q, m = DIRECTION_PARTS, DIRECTION_PHASES
    phase = 2 * np.pi * np.arange(m) / m
    basis = np.stack(
        [np.ones(m), np.cos(phase), np.sin(phase), np.cos(2 * phase), np.sin(2 * phase)]
    )  # (5, m)
    rho = c.rho
    t = index
    keys = ("11", "22", "12", "1x", "2x", "xx", "d1", "d2", "dx")
    out = np.empty(len(samples))
    for start in range(0, len(samples), _CHUNK):
        k = samples[start : start + _CHUNK]
        a = directions[start : start + _CHUNK]
        # The computed vectors of step 8a along a, (n,) each.
        on = {key: np.einsum("ni,ni->n", forms[key][k, t], a) for key in keys}
        s_uu0, s_uu2 = 0.5 * (on["11"] + on["22"]), 0.5 * (on["11"] - on["22"])
        arc = arcs[k]
        step = arc / q
        a_max = arc / rho
        lip_s = (
            (a_max * c.df_radial[k, t] + c.df_tangent[k, t]) / rho
            + 9 * a_max * c.bilinear[k, t]
            + (3 + 8 * a_max**2) * c.mixed[k, t]
        ) / rho
        ends = np.arange(q + 1)
        parts = 0.5 * np.diff(ends**2.0)
        weights = 0.5 * (np.append(parts, 0.0) + np.insert(parts, 0, 0.0))
        integral = np.zeros((len(k), m))
        first = np.zeros(len(k))
        for j in ends:
            s = j * step
            x = s / rho
            cx, sx, c2x = np.cos(x), np.sin(x), np.cos(2 * x)
            radial = sx - 2 * np.sin(2 * x)
            coefficients = np.stack(
                [
                    -cx * on["dx"] / rho + (sx**2 + cx - cx**2) * on["xx"] + c2x * s_uu0,
                    radial * on["1x"] - sx * on["d1"] / rho,
                    radial * on["2x"] - sx * on["d2"] / rho,
                    c2x * s_uu2,
                    c2x * on["12"],
                ],
                axis=-1,
            )  # a.g_2''(s_j; theta) = coefficients @ basis, (n, 5)
            w = weights[j] * step**2
            integral += w[:, None] * np.maximum(-(coefficients @ basis), 0.0)
            one = np.hypot(coefficients[:, 1], coefficients[:, 2])
            two = np.hypot(coefficients[:, 3], coefficients[:, 4])
            first += w * (one + 2 * two)
        span = arc**2 / 2.0
        out[start : start + len(k)] = (
            integral.max(axis=1)
            + np.pi / m * first
            + (lip_s * step / 2 + curvature.model_slack[k, t]) * span
            + curvature.model_rest[k, t]
        )
    return out


def direction_pads(tube, directions: np.ndarray, index: int) -> np.ndarray:
    """Step 5's ``m(a)`` at time index ``index``, m, shape (A,).

    Parameters
    ----------
    tube : LiftedTube
    directions : ndarray, shape (A, 3)
        Unit directions.
    index : int
    """
    index = as_index(index, "index", len(tube.times))
    points = tube.points[:, index]
    support = (points @ directions.T).max(axis=0)  # h(a), (A,)
    size = float(np.linalg.norm(tube.grasp_point))
    sphere = directions @ tube.center[index] + size + tube.center_radius - support
    pad = float(tube.pad[index])
    curvature = tube.boundary_curvature
    if curvature is None or tube.vertex_excess is not None or tube.pad_order[index] == "first":
        return np.minimum(sphere, pad)
    # The orientation pad that entered tube.pad (second order): pad_second, or the refined
    # cover's where it is lower (rgocp.reach.refined_cover replaces it there, pad_second stays);
    # the rest (rate, inertia, allowance, centre) is what the pad holds beyond it.
    orientation = float(tube.pad_second[index])
    if getattr(tube, "refined_pad", None) is not None:
        orientation = float(np.fmin(orientation, tube.refined_pad[index]))
    rest = pad - orientation
    # NaN: no claim of that route there (fmin keeps the other bound).
    uniform = np.fmin(curvature.sample_miss[:, index], float(tube.boundary_miss[index]))
    boundary_points = points[-len(uniform) :] @ directions.T  # (Kb, A)
    candidates = np.argwhere(boundary_points + uniform[:, None] > support[None])
    best = boundary_points + uniform[:, None]  # b_k(a) <= b_k, refined for the candidates
    if len(candidates) and curvature.forms is not None:
        own = directional_sample_miss(
            curvature, candidates[:, 0], directions[candidates[:, 1]], index
        )
        k, a = candidates[:, 0], candidates[:, 1]
        best[k, a] = boundary_points[k, a] + np.fmin(uniform[k], own)
    boundary = best.max(axis=0) - support
    own_orientation = np.minimum(
        float(tube.pad_first[index]),
        np.maximum(boundary, float(tube.interior_miss[index])),
    )
    return np.minimum(sphere, rest + np.minimum(orientation, own_orientation))


class DirectionPadSet(TargetSet):
    """The polytope ``Y_D`` as a TargetSet (its vertices, no pad) that keeps its rows' data.

    Parameters
    ----------
    vertices : ndarray, shape (V, 3)
        The vertices of ``{x : a.x <= h(a) + m(a), a in D}``, m.
    directions : ndarray, shape (A, 3)
        The unit directions ``D``.
    support : ndarray, shape (A,)
        ``h(a)``, the sample hull's support in each direction, m.
    pads : ndarray, shape (A,)
        The certified ``m(a) >= 0``, m.
    uniform_pad : float
        The tube's own pad at that time (every ``m(a)`` is at most it), m.
    """

    def __init__(self, vertices, directions, support, pads, uniform_pad: float) -> None:
        super().__init__(vertices)
        self.directions, self.hull_support, self.direction_pads = directions, support, pads
        self.uniform_pad = float(uniform_pad)

    def summary(self) -> str:
        """One line on the polytope, for a report."""
        m = 1e3 * self.direction_pads
        return (
            f"per-direction polytope: {len(self.vertices)} vertices from {len(m)} directions, "
            f"pads {m.min():.2f} to {m.max():.2f} mm (median {np.median(m):.2f}; the uniform "
            f"pad {1e3 * self.uniform_pad:.2f})"
        )

    def certificate(self) -> dict[str, object]:
        """What the rows claim, for ``result.json`` (``rgocp verify`` rebuilds and compares)."""
        return {
            "kind": "per_direction",
            "directions": len(self.directions),
            "largest_pad_m": float(self.direction_pads.max()),
            "median_pad_m": float(np.median(self.direction_pads)),
            "uniform_pad_m": self.uniform_pad,
        }


def direction_pad_set(tube, index: int = -1, sphere_directions: int = SPHERE_DIRECTIONS):
    """The polytope ``Y_D`` at time index ``index`` as a TargetSet (its vertices, no pad), and
    the directions and their pads; None where Qhull fails (the module docstring).

    Returns
    -------
    tuple of (DirectionPadSet, ndarray (A, 3), ndarray (A,)) or None
    """
    index = as_index(index, "index", len(tube.times))
    sphere_directions = as_positive_int(sphere_directions, "sphere_directions", minimum=4)
    points = tube.points[:, index]
    try:
        normals = ConvexHull(points).equations[:, :3]
    except QhullError:
        return None
    directions = np.concatenate([normals, sphere_cover(sphere_directions)[0]])
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    pads = np.maximum(direction_pads(tube, directions, index), 0.0)  # rounding of m_S
    support = (points @ directions.T).max(axis=0)
    try:
        vertices = HalfspaceIntersection(
            np.hstack([directions, -(support + pads)[:, None]]), points.mean(axis=0)
        ).intersections
    except QhullError:
        return None
    return DirectionPadSet(vertices, directions, support, pads, tube.pad[index]), directions, pads


def chosen_target_set(tube, index: int = -1) -> TargetSet:
    """The target set a scenario's RG-OCP gets: the per-direction polytope
    (:func:`direction_pad_set`) where the tube carries the per-sample boundary case, has at
    most :data:`FACET_PAD_MAX_SAMPLES` boundary samples and its pad is not the refined
    cover's, else ``tube.target_set(index)`` (both certified)."""
    index = as_index(index, "index", len(tube.times))
    refined = getattr(tube, "refined_pad", None)
    if (
        getattr(tube, "boundary_curvature", None) is not None
        and tube.vertex_excess is None
        and tube.boundary_samples <= FACET_PAD_MAX_SAMPLES
        # Where the refined cover set the uniform pad it is below every per-sample term the
        # directions use, and the polytope only adds vertices (paper, 20 samples: R_delta
        # 0.01769 N against the hull's 0.01766).
        and not (refined is not None and refined[index] < tube.pad_second[index])
    ):
        out = direction_pad_set(tube, index)
        if out is not None:
            return out[0]
    return tube.target_set(index)
