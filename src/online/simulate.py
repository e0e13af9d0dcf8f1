r"""Monte Carlo harness of the online interception, with an independent check of the guarantee.

Each run samples a true target inside the initial uncertainty (orientation in the geodesic ball,
a quarter of the runs on its boundary; rate offset in the rate ball; origin in the position
ball), propagates it with scipy ``solve_ivp`` (DOP853, rtol 1e-11, not the library's
integrator), and measures it every period with noise inside the bounds: uniform in the balls,
or (``corner``) on their boundary, the orientation error perpendicular to the grasp arm with a
sign fixed for the run (a persistent bias that moves the grasp point by ``eps_R |g|``).

The chaser is simulated exactly (:class:`LinearPlant`: the zero-order-hold matrices from
``scipy.linalg.expm`` of the continuous model, or piecewise ``solve_ivp``), apart from the
library's discretisation.

The guarantee at each step (:func:`check_step`): with the plan in force, from the chaser's
simulated state, the simulated nominal endpoint ``x_nom`` and the simulated endpoint map ``G`` of
a constant unit offset from the plan's offset start give the least-norm witness
``s = G^+ (y - x_nom) / R`` of the truth's grasp point ``y`` at ``T_f``; the truth is reached by a
control of the set iff (``G`` of full row rank, a constant offset being one of the per-step
choices) ``|s| <= 1``. Also reported: whether ``y`` lies in the step's target set.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from ..checks import as_positive_int
from ..dynamics import LinearDynamics, RigidBody
from ..errors import InvalidInputError
from ..geometry import GeodesicBall, so3
from .loop import OnlineInterception, OnlineRun, OnlineStep
from .measurement import Measurement, MeasurementModel

__all__ = [
    "LinearPlant",
    "RunReport",
    "Sensor",
    "TrueTarget",
    "check_step",
    "monte_carlo",
    "online_from_scenario",
    "sample_truth",
]

NOISE_MODES = ("uniform", "corner")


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

    def final_position(self, x: np.ndarray, controls: np.ndarray, positions) -> np.ndarray:
        for u in controls:
            x = self.step(x, u)
        return x[positions]


@dataclass(frozen=True)
class TrueTarget:
    """A realisation of the target: orientations (T, 3, 3), body rates (T, 3), origins (T, 3)."""

    R0: np.ndarray
    w0_body: np.ndarray
    orientations: np.ndarray
    body_rates: np.ndarray
    origins: np.ndarray
    grasp_point: np.ndarray

    def grasp(self, k: int) -> np.ndarray:
        """Grasp-point position at grid index ``k``, m."""
        return self.origins[k] + self.orientations[k] @ self.grasp_point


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
    """

    def __init__(self, truth, model, body, dt, rng, mode="uniform") -> None:
        if mode not in NOISE_MODES:
            raise InvalidInputError(f"Expected `mode` in {NOISE_MODES}, got {mode!r}.")
        self.truth, self.model, self.body, self.dt, self.rng, self.mode = (
            truth, model, body, dt, rng, mode,
        )  # fmt: skip
        self.sign = 1.0 if rng.random() < 0.5 else -1.0
        self.rate_direction = _unit(rng.normal(size=3))
        self.log: list[Measurement] = []

    def __call__(self, t: float) -> Measurement:
        k = round(t / self.dt)
        R = self.truth.orientations[k]
        w_body = self.truth.body_rates[k]
        w = R @ w_body if self.body.omega_frame == "world" else w_body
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
        # Slightly inside the bound: so3.exp and the distance round at 1e-16.
        measurement = Measurement(t, R @ so3.exp(xi * (1 - 1e-12)), w + delta * (1 - 1e-12))
        self.log.append(measurement)
        return measurement


def _unit(v: np.ndarray) -> np.ndarray:
    return np.asarray(v, dtype=float) / np.linalg.norm(v)


def check_step(
    online: OnlineInterception, run: OnlineRun, step: OnlineStep, plant: LinearPlant, y: np.ndarray
) -> tuple[bool, float]:
    """Whether the plan in force at ``step`` reaches ``y`` (simulated endpoint map); and ``|s|``."""
    plan, k = step.plan, step.k
    pos = online.pos
    tail = plan.u[k - plan.start :]
    rel = max(plan.offset_start - (k - plan.start), 0)
    final = plant.final_position(run.states[k], tail, pos)
    n, m = tail.shape
    G = np.empty((len(pos), m))
    for i in range(m):
        unit = np.zeros((n, m))
        unit[rel:, i] = 1.0
        G[:, i] = plant.final_position(np.zeros_like(run.states[k]), unit, pos)
    if plan.R <= 0:
        return bool(np.allclose(final, y, atol=0)), float("inf")
    s = np.linalg.pinv(G) @ (y - final) / plan.R
    norm = float(np.linalg.norm(s))
    return norm <= 1.0, norm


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

    def document(self) -> dict[str, Any]:
        """The run as ``online.json`` records it."""
        steps = []
        for step, ok, norm, inside in zip(
            self.run.steps, self.guaranteed, self.witness_norms, self.in_set, strict=True
        ):
            steps.append(
                {
                    "t": step.t,
                    "mode": step.mode,
                    "status": step.status,
                    "reason": step.reason,
                    "radius": step.radius,
                    "diameter_m": step.diameter,
                    "R_delta": step.R_delta,
                    "cycle_ms": step.cycle_ms,
                    "cycle_cpu_ms": step.cycle_cpu_ms,
                    "tube_ms": step.tube_ms,
                    "solve_ms": step.solve_ms,
                    "build_ms": step.build_ms,
                    "guaranteed": ok,
                    "witness_norm": norm,
                    "truth_in_set": inside,
                }
            )
        return {
            "truth": {
                "orientation": so3.log(self.truth.R0).tolist(),
                "omega_body": self.truth.w0_body.tolist(),
            },
            "noise": self.noise,
            "miss_m": self.miss_m,
            "tolerance_m": self.run.tolerance_m,
            "effort": self.run.effort,
            "model_violation": self.run.model_violation,
            "final_t": None
            if self.run.final_step is None
            else self.run.steps[self.run.final_step].t,
            "steps": steps,
        }


def online_from_scenario(
    scenario: Mapping[str, Any], period: float | None = None
) -> OnlineInterception:
    """The loop of a resolved scenario (its ``[online]`` table; ``period`` overrides)."""
    from ..scenario import build, target_body

    o, t = scenario["online"], scenario["target"]
    _, problem = build(scenario)
    body, ball = target_body(scenario)
    try:
        model = MeasurementModel(o["eps_R"], o["eps_omega"])
        options: dict[str, Any] = {}
        if o["enclosure"] == "lifted" and "pad_order" in t:
            options = {"order": t["pad_order"]}
        elif o["enclosure"] != "lifted":
            options = {key: t[key] for key in ("sides", "rings", "ball_center")}
        if model.eps_omega > 0:
            options["omega_cover"] = (1, 8)  # 9 rate points: the cycle budget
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
            tube_options=options,
        )
    except InvalidInputError as exc:
        message = str(exc)
        for key in ("period", "eps_R", "eps_omega", "samples", "enclosure"):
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
) -> list[RunReport]:
    """``runs`` interceptions with sampled truths and noise, each checked independently.

    Parameters
    ----------
    online : OnlineInterception
    body, ball : RigidBody, GeodesicBall
        The prior the truths are sampled from.
    runs : int
    seed : int
    corner_fraction : float
        Share of runs with ``corner`` noise (the rest ``uniform``).
    method : {"expm", "solve_ivp"}
        Chaser simulation (:class:`LinearPlant`).
    """
    runs = as_positive_int(runs, "runs")
    rng = np.random.default_rng(seed)
    p = online.problem
    reports = []
    for r in range(runs):
        truth = sample_truth(
            body, ball, p.times, online.grasp_point, online.center, online.center_radius,
            rng, boundary=r % 4 == 0,
        )  # fmt: skip
        noise = "corner" if r < round(corner_fraction * runs) else "uniform"
        sensor = Sensor(truth, online.model, body, p.dt, rng, noise)
        plant = LinearPlant(p.dynamics, p.dt, p.x0, method)
        run = online.run(sensor, plant)
        y = truth.grasp(p.N)
        checker = LinearPlant(p.dynamics, p.dt, p.x0, method)
        checks = [check_step(online, run, step, checker, y) for step in run.steps]
        in_set = [bool(step.target.contains(y[None], 1e-12)[0]) for step in run.steps]
        miss = float(np.linalg.norm(run.states[-1][online.pos] - y))
        reports.append(
            RunReport(
                truth, noise, run, miss, [c[0] for c in checks], [c[1] for c in checks], in_set
            )
        )
    return reports
