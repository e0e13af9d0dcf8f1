r"""Monte Carlo harness of the online interception, with an independent check of the guarantee.

Each run samples a true target inside the initial uncertainty (orientation in the geodesic ball,
a quarter of the runs on its boundary; rate offset in the rate ball; origin in the position
ball), propagates it with scipy ``solve_ivp`` (DOP853, rtol 1e-11, not the library's
integrator), and measures it every period with noise inside the bounds: uniform in the balls,
or (``corner``) on their boundary, the orientation error perpendicular to the grasp arm with a
sign fixed for the run (a persistent bias that moves the grasp point by ``eps_R |g|``).

Measurements can be lost (``drop``) or late (``late``, made ``delay`` s before they arrive);
the truth is then read from ``solve_ivp``'s dense output.

The chaser is simulated exactly (:class:`LinearPlant`: the zero-order-hold matrices from
``scipy.linalg.expm`` of the continuous model, or piecewise ``solve_ivp``), apart from the
library's discretisation. :class:`DisturbedPlant` adds the additive acceleration, piecewise
constant on :data:`DISTURBANCE_PIECES` pieces of each interval: at a corner of its bound
(``|w| = w_max``, one direction for the run), random in the ball, or adversarial (bang-bang
along the worst direction of the velocity limit: ``w_max sign(v_c) e_c`` for the largest
velocity component, the direction that attains the limit's support, uncertainty step 2), or
aimed (:data:`AIMED`, :mod:`~rgocp.online.adversary`, which reads the plan in force each
cycle and maximises exactly, over the pieces' disturbances, the functional the guarantee
bounds: the committing plan's promise and the final miss, or the tightest limit; it chooses
the chaser's and the target's measurement errors too, and where the chaser's losses fall),
and measures its state with an error inside its bounds (uniform, or on their boundary); its
measurements too can be lost or late (the state at the earlier time recomputed from the piece
it lies in, under that piece's control and disturbance).

The guarantee at each step (:func:`check_step`): with the plan in force, from the state the
step claims it from (the measured one), the simulated nominal endpoint ``x_nom`` and the
simulated endpoint map ``G`` of a constant unit offset from the plan's offset start give the
least-norm witness ``s = G^+ (y - x_nom) / R`` of the truth's grasp point ``y`` at ``T_f``; the
truth, moved by anything up to the step's pad, is reached by a control of the set if (``G`` of
full row rank, a constant offset being one of the per-step choices) the largest such witness
of ``y + d``, ``|d| <= pad``, has norm at most 1 (computed exactly: a quadratic's maximum on a
sphere). Where the plan before was a committing one, its promise is checked too: its tail, from
this step's reference state (measured, or predicted from an older measurement when the
chaser's was lost or late), reaches the truth without any pad. Also reported: whether ``y``
lies in the step's target set, and every limit of the problem on the true (disturbed) run
(:meth:`DisturbedPlant.limit_excess`): ``u_max`` on the applied controls, and ``v_max``, the
state box and the obstacles' faces at every piece's end and at :data:`SPEED_POINTS` times inside
each piece, from the exact flow of the piece's held control and disturbance (the velocity is
affine within a piece for the double integrator; HCW's bends, and positions bend for both).
Dense points, not a bound between them: a violation shorter than a seventh of a piece could
slip through, which the loop's between-samples certificates make moot only if they hold.

Those checks meet only the errors and disturbances a run draws, and they start from the
tightened limits and the pad the loop chose, so a tightening or pad too small by a third can
pass them all. Each plan's bounds are therefore also compared with their floors
(:mod:`~rgocp.online.chaser_floor`: the supports they must cover, computed without the loop's
bounds): ``floor_ratio`` is the largest floor over its bound, which must not exceed 1 (up to
rounding, :data:`FLOOR_ROUNDING`).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from ..checks import as_positive_int
from ..dynamics import LinearDynamics, RigidBody
from ..errors import InvalidInputError
from ..geometry import GeodesicBall, so3
from .adversary import ReachAdversary, largest_witness, observing
from .chaser_floor import ChaserFloors
from .loop import OnlineInterception, OnlineRun, OnlineStep
from .measurement import Measurement, MeasurementModel
from .uncertainty import ChaserUncertainty, StateMeasurement

__all__ = [
    "DISTURBANCES",
    "AimedSensor",
    "DisturbedPlant",
    "LinearPlant",
    "RunReport",
    "Sensor",
    "TrueTarget",
    "check_step",
    "floor_ratio",
    "monte_carlo",
    "online_from_scenario",
    "sample_truth",
    "uncertainty_from_scenario",
]

NOISE_MODES = ("uniform", "corner")

#: How :class:`DisturbedPlant` chooses its disturbance (module docstring).
DISTURBANCES = (
    "none", "corner", "random", "adversarial", "aim_miss", "aim_bias", "aim_limits",
)  # fmt: skip

#: The aimed disturbances: the adversary's aim, and whether the target's errors are a
#: persistent bias (:class:`AimedSensor`). ``aim_bias`` is ``aim_miss`` with the bias.
AIMED = {"aim_miss": ("miss", False), "aim_bias": ("miss", True), "aim_limits": ("limits", False)}

#: The disturbances :func:`monte_carlo` cycles over by default.
DISTURBANCE_CYCLE = ("corner", "random", "adversarial", "aim_miss", "aim_bias", "aim_limits")

#: Pieces of each control interval on which the simulated disturbance is constant.
DISTURBANCE_PIECES = 4

#: Times inside each disturbance piece at which the true state is checked against the limits.
SPEED_POINTS = 7

#: Relative rounding allowed between a bound and its floor where they are equal in exact
#: arithmetic (the double integrator's velocity tightenings).
FLOOR_ROUNDING = 1e-9


class LinearPlant:
    """The chaser ``x' = A x + B u`` under piecewise-constant controls, simulated exactly.

    Parameters
    ----------
    dynamics : LinearDynamics
    dt : float
    x0 : array_like, shape (n,)
    method : {"expm", "solve_ivp"}
        ``expm``: the zero-order-hold matrices of the augmented matrix exponential;
        ``solve_ivp``: DOP853 over each interval (rtol 1e-12), slower, for tests.
    """

    def __init__(
        self, dynamics: LinearDynamics, dt: float, x0: object, method: str = "expm"
    ) -> None:
        if method not in ("expm", "solve_ivp"):
            raise InvalidInputError(f"Expected `method` 'expm' or 'solve_ivp', got {method!r}.")
        self.A, self.B, self.dt, self.method = dynamics.A, dynamics.B, float(dt), method
        n, m = self.B.shape
        block = np.zeros((n + m, n + m))
        block[:n, :n], block[:n, n:] = self.A, self.B
        E = expm(block * self.dt)
        self.Ad, self.Bd = E[:n, :n], E[:n, n:]
        self.state = np.array(x0, dtype=float)

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The state after one interval from ``x`` under ``u``."""
        if self.method == "expm":
            return self.Ad @ x + self.Bd @ u
        sol = solve_ivp(
            lambda _t, y: self.A @ y + self.B @ u,
            (0.0, self.dt),
            x,
            method="DOP853",
            rtol=1e-12,
            atol=1e-14,
        )
        return sol.y[:, -1]

    def apply(self, u: np.ndarray) -> None:
        self.state = self.step(self.state, np.asarray(u, dtype=float))

    def measure(self) -> np.ndarray:
        """The state, exactly (no measurement error)."""
        return self.state.copy()

    def final_position(self, x: np.ndarray, controls: np.ndarray, positions) -> np.ndarray:
        for u in controls:
            x = self.step(x, u)
        return x[positions]


class DisturbedPlant(LinearPlant):
    """The chaser ``x' = A x + B u + E w`` with ``|w| <= w_max``, measured with bounded error.

    Parameters
    ----------
    dynamics : LinearDynamics
        With ``position_indices`` and ``velocity_indices`` (``E`` selects the velocities).
    dt : float
    x0 : array_like, shape (n,)
        True initial state.
    uncertainty : ChaserUncertainty
    rng : numpy.random.Generator
    disturbance : str
        One of :data:`DISTURBANCES`; those of :data:`AIMED` need :attr:`adversary` (which then
        chooses the measurement errors too).
    noise : {"uniform", "corner"}
        Of the state measurement: uniform in the error balls or on their boundary.
    method : {"expm", "solve_ivp"}
    drop, late : float
        Probabilities that a state measurement is lost (None), or made ``delay`` s before it
        is read (a :class:`~rgocp.online.uncertainty.StateMeasurement`).
    delay : float
        Age of a late measurement, s.

    Attributes
    ----------
    trace : list of ndarray, shape (n,)
        The true state at the end of every piece (the limits are checked on it).
    """

    def __init__(
        self, dynamics, dt, x0, uncertainty, rng, disturbance="corner", noise="uniform",
        method="expm", drop=0.0, late=0.0, delay=0.0,
    ) -> None:  # fmt: skip
        super().__init__(dynamics, dt, x0, method)
        self.drop, self.late, self.delay = float(drop), float(late), float(delay)
        if disturbance not in DISTURBANCES:
            raise InvalidInputError(
                f"Expected `disturbance` in {DISTURBANCES}, got {disturbance!r}."
            )
        if noise not in NOISE_MODES:
            raise InvalidInputError(f"Expected `noise` in {NOISE_MODES}, got {noise!r}.")
        self.uncertainty, self.rng, self.disturbance, self.noise = (
            uncertainty, rng, disturbance, noise,
        )  # fmt: skip
        self.pos = np.asarray(dynamics.position_indices)
        self.vel = np.asarray(dynamics.velocity_indices)
        n, m = self.B.shape
        d = self.vel.size
        self.E = np.zeros((n, d))
        self.E[self.vel, np.arange(d)] = 1.0
        self.h = self.dt / DISTURBANCE_PIECES
        # [x; u; w]' = [[A, B, E]; 0] [x; u; w]: the exact flow under a held control and
        # disturbance, for a piece and for any part of one.
        self._block = np.zeros((n + m + d, n + m + d))
        self._block[:n, :n], self._block[:n, n : n + m], self._block[:n, n + m :] = (
            self.A, self.B, self.E,
        )  # fmt: skip
        F = expm(self._block * self.h)
        self._Ah, self._Bh, self._Eh = F[:n, :n], F[:n, n : n + m], F[:n, n + m :]
        corner = rng.choice([-1.0, 1.0], size=d)
        self.direction = corner / np.linalg.norm(corner)
        self.trace = [self.state.copy()]
        self.disturbances: list[np.ndarray] = []
        self.pieces: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []
        self.t = 0.0
        self.log: list[str] = []
        #: A :class:`~rgocp.online.adversary.ReachAdversary` that chooses the disturbance and
        #: the measurement errors (the ``aim_*`` disturbances; set by :func:`monte_carlo`).
        self.adversary: ReachAdversary | None = None

    def _w(self, x: np.ndarray) -> np.ndarray:
        w_max, d = self.uncertainty.w_max, self.vel.size
        if self.disturbance == "none" or w_max == 0:
            return np.zeros(d)
        if self.disturbance == "corner":
            return w_max * self.direction
        if self.disturbance == "random":
            return w_max * self.rng.random() ** (1 / d) * _unit(self.rng.normal(size=d))
        v = x[self.vel]
        c = int(np.argmax(np.abs(v)))
        w = np.zeros(d)
        w[c] = w_max * (1.0 if v[c] >= 0 else -1.0)
        return w

    def _flow(self, x: np.ndarray, u: np.ndarray, w: np.ndarray, s: float) -> np.ndarray:
        """The state ``s`` s (at most one piece) after ``x`` under ``u`` and ``w``."""
        if self.method == "expm" and s == self.h:
            return self._Ah @ x + self._Bh @ u + self._Eh @ w
        if self.method == "expm":
            n, m = len(x), len(u)
            F = expm(self._block * s)
            return F[:n, :n] @ x + F[:n, n : n + m] @ u + F[:n, n + m :] @ w
        return solve_ivp(
            lambda _t, y: self.A @ y + self.B @ u + self.E @ w,
            (0.0, s), x, method="DOP853", rtol=1e-12, atol=1e-14,
        ).y[:, -1]  # fmt: skip

    def apply(self, u: np.ndarray) -> None:
        u = np.asarray(u, dtype=float)
        x = self.state
        aimed = None
        if self.disturbance in AIMED and self.adversary is None:
            raise InvalidInputError(
                f"The disturbance {self.disturbance!r} needs an adversary "
                "(`DisturbedPlant.adversary`, a ReachAdversary); none is set."
            )
        if self.adversary is not None and self.uncertainty.w_max > 0:
            aimed = self.adversary.disturbances(round(self.t / self.dt), x, u)
        for i in range(DISTURBANCE_PIECES):
            w = self._w(x) if aimed is None else aimed[i]
            self.disturbances.append(w)
            self.pieces.append((self.t + i * self.h, x.copy(), u, w))
            x = self._flow(x, u, w, self.h)
            self.trace.append(x.copy())
        self.state = x
        self.t += self.dt

    def state_at(self, t: float) -> np.ndarray:
        """The true state at an earlier time ``t`` s (from the piece it lies in)."""
        if t >= self.t - 1e-12:
            return self.state.copy()
        i = min(int((t + 1e-12) // self.h), len(self.pieces) - 1)
        t0, x, u, w = self.pieces[i]
        return x.copy() if t - t0 <= 1e-12 else self._flow(x, u, w, t - t0)

    def error(self, t: float | None = None) -> np.ndarray:
        """A state error ``x - x_m`` inside the bounds (uniform in the balls, or on their
        boundary), or with an :attr:`adversary` its aimed corner for a measurement made at
        ``t`` s (default: now)."""
        u = self.uncertainty
        if self.adversary is not None:
            return self.adversary.chaser_error(self.t if t is None else t)
        error = np.zeros_like(self.state)
        for index, eps in ((self.pos, u.eps_position), (self.vel, u.eps_velocity)):
            size = 1.0 if self.noise == "corner" else self.rng.random() ** (1 / index.size)
            # Slightly inside the bound: the loop's bounds are closed, the rounding is not.
            error[index] = eps * size * (1 - 1e-9) * _unit(self.rng.normal(size=index.size))
        return error

    def measure(self) -> np.ndarray | StateMeasurement | None:
        """The state minus an error inside the bounds: lost (None) or late with the
        probabilities ``drop`` and ``late`` (with an :attr:`adversary`, placed where they
        hurt: :meth:`~rgocp.online.adversary.ReachAdversary.loss_weight`)."""
        if self.drop + self.late > 0:  # no draw otherwise: the streams of the plain runs
            draw = self.rng.random()
            if self.adversary is not None:
                draw /= self.adversary.loss_weight()
            if draw < self.drop:
                self.log.append("lost")
                return None
            if draw < self.drop + self.late and self.delay > 0 and self.t - self.delay >= 0:
                self.log.append("late")
                t = self.t - self.delay
                return StateMeasurement(t, self.state_at(t) - self.error(t))
        self.log.append("measured")
        return self.state - self.error()

    def dense_states(self) -> np.ndarray:
        """The true state at every piece's end and at :data:`SPEED_POINTS` times inside every
        piece, shape (K, n): the exact flow (``expm`` of the augmented system) under the
        piece's held control and disturbance, so that a limit reached between samples is seen
        (HCW's velocity and every position bend inside a piece)."""
        states = [np.array(self.trace)]
        if self.pieces:
            x = np.array([piece[1] for piece in self.pieces])
            u = np.array([piece[2] for piece in self.pieces])
            w = np.array([piece[3] for piece in self.pieces])
            n, m = self.B.shape
            for s in np.arange(1, SPEED_POINTS + 1) * self.h / (SPEED_POINTS + 1):
                F = expm(self._block * s)[:n]
                states.append(x @ F[:, :n].T + u @ F[:, n : n + m].T + w @ F[:, n + m :].T)
        return np.vstack(states)

    def speed_excess(self, v_max: float) -> float:
        """Largest ``|v|_inf - v_max`` over the trajectory (m/s; <= 0 when the limit held), at
        the times of :meth:`dense_states`."""
        return float(np.abs(self.dense_states()[:, self.vel]).max()) - v_max

    def limit_excess(self, problem: Any) -> dict[str, float]:
        """How far the true run went past each limit of ``problem`` (<= 0 for every one that
        held), by name: ``u_max`` over the applied controls (the box's largest component or
        the ball's norm, control units), and over :meth:`dense_states` ``v_max`` (m/s),
        ``state_lower`` and ``state_upper`` (the largest violation over the components, state
        units) and ``obstacles`` (the largest ``p.x + h`` of a face, m). Only the limits the
        problem has are named; ``-inf`` before any control is applied."""
        out: dict[str, float] = {}
        controls = np.array([piece[2] for piece in self.pieces])
        if controls.size:
            size = (
                np.abs(controls).max(axis=1)
                if problem.control_set == "box"
                else np.linalg.norm(controls, axis=1)
            )
            out["u_max"] = float(size.max()) - problem.u_max
        else:
            out["u_max"] = float("-inf")
        x = self.dense_states()
        if problem.v_max is not None:
            out["v_max"] = float(np.abs(x[:, self.vel]).max()) - problem.v_max
        if problem.state_lower is not None:  # an open side (-inf) is never broken
            out["state_lower"] = float((problem.state_lower - x).max())
        if problem.state_upper is not None:
            out["state_upper"] = float((x - problem.state_upper).max())
        if problem.obstacles:
            out["obstacles"] = max(
                float((x[:, self.pos] @ face.normal + face.offset).max())
                for face in problem.obstacles
            )
        return out


@dataclass(frozen=True)
class TrueTarget:
    """A realisation of the target: orientations (T, 3, 3), body rates (T, 3), origins (T, 3)."""

    R0: np.ndarray
    w0_body: np.ndarray
    orientations: np.ndarray
    body_rates: np.ndarray
    origins: np.ndarray
    grasp_point: np.ndarray
    dense: Any = None

    def grasp(self, k: int) -> np.ndarray:
        """Grasp-point position at grid index ``k``, m."""
        return self.origins[k] + self.orientations[k] @ self.grasp_point

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Orientation (3, 3) and body rate (3,) at any time, from the dense output."""
        y = self.dense(float(t))
        U, _, Vt = np.linalg.svd(y[:9].reshape(3, 3))  # the interpolant, back onto SO(3)
        return U @ Vt, y[9:]


def sample_truth(
    body: RigidBody,
    ball: GeodesicBall,
    times: np.ndarray,
    grasp_point: np.ndarray,
    origins: np.ndarray,
    center_radius: float,
    rng: np.random.Generator,
    boundary: bool = False,
) -> TrueTarget:
    """A true target inside the initial uncertainty, propagated by ``solve_ivp`` on ``times``."""
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    radius = ball.radius * (1.0 if boundary else rng.random() ** (1 / 3))
    R0 = ball.center @ so3.exp(direction * radius)
    offset = rng.normal(size=3)
    offset *= body.omega_radius * rng.random() ** (1 / 3) / np.linalg.norm(offset)
    w0 = body.initial_body_rates(R0[None], offset[None])[0]
    J = body.inertia
    J_inv = np.linalg.inv(J)

    def rhs(_: float, y: np.ndarray) -> np.ndarray:
        R, w = y[:9].reshape(3, 3), y[9:]
        return np.concatenate([(R @ so3.hat(w)).ravel(), -J_inv @ np.cross(w, J @ w)])

    sol = solve_ivp(
        rhs,
        (0.0, float(times[-1])),
        np.concatenate([R0.ravel(), w0]),
        method="DOP853",
        t_eval=times,
        rtol=1e-11,
        atol=1e-12,
        dense_output=True,
    )
    shift = rng.normal(size=3)
    shift *= center_radius * rng.random() ** (1 / 3) / np.linalg.norm(shift)
    return TrueTarget(
        R0,
        w0,
        sol.y[:9].T.reshape(-1, 3, 3),
        sol.y[9:].T,
        origins + shift,
        np.asarray(grasp_point, dtype=float),
        sol.sol,
    )


class Sensor:
    """Measurements of ``truth`` with errors inside ``model``'s bounds.

    Parameters
    ----------
    truth : TrueTarget
    model : MeasurementModel
    body : RigidBody
        Its ``omega_frame`` is the frame of the measured rate.
    dt : float
        Grid step of ``truth``, s.
    rng : numpy.random.Generator
    mode : {"uniform", "corner"}
    drop, late : float
        Probabilities that a measurement is lost, or made ``delay`` s before it arrives.
    delay : float
        Age of a late measurement, s.
    """

    def __init__(
        self, truth, model, body, dt, rng, mode="uniform", drop=0.0, late=0.0, delay=0.0
    ) -> None:
        if mode not in NOISE_MODES:
            raise InvalidInputError(f"Expected `mode` in {NOISE_MODES}, got {mode!r}.")
        self.truth, self.model, self.body, self.dt, self.rng, self.mode = (
            truth, model, body, dt, rng, mode,
        )  # fmt: skip
        self.drop, self.late, self.delay = float(drop), float(late), float(delay)
        self.sign = 1.0 if rng.random() < 0.5 else -1.0
        self.rate_direction = _unit(rng.normal(size=3))
        self.log: list[Measurement | None] = []

    def __call__(self, t: float) -> Measurement | None:
        draw = self.rng.random()
        if draw < self.drop:
            self.log.append(None)
            return None
        shrink = 1 - 1e-12
        if draw < self.drop + self.late and self.delay > 0:
            t = t - self.delay
            R, w_body = self.truth.at(t)
            shrink = 1 - 1e-6  # the dense interpolant is accurate to far less than this
        else:
            k = round(t / self.dt)
            R = self.truth.orientations[k]
            w_body = self.truth.body_rates[k]
        w = R @ w_body if self.body.omega_frame == "world" else w_body
        xi, delta = self._errors(t, R)
        # Slightly inside the bound: so3.exp and the distance round at 1e-16.
        measurement = Measurement(t, R @ so3.exp(xi * shrink), w + delta * shrink)
        self.log.append(measurement)
        return measurement

    def _errors(self, t: float, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The orientation error (body frame, rad) and the rate error (the measured rate's
        frame) of a measurement made at ``t`` with the true orientation ``R``."""
        if self.mode == "corner":
            # Perpendicular to the grasp arm in the body frame: the grasp point moves the most.
            arm = _unit(self.truth.grasp_point) if np.any(self.truth.grasp_point) else None
            xi = self.rng.normal(size=3)
            if arm is not None:
                xi = np.cross(arm, self.rate_direction)
                if np.linalg.norm(xi) < 1e-9:
                    xi = np.cross(arm, [1.0, 0.0, 0.0] if abs(arm[0]) < 0.9 else [0, 1.0, 0])
            xi = self.sign * self.model.eps_R * _unit(xi)
            delta = self.model.eps_omega * self.rate_direction
        else:
            xi = self.model.eps_R * self.rng.random() ** (1 / 3) * _unit(self.rng.normal(size=3))
            delta = (
                self.model.eps_omega * self.rng.random() ** (1 / 3) * _unit(self.rng.normal(size=3))
            )
        return xi, delta


class AimedSensor(Sensor):
    """A :class:`Sensor` whose errors move the grasp point's estimate along the adversary's
    aim (:meth:`~rgocp.online.adversary.ReachAdversary.target_direction`, a world direction
    ``u``), at the corner of their bounds.

    To first order the orientation error ``xi`` (body frame) moves the grasp point at ``T_f``
    by ``R_f (xi x g)`` (``R_f`` the true orientation at ``T_f``, ``g`` the body-frame arm),
    whose part along ``u`` is ``xi . (g x R_f^T u)``: largest at ``xi = eps_R unit(g x R_f^T
    u)``. A rate error ``delta`` (world frame) moves it by about ``(T_f - t) delta x r_f``
    (``r_f = R_f g``), whose part along ``u`` is largest at ``delta = eps_omega unit(r_f x
    u)`` (in the body frame ``R^T`` of that when the rate is measured there). First order and
    a frozen arm: an aim, not a maximiser (the truth's set-membership is what the loop's tube
    certifies; these errors only choose where in it the estimate falls).

    ``persistent``: ``u`` is the aim's at the first measurement and kept (a bias fixed in the
    body frame, which the loop's intersection of consistent sets cannot average out: what
    the final miss feels), otherwise each measurement takes the current aim's (what the next
    promise feels).
    """

    def __init__(
        self, truth, model, body, dt, rng, adversary, drop=0.0, late=0.0, delay=0.0,
        persistent=False,
    ) -> None:  # fmt: skip
        super().__init__(truth, model, body, dt, rng, "corner", drop, late, delay)
        self.adversary, self.persistent = adversary, bool(persistent)
        self.direction: np.ndarray | None = None

    def _errors(self, t: float, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u = self.adversary.target_direction() if self.direction is None else self.direction
        if self.persistent:
            self.direction = u
        R_f = self.truth.orientations[-1]
        g = self.truth.grasp_point
        xi = np.cross(g, R_f.T @ u)
        if np.linalg.norm(xi) < 1e-12:  # the arm along the aim: no first-order move
            return super()._errors(t, R)
        delta = np.cross(R_f @ g, u)
        if self.body.omega_frame != "world":
            delta = R.T @ delta
        size = float(np.linalg.norm(delta))
        delta = delta / size if size > 1e-12 else np.zeros(3)
        return self.model.eps_R * _unit(xi), self.model.eps_omega * delta


def _unit(v: np.ndarray) -> np.ndarray:
    return np.asarray(v, dtype=float) / np.linalg.norm(v)


def check_step(
    online: OnlineInterception,
    run: OnlineRun,
    step: OnlineStep,
    plant: LinearPlant,
    y: np.ndarray,
    plan: Any = None,
) -> tuple[bool, float]:
    """Whether the plan in force at ``step`` reaches ``y`` moved by up to the step's pad.

    Simulated endpoint map from the step's reference state (module docstring); returns the
    verdict and the largest witness norm (over the truth moved by up to the pad). With
    ``plan`` (the previous step's committing plan): whether its tail from the step's
    reference reaches ``y`` itself (no pad).
    """
    pad = step.pad if plan is None else 0.0
    plan = step.plan if plan is None else plan
    k = step.k
    pos = online.pos
    tail = plan.u[k - plan.start :]
    rel = max(plan.offset_start - (k - plan.start), 0)
    start = run.states[k] if step.reference is None else step.reference
    final = plant.final_position(np.asarray(start, dtype=float), tail, pos)
    n, m = tail.shape
    G = np.empty((len(pos), m))
    for i in range(m):
        unit = np.zeros((n, m))
        unit[rel:, i] = 1.0
        G[:, i] = plant.final_position(np.zeros_like(start), unit, pos)
    if plan.R <= 0:
        return bool(np.allclose(final, y, atol=0)), float("inf")
    pinv = np.linalg.pinv(G)
    norm = _largest_norm(pinv @ (y - final), pinv, pad) / plan.R
    return norm <= 1.0, norm


def _largest_norm(a: np.ndarray, M: np.ndarray, rho: float) -> float:
    """``max |a + M d|`` over ``|d| <= rho``: the largest least-norm witness of the truth moved
    by up to ``rho`` (the triangle bound ``|a| + rho |M|`` is loose where ``M`` is not
    isotropic, HCW's endpoint maps); computed exactly by
    :func:`~rgocp.online.adversary.largest_witness`."""
    return largest_witness(a, M, rho)[0]


def floor_ratio(online: OnlineInterception, run: OnlineRun, floors: ChaserFloors) -> float:
    """The largest floor over its bound among the pads and tightenings of the plans made in
    ``run`` (the initial plan and each cycle's new one; module docstring): at most 1 (up to
    :data:`FLOOR_ROUNDING`) when they are sound, 0 when the chaser is known exactly.

    A bound of 0 under a positive floor gives ``inf``.
    """
    N, initial = online.problem.N, online.initial_plan
    start = initial.offset_start
    made = [(N, start, 0.0, online.limits_for(N, start)["tightening"], initial.pad)]
    for step in run.steps:
        if step.plan.start == step.k and step.mode != "model_violation":
            age, tightening = step.bounds["chaser_age_s"], step.bounds["tightening"]
            made.append((N - step.k, step.plan.offset_start, age, tightening, step.pad))
    worst = 0.0
    for n, P, age, tightening, pad in made:
        claimed = np.append(np.asarray(tightening, dtype=float), pad)
        floor = np.append(floors.tightening(n, age), floors.pad(n, P, age))
        positive = floor > 0
        with np.errstate(divide="ignore"):
            ratios = floor[positive] / claimed[positive]
        worst = max(worst, float(ratios.max(initial=0.0)))
    return worst


@dataclass
class RunReport:
    """One Monte Carlo run: the truth, the record and the independent checks."""

    truth: TrueTarget
    noise: str
    run: OnlineRun
    miss_m: float
    guaranteed: list[bool]
    witness_norms: list[float]
    in_set: list[bool]
    disturbance: str = "none"
    speed_excess: float = float("-inf")
    floor_ratio: float = 0.0
    limit_excess: dict[str, float] = field(default_factory=dict)
    aims: dict[str, int] = field(default_factory=dict)

    @property
    def limits_broken(self) -> list[str]:
        """The limits of the problem the true (disturbed) run went past
        (:meth:`DisturbedPlant.limit_excess`)."""
        return [name for name, excess in self.limit_excess.items() if excess > 0]

    @property
    def fallbacks_without_violation(self) -> int:
        """Steps that kept a final plan (``kept_final``) with no model violation reported: the
        recursive-feasibility argument says there are none."""
        if self.run.model_violation is not None:
            return 0
        return sum(step.mode == "kept_final" for step in self.run.steps)

    def document(self) -> dict[str, Any]:
        """The run as ``online.json`` records it: ``steps`` with the independent checks of each,
        and ``kept``, the cycle after the final plan that kept it (loop step 3 (e); none or
        one), in the same fields but without checks: it made no plan and claims nothing new
        (its ``bounds`` are those of the plan in force, made at ``bounds.plan_made_t``)."""
        steps = [
            {**_cycle_record(step), "guaranteed": ok, "witness_norm": norm, "truth_in_set": inside}
            for step, ok, norm, inside in zip(
                self.run.steps, self.guaranteed, self.witness_norms, self.in_set, strict=True
            )
        ]
        return {
            "truth": {
                "orientation": so3.log(self.truth.R0).tolist(),
                "omega_body": self.truth.w0_body.tolist(),
            },
            "noise": self.noise,
            "disturbance": self.disturbance,
            "adversary_aims": self.aims,
            "speed_excess_mps": self.speed_excess,
            "limit_excess": self.limit_excess,
            "limits_broken": self.limits_broken,
            "floor_ratio": self.floor_ratio,
            "miss_m": self.miss_m,
            "tolerance_m": self.run.tolerance_m,
            "effort": self.run.effort,
            "model_violation": self.run.model_violation,
            "final_t": None
            if self.run.final_step is None
            else self.run.steps[self.run.final_step].t,
            "steps": steps,
            "kept": [_cycle_record(step) for step in self.run.kept],
        }


def _cycle_record(step: OnlineStep) -> dict[str, Any]:
    """A cycle as ``online.json`` records it: its time, mode and why, the information and the
    bounds it used, the re-plan's status and its times (ms)."""
    return {
        "t": step.t,
        "mode": step.mode,
        "why": step.why,
        "source": step.source,
        "chaser_source": step.chaser_source,
        "status": step.status,
        "reason": step.reason,
        "radius": step.radius,
        "diameter_m": step.diameter,
        "R_delta": step.R_delta,
        "bounds": step.bounds,
        "cycle_ms": step.cycle_ms,
        "cycle_cpu_ms": step.cycle_cpu_ms,
        "tube_ms": step.tube_ms,
        "solve_ms": step.solve_ms,
        "build_ms": step.build_ms,
    }


#: The ``[online]`` keys of the chaser's uncertainty and of the measurement losses.
UNCERTAINTY_KEYS = ("w_max", "chaser_eps_position", "chaser_eps_velocity")


def uncertainty_from_scenario(scenario: Mapping[str, Any]) -> ChaserUncertainty:
    """The chaser's bounds of a resolved scenario's ``[online]`` table."""
    o = scenario["online"]
    return ChaserUncertainty(o["w_max"], o["chaser_eps_position"], o["chaser_eps_velocity"])


def online_from_scenario(
    scenario: Mapping[str, Any], period: float | None = None, **options: Any
) -> OnlineInterception:
    """The loop of a resolved scenario (its ``[online]`` table; ``period`` overrides).

    ``options`` go on to :class:`OnlineInterception` (``rebuild=True``) and override the
    table's (``cheaper_final=False``).
    """
    from ..scenario import build, target_body

    o, t = scenario["online"], scenario["target"]
    _, problem = build(scenario)
    body, ball = target_body(scenario)
    try:
        model = MeasurementModel(o["eps_R"], o["eps_omega"])
        tube_options: dict[str, Any] = {}
        if o["enclosure"] == "lifted" and "pad_order" in t:
            tube_options = {"order": t["pad_order"]}
        elif o["enclosure"] != "lifted":
            tube_options = {key: t[key] for key in ("sides", "rings", "ball_center")}
        if o["enclosure"] == "lifted":
            # Gronwall's orientation constants: those of rgocp.reach.world_orientation (exact
            # world-frame rates) are tighter but cost seconds per tube.
            tube_options["orientation_term"] = "gronwall"
        if model.eps_omega > 0:
            tube_options["omega_cover"] = (1, 8)  # 9 rate points: the cycle budget
            if o["enclosure"] == "lifted":
                # Gronwall's rate term: the world-frame rate pad (rgocp.reach.world_rates) is
                # tighter but costs about a second per tube.
                tube_options["rate_term"] = "gronwall"
        return OnlineInterception(
            problem,
            body,
            ball,
            o["period"] if period is None else period,
            model,
            grasp_point=t["grasp_point"],
            center=t["center"],
            center_radius=t["center_radius"],
            samples=o["samples"],
            solver=o["solver"],
            enclosure=o["enclosure"],
            tube_options=tube_options,
            uncertainty=uncertainty_from_scenario(scenario),
            final_within=o["final_within"],
            miss_budget=o["miss_budget"],
            **{
                "cheaper_final": o["cheaper_final"],
                "final_again": o["final_again"],
                "chaser_delay": o["delay"],
                **options,
            },
        )
    except InvalidInputError as exc:
        message = str(exc)
        for key in (
            "period", "eps_R", "eps_omega", "samples", "enclosure", "final_within", "miss_budget"
        ):  # fmt: skip
            message = message.replace(f"`{key}`", f"`online.{key}`")
        raise InvalidInputError(message) from exc


def monte_carlo(
    online: OnlineInterception,
    body: RigidBody,
    ball: GeodesicBall,
    runs: int,
    *,
    seed: int = 0,
    corner_fraction: float = 0.5,
    method: str = "expm",
    drop: float = 0.0,
    late: float = 0.0,
    delay: float = 0.0,
    disturbances: tuple[str, ...] = DISTURBANCE_CYCLE,
    chaser_drop: float = 0.0,
    chaser_late: float = 0.0,
    truth_uncertainty: ChaserUncertainty | None = None,
) -> list[RunReport]:
    """``runs`` interceptions with sampled truths, noise and disturbances, each checked
    independently.

    Parameters
    ----------
    online : OnlineInterception
    body, ball : RigidBody, GeodesicBall
        The prior the truths are sampled from.
    runs : int
    seed : int
    corner_fraction : float
        Share of runs with ``corner`` noise (the rest ``uniform``), of the target's and the
        chaser's measurements.
    method : {"expm", "solve_ivp"}
        Chaser simulation (:class:`DisturbedPlant`).
    drop, late, delay : float
        Of the target's measurements (:class:`Sensor`); ``delay`` also of the chaser's.
    disturbances : tuple of str
        Cycled over the runs (:data:`DISTURBANCES`; ignored when ``w_max = 0``).
    chaser_drop, chaser_late : float
        Of the chaser's state measurements (:class:`DisturbedPlant`).
    truth_uncertainty : ChaserUncertainty, optional
        The bounds the simulated chaser's disturbance and errors keep (default: the loop's).
        Larger ones weaken the loop on purpose: a check that can fail must then fail.

    The ``aim_*`` disturbances put a :class:`~rgocp.online.adversary.ReachAdversary` in
    charge of the chaser's disturbance and measurement errors and of the target's errors
    (:class:`AimedSensor`, at the corner of their bounds whatever ``corner_fraction`` says);
    it reads the plan in force each cycle (:func:`~rgocp.online.adversary.observing`).
    """
    runs = as_positive_int(runs, "runs")
    for name in disturbances:
        if name not in DISTURBANCES:
            raise InvalidInputError(f"Expected `disturbances` among {DISTURBANCES}, got {name!r}.")
    p = online.problem
    u = online.uncertainty
    truth_bounds = u if truth_uncertainty is None else truth_uncertainty
    floors = ChaserFloors(
        p.dynamics.A, p.dynamics.position_indices, p.dynamics.velocity_indices, p.dt,
        u.eps_position, u.eps_velocity, u.w_max,
    )  # fmt: skip
    reports = []
    # Each run draws its truth, its target's measurements and its chaser from streams of its
    # own: two loops compared on one seed meet the same truths, and the same noise up to their
    # first different decision (a loop that stops earlier asks for fewer measurements).
    for r, stream in enumerate(np.random.SeedSequence(seed).spawn(runs)):
        truth_rng, sensor_rng, plant_rng = (np.random.default_rng(s) for s in stream.spawn(3))
        truth = sample_truth(
            body, ball, p.times, online.grasp_point, online.center, online.center_radius,
            truth_rng, boundary=r % 4 == 0,
        )  # fmt: skip
        noise = "corner" if r < round(corner_fraction * runs) else "uniform"
        disturbance = disturbances[r % len(disturbances)] if truth_bounds.w_max else "none"
        plant = DisturbedPlant(
            p.dynamics, p.dt, p.x0, truth_bounds, plant_rng, disturbance, noise, method,
            chaser_drop, chaser_late, delay,
        )  # fmt: skip
        y = truth.grasp(p.N)
        adversary = None
        if disturbance in AIMED:
            aim, persistent = AIMED[disturbance]
            adversary = ReachAdversary(online, plant, y, aim, SPEED_POINTS)
            adversary.prime(p.x0)
            plant.adversary = adversary
            sensor: Sensor = AimedSensor(
                truth, online.model, body, p.dt, sensor_rng, adversary, drop, late, delay,
                persistent,
            )  # fmt: skip
        else:
            sensor = Sensor(truth, online.model, body, p.dt, sensor_rng, noise, drop, late, delay)
        # The problem's x0 is the initial measurement: the truth is anywhere consistent with it.
        plant.state = p.x0 + plant.error()
        plant.trace = [plant.state.copy()]
        if adversary is None:
            run = online.run(sensor, plant)
        else:
            with observing(online, adversary):
                run = online.run(sensor, plant)
        checker = LinearPlant(p.dynamics, p.dt, p.x0, method)
        checks = [check_step(online, run, step, checker, y) for step in run.steps]
        for i in range(1, len(run.steps)):  # the promise of a committing plan, one cycle on
            before = run.steps[i - 1]
            if before.mode == "replan" and checks[i][0]:
                kept = check_step(online, run, run.steps[i], checker, y, before.plan)
                checks[i] = (kept[0], max(checks[i][1], kept[1]))
        in_set = [bool(step.target.contains(y[None], 1e-12)[0]) for step in run.steps]
        miss = float(np.linalg.norm(run.states[-1][online.pos] - y))
        excess = plant.speed_excess(p.v_max) if p.v_max is not None else float("-inf")
        reports.append(
            RunReport(
                truth,
                noise if adversary is None else "aimed",
                run,
                miss,
                [c[0] for c in checks],
                [c[1] for c in checks],
                in_set,
                disturbance,
                excess,
                floor_ratio(online, run, floors) if not u.exact else 0.0,
                plant.limit_excess(p),
                {} if adversary is None else dict(Counter(name for _, name, _ in adversary.aims)),
            )
        )
    return reports
