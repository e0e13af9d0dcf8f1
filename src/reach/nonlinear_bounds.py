r"""Certified second-order bounds of the endpoint map of a nonlinear chaser (Brouwer certificate).

For a nominal control ``u*`` and a constant offset ``w`` (control units) held over the horizon,
let ``x_k(w)`` be the state of the *discrete* model (RK4 under zero-order hold, as rolled out by
:class:`~rgocp.dynamics.Dynamics`) at step ``k``. The certificate of
:mod:`rgocp.ocp.scp` needs constants ``K_k`` with

.. math:: |x_k(w) - x_k(0) - D x_k(0) w| \le K_k |w|^2 / 2 \quad \text{for all } |w| \le R,

separately for the position and the velocity rows. By Taylor's formula along the segment
``tau -> tau w`` it suffices that ``|d^2/dtau^2 x_k(tau h)| <= K_k`` for every unit ``h`` and
``|tau| <= R`` (where the second derivative exists; with a Lipschitz first derivative it exists
almost everywhere and the integral form of the remainder still holds).

This module derives ``K_k`` for *mechanical* models ``p' = v``, ``v' = a(v) + B u`` (the velocity
equation autonomous in ``p`` and affine in ``u``), which is the structure of the quadratic-drag
chaser (:class:`~rgocp.dynamics.QuadraticDrag`), from three constants:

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
for the discrete RK4 model; the RK4 model's distance to the continuous flow is not included
(rgocp's verification measures it: about 1e-10 m on ``drag``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..checks import as_positive_float, as_positive_int
from ..errors import InvalidInputError

__all__ = ["SecondOrderBound", "drag_second_order_bound", "mechanical_bound", "stage_speed_bound"]

_C = (0.0, 0.5, 0.5, 1.0)  # RK4 stage nodes
_B = (1.0, 2.0, 2.0, 1.0)  # RK4 weights times 6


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
        The stage speed bound ``V`` the constants hold under, m/s.
    description : str
        Which bound this is, for result reasons.
    """

    position: np.ndarray
    velocity: np.ndarray
    first_position: np.ndarray
    first_velocity: np.ndarray
    speed_bound: float
    description: str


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
            eta, kappa, zeta, lam = [], [], [], []
            for i, c in enumerate(_C):
                eta.append(Y + c * h * (kappa[i - 1] if i else 0.0))  # step 2
                kappa.append(L * eta[i] + g)
                zeta.append(Z + c * h * (lam[i - 1] if i else 0.0))  # step 3
                lam.append(L * zeta[i] + H * eta[i] ** 2)
            Y += h / 6.0 * sum(b * q for b, q in zip(_B, kappa, strict=True))  # step 4
            Z += h / 6.0 * sum(b * q for b, q in zip(_B, lam, strict=True))
            P1 += h / 6.0 * sum(b * q for b, q in zip(_B, eta, strict=True))
            P2 += h / 6.0 * sum(b * q for b, q in zip(_B, zeta, strict=True))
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
