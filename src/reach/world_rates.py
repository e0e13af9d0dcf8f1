r"""A second-order pad for a world-frame rate ball, from body-frame motions over its body rates.

With the rate known in the world frame to a ball, ``w = w0 + d``, ``|d| <= omega_radius``, the
Gronwall route of :mod:`~rgocp.reach.lifted` moves a realisation ``(xi, d)`` to the nearest
rate cover point ``d_j`` at the same orientation with a first-order term
``|r| L_omega delta_omega`` (its step 2), the global gain ``L_omega`` growing like ``e^{bt}``:
on the paper's target at ``rho = 0.35`` and rate radius 0.01 rad/s that term was 346 of a
446 mm pad. This module replaces that move by one of second order in the rate cover's
chord, with constants that follow computed motions; the orientation move at a fixed
``d_j`` (steps 3 to 7 of :mod:`~rgocp.reach.lifted`) is untouched.

Setting: ``R0(xi) = Ro exp(hat(xi))``, ``|xi| <= rho``; ``Psi(t; nu)`` the motion from the
identity with initial body rate ``nu`` (body inertia ``J``), ``u(nu) = Psi(t; nu) r`` on the
sphere ``|u| = |r|``. A realisation's orientation is ``R(t) = R0 Psi(t; R0^T (w0 + d))``, so its
grasp (about the centre) is

.. math:: f(\xi, d) = R_0(\xi)\, u\big(\nu_0(\xi) + R_0(\xi)^T d\big), \qquad
          \nu_0(\xi) = R_0(\xi)^T w_0 .

Derivation (norms Euclidean and spectral):

1. **A fixed orientation turns the world rate ball into a body rate ball.** For fixed ``xi``,
   ``e = R0(xi)^T d`` runs over the ball ``|e| <= omega_radius`` as ``d`` does, and a rotation
   keeps the rate cover's covering chord ``c_d`` on the sphere and its covering radius
   ``delta_d`` in the ball: ``e_j = R0^T d_j`` is a cover of the same quality. With
   ``b = R0^T a`` (unit), ``a.f(xi, d) = g(e) := b.u(nu_0 + e)``.
2. **The body rates of every realisation** lie in ``V = C (+) B(omega_radius)`` with ``C =
   {exp(-hat(xi)) Ro^T w0 : |xi| <= rho}``, the spherical cap of angular radius ``rho`` about
   ``v0 = Ro^T w0`` on the sphere ``|nu| = |w0|`` (a rotation by ``|xi| <= rho`` moves ``v0`` by
   an angle ``<= rho``, and every point of the cap is reached by a rotation about the normal of
   its plane with ``v0``). ``dist(p, C)^2 = |p|^2 + |w0|^2 - 2 |p| |w0| cos(max(angle(p, v0) -
   rho, 0))`` (the nearest point of the cap lies in the half-plane of ``p`` and ``v0``, on the
   rim where ``p`` is outside the cone), and ``dist(p, V) = max(dist(p, C) - omega_radius, 0)``.
   A cubic grid of spacing ``s`` about ``v0`` has every point within ``delta_V = s sqrt(3) / 2``
   of a grid point; the grid points with ``dist(p, C) <= omega_radius + delta_V`` keep that
   for every point of ``V`` (the nearest grid point of ``y`` in ``V`` is within ``delta_V`` of
   ``V``). Call them ``nu_m``. A cell can be refined: the cube of side ``s`` about ``nu_m``
   (which holds every point whose nearest grid point is ``nu_m``) is the union of eight cubes
   of side ``s / 2`` whose centres ``nu_m + s (+-1, +-1, +-1) / 4`` are within ``delta_V / 2``
   of each of their points; the children within ``delta_V / 2`` of ``V`` replace the cell.
3. **Derivative bounds over V.** ``d_v Psi = hat(Q v) Psi`` (``Q`` the spatial Jacobian in
   ``nu``) and ``X[u, v] = d_u (Q v)``, so ``D u [v] = hat(Q v) u`` and ``D^2 u [v, v] =
   hat(X[v, v]) u + hat(Q v)^2 u``. Along each ``nu_m`` the variations are integrated and their
   change within ``|nu - nu_m| <= delta_V`` bounded by steps 1 to 7 of
   :mod:`~rgocp.reach.local_bounds` on the ``d``-only motion (its step 8a: ``R0 = I``,
   ``h = J nu``, ``K = J``, ``P0 = 0``, ``X0 = 0``, ``DK = 0``), giving per time ``q_m >= |Q|``,
   ``Lambda_m >= |D u|``, ``K_m >= |X[v, v]|`` (unit ``v``) and ``floor_m <= sigma_min(Q)`` on
   that cell. Their maxima over ``m`` (minimum for ``floor``) ``q, Lambda, K, floor`` hold on all
   of ``V``; ``H = |r| (K + q^2)`` bounds ``|D^2 u [v, v]|`` there.
4. **The maximiser.** For fixed ``xi`` and unit ``a`` let ``e*`` maximise ``g`` over the ball
   (compact). KKT: ``grad g(e*) = lambda e* / omega_radius`` with ``0 <= lambda <= |grad g| <=
   Lambda``, ``lambda = 0`` unless ``|e*| = omega_radius``. Every segment below lies in the ball
   about ``nu_0``, so in ``V``.

   - *Boundary* (``lambda > 0``): a boundary ``e_j`` with ``|e_j - e*| <= c_d``; both on the
     sphere, so ``grad g . (e_j - e*) = -lambda |e_j - e*|^2 / (2 omega_radius)`` and Taylor's
     formula gives ``g(e_j) >= g(e*) - (Lambda / omega_radius + H) c_d^2 / 2``.
   - *Interior* (``grad g(e*) = 0``): an ``e_j`` within ``delta_d``; ``g(e_j) >= g(e*) - H
     delta_d^2 / 2``. Where ``floor > 0`` at the time, ``Q(nu*)`` is invertible, so ``D u(nu*)
     = -hat(u*) Q`` has the tangent plane at ``u* = u(nu*)`` as its range and ``b`` is normal:
     ``b = +- u* / |r|``. With ``-`` the image of the ball is the point ``u*`` (``u*``
     maximises ``b.u`` over the image and minimises it over the sphere); with ``+``, ``b.u_j =
     b.u* - |u_j - u*|^2 / (2 |r|)`` and ``|u_j - u*| <= Lambda delta_d`` (along the segment),
     so the miss is at most ``(Lambda delta_d)^2 / (2 |r|)``.

   So, for every ``xi``, ``sup_d a.f(xi, d) <= max_j a.f(xi, d_j) + eps_d`` with ``eps_d`` the
   larger case (:attr:`RatePad.second`), uniformly in ``a`` and ``xi``.
5. **First order**, the same constants: ``|f(xi, d) - f(xi, d_j)| = |u(nu_0 + e) - u(nu_0 +
   e_j)| <= Lambda delta_d`` (:attr:`RatePad.first`), the computed-motion counterpart of
   ``|r| L_omega delta_omega``.
6. **Rank two of the orientation map at a fixed rate** (for the interior case of step 6 of
   :mod:`~rgocp.reach.lifted`). Fix ``w = w0 + d_j`` and write ``E = R0(xi)``, ``nu = E^T w``,
   ``R = E Psi(t; nu)``. With ``d_v E = hat(y) E``, ``y = Ro J_l(xi) v``, ``d_v nu = -E^T hat(y)
   w = hat(nu) E^T y`` and ``E hat(z) Psi = hat(E z) E Psi``, the spatial Jacobian in ``xi`` is
   ``P_xi = E (I + Q(nu) hat(nu)) E^T Ro J_l(xi)``, so ``sigma_min(P_xi) >= sigma_min(I + Q(nu)
   hat(nu)) sinc(rho / 2)`` (``sigma_min(J_l) = sinc(|xi| / 2)``). On the cell of ``nu_m``,
   ``|Q hat(nu) - Q_m hat(nu_m)| <= D_m (|nu_m| + delta_V) + |Q_m| delta_V`` (``D_m`` the
   cell's bound of ``|Q - Q_m|``, step 3), and Weyl's inequality gives the lower bound
   :attr:`RatePad.orientation_floor` over all of ``V``. Where it is positive, ``P_xi`` is
   invertible at every orientation and every rate of the cover: the rank-two interior case
   holds without the computed Jacobians of the samples. The ``|Q_m| delta_V`` term is first
   order in the cell, so the cells where the bound is not positive at some time are refined
   once (step 2; on the paper's target at ``rho = 0.35``, rate radius 0.01, ``delta_V =
   0.006``: 38 % of 401 cells, the bound at 30 s from -0.19 to a positive value).
   Where it still fails, the interior case falls back to the second-order bound of
   :mod:`~rgocp.reach.lifted` (no refusal).
7. **Use.** Steps 3 to 7 of :mod:`~rgocp.reach.lifted` bound ``a.f(xi*, d_j) <= max_k
   a.f(xi_k, d_j) + eps_xi`` at every fixed ``d_j``; with step 4 at ``xi*`` (the orientation of
   the maximiser of ``a.f`` over the product) the product cover ``(xi_k, d_j)`` padded by
   ``eps_xi + min(eps_d, first order)`` contains every realisation. No cross term of the two
   balls enters, and step 3 costs one ``d``-only motion per grid point, whatever the number of
   orientation samples.
8. **The envelopes' time grid** (as in :mod:`~rgocp.reach.world_orientation`, its step 8): step 3's
   Volterra envelopes hold at every time of any grid from 0 they step on, and a long interval's sup
   of a growing forcing makes them looser. They run on the output times with every interval cut into
   the fewest equal parts of at most :data:`RATE_STEP_ANGLE` of turn at the largest body speed of
   ``V``, ``|w0| + omega_radius`` (:func:`~rgocp.reach.world_orientation.cap_times`), and steps 3 to
   6 are read at the output times (a failure between two of them is infinite from the next on); the
   splits of step 2 are decided on the whole grid. Measured (the paper's target at ``rho = 0.35``,
   rate radius 0.01 rad/s, 30 s): on the output times alone the tube's rate pad at 30 s was 18.1 mm
   on a 1 s grid and 21.6 mm on a 15 s grid, on the cut grid 18.1 mm on both. A cover of 24 boundary
   rates, no splits: ``eps_d`` at 30 s is 96.9 mm on a 1 s grid, on ``(0, 15, 30)`` 107.3 (3.75 s
   steps, angle 0.3), 99.6 (0.15), 96.9 (0.08, 1 s steps) and 95.5 (0.04, 1.3x the grid's 0.25 s of
   CPU): the grid is cheap next to the body-rate grid of :mod:`~rgocp.reach.world_orientation`, so
   its angle is the smaller.

Where it fails: a Volterra check of step 3 fails (the grid is too coarse for the motion), the
constants are infinite from that time on and so is the pad; the caller keeps the Gronwall
term there (both are certificates; also where the grid's variations fail to integrate, an
:class:`~rgocp.InvalidInputError` here), and a refusal names ``omega_radius`` and
``omega_cover``. Assumptions: the inertia is exact, the integrator's error is within the
allowances of :mod:`~rgocp.reach.local_bounds`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..dynamics import RigidBody
from ..geometry import so3
from .local_bounds import (
    _envelopes,
    allowance_of,
    lower_with,
    rate_variations,
    upper_with,
)
from .matrix_norms import singular_extremes
from .world_orientation import cap_times

__all__ = [
    "GRID_FRACTION",
    "RATE_STEP_ANGLE",
    "RatePad",
    "body_rate_grid",
    "grid_cells",
    "world_rate_pad",
]

#: The grid's covering radius ``delta_V`` as a fraction of ``omega_radius`` (step 2) when not
#: given.
GRID_FRACTION = 0.6

#: The largest turn, rad, of the body between two times of the grid step 3's envelopes step
#: on (step 8): the output intervals are cut to it.
RATE_STEP_ANGLE = 0.08


class RatePad(NamedTuple):
    """The rate pads of :func:`world_rate_pad` per time (m) and the constants behind them."""

    second: np.ndarray  # (T,) eps_d, step 4
    first: np.ndarray  # (T,) Lambda delta_d, step 5
    lipschitz: np.ndarray  # (T,) Lambda, m per rad/s
    hessian: np.ndarray  # (T,) H, m per (rad/s)^2
    rank_two: np.ndarray  # (T,) bool
    orientation_floor: np.ndarray  # (T,) lower bound of sigma_min(P_xi), step 6
    grid: int  # cells used (grid points nu_m, refined ones replaced by their children)
    grid_radius: float  # delta_V, rad/s


def _distance_to_cap(points: np.ndarray, v0: np.ndarray, rho: float) -> np.ndarray:
    """``dist(p, C)`` of step 2 for points (M, 3)."""
    norm = np.linalg.norm(points, axis=1)
    speed = float(np.linalg.norm(v0))
    if speed == 0:
        return norm
    cos = np.clip(points @ v0 / np.maximum(norm * speed, 1e-300), -1.0, 1.0)
    gap = np.maximum(np.arccos(cos) - rho, 0.0)
    return np.sqrt(np.maximum(norm**2 + speed**2 - 2.0 * norm * speed * np.cos(gap), 0.0))


def _near(points: np.ndarray, v0: np.ndarray, rho: float, wr: float, radius: float) -> np.ndarray:
    """Which points are within ``radius`` of ``V`` (with a little slack: one too many is safe)."""
    return _distance_to_cap(points, v0, rho) <= (wr + radius) * (1 + 1e-9) + 1e-15


def body_rate_grid(
    v0: np.ndarray, rho: float, omega_radius: float, grid_radius: float
) -> np.ndarray:
    """Step 2: grid points ``nu_m`` (M, 3), rad/s, covering ``V`` within ``grid_radius``."""
    spacing = 2.0 * grid_radius / np.sqrt(3.0)
    speed = float(np.linalg.norm(v0))
    # Every point of V is within 2 |w0| sin(rho / 2) + omega_radius of v0.
    extent = 2.0 * speed * np.sin(min(rho, np.pi) / 2.0) + omega_radius + grid_radius
    n = int(np.ceil(extent / spacing))
    axis = spacing * np.arange(-n, n + 1)
    grid = v0 + np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    return grid[_near(grid, v0, rho, omega_radius, grid_radius)]


#: The eight children of a grid cube (step 2, refined): centres at +-1/4 of the spacing.
_CHILDREN = np.stack(np.meshgrid(*[[-0.25, 0.25]] * 3, indexing="ij"), -1).reshape(-1, 3)


def _cells(
    body: RigidBody, nu: np.ndarray, radius: float, times: np.ndarray, grasp: np.ndarray
) -> tuple[np.ndarray, ...]:
    """Step 3 and step 6's bounds on the cells of radius ``radius`` about ``nu`` (M, 3):
    ``q, Lambda, K, floor, lower, upper``, each (M, T), infinite (``lower``: -inf) where a
    check failed; ``lower <= sigma_min(I + Q hat(nu))`` and ``upper >= |I + Q hat(nu)|`` on
    the cell (Weyl's inequality, both ways)."""
    size = float(np.linalg.norm(grasp))
    var, c, norms = rate_variations(body, nu, times, grasp)
    q, lam, K, floor, D = _envelopes(var, norms, c, times, np.array([radius]), size)[:5]
    # Step 6: sigma_min(I + Q_m hat(nu_m)) at the grid point (the computed value is a lower
    # bound of the exact one, matrix_norms step 3), less the cell's change.
    big, small = singular_extremes(np.eye(3) + var.P @ so3._hat(nu)[:, None])
    speed = np.linalg.norm(nu, axis=1)[:, None]
    with np.errstate(invalid="ignore"):
        change = D[..., 0] * (speed + radius) + norms["P"][..., 0] * radius
        # The integration error of I + P hat(nu): at most |P~ - P| |nu| (local_bounds, 1a).
        error = allowance_of(var).P * speed
        lower = lower_with(small, error) - change
        upper = upper_with(big, error) + change
    lower = np.where(np.isnan(lower), -np.inf, lower)
    upper = np.where(np.isnan(upper), np.inf, upper)
    return q[..., 0], lam[..., 0], K[..., 0, 0], floor, lower, upper


def grid_cells(
    body: RigidBody,
    v0: np.ndarray,
    rho: float,
    omega_radius: float,
    grid_radius: float,
    times: np.ndarray,
    grasp: np.ndarray,
    split: bool = False,
    levels: int = 1,
) -> tuple[np.ndarray, ...]:
    """Steps 2, 3 and 6 on the grid over ``V``, its failing cells split.

    Parameters
    ----------
    body : RigidBody
    v0 : ndarray, shape (3,)
        ``Ro^T w0``, rad/s.
    rho, omega_radius, grid_radius : float
        ``rho`` (rad), the rate radius and ``delta_V`` (rad/s; ``omega_radius`` may be 0).
    times : ndarray, shape (T,)
    grasp : ndarray, shape (3,)
    split : bool
        Split, besides the cells whose Volterra check failed, those whose step 6 lower bound
        is not positive at some time.
    levels : int
        How many times such cells are split (each time into the eight half cubes of step 2,
        the children's covering radius halved).

    Returns
    -------
    tuple of ndarray
        :func:`_cells`' six bounds per cell (M, T), the cells (grid points, each split one
        replaced by its children) covering ``V``.
    """
    nu, radius = body_rate_grid(v0, rho, omega_radius, grid_radius), grid_radius
    cells = _cells(body, nu, radius, times, grasp)
    kept = []
    for level in range(levels + 1):
        failing = ~np.all(np.isfinite(cells[1]), axis=1)
        if split:
            failing |= cells[4].min(axis=1) <= 0
        if level == levels or not np.any(failing):
            kept.append(cells)
            break
        kept.append(tuple(x[~failing] for x in cells))
        spacing = 2.0 * radius / np.sqrt(3.0)
        children = (nu[failing][:, None] + spacing * _CHILDREN).reshape(-1, 3)
        radius = radius / 2
        nu = children[_near(children, v0, rho, omega_radius, radius)]
        if len(nu) == 0:  # no child near V: the kept cells cover it
            break
        cells = _cells(body, nu, radius, times, grasp)
    return tuple(np.concatenate(parts) for parts in zip(*kept, strict=True))


def world_rate_pad(
    body: RigidBody,
    orientation_center: np.ndarray,
    rho: float,
    times: np.ndarray,
    grasp_point: np.ndarray,
    *,
    chord: float,
    covering: float,
    grid_radius: float | None = None,
    refine: bool = True,
) -> RatePad:
    """Steps 1 to 6 of the module docstring: the rate pads of a world-frame rate ball.

    Parameters
    ----------
    body : RigidBody
        World-frame rate ``w0`` with ``omega_radius > 0``, exact inertia.
    orientation_center : ndarray, shape (3, 3)
        ``Ro``.
    rho : float
        Orientation radius, rad.
    times : ndarray, shape (T,)
        s, from 0.
    grasp_point : ndarray, shape (3,)
        Body frame, m.
    chord, covering : float
        The rate cover's covering chord on its sphere ``c_d`` and covering radius of the whole
        ball ``delta_d``, rad/s.
    grid_radius : float, optional
        ``delta_V``; default :data:`GRID_FRACTION` times ``omega_radius``.
    refine : bool, optional
        Split once, into its eight half cubes, every grid cell whose lower bound of step 6
        is not positive at some time (each point of a cube is within ``delta_V / 2`` of a
        child's centre); the children's bounds replace the cell's. Cells whose Volterra
        check failed are split once whatever ``refine`` says.

    Returns
    -------
    RatePad
        Infinite pads from a time where a Volterra check failed.
    """
    wr = body.omega_radius
    size = float(np.linalg.norm(grasp_point))
    times = np.asarray(times, float)
    delta_v = GRID_FRACTION * wr if grid_radius is None else float(grid_radius)
    v0 = orientation_center.T @ body.omega
    # Step 8: the envelopes on the output times cut to RATE_STEP_ANGLE of turn, read at them.
    grid, at = cap_times(times, float(np.linalg.norm(body.omega)) + wr, RATE_STEP_ANGLE)
    # Cells whose Volterra check failed (step 3) are split in any case, those whose step 6
    # bound is not positive with ``refine``.
    cells = grid_cells(body, v0, rho, wr, delta_v, grid, grasp_point, refine)
    q, lam, K, floor, lower, _ = cells
    count = len(q)
    q, lam, K = q.max(axis=0), lam.max(axis=0), K.max(axis=0)
    orientation_floor = lower.min(axis=0) * np.sinc(rho / (2 * np.pi))
    rank_two = floor.min(axis=0) > 0
    hessian = size * (K + q**2)
    with np.errstate(invalid="ignore"):
        boundary = (lam / wr + hessian) * chord**2 / 2.0
        interior = np.where(
            rank_two, (lam * covering) ** 2 / (2.0 * size), hessian * covering**2 / 2.0
        )
        second = np.maximum(boundary, interior)
        first = lam * covering
    bad = ~np.isfinite(second) | ~np.isfinite(first)
    # A failed check is infinite from its time on (local_bounds, step 6).
    failed = np.maximum.accumulate(bad)
    second = np.where(failed, np.inf, second)[at]
    first = np.where(failed, np.inf, first)[at]
    lam, hessian, rank_two, orientation_floor = (
        x[at] for x in (lam, hessian, rank_two, orientation_floor)
    )
    return RatePad(second, first, lam, hessian, rank_two, orientation_floor, count, delta_v)
