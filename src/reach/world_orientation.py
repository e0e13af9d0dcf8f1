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
Volterra envelopes of :mod:`~rgocp.reach.local_bounds` on its cell, and hands them to steps 4
to 7 of :mod:`~rgocp.reach.lifted` unchanged (boundary case, interior case, first-order pad).
The body rates all have the speed ``|w0|``: the grid lies on that sphere and each cell's
offsets are split into a tangent block and a normal block of second-order length, so that the
phase's secular drift with the speed (the direction the envelopes amplify) enters at second
order only (steps 1 to 3).

Derivation (norms Euclidean and spectral; ``v`` a unit vector of the tangent space):

1. **The body rates and their cover on the sphere.** ``nu(xi) = exp(-hat(xi)) v0``, ``v0 =
   Ro^T w0``, lies on the cap ``C`` of angular radius ``rho`` about ``v0`` on the sphere
   ``|nu| = |w0|`` (a rotation by ``|xi| <= rho`` turns ``v0`` by at most ``|xi|``), for every
   ``xi`` of the ball, so on every segment of the ball that steps 5 and 6 of
   :mod:`~rgocp.reach.lifted` use (the ball is convex). Every point of ``C`` is ``c(zeta) =
   exp(-hat(zeta)) v0`` for some ``zeta`` of the disk ``|zeta| <= rho`` in the plane
   normal to ``v0`` (a rotation about the normal of the plane of ``v0`` and the point).
   ``zeta -> c(zeta) / |w0|`` is the exponential map of the unit sphere at ``v0 / |w0|`` (up
   to a quarter turn of the plane), which is 1-Lipschitz on ``|zeta| < pi`` (in geodesic
   polar coordinates its metric is ``dr^2 + sin(r)^2 dphi^2 <= dr^2 + r^2 dphi^2``; the
   cells below reach ``|zeta| <= rho + s / sqrt(2)``, so ``rho + s < pi`` is required) and a
   chord is at most its arc: ``|c(zeta) - c(zeta')| <= |w0| |zeta - zeta'|``. A square grid
   of spacing ``s`` in the plane has every point within ``s / sqrt(2)`` of a grid point, and
   the grid points with ``|zeta_m| <= rho + s / sqrt(2)`` keep that for the disk; so every
   point of ``C`` is within ``delta_V = |w0| s / sqrt(2)`` of a grid point ``nu_m =
   c(zeta_m)`` *on the sphere*. A cell can be split: the square of side ``s`` about
   ``zeta_m`` is the union of four squares of side ``s / 2`` about ``zeta_m + s (+-1, +-1) /
   4`` (the children, covering radius ``delta_V / 2``); those with ``|zeta| <= rho + (s / 2)
   / sqrt(2)`` replace the cell.
2. **Tangent and normal blocks.** Let ``n_m = nu_m / |w0|`` and ``t1, t2`` complete an
   orthonormal frame ``B_m``. A point ``nu`` of ``C`` within ``delta_V`` of ``nu_m`` is
   ``nu_m + B_T a + n_m b`` with ``|a| <= |nu - nu_m| <= delta_V`` and, both on the sphere
   (``2 nu_m.(nu - nu_m) + |nu - nu_m|^2 = 0``), ``|b| = |nu - nu_m|^2 / (2 |w0|) <=
   delta_V^2 / (2 |w0|)``: the cell lies in the box of block lengths ``(delta_V, delta_V^2 /
   (2 |w0|))`` (convex, so the segments from ``nu_m`` stay in it). The motions ``Psi(t; nu_m
   + B_m u)`` are the rate-only motions of :mod:`~rgocp.reach.local_bounds` (its step 8a:
   ``R0 = I``, ``h = J nu``, ``P0 = 0``, ``X0 = 0``, ``DK = 0``) with ``K = J B_m``: its steps 1
   to 6, with these two blocks, bound on the cell, per time, ``q_T >= |Q B_T|``, ``q_N >= |Q
   n_m|`` (``d_e Psi = hat(Q e) Psi``, ``Q`` the spatial Jacobian in ``nu``), the change
   ``D_T >= |(Q - Q_m) B_T|``, ``D_N >= |(Q - Q_m) n_m|`` and the block quadratic forms
   ``K_TT, K_TN, K_NN`` of ``X[e, e'] = d_e (Q e')`` (``|X[a, a]| <= K_TT |a|^2`` for ``a`` in
   the tangent block, ``|X[a, b] + X[b, a]| <= 2 K_TN |a| |b|``, ``|X[b, b]| <= K_NN |b|^2``).
   The normal block's length is of second order: the secular drift of the phase with the
   speed ``|nu|`` (``|Q n| ~ t``), which the cube cells of :mod:`~rgocp.reach.world_rates`
   feed into every forcing term at first order, enters the envelopes only at second order.
3. **The cell's constants.** For a unit ``v = B_T a + n_m b`` (``|a|^2 + b^2 = 1``), ``|Q v|
   <= q := sqrt(q_T^2 + q_N^2)``. Every ``e`` that step 5 below needs is normal to its ``nu``
   (``e = hat(nu) z``), so its normal component is ``|e.n_m| = |e.(n_m - nu / |w0|)| <=
   sigma |e|``, ``sigma = delta_V / |w0|``, and ``|X[e, e]| <= K_e |e|^2`` with ``K_e = K_TT
   + 2 sigma K_TN + sigma^2 K_NN``. ``|Q hat(nu) - Q_m hat(nu_m)| <= |(Q - Q_m) hat(nu)| +
   |Q_m| delta_V`` and ``hat(nu) z`` is normal to ``nu``, so ``|(Q - Q_m) hat(nu)| <= |w0|
   (D_T + sigma D_N)``; with the computed ``I + Q_m hat(nu_m)`` (:mod:`~rgocp.reach.matrix_norms`
   bounds, the integrator's allowance) and Weyl's inequality both ways, ``lower_m <=
   sigma_min(I + Q hat(nu)) <= |I + Q hat(nu)| <= upper_m`` on the cell. The maxima over the
   cells (``lower``: the minimum) ``q, K_e, M, lower`` hold on all of ``C``, per time.
4. **First variation.** With ``E = R0(xi)``, ``d_v E = hat(y) E``, ``y = Ro J_l(xi) v``, ``z =
   E^T y = J_r(xi) v`` (``J_l = exp(hat(xi)) J_r``), ``d_v nu = -E^T hat(y) w0 = hat(nu) z``,
   and ``E hat(s) Psi = hat(E s) E Psi``, the spatial Jacobian of ``R = E Psi`` in ``xi`` is
   ``P v = E (I + Q hat(nu)) z``. ``|z| <= |J_r| |v| <= 1``, so ``|P| <= M =: L_P`` and
   ``|Df| <= |r| M =: L_f`` (``Df v = (P v) x R r``).
5. **Second variation along a line** (``xi + s v``; Taylor's formula in steps 5 and 6 of
   :mod:`~rgocp.reach.lifted` needs only this quadratic form). Write ``P v = E w``, ``w = z +
   Q(nu) hat(nu) z``. Then ``d_v (P v) = hat(y) E w + E d_v w`` and, with ``e = d_v nu =
   hat(nu) z`` (normal to ``nu``), ``d_v w = (I + Q hat(nu)) d_v z + X[e, e] + Q hat(e) z``
   (the argument of ``Q`` moves by ``e`` and ``hat(nu) z = e``). Bounds: ``|hat(y) E w| <=
   |y| |w| <= M``; ``|d_v z| = |d_v (J_l(-xi) v)| <= kappa = rho / 6 + rho^2 / 24``
   (:func:`~rgocp.reach.attitude_bounds.cap_curvature`, at ``-xi``, also in the ball); ``|e|
   <= |nu| = |w0|``, so ``|X[e, e]| <= K_e |w0|^2`` and ``|Q hat(e) z| <= q |w0|``. Hence
   ``|d_v (P v)| <= K_xi := M (1 + kappa) + K_e |w0|^2 + q |w0|``, and with ``D^2 f [v, v] =
   d_v (P v) x R r + P v x (P v x R r)``, ``|D^2 f [v, v]| <= H := |r| (K_xi + M^2)``.
6. **Rank two.** ``P = E (I + Q hat(nu)) E^T Ro J_l(xi)`` has ``sigma_min(P) >= lower
   sinc(rho / 2)`` (``sigma_min(J_l(xi)) = sinc(|xi| / 2)``), :attr:`CapBounds.floor`: where it
   is positive ``P(xi*)`` is invertible at every orientation, the rank-two interior case of
   :mod:`~rgocp.reach.lifted` (step 6) holds.
7. **Use** (:func:`~rgocp.reach.lifted.lifted_tube`): ``L_P``, ``L_f`` and ``H`` enter steps 4
   to 7 of :mod:`~rgocp.reach.lifted` in place of Gronwall's where smaller, per time: both are
   bounds of the same derivatives over the whole ball, so their minimum is one too; the pads
   follow: boundary ``(L_f / rho + H) c_b^2 / 2``, interior ``|r| (L_P delta_B)^2 / 2`` (rank
   two) or ``H delta_B^2 / 2``, first order ``|r| L_P delta_B``. Every term but the cells'
   envelopes is exact, and those are of first order in ``delta_V``: the pad is of second order
   in the cover's chord with constants that follow the computed motions.
8. **The envelopes' time grid.** The envelopes of step 2 (the Volterra inequalities of
   :mod:`~rgocp.reach.local_bounds`, its step 6) bound the cells' deviations at every time of the
   grid they step on, for any grid from 0: on an interval ``I_m`` they take the kernel's growth
   ``e_m = exp(beta dt_m)`` and the forcing's sup over ``I_m`` (with the envelope ``U`` reached
   anywhere on it), which holds for any length ``dt_m`` and overstates a forcing that grows within
   ``I_m`` by a term of first order in ``dt_m``: valid on any grid, as a rule tighter on a finer one
   (not always: the splits below may differ). Steps 3 to 6 need them only at the output times. So
   they run on the output times with every interval cut into the fewest equal parts of at most
   :data:`CAP_STEP_ANGLE` of turn (``|w0| dt <= CAP_STEP_ANGLE``, :func:`cap_times`) and are read at
   the output times; a failure at a time between two output times leaves the constants infinite from
   the next output time on (the failure's infinity runs on, as in step 6 there). The cell splits of
   step 1 are decided on the whole grid (its failed checks and floors at every grid time), so they
   follow the cut grid, not the output spacing. The cost is that of the cut grid (the variations'
   integration grows with its times, the kernels ``|Phi_k(t_j, t_m)|`` as their square). An output
   grid fine enough is unchanged; a grid whose spacing is a multiple of a fine enough one's gets
   that grid and the same constants at the common times. Measured (0.3 rad/s about the intermediate
   axis, 60 s, 1000 boundary samples; the bench's row, ``python -m rgocp.bench hard``): on the
   output times alone the tube's ``H`` at 60 s was 158 m/rad^2 on a 1 s grid, 354 on a 6 s grid and
   2585 on a 12 s grid (a 12 s interval's sup of a forcing that grows within it; failing checks then
   split cells over all four levels), and its pad 4.50, 7.86 and 34.6 mm; on the cut grid all three
   give ``H = 158`` and 4.50 mm. Without splits, over 30 s, ``H`` at 30 s is 113 on 1 s steps (angle
   0.3), 94.6 on 0.5 s steps and 87.4 on 0.25 s steps; with the 60 s case's splits a 0.5 s grid
   (angle 0.15) gives 152 against 158 at twice the grid's cost (19 against 9 s of CPU):
   :data:`CAP_STEP_ANGLE` is 0.3.

Why the envelopes grew on cube cells (measured on one grid point, 0.3 rad/s about the
intermediate axis of ``J = (29.2, 30, 38.4)``, 60 s, a 3-D cell of radius ``delta``): the
computed ``|Q_m| = t`` (60 at 60 s) is the phase drift with the speed, and the envelope of
``X``'s change, whose forcing carries the orientation gap ``theta <= |Q| delta`` times
``|Q|^2`` (the commutator terms of :mod:`~rgocp.reach.local_bounds`, step 5), reached ``K =
8660`` against the computed ``|X_m| = 821`` (true maximum on the cell 837) at ``delta =
0.0019``, 1990 at ``5e-4``, 1080 at ``1.25e-4``: first order in ``delta`` with a constant ten
times the truth's, so refining the cube cells would need about 10^6 of them. The kernel
``|Phi_k(t, s)|`` is only 6 at 60 s and ``exp(beta dt)`` 1.04 per second: neither is the
cause. On the sphere's cells (steps 1 and 2, the drift's direction of length ``delta_V^2 / (2
|w0|)``) the tangent block's ``K_TT`` is 1210 against the computed 361 at ``0.0019`` and 522 at
``5e-4``, and ``D_T`` 2.3 against 18.

Measured (``python -m rgocp.bench hard``, the same target, ``rho = 0.17``, grasp ``(1, 0, 0)``,
250 boundary samples; BENCHMARKS.md): over 30 s the cells (97 of ``delta_V = 0.0077``, split
where needed, 1166 in all) give ``M = 3.84``, ``H = 55.5`` (the cube cells: 4.9 and 74 from
3100 cells) and a positive floor at every time: pad 37.7 -> 30.4 mm (1.08x -> 1.06x its limit).
Over 60 s (6153 cells evaluated over four levels, the 4564 finest kept) ``M = 8.08`` against
the computed ``|P| <= 7.81`` at the grid points (7.20 measured by ``solve_ivp`` differences on
300 lines), ``H = 158`` against a measured second difference of 54, and the floor is negative
at 60 s (the computed ``sigma_min`` is 0.08 at every grid point there, the cells' change 0.27
at ``delta_V = 0.00096``): the interior case is then the dense re-cover's
(:func:`~rgocp.reach.lifted.lifted_tube`, step 3), the pad 79.9 mm where Gronwall's refused
(1.55 m), 1.08x its limit, at about 100 s of reach under load.

Where it fails: a cell's Volterra check fails (the cell is too large for the motion); such
cells are split into four (step 1), up to :data:`SPLIT_LEVELS` times, and, with ``split``, so
are the cells whose rank-two lower bound is not positive at some time while the computed
``sigma_min(I + Q_m hat(nu_m))`` at their grid point is (a cell whose own point is singular
cannot be helped by splitting). Where a check still fails the constants are infinite from that
time on: the caller keeps Gronwall's there (and refuses, as before, only where Gronwall's pad
reaches ``|r|`` too); where the floor stays non-positive the interior case keeps its
second-order bound ``H delta_B^2 / 2`` (no refusal). The variations failing to integrate is
an :class:`~rgocp.InvalidInputError`, upon which the caller keeps Gronwall's constants.
Assumptions: the inertia is exact, the rate exact and in the world frame, ``rho + s < pi``
(else an :class:`~rgocp.InvalidInputError`: the caller keeps Gronwall's constants), the
integrator's error within the allowances of :mod:`~rgocp.reach.local_bounds`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..dynamics import RigidBody
from ..errors import InvalidInputError
from ..geometry import so3
from .attitude_bounds import cap_curvature
from .local_bounds import (
    _block_norms,
    _Constants,
    _envelopes,
    allowance_of,
    lower_with,
    sample_variations,
    upper_with,
)
from .matrix_norms import singular_extremes

__all__ = [
    "CAP_GRID_FRACTION",
    "CAP_STEP_ANGLE",
    "SPLIT_LEVELS",
    "CapBounds",
    "cap_grid_points",
    "cap_orientation_bounds",
    "cap_times",
]

#: The grid's covering radius ``delta_V`` as a fraction of the cap's angular extent times the
#: speed, ``|w0| rho``, when not given (step 1).
CAP_GRID_FRACTION = 0.15

#: The largest turn, rad, of the body between two times of the grid on which the cells'
#: Volterra envelopes step (step 8): the output intervals are cut to it.
CAP_STEP_ANGLE = 0.3

#: How many times a cell whose check fails is split (step 1; only the failing cells are).
SPLIT_LEVELS = 3

#: The four children of a square cell (step 1): centres at +-1/4 of the spacing.
_CHILDREN = np.array([[-0.25, -0.25], [-0.25, 0.25], [0.25, -0.25], [0.25, 0.25]])

#: Input columns of the tangent and normal blocks in the three-wide layout of local_bounds
#: (``t1, t2, 0 | n, 0, 0``; the zero columns carry no variation).
_COLUMNS = [0, 1, 3]


class CapBounds(NamedTuple):
    """Bounds of :func:`cap_orientation_bounds` per time over the whole orientation ball."""

    jacobian: np.ndarray  # (T,) L_P = M >= |P|, rad per rad (step 4)
    lipschitz: np.ndarray  # (T,) L_f = |r| M, m per rad
    curvature: np.ndarray  # (T,) K_xi, rad per rad^2 (step 5)
    hessian: np.ndarray  # (T,) H, m per rad^2
    floor: np.ndarray  # (T,) lower bound of sigma_min(P) (step 6)
    grid: int  # cells used (grid points, split ones replaced by their children)
    grid_radius: float  # delta_V of the coarsest cells, rad/s


def _plane(v0: np.ndarray) -> np.ndarray:
    """An orthonormal basis (2, 3) of the plane normal to ``v0``."""
    n = v0 / np.linalg.norm(v0)
    a1 = np.cross(n, np.eye(3)[np.argmin(np.abs(n))])
    a1 /= np.linalg.norm(a1)
    return np.stack([a1, np.cross(n, a1)])


def cap_grid_points(v0: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """Step 1: ``c(zeta) = exp(-hat(zeta)) v0`` (M, 3), rad/s, for plane points ``zeta`` (M, 2)
    in the basis :func:`_plane` of the plane normal to ``v0``."""
    return so3._exp(-(zeta @ _plane(v0))) @ v0


def _disk_grid(rho: float, spacing: float) -> np.ndarray:
    """Step 1: square grid points (M, 2) of ``spacing`` covering the disk ``|zeta| <= rho``."""
    n = int(np.ceil(rho / spacing)) + 1
    axis = spacing * np.arange(-n, n + 1)
    grid = np.stack(np.meshgrid(axis, axis, indexing="ij"), -1).reshape(-1, 2)
    return grid[_in_reach(grid, rho, spacing)]


def _in_reach(zeta: np.ndarray, rho: float, spacing: float) -> np.ndarray:
    """Squares of side ``spacing`` about ``zeta`` that may meet the disk (one too many is safe)."""
    return np.linalg.norm(zeta, axis=1) <= (rho + spacing / np.sqrt(2.0)) * (1 + 1e-9)


def _children(zeta: np.ndarray, rho: float, spacing: float) -> np.ndarray:
    """Step 1's split: the centres (M', 2) of the four squares of side ``spacing / 2`` that
    tile each square of side ``spacing`` about ``zeta`` (M, 2), those that may meet the disk."""
    children = (zeta[:, None] + spacing * _CHILDREN).reshape(-1, 2)
    return children[_in_reach(children, rho, spacing / 2)]


def _sphere_cells(
    body: RigidBody,
    v0: np.ndarray,
    zeta: np.ndarray,
    spacing: float,
    times: np.ndarray,
    grasp: np.ndarray,
) -> tuple[np.ndarray, ...]:
    """Steps 2 and 3 on the cells of ``zeta`` (M, 2): ``q, K_e, lower, upper, smin`` (M, T),
    infinite (``lower``: ``-inf``) where a check failed; ``smin`` is the computed lower bound
    of ``sigma_min(I + Q_m hat(nu_m))`` at the grid points."""
    speed = float(np.linalg.norm(v0))
    size = float(np.linalg.norm(grasp))
    delta = speed * spacing / np.sqrt(2.0)
    nu = cap_grid_points(v0, zeta)
    count, J = len(nu), body.inertia
    normal = nu / np.linalg.norm(nu, axis=1, keepdims=True)
    t1 = _plane(v0)[0] - (normal @ _plane(v0)[0])[:, None] * normal
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    frame = np.stack([t1, np.cross(normal, t1), normal], -1)  # B_m, columns t1, t2, n
    var = sample_variations(
        J,
        np.broadcast_to(np.eye(3), (count, 3, 3)).copy(),
        nu @ J.T,
        J @ frame,
        np.zeros((count, 3, 3)),
        np.zeros((count, 3, 3, 3)),
        np.zeros((count, 3, 3, 3)),
        times,
    )
    # The two blocks in local_bounds' three-wide layout (a zero column stays zero).
    P = np.zeros((*var.P.shape[:-1], 6))
    P[..., _COLUMNS] = var.P
    X = np.zeros((*var.X.shape[:-2], 6, 6))
    X[..., np.array(_COLUMNS)[:, None], np.array(_COLUMNS)[None]] = var.X
    K = np.zeros((count, 3, 6))
    K[..., _COLUMNS] = var.K
    blocks = var._replace(P=P, X=X, K=K)
    moments = body.principal_moments
    constants = _Constants(
        float(moments.min()),
        1.0 / float(moments.min()) - 1.0 / float(moments.max()),
        np.zeros((2, 2)),
        np.zeros((2, 2, 2)),
        np.zeros(2),
        0.0,
    )
    norms = _block_norms(blocks, [slice(0, 3), slice(3, 6)], size, grasp)
    lengths = np.array([delta, delta**2 / (2.0 * speed)])
    q, _, quad, _, D = _envelopes(blocks, norms, constants, times, lengths, size)[:5]
    sigma = delta / speed
    with np.errstate(invalid="ignore"):
        q_full = np.hypot(q[..., 0], q[..., 1])
        k_e = quad[..., 0, 0] + 2.0 * sigma * quad[..., 0, 1] + sigma**2 * quad[..., 1, 1]
        # Step 3: the computed I + Q_m hat(nu_m) (Q_m = P B_m^T), less the cell's change.
        Q = var.P @ np.swapaxes(frame, 1, 2)[:, None]
        big, small = singular_extremes(np.eye(3) + Q @ so3._hat(nu)[:, None])
        # The integration error of I + Q hat(nu): at most |P~ - P| |nu| (local_bounds, 1a).
        error = allowance_of(var).P * speed
        small = lower_with(small, error)
        change = speed * (D[..., 0] + sigma * D[..., 1])
        change = change + np.hypot(norms["P"][..., 0], norms["P"][..., 1]) * delta
        lower = small - change
        upper = upper_with(big, error) + change
    lower = np.where(np.isnan(lower), -np.inf, lower)
    upper = np.where(np.isnan(upper), np.inf, upper)
    q_full = np.where(np.isnan(q_full), np.inf, q_full)
    k_e = np.where(np.isnan(k_e), np.inf, k_e)
    return q_full, k_e, lower, upper, small


#: Cells per batch of :func:`_sphere_cells` (the kernels ``|Phi_k(t_j, t_m)|`` and the padded
#: second variations take about 100 kB per cell and output time: batches bound the memory).
_BATCH = 1000


def _batched_cells(
    body: RigidBody,
    v0: np.ndarray,
    zeta: np.ndarray,
    spacing: float,
    times: np.ndarray,
    grasp: np.ndarray,
) -> tuple[np.ndarray, ...]:
    """:func:`_sphere_cells` in batches of :data:`_BATCH` cells (the same result)."""
    parts = [
        _sphere_cells(body, v0, zeta[i : i + _BATCH], spacing, times, grasp)
        for i in range(0, len(zeta), _BATCH)
    ]
    return tuple(np.concatenate(x) for x in zip(*parts, strict=True))


def _split_cells(
    body: RigidBody,
    v0: np.ndarray,
    rho: float,
    spacing: float,
    times: np.ndarray,
    grasp: np.ndarray,
    split: bool,
    levels: int,
) -> tuple[np.ndarray, ...]:
    """Steps 1 to 3 on the disk grid, failing cells split up to ``levels`` times: the four
    bounds of :func:`_sphere_cells` per cell (M, T), the cells covering ``C``."""
    zeta = _disk_grid(rho, spacing)
    cells = _batched_cells(body, v0, zeta, spacing, times, grasp)
    kept = []
    for level in range(levels + 1):
        failing = ~np.all(np.isfinite(cells[3]), axis=1)
        if split:
            # Splitting helps only where the grid point's own floor is positive.
            failing |= (cells[2].min(axis=1) <= 0) & (cells[4].min(axis=1) > 0)
        if level == levels or not np.any(failing):
            kept.append(cells[:4])
            break
        kept.append(tuple(x[~failing] for x in cells[:4]))
        zeta, spacing = _children(zeta[failing], rho, spacing), spacing / 2
        if len(zeta) == 0:  # no child meets the disk: the kept cells cover it
            break
        cells = _batched_cells(body, v0, zeta, spacing, times, grasp)
    return tuple(np.concatenate(parts) for parts in zip(*kept, strict=True))


def cap_times(
    times: np.ndarray, speed: float, angle: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Step 8: the envelopes' grid, ``times`` (T,) with every interval cut into the fewest equal
    parts of at most ``angle`` / ``speed`` s (``angle``, rad, default
    :data:`CAP_STEP_ANGLE`; ``speed`` a bound of the body rate, rad/s), and the indices (T,)
    of ``times`` in it.

    An output grid fine enough already is the grid itself; a coarser one whose spacing is a
    multiple of a finer one's that is fine enough gets the finer one's grid.
    """
    if len(times) < 2:
        return times, np.arange(len(times))
    step = (CAP_STEP_ANGLE if angle is None else angle) / speed
    parts = np.maximum(1, np.ceil(np.diff(times) / step - 1e-9)).astype(int)
    pieces = [
        t0 + (t1 - t0) * np.arange(m) / m
        for t0, t1, m in zip(times[:-1], times[1:], parts, strict=True)
    ]
    return np.concatenate([*pieces, times[-1:]]), np.concatenate([[0], np.cumsum(parts)])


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
    """Steps 1 to 6 of the module docstring: derivative bounds of ``xi -> f(xi)`` per time.

    Parameters
    ----------
    body : RigidBody
        World-frame rate ``w0 != 0`` known exactly (``omega_radius = 0``), exact inertia.
    orientation_center : ndarray, shape (3, 3)
        ``Ro``.
    rho : float
        Orientation radius, rad (``0 < rho < pi``).
    times : ndarray, shape (T,)
        s, from 0.
    grasp_point : ndarray, shape (3,)
        Body frame, m.
    grid_radius : float, optional
        ``delta_V`` of the coarsest cells, rad/s; default :data:`CAP_GRID_FRACTION` times
        ``|w0| rho``.
    split : bool, optional
        Also split the cells whose rank-two lower bound (step 6) is not positive at some time
        (cells whose Volterra check failed are split in any case).

    Returns
    -------
    CapBounds
        Infinite (``floor``: ``-inf``) from a time where a Volterra check failed.
    """
    if body.omega_frame != "world" or body.omega_radius != 0:
        raise ValueError("cap_orientation_bounds needs an exact world-frame rate")
    speed = float(np.linalg.norm(body.omega))
    if speed == 0 or not 0 < rho < np.pi:
        raise ValueError(
            "cap_orientation_bounds needs a non-zero rate and an orientation radius in (0, pi)"
        )
    times = np.asarray(times, float)
    size = float(np.linalg.norm(grasp_point))
    delta_v = CAP_GRID_FRACTION * speed * rho if grid_radius is None else float(grid_radius)
    v0 = orientation_center.T @ body.omega
    spacing = np.sqrt(2.0) * delta_v / speed
    if rho + spacing >= np.pi:
        # Step 1's Lipschitz bound of the sphere's exponential map needs |zeta| < pi on every
        # cell: the caller keeps Gronwall's constants.
        raise InvalidInputError(
            f"The body-rate grid needs rho + its spacing < pi, got {rho:.3g} + {spacing:.3g} rad."
        )
    # Step 8: the cells' envelopes on a grid of at most CAP_STEP_ANGLE of turn per step, read
    # at the output times (on the output times alone, 0.3 rad/s over 60 s, the pad at 60 s
    # was 4.50 mm on a 1 s grid and 34.6 mm on a 12 s one).
    grid, at = cap_times(times, speed)
    q, K, lower, upper = _split_cells(
        body, v0, rho, spacing, grid, grasp_point, split, SPLIT_LEVELS
    )
    count = len(q)
    q, K, M = q.max(axis=0), K.max(axis=0), upper.max(axis=0)
    with np.errstate(invalid="ignore"):
        curvature = M * (1.0 + cap_curvature(rho)) + K * speed**2 + q * speed
        hessian = size * (curvature + M**2)
    floor = lower.min(axis=0) * np.sinc(rho / (2 * np.pi))
    # A failed check is infinite from its time on (local_bounds, step 6).
    failed = np.maximum.accumulate(~np.isfinite(hessian) | ~np.isfinite(M))
    # Read at the output times (a failure at a grid time between them stays infinite on).
    M, curvature, hessian, floor, failed = (x[at] for x in (M, curvature, hessian, floor, failed))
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
