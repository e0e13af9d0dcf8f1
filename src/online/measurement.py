r"""Bounded-error measurements of the tumbling target and the set-membership update.

A measurement at time ``t_k`` gives an orientation ``R_m`` and an angular velocity ``w_m`` (in the
body's ``omega_frame``) with known bounds,

.. math:: d(R_m, R(t_k)) \le \varepsilon_R, \qquad |w_m - w(t_k)| \le \varepsilon_\omega,

the assumption that keeps a guarantee possible. So the truth lies in the prior set *and* in
``B(R_m, eps_R) x B(w_m, eps_omega)``; the latter is exactly the input of
:func:`~rgocp.reach.target_tube` (a :class:`~rgocp.geometry.GeodesicBall` and a
:class:`~rgocp.dynamics.RigidBody` with ``omega_radius = eps_omega``), so the target set at
``T_f`` after the measurement is the certified tube from ``t_k`` of that ball
(:func:`measured_tube`), which encloses the truth for the same reasons the prior tube does.

Consistency with the prior (never absorbed). If the truth lies in both sets, they intersect.
Two tests of that are cheap and sound (a failed test proves the model wrong: the measurement
bound, the prior or the dynamics):

1. Orientation: the prior gives a certified ball ``B(C_k, r_k)`` at ``t_k`` holding the truth
   (:func:`drift_ball`: the nominal motion of the previous measurement, or of the initial
   ball, and the drift bound); the truth is also within ``eps_R`` of ``R_m``, so
   ``d(R_m, C_k) <= r_k + eps_R`` (triangle inequality).
2. Angular momentum, conserved in the world frame by torque-free motion, ``L = R J R^T w`` (world
   rate ``w``) or ``L = R J w`` (body rate). For ``R = exp(theta a) R_c`` (a geodesic from
   ``R_c``, ``|theta| <= rho``) and ``|w - w_c| <= r``:

   a. ``d/dtheta (R J R^T) w = a x (J' w) - J' (a x w)`` with ``J' = R J R^T``; replacing ``J'``
      by ``J' - c I``, ``c = (j_max + j_min) / 2``, changes nothing (the ``c`` terms cancel), and
      ``|J' - c I| = (j_max - j_min) / 2``, so the derivative has norm at most
      ``(j_max - j_min) |w|``; integrating over ``theta``, ``|R J R^T w - R_c J R_c^T w| <=
      rho (j_max - j_min) |w|``.
   b. ``|R_c J R_c^T (w - w_c)| <= j_max r``.
   c. So ``L`` lies in the ball of centre ``R_c J R_c^T w_c`` and radius
      ``rho (j_max - j_min) (|w_c| + r) + j_max r`` (world rates). For body rates,
      ``|(R - R_c) J w| <= 2 sin(rho / 2) j_max |w| <= rho j_max |w|`` replaces (a).

   The prior's momentum ball (from the initial set) and every measurement's ball contain the
   true ``L``; a measurement whose ball misses one of them is a model violation.

Neither test can accept a measurement inconsistent with the sets as they are *enclosed*; they
can miss an inconsistency hidden in the enclosures' slack (a measurement that is wrong by less
than the slack), which then keeps the guarantee anyway if the measured ball holds the truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..checks import as_finite_array, as_positive_float
from ..dynamics import RigidBody
from ..dynamics.integration_error import certified_allowance
from ..errors import InvalidInputError
from ..geometry import GeodesicBall, so3
from ..reach import drift_gains, target_tube
from ..reach.lifted import lifted_tube

__all__ = [
    "ENCLOSURES",
    "Consistency",
    "Measurement",
    "MeasurementModel",
    "MomentumBall",
    "check_consistency",
    "drift_ball",
    "drift_radius",
    "measured_tube",
    "momentum_ball",
    "nominal_motion",
]


#: Enclosures of the measured target set: the lifted sample hull with its certified pad
#: (:func:`~rgocp.reach.lifted.lifted_tube`) or the padded geodesic ball's cap enclosures.
ENCLOSURES = ("lifted", "prism", "polytope")


@dataclass(frozen=True)
class MeasurementModel:
    """The error bounds of the sensor.

    Parameters
    ----------
    eps_R : float
        Bound of the geodesic distance between measured and true orientation, rad, > 0.
    eps_omega : float
        Bound of the 2-norm of the angular-velocity error, rad/s, >= 0 (in the body's
        ``omega_frame``).
    """

    eps_R: float
    eps_omega: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "eps_R", as_positive_float(self.eps_R, "eps_R"))
        object.__setattr__(
            self, "eps_omega", as_positive_float(self.eps_omega, "eps_omega", allow_zero=True)
        )
        if self.eps_R >= np.pi / 2:
            raise InvalidInputError(
                f"Expected `eps_R` < pi/2 (the convexity radius of SO(3)), got {self.eps_R!r}."
            )


@dataclass(frozen=True)
class Measurement:
    """One measurement of the target.

    Parameters
    ----------
    t : float
        Time, s, since the start of the plan.
    orientation : array_like, shape (3, 3)
        Measured orientation, world-from-body.
    omega : array_like, shape (3,)
        Measured angular velocity, rad/s, in the body's ``omega_frame``.
    """

    t: float
    orientation: np.ndarray
    omega: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "t", float(as_finite_array(self.t, "t", ())))
        object.__setattr__(
            self, "orientation", so3.as_rotation_matrix(self.orientation, "orientation")
        )
        object.__setattr__(self, "omega", as_finite_array(self.omega, "omega", (3,)))


@dataclass(frozen=True)
class MomentumBall:
    """A ball of world angular momenta, kg m^2/s: ``center`` (3,) and ``radius``."""

    center: np.ndarray
    radius: float

    def meets(self, other: MomentumBall) -> bool:
        """Whether the two balls intersect."""
        gap = float(np.linalg.norm(self.center - other.center))
        return gap <= self.radius + other.radius


def momentum_ball(
    body: RigidBody, orientation: GeodesicBall, omega: object, omega_radius: float
) -> MomentumBall:
    """The ball holding every world angular momentum of the set (module docstring, step 2).

    Parameters
    ----------
    body : RigidBody
        Its inertia and ``omega_frame`` (the frame of ``omega``).
    orientation : GeodesicBall
        Orientations, world-from-body.
    omega : array_like, shape (3,)
        Centre of the angular velocities, rad/s, in ``body.omega_frame``.
    omega_radius : float
        Their radius, rad/s.
    """
    w = as_finite_array(omega, "omega", (3,))
    r = as_positive_float(omega_radius, "omega_radius", allow_zero=True)
    return _momentum_ball(body, orientation.center, orientation.radius, w, r)


def _momentum_ball(
    body: RigidBody, Rc: np.ndarray, rho: float, w: np.ndarray, r: float
) -> MomentumBall:
    """:func:`momentum_ball` of validated values: a rotation ``Rc`` (3, 3), ``rho`` rad, a
    finite rate ``w`` (3,) and ``r >= 0`` rad/s (a measurement's, checked when it was made)."""
    j_min, j_max = float(body.principal_moments.min()), float(body.principal_moments.max())
    speed = float(np.linalg.norm(w)) + r
    if body.omega_frame == "world":
        center = Rc @ body.inertia @ Rc.T @ w
        radius = rho * (j_max - j_min) * speed + j_max * r
    else:
        center = Rc @ body.inertia @ w
        radius = rho * j_max * speed + j_max * r
    return MomentumBall(center, float(radius))


@dataclass(frozen=True)
class Consistency:
    """Whether a measurement can be true given the prior; ``reason`` says why not."""

    consistent: bool
    reason: str
    orientation_gap: float


def check_consistency(
    measurement: Measurement,
    model: MeasurementModel,
    prior: GeodesicBall | None,
    momenta: list[MomentumBall],
    body: RigidBody,
) -> tuple[Consistency, MomentumBall]:
    """Test a measurement against the prior (module docstring); never absorbs an inconsistency.

    Parameters
    ----------
    measurement : Measurement
    model : MeasurementModel
    prior : GeodesicBall or None
        The prior's certified orientation ball at the measurement's time (None: no
        orientation test, the ball being wider than pi/2).
    momenta : list of MomentumBall
        Balls known to hold the true angular momentum (the prior's and earlier measurements').
    body : RigidBody

    Returns
    -------
    Consistency
    MomentumBall
        The measurement's own momentum ball (add it to ``momenta`` once accepted).
    """
    # A Measurement, a MeasurementModel and a GeodesicBall check their values when they are
    # made: the kernels below take them as they are (the online cycle's budget).
    if prior is None:  # the prior's orientation ball is too wide to test anything
        gap, excess = float("nan"), -1.0
    else:
        gap = float(so3._angle(prior.center.T @ measurement.orientation))  # so3.distance
        excess = gap - prior.radius - model.eps_R
    own = _momentum_ball(
        body, measurement.orientation, model.eps_R, measurement.omega, model.eps_omega
    )
    if excess > 0:
        return (
            Consistency(
                False,
                f"model violation at t = {measurement.t:g} s: the measured orientation is "
                f"{gap:.4f} rad from the prior ball's centre, beyond its radius "
                f"{prior.radius:.4f} + eps_R {model.eps_R:.4f} rad",
                gap,
            ),
            own,
        )
    # Every known ball at once (one per accepted measurement: up to N of them), the first
    # that the own ball misses named; not ``<=`` fails a NaN too, as MomentumBall.meets.
    centers = np.array([ball.center for ball in momenta]).reshape(-1, 3)
    radii = np.array([ball.radius for ball in momenta])
    distances = np.linalg.norm(centers - own.center, axis=1)
    apart = np.flatnonzero(~(distances <= own.radius + radii))
    if apart.size:
        k = int(apart[0])
        ball, distance = momenta[k], float(distances[k])
        return (
            Consistency(
                False,
                f"model violation at t = {measurement.t:g} s: the angular momentum of the "
                f"measurement is {distance:.4g} kg m^2/s from known ball {k}, beyond the "
                f"radii {own.radius:.4g} + {ball.radius:.4g} (the rate is inconsistent)",
                gap,
            ),
            own,
        )
    return Consistency(True, "consistent", gap), own


def nominal_motion(body: RigidBody, orientation: np.ndarray, omega: object, times: object):
    """Orientations (T, 3, 3) of the motion from ``orientation`` at rate ``omega`` (its frame).

    The library's integrator (accurate to about 1e-13 rad, within the tube's allowance).
    """
    R0 = np.asarray(orientation, dtype=float)
    w = np.asarray(omega, dtype=float)
    # The body rate ``initial_body_rates`` would give a body built with this rate; ``body``'s
    # own integrator then serves (building a body costs more than integrating one motion).
    w_body = R0.T @ w if body.omega_frame == "world" else w
    R, _ = body.propagate(R0[None], w_body[None], times)
    return R[0]


def drift_radius(
    body: RigidBody, radius: float, omega_norm: float, omega_radius: float, times: object
) -> np.ndarray:
    """Bound (T,) of the distance between the nominal motion and any motion of the set, rad.

    Every motion starting within ``radius`` of the centre, with a rate within ``omega_radius``
    of the centre's, stays within ``L_theta(t) radius + L_omega(t) omega_radius`` of the nominal
    motion (the drift bound of :func:`~rgocp.reach.drift_gains`, the tube's own padding
    argument, with the initial speed bound ``omega_norm + omega_radius``), plus the integration
    allowance of the nominal: the certified route of
    :func:`~rgocp.dynamics.integration_error.certified_allowance` for any motion of initial
    speed up to ``omega_norm`` (the nominal's motion is not known here; on slow tumbles it is the
    floor, 1e-8 rad).
    """
    L_theta, L_omega = drift_gains(
        body.principal_moments,
        float(omega_norm) + float(omega_radius),
        np.asarray(times, dtype=float),
        body.omega_frame,
    )
    moments = body.principal_moments
    rate_bound = float(np.sqrt(moments.max() / moments.min())) * float(omega_norm)
    allowance = certified_allowance(body, rate_bound, np.asarray(times, dtype=float))
    return L_theta * radius + L_omega * omega_radius + allowance


def drift_ball(center: np.ndarray, radius: float) -> GeodesicBall | None:
    """The ball ``B(center, radius)``, or None when the radius reaches pi/2 (no test then)."""
    if radius >= np.pi / 2 - 1e-9:
        return None
    return GeodesicBall(center, float(radius))


def _drift_ball(center: np.ndarray, radius: float) -> GeodesicBall | None:
    """:func:`drift_ball` of an integrated motion's orientation, a rotation by construction
    (unit quaternions' matrices): not checked again (the radius is)."""
    if radius >= np.pi / 2 - 1e-9:
        return None
    return GeodesicBall._of_rotation(center, float(radius))


def measured_tube(
    body: RigidBody,
    measurement: Measurement,
    model: MeasurementModel,
    times: object,
    grasp_point: object,
    *,
    center: object = (0.0, 0.0, 0.0),
    center_radius: float = 0.0,
    samples: int = 50,
    enclosure: str = "lifted",
    nominal_times: object = None,
    _checked: bool = False,
    **options: object,
):
    """The certified enclosure of the target from the measurement's time: the set-membership update.

    The truth at ``t_k`` lies in ``B(R_m, eps_R) x B(w_m, eps_omega)`` (module docstring), which
    is the input of the tubes; the tube from it encloses every motion the truth can have from
    ``t_k`` on, and its ``target_set(index)`` is the certified set of grasp positions.

    Parameters
    ----------
    body : RigidBody
        The target's inertia and ``omega_frame`` (its nominal rate and radius are replaced by
        the measurement's).
    measurement : Measurement
    model : MeasurementModel
    times : array_like, shape (T,)
        Times since ``t_k``, s, from 0.
    grasp_point : array_like, shape (3,)
    center : array_like, shape (3,) or (T, 3)
        Body-origin position on ``times``, m.
    center_radius : float
        Position uncertainty, m (not measured).
    samples : int
        Orientation samples of the tube.
    enclosure : {"lifted", "prism", "polytope"}
        :func:`~rgocp.reach.lifted.lifted_tube` (hull of lifted samples + certified pad), or
        :func:`~rgocp.reach.target_tube` with that cap enclosure.
    nominal_times : array_like, shape (E,), optional
        Times since ``t_k`` in ``(0, times[-1])``, s, at which the nominal motion's orientations
        are wanted too (the next priors, :func:`drift_ball`): the lifted tube's samples'
        integration gives them as ``tube.nominal_orientation`` (None where it does not).
    _checked : bool, optional
        Internal (the online loop after its first tube): the lifted tube's inputs are
        ``times`` (T,) from 0, a non-zero ``grasp_point`` (3,), ``center`` (T, 3), a float
        ``center_radius``, an int ``samples``, ``nominal_times`` in ``(0, times[-1])`` and
        ``options`` that the same call checked before, without an inertia tolerance: they
        are passed to :func:`~rgocp.reach.lifted.lifted_tube` as checked (its ``_checked``),
        not checked again. Ignored for the other enclosures and with an inertia tolerance.
    **options
        Passed on to the tube function (``omega_cover``, ``sides``, ``order``...).

    Returns
    -------
    LiftedTube or TargetTube
    """
    if enclosure not in ENCLOSURES:
        raise InvalidInputError(f"Expected `enclosure` in {ENCLOSURES}, got {enclosure!r}.")
    measured_body = body.with_rate(measurement.omega, model.eps_omega)
    ball = GeodesicBall._of_rotation(measurement.orientation, model.eps_R)  # checked when made
    common = {"center": center, "center_radius": center_radius, "samples": samples}
    if enclosure == "lifted":
        if _checked and not np.any(options.get("inertia_tolerance", 0.0)):
            times = np.asarray(times, dtype=float)
            nominal_times = None if nominal_times is None else np.asarray(nominal_times, float)
            return lifted_tube(
                measured_body, ball, times, grasp_point, **common, _nominal_times=nominal_times,
                _checked=True, **options,
            )  # fmt: skip
        return lifted_tube(
            measured_body, ball, times, grasp_point, **common, _nominal_times=nominal_times,
            **options,
        )  # fmt: skip
    return target_tube(
        measured_body, ball, times, grasp_point, enclosure=enclosure, **common, **options
    )
