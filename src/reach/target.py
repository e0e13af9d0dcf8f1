"""Reachable sets of an uncertain tumbling target on SO(3)/SE(3) (paper section IV).

The initial orientation lies in a geodesic ball ``B(Ro, rho)`` and the initial angular velocity,
known in the world or the body frame, optionally in a ball of radius ``omega_radius``. A cover of
that set is propagated through torque-free dynamics; at every time the propagated samples are
enclosed in a geodesic ball, padded so that it encloses the *continuous* set, then lifted to the
grasp point and enclosed in a convex polytope of R^3.

Why padding, and which (see :mod:`rgocp.reach.attitude_bounds` for the drift bound):

- While the map from initial to current orientation is injective (for a fixed rate offset), it
  is open on the interior of the ball, and the distance to any centre ``C`` has no local
  maximum inside an open set of SO(3) (its gradient has unit norm below distance pi). So the
  farthest orientation from ``C`` is the image of a point of the boundary sphere
  ``|xi| = rho``, and rgocp covers that sphere only, by ``sphere_cover`` directions with exact
  covering angle. Injectivity is certified by the lower Gronwall bound of
  :func:`~rgocp.reach.attitude_bounds.separation_gain` (with world-frame rates the initial rate
  depends on the orientation, so the map is not one flow map and could in principle fold);
  where it cannot be certified, the whole ball is covered instead.
- A boundary point ``xi`` lies within the chord ``delta_xi`` of a cover point ``xi_k``, hence
  (exp is 1-Lipschitz) its initial orientation within ``delta_xi`` of the sample's; an angular
  velocity lies within ``delta_omega`` of an angular-velocity cover point. Their motions stay
  within ``L_theta(t) delta_xi + L_omega(t) delta_omega`` of each other (Gronwall bound). So

  .. math:: d(C, R(t)) \\le \\max_k d(C, R_k(t)) + L_\\theta(t) \\delta_\\xi
            + L_\\omega(t) \\delta_\\omega + \\epsilon_{num}

  for every orientation ``R(t)`` the target can have, ``epsilon_num`` an allowance for the
  integrator's error (checked against ``solve_ivp`` in the tests).
- When the rate is known in the body frame every sample shares it, ``R_k(t) = R_k(0) Phi(t)``,
  and the set is exactly the ball ``B(Ro Phi(t), rho)`` at every time: no padding is needed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from ..checks import as_choice, as_finite_array, as_index, as_positive_float, as_positive_int
from ..dynamics import RigidBody
from ..dynamics.integration_error import ALLOWANCE_FLOOR, integration_allowance
from ..errors import InvalidInputError, SolverError
from ..geometry import so3
from ..geometry.caps import cap_polytope, cap_prism
from ..geometry.covers import ball_cover, so3_ball_cover, so3_sphere_cover
from ..geometry.geodesic_ball import GeodesicBall
from ..geometry.means import enclosing_ball, karcher_means
from ..geometry.sets import Polytope
from ..geometry.target_set import TargetSet
from .attitude_bounds import drift_gains, separation_gain

__all__ = ["TargetTube", "target_tube"]

#: Floor, radians, of the attitude integrator's error allowance at the grid times: the allowance
#: itself is derived at run time for the motions integrated
#: (:func:`~rgocp.dynamics.integration_error.integration_allowance`), and is this constant
#: wherever the derived bound is below it (the paper's case: 1.4e-12 rad).
INTEGRATION_ALLOWANCE = ALLOWANCE_FLOOR


@dataclass(frozen=True)
class TargetTube:
    """Conservative enclosures of an uncertain target over a time grid.

    Attributes
    ----------
    times : ndarray, shape (T,)
        Times, s, from 0.
    samples : ndarray, shape (K, T, 3, 3)
        Propagated cover orientations, world-from-body.
    centers : ndarray, shape (T, 3, 3)
        Centres of the enclosing geodesic balls.
    sample_radius : ndarray, shape (T,)
        Largest distance from each centre to the samples, rad.
    pad : ndarray, shape (T,)
        Certified padding added to ``sample_radius``, rad.
    nominal : ndarray, shape (T, 3, 3)
        Orientation of the nominal motion (from the ball's centre at the nominal rate).
    translation : ndarray, shape (T, 3)
        Position of the target's body origin, m.
    translation_radius : float
        Radius of the position uncertainty ball, m.
    grasp_point : ndarray, shape (3,)
        The lifted body point, body frame, m.
    enclosure : {"prism", "polytope"}
        How the lifted cap is enclosed (see :func:`target_tube`), with ``sides`` and ``rings``.
    cover_size : int
        Number of orientation samples.
    cover_radius : float
        Covering radius of the orientation cover (a chord on the tangent sphere for a boundary
        cover), rad.
    boundary_cover : bool
        Whether the samples cover only the ball's boundary (valid while the flow provably does
        not fold the ball) or the whole ball.
    omega_cover_size : int
        Number of angular-velocity cover points (1 without rate uncertainty).
    omega_cover_radius : float
        Covering radius of the angular-velocity cover, rad/s.
    exact : bool
        True when the balls are exact (rate known in the body frame) rather than padded.
    """

    times: np.ndarray
    samples: np.ndarray
    centers: np.ndarray
    sample_radius: np.ndarray
    pad: np.ndarray
    nominal: np.ndarray
    translation: np.ndarray
    translation_radius: float
    grasp_point: np.ndarray
    enclosure: str
    sides: int
    rings: int
    cover_size: int
    cover_radius: float
    boundary_cover: bool
    omega_cover_size: int
    omega_cover_radius: float
    exact: bool

    @property
    def radius(self) -> np.ndarray:
        """Radius of the padded enclosing balls, rad, shape (T,)."""
        return self.sample_radius + self.pad

    def ball(self, index: int) -> GeodesicBall:
        """The padded enclosing geodesic ball at time index ``index``."""
        return GeodesicBall(self.centers[index], float(self.radius[index]))

    def polytope(self, index: int) -> Polytope:
        """Conservative convex enclosure of every grasp-point position at time index ``index``.

        World frame, m. Built on demand: the optimisation needs only the last one.
        """
        return _lift(
            self.ball(index),
            self.grasp_point,
            self.translation[index],
            self.translation_radius,
            self.enclosure,
            self.sides,
            self.rings,
        )

    @cached_property
    def polytopes(self) -> tuple[Polytope, ...]:
        """:meth:`polytope` at every time of the grid."""
        return tuple(self.polytope(i) for i in range(len(self.times)))

    def target_set(self, index: int) -> TargetSet:
        """:meth:`polytope` at time index ``index`` as the RG-OCP's target set (no pad)."""
        index = as_index(index, "index", len(self.times))
        return TargetSet.from_vertices(self.polytope(index).vertices)

    def __repr__(self) -> str:
        return (
            f"TargetTube({self.cover_size} samples, {len(self.times)} times to "
            f"{self.times[-1]:g} s, ball radius {self.radius[-1]:.4f} rad at the end, "
            f"{self.enclosure})"
        )

    def summary(self) -> str:
        """One line on the enclosure at the last time, for a report."""
        return (
            f"{self.cover_size} samples, ball radius {self.radius[-1]:.4f} rad (samples "
            f"{self.sample_radius[-1]:.4f} + certified pad {self.pad[-1]:.4f}), "
            f"{self.enclosure} with {len(self.polytope(len(self.times) - 1).vertices)} vertices"
        )

    def certificate(self) -> dict[str, object]:
        """What certifies the enclosure at the last time, for ``result.json``."""
        return {
            "kind": self.enclosure,
            "samples": self.cover_size,
            "ball_center": self.centers[-1],
            "ball_radius": float(self.radius[-1]),
            "sample_radius": float(self.sample_radius[-1]),
            "pad_rad": float(self.pad[-1]),
            "cover_radius": self.cover_radius,
        }

    @property
    def nominal_grasp(self) -> np.ndarray:
        """Grasp-point position of the nominal motion, m, shape (T, 3)."""
        return self.translation + self.nominal @ self.grasp_point

    @property
    def grasp_samples(self) -> np.ndarray:
        """Grasp-point positions of the propagated samples, m, shape (K, T, 3)."""
        return self.translation + self.samples @ self.grasp_point


def target_tube(
    body: RigidBody,
    orientation: GeodesicBall,
    times: object,
    grasp_point: object,
    *,
    center: object = (0.0, 0.0, 0.0),
    center_radius: float = 0.0,
    samples: int = 2000,
    omega_cover: tuple[int, int | Sequence[int]] = (2, 24),
    enclosure: Literal["prism", "polytope"] = "prism",
    sides: int = 4,
    rings: int = 2,
    ball_center: Literal["karcher", "minimax"] = "karcher",
) -> TargetTube:
    """Enclose every configuration of an uncertain tumbling target over a time grid.

    Parameters
    ----------
    body : RigidBody
        Torque-free dynamics with the nominal angular velocity, its frame and its uncertainty.
    orientation : GeodesicBall
        Uncertain initial orientation ``B(Ro, rho)``, world-from-body, ``rho > 0``.
    times : array_like, shape (T,)
        Increasing times, s, starting at 0.
    grasp_point : array_like, shape (3,)
        Body point to lift (the grasp point), body frame, m.
    center : array_like, shape (3,) or (T, 3), optional
        Position of the body origin, m: fixed, or a trajectory on the grid (SE(3)).
    center_radius : float, optional
        Radius of the position uncertainty ball, m; the polytopes are grown by it.
    samples : int, optional
        Directions covering the boundary of the orientation ball (at least 4), or the outer
        shell of a three-shell cover of the whole ball when the boundary does not suffice. The
        padding shrinks like ``1/sqrt(samples)``; the cost of propagation grows linearly.
    omega_cover : (int, int or sequence of int), optional
        ``(shells, points)`` of the :func:`~rgocp.geometry.covers.ball_cover` of the
        angular-velocity ball; unused when the body's ``omega_radius`` is 0.
    enclosure : {"prism", "polytope"}, optional
        :func:`~rgocp.geometry.caps.cap_prism` (``2 * sides`` vertices; ``sides=4`` is the
        paper's 8-vertex box) or the tighter :func:`~rgocp.geometry.caps.cap_polytope`.
    sides, rings : int, optional
        Shape parameters of the enclosure.
    ball_center : {"karcher", "minimax"}, optional
        Centre of the enclosing balls of the samples.

    Returns
    -------
    TargetTube
    """
    times, grasp_point, translation, center_radius, samples = check_target_inputs(
        body, orientation, times, grasp_point, center, center_radius, samples
    )
    sides = as_positive_int(sides, "sides", minimum=3)
    rings = as_positive_int(rings, "rings", minimum=1)
    as_choice(enclosure, "enclosure", ("prism", "polytope"))
    as_choice(ball_center, "ball_center", ("karcher", "minimax"))

    omega_max = float(np.linalg.norm(body.omega)) + body.omega_radius
    exact = body.omega_frame == "body" and body.omega_radius == 0
    # The boundary suffices while the flow provably cannot fold the ball (attitude_bounds, 5);
    # otherwise cover the whole ball (about 1.5 times the points, a larger covering radius).
    injective = exact or bool(
        np.all(separation_gain(body.principal_moments, omega_max, times, body.omega_frame) > 0)
    )
    if injective:
        cover = so3_sphere_cover(orientation, samples)
    else:
        cover = so3_ball_cover(orientation, 3, samples)

    if body.omega_radius > 0:
        try:
            shells, points = omega_cover
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(
                f"Expected `omega_cover` to be a pair (shells, points), got {omega_cover!r}."
            ) from exc
        unit, unit_radius = ball_cover(shells, points)
        omega_offsets = body.omega_radius * unit
        omega_radius = body.omega_radius * unit_radius
    else:
        omega_offsets, omega_radius = np.zeros((1, 3)), 0.0
    # Every pair (orientation sample, rate sample), orientation-major, after the nominal motion
    # (the ball's centre at the nominal rate): one batch, one integration.
    R0 = np.concatenate(
        [orientation.center[None], np.repeat(cover.rotations, len(omega_offsets), 0)]
    )
    offsets = np.concatenate([np.zeros((1, 3)), np.tile(omega_offsets, (len(cover.rotations), 1))])
    rates = body.initial_body_rates(R0, offsets)
    R, _ = body.propagate(R0, rates, times)
    nominal, R = R[0], R[1:]

    if exact:
        # Shared body rate: B(Ro Phi(t), rho) exactly, Phi = Ro^T R_nominal(t).
        centers = nominal
        sample_radius = np.full(len(times), orientation.radius)
        pad = integration_allowance(body, rates, times, sensitivity=False)
    else:
        centers, sample_radius = _enclose(R, ball_center, times)
        gain_theta, gain_omega = drift_gains(
            body.principal_moments, omega_max, times, body.omega_frame
        )
        pad = gain_theta * cover.covering_radius + gain_omega * omega_radius
        pad = pad + integration_allowance(body, rates, times, sensitivity=False)

    radius = sample_radius + pad
    if np.any(radius >= np.pi / 2):
        worst = int(np.argmax(radius))
        raise InvalidInputError(
            f"The target's orientation set spreads to a radius of {radius[worst]:.3f} rad at "
            f"t = {times[worst]:g} s (samples {sample_radius[worst]:.3f} rad + Gronwall pad "
            f"{pad[worst]:.3f} rad), beyond the convexity radius pi/2: shorten the horizon, "
            "shrink `orientation_radius` (the radius of the `orientation` ball) or "
            f"`omega_radius`, or raise `samples` (now {samples}) to reduce the pad; the lifted "
            "enclosure (`enclosure` 'lifted') does not need the convexity radius."
        )
    return TargetTube(
        times=times,
        samples=R,
        centers=centers,
        sample_radius=sample_radius,
        pad=pad,
        nominal=nominal,
        translation=translation,
        translation_radius=center_radius,
        grasp_point=grasp_point,
        enclosure=enclosure,
        sides=sides,
        rings=rings,
        cover_size=len(cover.rotations),
        cover_radius=cover.covering_radius,
        boundary_cover=injective,
        omega_cover_size=len(omega_offsets),
        omega_cover_radius=omega_radius,
        exact=exact,
    )


def _lift(
    ball: GeodesicBall,
    point: np.ndarray,
    offset: np.ndarray,
    grow: float,
    enclosure: str,
    sides: int,
    rings: int,
) -> Polytope:
    if enclosure == "prism":
        polytope = cap_prism(ball, point, sides=sides, center=offset)
    else:
        polytope = cap_polytope(ball, point, sides=sides, rings=rings, center=offset)
    if grow == 0:
        return polytope
    # P + B(r) lies in {A x <= b + r} for unit rows A: exact along every facet normal.
    A, b = polytope.halfspaces
    return Polytope.from_halfspaces(A, b + grow)


def _enclose(R: np.ndarray, ball_center: str, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres (T, 3, 3) and radii (T,) of the enclosing balls of samples R (K, T, 3, 3)."""
    per_time = np.swapaxes(R, 0, 1)
    try:
        if ball_center == "karcher":
            # Any centre gives a valid ball (its radius is measured from it): 1e-9 rad is plenty.
            centers = karcher_means(per_time, tol=1e-9)
        else:
            centers = np.stack([enclosing_ball(Rt, center="minimax").center for Rt in per_time])
    except SolverError:
        # A slow mean is still a valid centre; the radius check below catches a real spread.
        centers = np.stack([Rotation.from_matrix(Rt).mean().as_matrix() for Rt in per_time])
    except InvalidInputError as exc:  # no unique mean: the set is too spread
        raise InvalidInputError(
            "The target's orientation set spreads beyond the convexity radius pi/2 within "
            f"t <= {times[-1]:g} s: shorten the horizon or shrink `orientation_radius` (the "
            "radius of the `orientation` ball); the lifted enclosure (`enclosure` 'lifted') "
            "does not need the convexity radius."
        ) from exc
    radius = so3._angle(np.swapaxes(centers, -1, -2)[:, None] @ per_time).max(axis=1)
    return centers, radius


def check_target_inputs(
    body: object,
    orientation: object,
    times: object,
    grasp_point: object,
    center: object,
    center_radius: object,
    samples: object,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, int]:
    """Validate what every target enclosure takes; returns times, grasp point, centres (T, 3),
    centre radius and sample count, as arrays and numbers."""
    if not isinstance(body, RigidBody):
        raise InvalidInputError(f"Expected `body` to be a RigidBody, got {type(body).__name__}.")
    if not isinstance(orientation, GeodesicBall):
        raise InvalidInputError(
            f"Expected `orientation` to be a GeodesicBall, got {type(orientation).__name__}."
        )
    if orientation.radius <= 0:
        raise InvalidInputError(
            f"Expected `orientation` to have a radius > 0, got {orientation.radius!r}."
        )
    times = _check_times(times)
    return (
        times,
        as_finite_array(grasp_point, "grasp_point", (3,)),
        _check_center(center, len(times)),
        as_positive_float(center_radius, "center_radius", allow_zero=True),
        as_positive_int(samples, "samples", minimum=4),
    )


def _check_times(times: object) -> np.ndarray:
    times = as_finite_array(times, "times", (None,))
    if len(times) < 1 or times[0] != 0 or np.any(np.diff(times) <= 0):
        raise InvalidInputError(
            "Expected `times` to be increasing and to start at 0, got "
            f"{np.array2string(times[:4], precision=3)}{'...' if len(times) > 4 else ''}."
        )
    return times


def _check_center(center: object, count: int) -> np.ndarray:
    center = as_finite_array(center, "center")
    if center.shape == (3,):
        return np.broadcast_to(center, (count, 3)).copy()
    if center.shape == (count, 3):
        return center
    raise InvalidInputError(
        f"Expected `center` to have shape (3,) or ({count}, 3), got {center.shape}."
    )
