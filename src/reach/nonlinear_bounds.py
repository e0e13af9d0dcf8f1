r"""Certified second-order bounds of the endpoint map of a nonlinear chaser (Brouwer certificate).

For a nominal control ``u*`` and a constant offset ``w`` (control units) held over the horizon,
let ``x_k(w)`` be the state of the *discrete* model (RK4 under zero-order hold, as rolled out by
:class:`~rgocp.dynamics.Dynamics`) at step ``k``. The certificate of
:mod:`rgocp.ocp.scp` needs constants ``K_k`` with

.. math:: |x_k(w) - x_k(0) - D x_k(0) w| \le K_k |w|^2 / 2 \quad \text{for all } |w| \le R,

separately for the position and the velocity rows (or one ``K_k`` for the whole state). By
Taylor's formula along the segment ``tau -> tau w`` it suffices that
``|d^2/dtau^2 x_k(tau h)| <= K_k`` for every unit ``h`` and ``|tau| <= R`` (where the second
derivative exists; with a Lipschitz first derivative it exists almost everywhere and the
integral form of the remainder still holds).

Two families of bounds are derived here:

- :func:`general_bound`, for any model ``x' = f(x, u)`` from user-given bounds of ``f`` and of
  its first and second derivatives on a state box (:class:`DerivativeBounds`); its ``K_k``
  bounds the 2-norm of the *full* state's second variation, and it comes with the shrunk box
  that the sample-time states of the whole set must stay in for the constants to apply
  (:attr:`SecondOrderBound.region`). Its derivation is in its docstring.
- :func:`mechanical_bound` (below), tighter for *mechanical* models ``p' = v``,
  ``v' = a(v) + B u`` (the velocity equation autonomous in ``p`` and affine in ``u``), which is
  the structure of the quadratic-drag chaser (:class:`~rgocp.dynamics.QuadraticDrag`), from
  three constants:

- ``g >= ||B||_2`` (the control gain),
- ``L >= ||da/dv||_2`` at every RK4 stage velocity of every trajectory of the set,
- ``H``, a Lipschitz constant of ``da/dv`` in the operator norm (bounds the second derivative).

Derivation (discrete Gronwall on the second variational equation of the RK4 map):

1. One RK4 substep of length ``h`` from ``(p, v)`` has stages ``xi_i = v + c_i h k_{i-1}``
   (``c = 0, 1/2, 1/2, 1``, ``k_0 = 0``), ``k_i = a(xi_i) + B u``, and
   ``v+ = v + h/6 sum_i b_i k_i``, ``p+ = p + h/6 sum_i b_i xi_i`` (``b = 1, 2, 2, 1``): the
   position stages are the velocity stages, since ``p' = v`` does not depend on ``p``.
2. Differentiate once along ``tau`` (offset ``tau h``, ``|h| = 1``); ``y, eta_i, kappa_i`` are the
   first variations of ``v, xi_i, k_i``: ``eta_i = y + c_i h kappa_{i-1}``,
   ``kappa_i = a'(xi_i) eta_i + B h``. So ``|eta_i| <= Y + c_i h |kappa_{i-1}|`` and
   ``|kappa_i| <= L |eta_i| + g`` with ``Y >= |y|``.
3. Differentiate twice; ``z, zeta_i, lambda_i`` are the second variations:
   ``zeta_i = z + c_i h lambda_{i-1}``, ``lambda_i = a'(xi_i) zeta_i + (d/dtau a'(xi_i)) eta_i``
   with ``|d/dtau a'(xi_i)| <= H |eta_i|`` (Lipschitz), so
   ``|lambda_i| <= L |zeta_i| + H |eta_i|^2``. The control term ``B h`` is constant in tau.
4. The update rules give ``Y+ <= Y + h/6 sum b_i |kappa_i|``, ``Z+ <= Z + h/6 sum b_i |lambda_i|``
   for the velocity and ``P1+ <= P1 + h/6 sum b_i |eta_i|``, ``P2+ <= P2 + h/6 sum b_i |zeta_i|``
   for the position, from ``Y = Z = P1 = P2 = 0`` at the fixed initial state.
5. After the substeps of step ``k``, ``P2`` and ``Z`` are ``K_k`` for the position and velocity
   rows; ``P1``, ``Y`` bound the first variations (reported, not needed by the certificate).

Assumptions and what happens when they fail: ``L`` must hold at every stage velocity of every
trajectory of the control set. :func:`stage_speed_bound` gives a speed bound ``V`` for them from
a speed bound at the sample times, which the certified SCP imposes for the whole set (its outer
velocity rows use these same ``K_k`` at earlier steps only, so the induction over the steps is
sound); without a velocity limit no ``V`` follows and the caller must not certify. The bound is
for the discrete RK4 model. The ODE's own constants are at most these (they are this bound with
``L = 0``, :mod:`rgocp.reach.flow_gap`), and the ODE's distance to the RK4 model along ``u*``
is bounded there; :mod:`rgocp.ocp.brouwer` puts both in every row.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..checks import as_positive_float, as_positive_int
from ..dynamics.derivative_bounds import DerivativeBounds
from ..errors import InvalidInputError

__all__ = [
    "DerivativeBounds",
    "SecondOrderBound",
    "drag_second_order_bound",
    "general_bound",
    "mechanical_bound",
    "stage_speed_bound",
]

_C = (0.0, 0.5, 0.5, 1.0)  # RK4 stage nodes
_B = (1.0, 2.0, 2.0, 1.0)  # RK4 weights times 6


def _rk4_stages(
    Y: float, Z: float, h: float, first: Callable, second: Callable
) -> tuple[list[float], list[float], list[float], list[float]]:
    """Bounds of the first and second variations at the four RK4 stages of one substep.

    ``eta_i = Y + c_i h kappa_{i-1}`` and ``zeta_i = Z + c_i h lambda_{i-1}`` bound the stage
    points' variations; ``kappa_i = first(eta_i)`` and ``lambda_i = second(zeta_i, eta_i)`` the
    field's, by the model's derivative bounds.
    """
    eta: list[float] = []
    kappa: list[float] = []
    zeta: list[float] = []
    lam: list[float] = []
    for i, c in enumerate(_C):
        eta.append(Y + c * h * (kappa[i - 1] if i else 0.0))
        kappa.append(first(eta[i]))
        zeta.append(Z + c * h * (lam[i - 1] if i else 0.0))
        lam.append(second(zeta[i], eta[i]))
    return eta, kappa, zeta, lam


def _rk4_sum(h: float, stages: list[float]) -> float:
    """``h/6 sum_i b_i q_i``: how much one substep adds to a bound from its stage bounds."""
    return h / 6.0 * sum(b * q for b, q in zip(_B, stages, strict=True))


@dataclass(frozen=True)
class SecondOrderBound:
    """Bounds of the first and second variations of the discrete endpoint map along offsets.

    Attributes
    ----------
    position, velocity : ndarray, shape (N+1,)
        ``K_k``: ``|D^2 x_k[h, h]| <= K_k`` for unit offsets ``h`` (position rows, m/N^2 for a
        force; velocity rows, m/s/N^2), over the whole control set.
    first_position, first_velocity : ndarray, shape (N+1,)
        Bounds of ``|D x_k h|`` (m/N, m/s/N).
    speed_bound : float
        The stage speed bound ``V`` the constants hold under, m/s (NaN where none is used).
    description : str
        Which bound this is, for result reasons.
    full_state : ndarray, shape (N+1,), optional
        ``K_k`` bounding the 2-norm of the whole state's second variation, hence every state
        component (:func:`general_bound`); None when the bound covers only the position and
        velocity rows (:func:`mechanical_bound`).
    region : (ndarray, ndarray), optional
        ``(lower, upper)``, shape (n,) each (state units, infinite entries allowed): the box
        that every sample-time state of every trajectory of the control set must lie in for
        the constants to hold (:func:`general_bound`, step 7). The certified formulation
        imposes it for the whole set like a state limit, and refuses an initial state outside
        it. None: no such condition (the mechanical bounds carry theirs in ``speed_bound``).
    """

    position: np.ndarray
    velocity: np.ndarray
    first_position: np.ndarray
    first_velocity: np.ndarray
    speed_bound: float
    description: str
    full_state: np.ndarray | None = None
    region: tuple[np.ndarray, np.ndarray] | None = None


def mechanical_bound(
    gain: float,
    jacobian_bound: float,
    hessian_bound: float,
    dt: float,
    N: int,
    substeps: int,
    *,
    speed_bound: float = float("nan"),
    description: str = "",
) -> SecondOrderBound:
    """``K_k`` for ``p' = v``, ``v' = a(v) + B u`` under RK4 (steps 1-5 of the module docstring).

    Parameters
    ----------
    gain : float
        ``g >= ||B||_2``.
    jacobian_bound : float
        ``L >= ||da/dv||_2`` at every stage velocity of the set, 1/s.
    hessian_bound : float
        ``H``, Lipschitz constant of ``da/dv`` (operator norm).
    dt : float
        Control interval, s.
    N : int
        Number of intervals.
    substeps : int
        RK4 substeps per interval (the model's).
    """
    g = as_positive_float(gain, "gain", allow_zero=True)
    L = as_positive_float(jacobian_bound, "jacobian_bound", allow_zero=True)
    H = as_positive_float(hessian_bound, "hessian_bound", allow_zero=True)
    dt = as_positive_float(dt, "dt")
    N = as_positive_int(N, "N")
    substeps = as_positive_int(substeps, "substeps")
    h = dt / substeps
    Y = Z = P1 = P2 = 0.0
    out = np.zeros((4, N + 1))
    for k in range(N):
        for _ in range(substeps):
            eta, kappa, zeta, lam = _rk4_stages(  # steps 2 and 3
                Y, Z, h, lambda e: L * e + g, lambda z, e: L * z + H * e**2
            )
            Y += _rk4_sum(h, kappa)  # step 4
            Z += _rk4_sum(h, lam)
            P1 += _rk4_sum(h, eta)
            P2 += _rk4_sum(h, zeta)
        out[:, k + 1] = (P2, Z, P1, Y)
    return SecondOrderBound(
        position=out[0],
        velocity=out[1],
        first_position=out[2],
        first_velocity=out[3],
        speed_bound=float(speed_bound),
        description=description,
    )


def stage_speed_bound(sample_speed: float, control_accel: float, drag: float, dt: float) -> float:
    r"""A speed bound ``V`` at every RK4 stage of a quadratic-drag trajectory.

    1. Within one interval, every substep state and stage velocity lies within
       ``dt * max |k|`` of the interval's initial velocity: each substep moves the state by
       ``h/6 sum b_i k_i`` and each stage point sits ``c_i h |k_{i-1}|`` further, and the
       substeps of an interval add up to ``dt``.
    2. ``|k| = |u/m - c |xi| xi| <= a_u + c V^2`` at a stage velocity ``|xi| <= V``
       (``a_u`` bounds ``|u| / m`` over the control set).
    3. So ``V = V_0 + dt (a_u + c V^2)`` (``V_0`` bounding the speed at the sample times) is a
       bound by induction over the points in order: its smaller root,
       ``V = (1 - sqrt(1 - 4 c dt (V_0 + dt a_u))) / (2 c dt)``, exists when
       ``4 c dt (V_0 + dt a_u) <= 1``; otherwise no bound follows and this raises.

    Parameters
    ----------
    sample_speed : float
        ``V_0``, a bound of the 2-norm speed at the sample times for the whole set, m/s.
    control_accel : float
        ``a_u >= |u| / m`` over the control set, m/s^2.
    drag : float
        ``c``, 1/m.
    dt : float
        Control interval, s.
    """
    V0 = as_positive_float(sample_speed, "sample_speed", allow_zero=True)
    au = as_positive_float(control_accel, "control_accel", allow_zero=True)
    c = as_positive_float(drag, "drag", allow_zero=True)
    dt = as_positive_float(dt, "dt")
    if c == 0.0:
        return V0 + dt * au
    disc = 1.0 - 4.0 * c * dt * (V0 + dt * au)
    if disc < 0.0:
        raise InvalidInputError(
            f"Expected 4 c dt (V_0 + dt a_u) <= 1 for a stage speed bound, got "
            f"{1.0 - disc:.3g}: shorten `dt` or lower the velocity limit."
        )
    return float((1.0 - np.sqrt(disc)) / (2.0 * c * dt))


def drag_second_order_bound(
    dynamics: object, N: int, dt: float, sample_speed: float, control_norm: float
) -> SecondOrderBound:
    """:func:`mechanical_bound` for a :class:`~rgocp.dynamics.QuadraticDrag` chaser.

    Parameters
    ----------
    dynamics : QuadraticDrag
    N : int
    dt : float
        s.
    sample_speed : float
        Bound of the speed (2-norm) at every sample time for the whole set, m/s.
    control_norm : float
        Bound of ``|u|_2`` over the control set, N.
    """
    from ..dynamics.drag import QuadraticDrag

    if not isinstance(dynamics, QuadraticDrag):
        raise InvalidInputError(
            f"Expected `dynamics` to be QuadraticDrag, got {type(dynamics).__name__}."
        )
    V = stage_speed_bound(sample_speed, control_norm / dynamics.mass, dynamics.drag_coefficient, dt)
    return mechanical_bound(
        dynamics.control_gain,
        dynamics.jacobian_bound(V),
        dynamics.hessian_bound(),
        dt,
        N,
        dynamics.substeps,
        speed_bound=V,
        description=(
            f"quadratic drag c = {dynamics.drag_coefficient:g} 1/m: |d a/dv| <= 2 c V with stage "
            f"speed V = {V:.4g} m/s, Lipschitz 2 c, discrete Gronwall on RK4 "
            f"({dynamics.substeps} substeps)"
        ),
    )


def general_bound(
    bounds: DerivativeBounds,
    dt: float,
    N: int,
    substeps: int,
    *,
    description: str = "",
) -> SecondOrderBound:
    r"""``K_k`` for any model ``x' = f(x, u)`` under RK4, from :class:`DerivativeBounds`.

    A discrete Gronwall bound on the second variational equation of the *discrete* model (RK4
    under zero-order hold, ``substeps`` steps of ``h = dt / substeps`` per interval, as
    :class:`~rgocp.dynamics.Dynamics` rolls it out), along a constant offset ``tau e``
    (``|e|_2 = 1``) added to the control of every step. Norms are 2-norms.

    1. One RK4 step from ``x`` under the control ``u``: stages ``xi_i = x + c_i h k_{i-1}``
       (``c = 0, 1/2, 1/2, 1``, ``k_0 = 0``), slopes ``k_i = f(xi_i, u)``, and
       ``x+ = x + h/6 sum_i b_i k_i`` (``b = 1, 2, 2, 1``, ``sum b_i / 6 = 1``).
    2. First variation (``d/dtau``; ``y, eta_i, kappa_i`` of ``x, xi_i, k_i``):
       ``eta_i = y + c_i h kappa_{i-1}``, ``kappa_i = f_x eta_i + f_u e`` at ``(xi_i, u)``, and
       ``y+ = y + h/6 sum_i b_i kappa_i``. With ``Y >= |y|`` the triangle inequality gives
       ``|eta_i| <= E_i = Y + c_i h Kappa_{i-1}``, ``|kappa_i| <= Kappa_i = L_x E_i + L_u``
       and ``|y+| <= Y + h/6 sum_i b_i Kappa_i`` (all terms >= 0, so bounds propagate).
    3. Second variation (``z, zeta_i, lambda_i``): ``zeta_i = z + c_i h lambda_{i-1}``,
       ``lambda_i = f_x zeta_i + f_xx[eta_i, eta_i] + 2 f_xu[eta_i, e] + f_uu[e, e]`` (the
       derivative of ``kappa_i`` along ``tau``; ``e`` is constant), ``z+ = z + h/6 sum b_i
       lambda_i``. So ``|zeta_i| <= Z_i = Z + c_i h Lambda_{i-1}``,
       ``|lambda_i| <= Lambda_i = L_x Z_i + H_xx E_i^2 + 2 H_xu E_i + H_uu`` and
       ``|z+| <= Z + h/6 sum_i b_i Lambda_i``. Where ``f`` is only C^{1,1}, ``tau -> kappa_i``
       is Lipschitz, its derivative exists almost everywhere and the Lipschitz constants of
       :class:`DerivativeBounds` give the same ``Lambda_i`` (``|d/dtau f_x| <= H_xx |eta_i| +
       H_xu``, ``|d/dtau f_u| <= H_xu |eta_i| + H_uu``).
    4. The initial state is fixed: ``Y = Z = 0`` at step 0. Iterating steps 2-3 over the
       substeps of each interval gives ``K_k = Z`` and the first-variation bound ``Y`` after
       ``k`` intervals.
    5. Taylor's formula along ``tau -> tau w / |w|`` (in integral form, valid a.e. in the
       C^{1,1} case) then gives ``|x_k(w) - x_k(0) - G_k w| <= K_k |w|^2 / 2`` for every
       ``|w| <= R`` whose segment ``[0, w]`` lies in the control set (it does: the set is a
       ball about ``u*``). The norm is the 2-norm of the *whole* state's variation, so ``K_k``
       also bounds every component and the position block: the position, velocity and
       full-state constants of the result are all this ``K_k`` (loose for components whose
       second variation is small; the 2-norm is not invariant under rescaling the states, so
       a model written in units where ``||f_x||`` is small gives a smaller ``K``).
    6. Validity: the constants hold only at stage points in the box. Within an interval that
       starts at ``x_k``, every substep state and stage point lies within ``dt F`` of ``x_k``,
       by induction over the points in the order RK4 computes them: if every earlier stage
       point lies in the box, their slopes have ``|k| <= F``; the ``j``-th substep state is
       ``x_k + h/6 sum b_i k_i`` summed over ``j`` substeps, within ``j h F``, and its stage
       ``i`` sits ``c_i h |k_{i-1}| <= h F`` further, within ``(j + 1) h F <= dt F`` of
       ``x_k``. Each component moves by at most the 2-norm, so if ``x_k`` lies in the box
       shrunk by ``dt F`` on every side, the new point lies in the box, and the induction
       goes on.
    7. Hence the constants hold for the whole set when every sample-time state of every
       trajectory of the set lies in ``region = [lower + dt F, upper - dt F]``. The certified
       formulation imposes that box for the whole set like a state limit,
       ``c.x_t(u*) + R |G_t^T c| + K_t R^2 / 2 <= b``, at every ``t``; ``K_t`` depends only on
       the intervals before ``t``, whose stage points the rows at earlier steps already keep in
       the box: an induction over ``t`` from ``x_0`` in the region (checked when the
       formulation is built). It imposes the region at ``t = N`` too, which the argument does
       not need (slightly conservative).

    Assumptions and what happens where they fail: the constants must be true bounds on the
    box and over the problem's admissible controls (too small a constant gives a wrong
    certificate, which dense independent sampling exposes: see tests/test_general_bound.py);
    ``f`` must be C^2, or C^{1,1} with the Lipschitz reading. An empty region (``2 dt F`` wider
    than the box on some state) raises: shorten ``dt`` or enlarge the box; an initial state
    outside the region makes the certified formulation raise. The bound is for the discrete
    RK4 model; its distance to the continuous flow is not included (rgocp's verification
    measures it).

    Parameters
    ----------
    bounds : DerivativeBounds
    dt : float
        Control interval, s.
    N : int
        Number of intervals.
    substeps : int
        RK4 substeps per interval (the model's :attr:`~rgocp.dynamics.Dynamics.substeps`).
    description : str, optional
        Which model the bounds are of, for result reasons (a default names the constants).

    Returns
    -------
    SecondOrderBound
        ``position = velocity = full_state = K`` (shape (N+1,)), ``first_position =
        first_velocity = Y``, ``speed_bound`` NaN, and ``region`` the shrunk box (None when
        every side of the box is open).

    Raises
    ------
    InvalidInputError
        When ``bounds`` is not a :class:`DerivativeBounds`, ``dt``, ``N`` or ``substeps`` is
        invalid, or the region is empty.
    """
    if not isinstance(bounds, DerivativeBounds):
        raise InvalidInputError(
            f"Expected `bounds` to be a DerivativeBounds, got {type(bounds).__name__}."
        )
    dt = as_positive_float(dt, "dt")
    N = as_positive_int(N, "N")
    substeps = as_positive_int(substeps, "substeps")
    b = bounds
    Lx, Lu = b.state_jacobian, b.control_jacobian
    Hxx, Hxu, Huu = b.state_hessian, b.mixed_hessian, b.control_hessian
    h = dt / substeps
    Y = Z = 0.0  # step 4
    first = np.zeros(N + 1)
    second = np.zeros(N + 1)
    for k in range(N):
        for _ in range(substeps):
            _, kappa, _, lam = _rk4_stages(  # steps 2 and 3
                Y,
                Z,
                h,
                lambda e: Lx * e + Lu,
                lambda z, e: Lx * z + Hxx * e**2 + 2.0 * Hxu * e + Huu,
            )
            Y += _rk4_sum(h, kappa)
            Z += _rk4_sum(h, lam)
        first[k + 1], second[k + 1] = Y, Z
    region = None
    if np.any(np.isfinite(b.lower)) or np.any(np.isfinite(b.upper)):
        shrink = dt * b.field  # step 6; finite here (DerivativeBounds checks it)
        lower, upper = b.lower + shrink, b.upper - shrink
        if np.any(lower > upper):
            bad = int(np.flatnonzero(lower > upper)[0])
            raise InvalidInputError(
                f"Expected the state box shrunk by dt F = {shrink:.4g} on every side to be "
                f"non-empty, got [{lower[bad]:.4g}, {upper[bad]:.4g}] for state {bad}: shorten "
                "`dt` or enlarge the box of `bounds`."
            )
        region = (lower, upper)
        for side in region:
            side.setflags(write=False)
    if not description:
        description = (
            f"user derivative bounds (F = {b.field:.4g}, L_x = {Lx:.4g}, L_u = {Lu:.4g}, "
            f"H_xx = {Hxx:.4g}, H_xu = {Hxu:.4g}, H_uu = {Huu:.4g})"
        )
    description += f", discrete Gronwall on RK4 ({substeps} substeps), full-state 2-norm K"
    if region is not None:
        description += ", valid while the set stays in the box shrunk by dt F"
    return SecondOrderBound(
        position=second,
        velocity=second.copy(),
        first_position=first,
        first_velocity=first.copy(),
        speed_bound=float("nan"),
        description=description,
        full_state=second.copy(),
        region=region,
    )
