"""A run-time allowance for the attitude integrator's error, derived for the motions integrated.

:class:`~rgocp.dynamics.RigidBody` integrates by Taylor series (:mod:`.rigid_body`); its
orientations are accurate to about ``1e-13`` rad on slow tumbles, but the motion amplifies its
rounding where it is unstable (near a spin about the intermediate axis, or near the separatrix
of the polhodes): measured against an independent longdouble Taylor reference, 1.3e-8 rad
(``J = (sqrt 2 - 1, 1, sqrt 2)``, ``w0 = (1e-3, 1, 1e-3)`` rad/s, 300 s) and 3.7e-7 rad
(``J = (1, 2, 2.5)``, ``w0 = 3 unit(1e-6, 1, 1e-6)`` rad/s, 30 s), whatever the step length.
A fixed allowance cannot cover that, so :func:`integration_allowance` derives one per output time
for the motions actually integrated, with :data:`ALLOWANCE_FLOOR` (the constant the pads added
before) as a floor: where the derived bound is below it, the floor is returned unchanged and the
pads do not change by a bit.

Derivation
----------
Notation: the kernel steps from ``t_0 = 0`` by equal steps ``h = t_end / N_s``, ``N_s`` from the
rate bound ``W`` (``|w(t)| <= W``, the conserved energy) and the step angle ``a``; ``u = 2^-53``.

1. *Local error of a step.* The step's series are computed from the step's computed start by
   the recursion of :func:`~rgocp.dynamics.rigid_body._integrate`. With ``Y_n`` the coefficients
   of the majorant of :data:`~rgocp.dynamics.rigid_body._LONG_STEP_ANGLE` (absolute values of
   every factor, ``|c_i| <= 1``; ``Y_n h^n <= (beta a)^n`` relative to the state's size,
   ``beta = 1 / sqrt 2``), assume the computed coefficients carry relative errors
   ``delta_m <= m g`` of ``Y_m`` up to order ``n``; the next coefficient's Cauchy sum of
   ``n + 1`` products (each one of at most 3 weighted terms) then adds ``g = gamma_{n + 4}`` and
   propagates ``(1 / (n + 1)) sum_m (delta_{n-m} + delta_m) Y_{n-m} Y_m <= n g Y_{n+1}``, so
   ``delta_n <= n gamma_{n+4}``. Evaluating the series (the sum of ``N + 1`` terms, each a
   power of ``h`` times a coefficient: ``2 N`` roundings at most) adds ``gamma_{2 N}`` of each
   term's majorant, the renormalisation of the quaternion ``4 u``: every component's error,
   relative to its size, is at most ``delta = u' sum_{n <= N} (n (n + 4) + 2 N) (beta a)^n +
   4 u`` (``u' = u / (1 - (2 N + 4) u)``, the standard ``gamma`` bound; about ``500 u`` at
   ``N = 30``, ``a = 1.1``), hence the rates' error (norm) at most ``e_w = sqrt 3 delta W`` and
   the orientation's at most ``e_theta = 2 (2 delta) + 4 u`` rad (the quaternion's 4
   components; a unit quaternion's error ``e`` turns the rotation by at most ``2 e``). The
   truncation is *assumed* negligible: the kernel stops after two consecutive terms below
   ``1e-17`` of the state's size, and the terms beyond are taken to
   fall at least as fast (the majorant alone does not prove it at ``a = 1.1``, see
   ``_LONG_STEP_ANGLE``). Each output time's own evaluation inside its step carries the same
   ``e_theta``.
2. *Propagation (Lady Windermere's fan).* The error at an output time ``t`` is at most the sum
   over the steps' ends ``t_j < t`` of the difference, at ``t``, between the exact motions from
   the computed state at ``t_j`` and from the exact flow of the computed state at ``t_{j-1}``
   (whose difference at ``t_j`` is step 1's local error), plus the output's own evaluation.
3. *Certified gains (the first route).* Two exact motions whose rates differ by ``dw`` at
   ``t_j`` and whose rates stay within ``W' = W (1 + 1e-6)`` of 0: Euler's equation is
   ``w' = B(w, w)``, ``B(a, b)_i = c_i (a_j b_k + a_k b_j) / 2``, with ``|B(a, b)| <= beta_c
   |a| |b|``, ``beta_c = max|c_i| / sqrt 2`` (the argument of ``_LONG_STEP_ANGLE``'s step 1
   with the body's own ``c_i``), so ``|dw|' = |B(w_1 + w_2, dw)| <= lambda |dw|``, ``lambda =
   2 beta_c W'``; their world-frame relative rotation ``F = R_2 R_1^T`` turns at the rate
   ``R_1 (w_2 - w_1)`` (``F' = F hat(R_1 dw)``), so the angle between them grows at most by
   ``|dw|``. A local error ``(e_theta, e_w)`` at ``t_j`` therefore adds at most ``e_theta +
   e_w (exp(lambda (t - t_j)) - 1) / lambda`` at ``t``: a certified sum that needs no
   integration and holds on either step grid the kernel takes.
4. *Computed gains (the second route, only where the first exceeds the floor).* The linearised
   flow from ``t_j`` to a step's end ``t_m``, ``Phi(t_m, t_j)`` (6 x 6 on the body-frame attitude
   tangent and the rate), is the product of the steps' transition matrices, each from the
   variational equations integrated by the same kernel over one step from the computed state
   at the step's start (the attitude columns from ``eta(0) = I, dw(0) = 0``, the rate columns
   from ``eta(0) = 0, dw(0) = I``); each local error adds ``|Phi_theta,theta| e_theta +
   |Phi_theta,w| e_w`` to the attitude error at ``t_m`` and ``|Phi_w,theta| e_theta + |Phi_w,w|
   e_w`` to the rate error (Frobenius norms of the blocks, at least the spectral). An output
   time ``tau`` into step ``m`` takes those errors at ``t_m`` over the rest of the way by step
   3's gains (``theta + omega (exp(lambda tau) - 1) / lambda``, ``lambda tau <= 1.56`` at most)
   plus its own evaluation's ``e_theta``. What this assumes, plainly: that the error propagates
   linearly (its second-order term, of the size of the flow's second variation times the error
   squared, is neglected: a bound above :data:`ALLOWANCE_LIMIT` is refused, see 6), and that the
   computed variational equations are accurate to the first figure (their own rounding is
   amplified the same way, relative to gains of the same size).
5. The allowance is the smaller of the two routes at each time, raised to
   :data:`ALLOWANCE_FLOOR`, the largest over the motions integrated. Route 3 is taken on
   either step grid the kernel may use (:data:`~rgocp.dynamics.rigid_body._LONG_STEP_ANGLE`
   or its fallback :data:`~rgocp.dynamics.rigid_body._STEP_ANGLE`, each with its own ratio
   ``beta a`` in step 1) at the largest order the kernel allows, the larger of the two; it
   grows with ``t``, so it is first evaluated at the last time alone (a few float operations),
   and where that is within the floor the floor is returned: on the paper's target (0.07
   rad/s, 29 s) it is 1.4e-12 rad, and 4.2e-9 rad for a world rate of 0.3 rad/s over 60 s.
   Route 4 runs only past that (its step grid and orders from its own plain integration of
   the motions, as the kernel's).
6. *Where it fails.* If the allowance exceeds :data:`ALLOWANCE_LIMIT` (or is not finite), the
   linearisation of 4 is not trusted and the motion is too unstable for this integrator over
   this horizon: :func:`integration_allowance` raises :class:`~rgocp.errors.InvalidInputError`
   naming the integrator's error and asking for a shorter horizon; the callers refuse the same
   way where the allowance times the grasp radius is too large for a useful pad.

Cost and tightness (measured against the longdouble reference of
``tests/test_integration_error.py``, process CPU at load 5): route 3 is a few float operations
(about 0.1 ms with the array checks, for the paper's 60 motions); route 4 is one plain
integration to the steps' ends, one variational integration of a single step per step and
motion, and products of 6 x 6 matrices back over the steps: 1.6 to 1.7 times a plain
propagation of the same motion (92 against 58 ms, 3 rad/s over 30 s; 502 against 291 ms near
the separatrix over 300 s), 4.6 to 4.9 times with the sensitivity batch's second grid. Where the
kernel's error exceeds the floor the derived allowance is 1.3e3 to 1.4e4 times it (530 times
at least at any time; it sums worst-case norms of worst-case local errors, the true rounding
is about ``u`` per step and partly cancels). The a-posteriori alternative, a second
integration on a shifted step grid (3 % shorter steps), costs one propagation (56 and 279 ms)
and its difference is 0.56 to 3.1 times the true error: a good estimate, but it proves nothing
(two roundings of one unstable motion can agree by chance, and did to 0.56 times the error),
so it is not used.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ..errors import InvalidInputError, SolverError
from . import rigid_body as _rb

__all__ = [
    "ALLOWANCE_FLOOR",
    "ALLOWANCE_LIMIT",
    "allowance_or_inf",
    "certified_allowance",
    "integration_allowance",
]

#: The allowance's floor, rad: the constant the pads added before it was derived (far above the
#: derived bound on slow tumbles, so the paper's pads are bit-identical).
ALLOWANCE_FLOOR = 1e-8

#: Largest allowance, rad, the linearised propagation (step 4) is trusted for; beyond it
#: :func:`integration_allowance` refuses.
ALLOWANCE_LIMIT = 1e-2

#: Motions per batch of route 4 (its arrays grow with motions x steps x output times).
_CHUNK = 32

_U = 2.0**-53
_BETA = 1.0 / np.sqrt(2.0)


@functools.lru_cache(maxsize=16)
def _relative_error(order: int, step_angle: float) -> float:
    """Step 1's ``delta``: a step's error relative to each component's size."""
    u = _U / (1.0 - (2 * order + 4) * _U)
    x = _BETA * step_angle
    total = sum((n * (n + 4) + 2 * order) * x**n for n in range(order + 1))
    return total * u + 4.0 * _U


def _local_errors(order: int, step_angle: float, W: float) -> tuple[float, float]:
    """Step 1: (e_theta rad, e_w rad/s) of one step whose series stop by ``order``."""
    delta = _relative_error(order, step_angle)
    return 4.0 * delta + 4.0 * _U, math.sqrt(3.0) * delta * W


def _kernel_grid(body: _rb.RigidBody, w0: np.ndarray) -> tuple[np.ndarray, float]:
    """Principal-frame rates (K, 3) and the rate bound ``W`` the kernel uses
    (:meth:`RigidBody._run`, the same formula: its step grid)."""
    wp = w0 @ body._axes
    energy = float(np.einsum("ki,i,ki->k", wp, body._moments, wp).max())
    speed = math.sqrt(float(np.einsum("ki,ki->k", w0, w0).max()))
    W = min(math.sqrt(energy / float(body._moments.min())), body._rate_growth * speed)
    return wp, W


def _growth_rate(body: _rb.RigidBody, W: float) -> float:
    """Step 3's ``lambda = sqrt 2 max|c_i| W (1 + 1e-6)``, 1/s."""
    c = body._c
    return (
        math.sqrt(2.0) * max(abs(float(c[0])), abs(float(c[1])), abs(float(c[2]))) * W * (1 + 1e-6)
    )


def _certified(times: np.ndarray, h: float, lam: float, errors: tuple[float, float]) -> np.ndarray:
    """Step 3 at every output time (T,), rad, with the growth rate ``lam`` (1/s)."""
    e_theta, e_w = errors
    steps = round(float(times[-1]) / h) if h > 0 else 0
    ends = h * np.arange(1, steps + 1)
    elapsed = times[:, None] - ends[None, :]  # (T, N_s)
    before = elapsed > 0
    with np.errstate(over="ignore"):
        growth = np.expm1(lam * np.where(before, elapsed, 0.0)) / max(lam, 1e-300)
    return e_theta * (1 + before.sum(axis=1)) + e_w * np.where(before, growth, 0.0).sum(axis=1)


def _certified_last(h: float, steps: int, lam: float, errors: tuple[float, float]) -> float:
    """Step 3 at the last time ``steps h`` alone, rad: the ends ``t_j = j h``, ``j < steps``,
    are ``(steps - j) h`` before it (a geometric sum, with a margin for its rounding)."""
    e_theta, e_w = errors
    if steps <= 1:
        return e_theta * (1 + 1e-6)
    if lam * h * steps > 700:
        return math.inf
    if lam == 0:
        growth = sum(i * h for i in range(1, steps))
    else:
        ratio = math.exp(lam * h)
        growth = (
            ratio * math.expm1(lam * h * (steps - 1)) / math.expm1(lam * h) - (steps - 1)
        ) / lam
    return (e_theta * steps + e_w * growth) * (1 + 1e-6)


def _computed(
    body: _rb.RigidBody,
    wp: np.ndarray,
    times: np.ndarray,
    W: float,
    scale: np.ndarray,
    angles: tuple[float, ...],
) -> np.ndarray:
    """Step 4 at every output time, the largest over the motions (T,), rad: on each step grid
    of ``angles`` (the short one where these motions alone do not converge at the long one),
    the larger."""
    bounds = []
    for angle in angles:
        bound = _computed_on(body, wp, times, W, scale, angle)
        if bound is None and angle != _rb._STEP_ANGLE:
            bound = _computed_on(body, wp, times, W, scale, _rb._STEP_ANGLE)
        if bound is None:  # pragma: no cover - the kernel itself would have failed
            raise InvalidInputError("The attitude integrator did not converge on these motions.")
        bounds.append(bound)
    return np.max(bounds, axis=0)


def _computed_on(
    body: _rb.RigidBody,
    wp: np.ndarray,
    times: np.ndarray,
    W: float,
    scale: np.ndarray,
    angle: float,
) -> np.ndarray | None:
    """Step 4 on the step grid of ``angle`` (None where the plain state does not converge)."""
    t_end = float(times[-1])
    K = wp.shape[0]
    grid = _step_transitions(body, wp, t_end, W, scale, angle, outputs=times)
    if grid is None:
        return None
    ends, order, step_phi = grid
    steps = len(ends) - 1
    e_theta, e_w = _local_errors(order, angle, W)
    lam = _growth_rate(body, W)
    # Each output in step m, at tau into it (0 at the steps' ends, the last time included).
    m = np.searchsorted(ends, times, side="right") - 1
    m[times >= t_end] = steps
    tau = np.maximum(times - ends[m], 0.0)
    # The errors at the steps' ends t_m the outputs read (m = 0 .. N_s) of every earlier end's
    # local error, through M = Phi(t_m, t_j), j = m - lag, back over the steps: attitude
    # theta, rate omega (K, the ends read).
    read = np.unique(m)
    theta = np.zeros((K, read.size))
    omega = np.zeros((K, read.size))
    M = np.broadcast_to(np.eye(6), (K, read.size, 6, 6)).copy()
    for lag in range(int(read.max())):
        live = read - lag >= 1  # the ends with j = m - lag >= 1
        block = M[:, live]
        theta[:, live] += e_theta * _frobenius(block[..., :3, :3]) + e_w * _frobenius(
            block[..., :3, 3:]
        )
        omega[:, live] += e_theta * _frobenius(block[..., 3:, :3]) + e_w * _frobenius(
            block[..., 3:, 3:]
        )
        # Phi(t_m, t_{j-1}) = Phi(t_m, t_j) Phi_{j-1}: the step from t_{j-1} to t_j.
        M[:, live] = block @ step_phi[:, read[live] - lag - 1]
    at = np.searchsorted(read, m)
    # Its own evaluation, then step 3's certified gains over the part of the step (the errors
    # at t_m are as (theta, omega) there).
    partial = np.expm1(lam * tau) / lam if lam > 0 else tau
    total = e_theta + theta[:, at] + omega[:, at] * partial
    return total.max(axis=0)


def _step_transitions(
    body: _rb.RigidBody,
    wp: np.ndarray,
    t_end: float,
    W: float,
    scale: np.ndarray,
    angle: float,
    outputs: np.ndarray | None = None,
) -> tuple[np.ndarray, int, np.ndarray] | None:
    """The plain batch ``wp`` (K, 3) on the step grid of ``angle`` to ``t_end``: the steps'
    ends (N_s + 1,), s, the largest Taylor order the kernel took, and every step's transition
    matrix of the linearised flow from the computed state at its start, (K, N_s, 6, 6) (route
    4 here, the sensitivities' error in :mod:`.sensitivity_error`); None where the plain state
    does not converge on that grid. ``outputs`` are integrated to as well (the kernel's steps
    do not depend on them)."""
    K = wp.shape[0]
    z0 = np.zeros((K, _rb._SIZE_PLAIN))
    z0[:, _rb._W] = wp
    z0[:, 3] = 1.0
    steps = 1 if W == 0 else max(1, math.ceil(t_end * W / angle))
    h = t_end / steps
    ends = h * np.arange(steps + 1)
    ends[-1] = t_end
    nodes = ends if outputs is None else np.union1d(ends, outputs)
    orders: list[int] = []
    try:
        states = _rb._integrate(z0, nodes, body._systems[False], W, scale, angle, _orders=orders)
    except SolverError:
        return None
    starts = states[:, np.searchsorted(nodes, ends[:-1]), _rb._W]  # (K, N_s, 3)
    # Every step's transition matrix, from the computed state at its start, in one batch.
    d = _rb._SIZE_SENSITIVITY
    zs = np.zeros((K, steps, 2, d))
    zs[:, :, :, _rb._W] = starts[:, :, None, :]
    zs[:, :, :, 3] = 1.0
    eye = np.eye(3).ravel()
    zs[:, :, 0, _rb._ETA : _rb._DW] = eye  # attitude columns
    zs[:, :, 1, _rb._DW :] = eye  # rate columns
    sscale = np.ones(d)
    sscale[_rb._W] = max(W, 1e-300)
    flat = zs.reshape(-1, d)
    seg = None
    for a in (angle, _rb._STEP_ANGLE):
        try:
            seg = _rb._integrate(flat, np.array([0.0, h]), body._systems[True], W, sscale, a)
        except SolverError:
            continue
        break
    if seg is None:  # pragma: no cover - the kernel's own fallback would have failed too
        raise InvalidInputError("The attitude integrator's variational equations did not converge.")
    return ends, max(orders), _transition(seg[:, 1].reshape(K, steps, 2, d))


def _frobenius(blocks: np.ndarray) -> np.ndarray:
    """Frobenius norms of (..., 3, 3) blocks (at least their spectral norms)."""
    return np.sqrt(np.einsum("...ij,...ij->...", blocks, blocks))


def _transition(states: np.ndarray) -> np.ndarray:
    """6 x 6 transition matrices (..., 6, 6) from the pairs of variational states (..., 2, d):
    rows (attitude tangent, rate), columns (attitude, rate)."""
    shape = states.shape[:-2]
    eta = states[..., _rb._ETA : _rb._DW].reshape(*shape, 2, 3, 3)
    dw = states[..., _rb._DW :].reshape(*shape, 2, 3, 3)
    phi = np.empty((*shape, 6, 6))
    phi[..., :3, :3] = eta[..., 0, :, :]
    phi[..., :3, 3:] = eta[..., 1, :, :]
    phi[..., 3:, :3] = dw[..., 0, :, :]
    phi[..., 3:, 3:] = dw[..., 1, :, :]
    return phi


def _grids(body: _rb.RigidBody, W: float, t_end: float) -> list:
    """Either step grid the kernel may take: (h, steps, step 1's errors) at each angle."""
    grids = []
    for angle in (_rb._LONG_STEP_ANGLE, _rb._STEP_ANGLE):
        steps = 1 if W == 0 else max(1, math.ceil(t_end * W / angle))
        grids.append((t_end / steps, steps, _local_errors(_rb._MAX_ORDER, angle, W)))
    return grids


def _within_floor(body: _rb.RigidBody, W: float, t_end: float, floor: float) -> bool:
    """Whether route 3 at the last time (hence at every time) is within ``floor``."""
    lam = _growth_rate(body, W)
    grids = _grids(body, W, t_end)
    return max(_certified_last(h, steps, lam, errors) for h, steps, errors in grids) <= floor


def certified_allowance(
    body: _rb.RigidBody, rate_bound: float, times: np.ndarray, floor: float = ALLOWANCE_FLOOR
) -> np.ndarray:
    """Route 3 alone (module docstring) for any motion of ``body`` whose rate stays within
    ``rate_bound`` (rad/s), at every output time (T,), rad, at least ``floor``: no integration,
    for callers that do not hold the motion (it may be far above route 4 on unstable spins).

    The kernel's rate bound is at most ``sqrt(J_max / J_min) |w0|`` (:meth:`RigidBody._run`),
    so ``rate_bound = sqrt(J_max / J_min) |w0|_max`` covers every motion of initial rate up to
    ``|w0|_max``.
    """
    times = np.asarray(times, dtype=float)
    if times.size == 0 or float(times.max()) <= 0:
        return np.full(times.size, floor)
    W = float(rate_bound)
    grids = _grids(body, W, float(times.max()))
    # The bound grows with t (more steps' ends before it, each farther back): where it is
    # within the floor at the last time, it is everywhere (a few float operations: the paper's
    # tubes and the online cycle's drift radii end here).
    lam = _growth_rate(body, W)
    if max(_certified_last(h, steps, lam, errors) for h, steps, errors in grids) <= floor:
        return np.full(times.size, floor)
    bound = np.zeros(times.size)
    for h, _, errors in grids:
        bound = np.maximum(bound, _certified(times, h, lam, errors))
    return np.maximum(bound, floor)


def integration_allowance(
    body: _rb.RigidBody,
    w0_body: np.ndarray,
    times: np.ndarray,
    floor: float = ALLOWANCE_FLOOR,
    sensitivity: bool = True,
) -> np.ndarray:
    """The integrator's orientation error allowance at every output time (module docstring).

    Parameters
    ----------
    body : RigidBody
        The body integrated.
    w0_body : ndarray, shape (K, 3)
        The initial body rates of the batch integrated together, rad/s (their largest energy
        sets the kernel's steps, as in :meth:`RigidBody.propagate`).
    times : ndarray, shape (T,)
        Output times, s, from 0, increasing.
    floor : float
        The allowance's floor, rad.
    sensitivity : bool
        Whether the orientations come from :meth:`RigidBody.propagate_with_sensitivity`, whose
        batch may fall back to the short step where the plain one does not (route 4 then
        takes both grids; False: the plain batch's own grid, checked by integrating it).

    Returns
    -------
    ndarray, shape (T,)
        Rad: at least ``floor``, at least the derived bound of every motion of the batch.

    Raises
    ------
    InvalidInputError
        Where the derived bound exceeds :data:`ALLOWANCE_LIMIT`: the motion amplifies the
        integrator's rounding beyond what this allowance certifies (shorten the horizon).
    """
    times = np.asarray(times, dtype=float)
    w0 = np.asarray(w0_body, dtype=float).reshape(-1, 3)
    if times.size < 2:
        return np.full(times.size, floor)
    # Route 3 on either step grid (the kernel's fallback has more steps) at the largest order
    # the kernel allows: no integration at all. First with the rate bound sqrt(J_max / J_min)
    # max |w0| (at least the kernel's W; route 3 grows with W): one product, the online cycle's
    # and the paper's tubes end here.
    t_end = float(times[-1])
    speed = math.sqrt(float(np.einsum("ki,ki->k", w0, w0).max()))
    if _within_floor(body, body._rate_growth * speed * (1 + 1e-12), t_end, floor):
        return np.full(times.size, floor)
    wp, W = _kernel_grid(body, w0)
    if _within_floor(body, W, t_end, floor):
        return np.full(times.size, floor)
    bound = certified_allowance(body, W, times, floor)
    scale = np.ones(_rb._SIZE_PLAIN)
    scale[_rb._W] = max(W, 1e-300)
    # The grid the kernel took: its plain batch (one motion where the rates are equal, as in
    # RigidBody._propagate) converges at the long angle or falls back to the short one, the
    # same arithmetic whatever the output times; a sensitivity batch may fall back alone.
    batch = wp[:1] if bool(np.all(wp == wp[0])) else wp
    unique = np.unique(wp, axis=0)
    angles: tuple[float, ...] = (_rb._LONG_STEP_ANGLE,)
    if sensitivity:
        angles = (_rb._LONG_STEP_ANGLE, _rb._STEP_ANGLE)
    elif len(unique) == len(batch) and len(unique) <= _CHUNK:
        pass  # route 4's own plain integration of these rows is the kernel's (its fallback too)
    else:
        z0 = np.zeros((len(batch), _rb._SIZE_PLAIN))
        z0[:, _rb._W] = batch
        z0[:, 3] = 1.0
        try:
            _rb._integrate(
                z0, np.array([0.0, t_end]), body._systems[False], W, scale, _rb._LONG_STEP_ANGLE
            )
        except SolverError:
            angles = (_rb._STEP_ANGLE,)
    computed = np.max(
        [
            _computed(body, unique[start : start + _CHUNK], times, W, scale, angles)
            for start in range(0, len(unique), _CHUNK)
        ],
        axis=0,
    )
    bound = np.minimum(bound, computed)
    if not np.all(np.isfinite(bound)) or np.any(bound > ALLOWANCE_LIMIT):
        worst = int(np.argmax(np.where(np.isfinite(bound), bound, np.inf)))
        raise InvalidInputError(
            f"The attitude integrator's error allowance (rgocp.dynamics.integration_error) "
            f"reaches {bound[worst]:.3g} rad at t = {times[worst]:g} s, beyond the "
            f"{ALLOWANCE_LIMIT:g} rad its linearised propagation is trusted for: the motion "
            "amplifies the integrator's rounding (an unstable spin near the intermediate axis). "
            "Shorten the horizon (`times`; `N` x `dt` in a scenario)."
        )
    return np.maximum(bound, floor)


def allowance_or_inf(body: _rb.RigidBody, w0_body: np.ndarray, times: np.ndarray) -> np.ndarray:
    """:func:`integration_allowance` of a plain batch that only adds to a certificate (extra
    motions, a finer cover): ``inf`` at every time where it refuses, so that the batch
    certifies nothing there and the caller keeps what it had, rather than refusing the tube.

    Returns
    -------
    ndarray, shape (T,)
        Rad.
    """
    try:
        return integration_allowance(body, w0_body, times, sensitivity=False)
    except InvalidInputError:
        return np.full(np.size(times), np.inf)
