r"""Rollouts of a sampled control set and the padding that makes their hull conservative.

The control set is ``U = {u*(t) + R s : |s| <= 1}`` with one offset ``s`` for the whole horizon
(paper eq. ControlRadiusSet); its cover is ``{u* + R s_j}`` for unit directions ``s_j`` whose
covering angle ``theta`` is certified (:func:`~rgocp.geometry.covers.sphere_cover`).

Padding ``eps_k`` such that every state the set reaches at step ``k`` lies in
``H({x_j(t_k)}) + B(eps_k)``:

- **Linear dynamics, exact.** ``x(t_k) = x_nom(t_k) + R G_k s``. Every facet of the hull of unit
  vectors with covering angle ``theta < pi/2`` is at distance at least ``cos(theta)`` from the
  origin (its circumscribed cap, centred at a Voronoi vertex, has angular radius at most
  ``theta``), so ``B(0, cos(theta)) subset H(S)``. For ``|s| <= 1`` the point ``s cos(theta)``
  lies in ``H(S)`` at distance ``|s| (1 - cos(theta))`` from ``s``, and ``s -> R G_k s`` is
  ``R ||G_k||_2``-Lipschitz:

  .. math:: \epsilon_k = R \|G_k\|_2 (1 - \cos\theta)

  (:func:`hull_gap`; the DESIGN's ``1/cos(theta) - 1`` is larger by ``1/cos(theta)``).

- **Nonlinear dynamics (Lew et al.), first order.** If the map from the offset to ``x(t_k)`` is
  ``L_k``-Lipschitz and the points ``{0} U {s_j}`` cover the unit ball within ``delta``, every
  reachable state is within ``eps_k = L_k R delta`` of a sampled one (the nominal rollout is the
  sample ``s = 0``). With Lipschitz bounds ``l_x >= ||df/dx||`` and ``l_u >= ||df/du||`` over the
  region the trajectories visit, Gronwall gives ``L_k = l_u (e^{l_x t_k} - 1) / l_x``: then the
  padding is certified. Without them ``L_k`` is estimated from the sensitivities at the samples,
  and :attr:`Rollouts.certified` is False.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..checks import as_finite_array, as_positive_float
from ..dynamics import Dynamics, LinearDynamics
from ..errors import InvalidInputError
from ..geometry.covers import covering_angle as exact_covering_angle

__all__ = ["Rollouts", "ball_covering_radius", "hull_gap", "rollouts"]


@dataclass(frozen=True)
class Rollouts:
    """Sampled trajectories of a control set and their padding.

    Attributes
    ----------
    states : ndarray, shape (M, N+1, n)
        Trajectories of the controls ``u* + R s_j``.
    nominal : ndarray, shape (N+1, n)
        Trajectory of ``u*``.
    pad : ndarray, shape (N+1,)
        ``eps_k``: every reachable state at step k is within this distance of the hull of the
        samples (state units).
    component_pad : ndarray, shape (N+1, n)
        The same bound for each state component alone (never larger than ``pad``): limits on one
        component need only its own.
    covering_angle : float
        Covering angle of the directions, rad.
    certified : bool
        Whether ``pad`` is a proved bound (always for linear dynamics; for nonlinear ones only
        with Lipschitz bounds supplied).
    """

    states: np.ndarray
    nominal: np.ndarray
    pad: np.ndarray
    component_pad: np.ndarray
    covering_angle: float
    certified: bool


def hull_gap(covering_angle: float) -> float:
    """Largest distance from a point of the unit ball to the hull of directions, ``1 - cos(theta)``.

    The hull of unit vectors with covering angle ``theta < pi/2`` contains the ball of radius
    ``cos(theta)`` (see the module docstring).
    """
    return float(1.0 - np.cos(covering_angle))


def ball_covering_radius(covering_angle: float) -> float:
    """Covering radius of the unit ball by the origin and unit vectors of covering angle theta.

    A point at radius ``r`` is within ``r`` of the origin and within
    ``sqrt(r^2 + 1 - 2 r cos(theta))`` of a unit vector, so the squared radius is
    ``max_r min(r^2, r^2 + 1 - 2 r cos(theta))``: ``r^2`` up to ``r* = 1 / (2 cos theta)``, then a
    convex function largest at ``r = 1``. Hence ``max(min(r*, 1)^2, 2 - 2 cos(theta))``, and never
    more than 1, the distance from any point of the ball to the origin.
    """
    cos = np.cos(covering_angle)
    switch = min(1.0 / (2.0 * cos), 1.0)
    return float(min(np.sqrt(max(switch**2, 2.0 - 2.0 * cos)), 1.0))


def rollouts(
    dynamics: Dynamics,
    x0: object,
    u_nominal: object,
    radius: float,
    directions: object,
    dt: float,
    *,
    covering_angle: float | None = None,
    lipschitz: tuple[float, float] | None = None,
) -> Rollouts:
    """Roll out the cover ``{u* + R s_j}`` of a control set and bound its sampling error.

    Parameters
    ----------
    dynamics : Dynamics
        The controlled system (a :class:`~rgocp.dynamics.LinearDynamics` gets the exact bound).
    x0 : array_like, shape (n,)
        Initial state.
    u_nominal : array_like, shape (N, m)
        Nominal controls ``u*``, held over each interval.
    radius : float
        Radius ``R_delta >= 0`` of the control ball, control units.
    directions : array_like, shape (M, m)
        Unit directions ``s_j``.
    dt : float
        Control interval, s.
    covering_angle : float, optional
        Covering angle of ``directions``, rad; computed exactly when omitted (3-D controls).
    lipschitz : (float, float), optional
        ``(l_x, l_u)``, bounds of ``||df/dx||`` and ``||df/du||`` for nonlinear dynamics.

    Returns
    -------
    Rollouts
    """
    if not isinstance(dynamics, Dynamics):
        raise InvalidInputError(
            f"Expected `dynamics` to be a Dynamics, got {type(dynamics).__name__}."
        )
    m = dynamics.n_control
    x0 = as_finite_array(x0, "x0", (dynamics.n_state,))
    u = as_finite_array(u_nominal, "u_nominal", (None, m))
    radius = as_positive_float(radius, "radius", allow_zero=True)
    s = as_finite_array(directions, "directions", (None, m))
    if not np.allclose(np.linalg.norm(s, axis=1), 1.0, rtol=0.0, atol=1e-9):
        raise InvalidInputError("Expected `directions` to be unit vectors.")
    dt = as_positive_float(dt, "dt")
    if covering_angle is None:
        if m != 3:
            raise InvalidInputError(
                f"Pass `covering_angle` for {m}-D controls; it is computed only for 3-D ones."
            )
        covering_angle = exact_covering_angle(s)
    theta = as_positive_float(covering_angle, "covering_angle", allow_zero=True)
    if theta >= np.pi / 2:
        raise InvalidInputError(
            f"Expected `covering_angle` below pi/2 (the directions must surround the origin), "
            f"got {theta!r}: use more directions."
        )

    controls = np.concatenate([u[None], u[None] + radius * s[:, None, :]])
    X = dynamics.rollout(np.broadcast_to(x0, (len(controls), len(x0))), controls, dt)
    nominal, states = X[0], X[1:]
    N = len(u)
    if isinstance(dynamics, LinearDynamics):
        G = dynamics.input_to_state(N, dt)
        pad = radius * np.linalg.norm(G, ord=2, axis=(1, 2)) * hull_gap(theta)
        # Component c moves by G_k[c] . s, Lipschitz with constant |G_k[c]|.
        component_pad = radius * np.linalg.norm(G, axis=2) * hull_gap(theta)
        certified = True
    else:
        times = dt * np.arange(N + 1)
        if lipschitz is not None:
            lx = as_positive_float(lipschitz[0], "lipschitz[0]", allow_zero=True)
            lu = as_positive_float(lipschitz[1], "lipschitz[1]")
            gain = lu * (times if lx == 0 else np.expm1(lx * times) / lx)
            component_gain = np.broadcast_to(gain[:, None], (N + 1, dynamics.n_state))
            certified = True
        else:
            _, D = dynamics.linearize_rollout(
                np.broadcast_to(x0, (len(controls), len(x0))), controls, dt
            )
            # Sensitivity of x_k to one offset held over the horizon: sum over the intervals.
            offset_gain = D.sum(axis=3)  # (M+1, N+1, n, m)
            gain = np.linalg.norm(offset_gain, ord=2, axis=(2, 3)).max(axis=0)
            component_gain = np.linalg.norm(offset_gain, axis=3).max(axis=0)
            certified = False
        delta = radius * ball_covering_radius(theta)
        pad = gain * delta
        component_pad = component_gain * delta
    return Rollouts(
        states=states,
        nominal=nominal,
        pad=pad,
        component_pad=np.array(component_pad),
        covering_angle=theta,
        certified=certified,
    )
