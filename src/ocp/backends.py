r"""Backends of the convex RG-OCP, and a check of their answers that trusts no solver.

Three families, named ``"<family>:<solver>"`` as in the table of ``rgocp bench``:

- ``cvxpy:*``, the conic program :class:`~rgocp.ocp.ConvexRGOCP` through cvxpy (Clarabel by
  default, ECOS, SCS): every convex RG-OCP (ball controls, obstacles).
- ``qp:*``, the sparse QP :class:`~rgocp.ocp.qp.QPRGOCP` through qpsolvers (PIQP, OSQP, ProxQP,
  HiGHS, DAQP, Clarabel): box controls without obstacles only.
- ``nlp:ipopt``, the baseline: the paper's problem as one NLP in CasADi, solved by IPOPT
  (:func:`~rgocp.ocp.nlp.solve_nlp`), with rgocp's whole-set velocity limits so that its optimum
  is the convex one and its answer can be checked like the others.

A backend whose package is missing is listed by :func:`missing_backends` with the command that
installs it; asking for it raises :class:`~rgocp.errors.SolverNotAvailableError` with that hint.
Nothing here imports a solver at import time.

:func:`residuals` recomputes the problem's own constraint violations from the returned
``(u, R, mu)`` alone (the trajectory is rolled out again from ``x0`` by the exact
discretisation), whatever status the solver reported; :func:`compare` measures an answer
against the best one. A solver that reports success with a wrong answer is caught there.
"""

from __future__ import annotations

import dataclasses
import importlib.util
from collections.abc import Mapping
from dataclasses import dataclass, field
from time import perf_counter
from typing import Any, NamedTuple

import numpy as np

from ..dynamics import LinearDynamics
from ..errors import InvalidInputError, SolverNotAvailableError
from .containment import make_containment
from .control_set import OffsetResponse, discrete_model
from .problem import RGOCP
from .result import RGOCPResult

__all__ = [
    "BACKENDS",
    "DEFAULT_BACKEND",
    "Answer",
    "Backend",
    "BackendSolver",
    "Residuals",
    "available_backends",
    "compare",
    "get_backend",
    "make_solver",
    "missing_backends",
    "residuals",
    "solve_with",
]

#: The backend used when none is named.
DEFAULT_BACKEND = "cvxpy:clarabel"


@dataclass(frozen=True)
class Backend:
    """One solver behind one formulation.

    Attributes
    ----------
    name : str
        ``"cvxpy:<solver>"`` or ``"qp:<solver>"``.
    family : {"cvxpy", "qp"}
        The conic program through cvxpy, or the QP through qpsolvers.
    solver : str
        The solver's name in cvxpy (upper case) or in qpsolvers.
    module : str
        The Python module that must be importable.
    package : str
        The pip package that provides it.
    settings : mapping
        Defaults passed to the solver, overridden by the caller's settings. They are what
        the benchmark measures; see each entry for why.
    """

    name: str
    family: str
    solver: str
    module: str
    package: str
    settings: Mapping[str, Any] = field(default_factory=dict)

    @property
    def installed(self) -> bool:
        """Whether the solver's module can be imported (and qpsolvers, for the QP family)."""
        needed = [self.module, *{"qp": ["qpsolvers"], "cvxpy": ["cvxpy"]}.get(self.family, [])]
        return all(importlib.util.find_spec(name) is not None for name in needed)

    @property
    def install_hint(self) -> str:
        """The command that installs the missing piece."""
        return f"pip install {self.package}"


def _entries() -> dict[str, Backend]:
    entries = [
        Backend("cvxpy:clarabel", "cvxpy", "CLARABEL", "clarabel", "clarabel"),
        Backend("cvxpy:ecos", "cvxpy", "ECOS", "ecos", "ecos"),
        # SCS's defaults (1e-4) leave a relative cost error of 4e-5 on the paper problem;
        # 1e-8 agrees with the interior-point solvers to 2e-9.
        Backend(
            "cvxpy:scs",
            "cvxpy",
            "SCS",
            "scs",
            "scs",
            {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iters": 200_000},
        ),
        Backend("qp:piqp", "qp", "piqp", "piqp", "piqp"),
        # Defaults stop OSQP at 4000 iterations, inaccurate; its polish step fails on this
        # degenerate problem (many mu at their bound), so accuracy must come from ADMM itself:
        # 1e-7 takes about 38k iterations on the paper problem.
        Backend(
            "qp:osqp",
            "qp",
            "osqp",
            "osqp",
            "osqp",
            {"eps_abs": 1e-7, "eps_rel": 1e-7, "polish": True, "max_iter": 200_000},
        ),
        # qpsolvers' ProxQP default leaves a relative cost error of 3e-4 while reporting success.
        Backend("qp:proxqp", "qp", "proxqp", "proxsuite", "proxsuite", {"eps_abs": 1e-9}),
        Backend("qp:highs", "qp", "highs", "highspy", "highspy", {"output_flag": False}),
        Backend("qp:daqp", "qp", "daqp", "daqp", "daqp"),
        Backend("qp:clarabel", "qp", "clarabel", "clarabel", "clarabel"),
        Backend("nlp:ipopt", "nlp", "ipopt", "casadi", "casadi"),
    ]
    return {b.name: b for b in entries}


#: Every backend rgocp knows, installed or not.
BACKENDS: dict[str, Backend] = _entries()


def available_backends(family: str | None = None) -> list[str]:
    """Names of the installed backends (of one family if given), in registry order."""
    return [
        name
        for name, b in BACKENDS.items()
        if b.installed and (family is None or b.family == family)
    ]


def missing_backends() -> dict[str, str]:
    """Backends that are not installed, each with the command that installs it."""
    return {name: b.install_hint for name, b in BACKENDS.items() if not b.installed}


def get_backend(name: object) -> Backend:
    """The installed backend called ``name``.

    Raises
    ------
    InvalidInputError
        For a name rgocp does not know.
    SolverNotAvailableError
        For a known backend that is not installed (the message says how to install it).
    """
    if not isinstance(name, str) or name.lower() not in BACKENDS:
        raise InvalidInputError(
            f"Expected `backend` to be one of {', '.join(BACKENDS)}, got {name!r}."
        )
    backend = BACKENDS[name.lower()]
    if not backend.installed:
        raise SolverNotAvailableError(
            f"Backend {backend.name!r} needs the {backend.module!r} module: {backend.install_hint}."
        )
    return backend


class Answer(NamedTuple):
    """The raw point a backend returned (before any clipping or normalisation)."""

    u: np.ndarray
    x: np.ndarray
    R: float
    mu: np.ndarray


class BackendSolver:
    """A convex RG-OCP built once for one backend; :meth:`solve` may move the target.

    Parameters
    ----------
    problem : RGOCP
    backend : str
        A name of :data:`BACKENDS`.
    **settings
        Override the backend's default settings.

    Attributes
    ----------
    answer : Answer or None
        The raw point of the last solve, for :func:`residuals`.
    solver_ms : float
        The solver's own time in the last solve (setup and solve), ms; NaN when unknown.
    solver_iterations : int or None
        The solver's iterations in the last solve, when it reports them.
    build_ms : float
        Time to build the program, ms.
    """

    def __init__(self, problem: RGOCP, backend: str = DEFAULT_BACKEND, **settings: Any) -> None:
        self.backend = get_backend(backend)
        self.problem = problem
        options = {**self.backend.settings, **settings}
        start = perf_counter()
        if self.backend.family == "qp":
            from .qp import QPRGOCP

            self._impl: Any = QPRGOCP(problem, self.backend.solver, **options)
        elif self.backend.family == "nlp":
            self._impl = _NLP(problem, **options)
        else:
            from .convex import ConvexRGOCP

            self._impl = ConvexRGOCP(problem, self.backend.solver, **options)
        self.build_ms = 1e3 * (perf_counter() - start)
        self.answer: Answer | None = None
        self.solver_ms = float("nan")
        self.solver_iterations: int | None = None
        self._solves = 0

    def solve(
        self,
        target_vertices: object = None,
        nominal_endpoint: object = None,
        x0: object = None,
    ) -> RGOCPResult:
        """Solve (optionally with a moved target or initial state); never raises on failure.

        Returns
        -------
        RGOCPResult
            ``backend`` is the registry name; ``timings_ms`` holds ``build`` (first solve only),
            ``solve``, ``total`` and ``solver``.
        """
        start = perf_counter()
        result = self._impl.solve(target_vertices, nominal_endpoint, x0)
        elapsed = 1e3 * (perf_counter() - start)
        build = self.build_ms if self._solves == 0 else 0.0
        self._solves += 1
        if self.backend.family in ("qp", "nlp"):
            raw = self._impl.answer
            self.solver_ms = self._impl.solver_ms
            self.solver_iterations = self._impl.solver_iterations
        else:
            raw = _cvxpy_answer(self._impl) if result.status in ("solved", "inaccurate") else None
            stats = self._impl.cvxpy_problem.solver_stats
            seconds = [t for t in (stats.setup_time, stats.solve_time) if t is not None]
            self.solver_ms = 1e3 * sum(seconds) if stats and seconds else float("nan")
            self.solver_iterations = stats.num_iters if stats else None
        self.answer = None if raw is None else Answer(*raw)
        timings = {
            "build": build,
            "solve": elapsed,
            "total": build + elapsed,
            "solver": self.solver_ms,
        }
        return dataclasses.replace(result, backend=self.backend.name, timings_ms=timings)


class _NLP:
    """The IPOPT baseline behind the interface of :class:`BackendSolver` (built at each solve).

    CasADi builds its graph inside :func:`~rgocp.ocp.nlp.solve_nlp`, so the baseline's build
    time is in its ``solve`` time, and ``solver_ms`` is IPOPT's own time.
    """

    def __init__(self, problem: RGOCP, **options: Any) -> None:
        from .nlp import check_nlp_problem

        check_nlp_problem(problem)
        self.problem = problem
        self.options = options
        self.answer: tuple[np.ndarray, np.ndarray, float, np.ndarray] | None = None
        self.solver_ms = float("nan")
        self.solver_iterations: int | None = None

    def solve(self, target_vertices: object, nominal_endpoint: object, x0: object) -> RGOCPResult:
        from .nlp import solve_nlp

        changes = {
            "target_vertices": target_vertices,
            "nominal_endpoint": nominal_endpoint,
            "x0": x0,
        }
        problem = dataclasses.replace(
            self.problem, **{k: v for k, v in changes.items() if v is not None}
        )
        out = solve_nlp(problem, whole_set=True, **self.options)
        self.solver_ms = 1e3 * out["solve_s"]
        self.solver_iterations = out["iterations"]
        reason = str(out.get("return_status", ""))
        if out["status"] not in ("solved", "inaccurate"):
            self.answer = None
            return RGOCPResult.unsolved(
                problem,
                out["status"],
                reason,
                "nlp",
                "nlp:ipopt",
                iterations=int(out["iterations"] or 0),
            )
        u, R = np.asarray(out["u"]), float(out["R_delta"])
        Lambda, x = np.asarray(out["Lambda"]), np.asarray(out["x_nominal"])
        self.answer = (u, x, R, R * Lambda)
        return RGOCPResult(
            status=out["status"],
            reason=reason,
            u_nominal=u,
            x_nominal=x,
            R_delta=R,
            Lambda=Lambda,
            directions=problem.directions,
            rollouts=_rollouts(problem, u, R),
            cost=float(out["cost"]),
            method="nlp",
            backend="nlp:ipopt",
            iterations=int(out["iterations"] or 0),
        )


def _rollouts(problem: RGOCP, u: np.ndarray, R: float) -> np.ndarray:
    """Trajectories of the sampled controls ``u + R s_j``, shape (M, N+1, n)."""
    S = problem.directions
    x0 = np.broadcast_to(problem.x0, (len(S), len(problem.x0)))
    return problem.dynamics.rollout(x0, u[None] + R * S[:, None, :], problem.dt)


def _cvxpy_answer(impl: Any) -> tuple[np.ndarray, np.ndarray, float, np.ndarray | None] | None:
    mu = getattr(impl.containment, "mu", None)  # the sampled form's coefficients only
    values = (impl.u.value, impl.x.value, impl.radius.value)
    if any(v is None for v in values) or (mu is not None and mu.value is None):
        return None
    u, x, R = values
    return np.asarray(u), np.asarray(x), float(R), None if mu is None else np.asarray(mu.value)


def make_solver(problem: RGOCP, backend: str = DEFAULT_BACKEND, **settings: Any) -> BackendSolver:
    """Build the convex RG-OCP for ``backend`` once (see :class:`BackendSolver`)."""
    return BackendSolver(problem, backend, **settings)


def solve_with(problem: RGOCP, backend: str = DEFAULT_BACKEND, **settings: Any) -> RGOCPResult:
    """Build and solve the convex RG-OCP with ``backend``; an :class:`RGOCPResult`."""
    return BackendSolver(problem, backend, **settings).solve()


@dataclass(frozen=True)
class Residuals:
    """Constraint violations of an answer, recomputed from ``(u, R, mu)``.

    Attributes
    ----------
    items : dict of str to float
        Largest violation (>= 0) per constraint family, in the constraint's units (N for
        controls, m/s for velocities, m for positions): ``control``, ``velocity``, ``state``,
        ``endpoint``, ``containment`` (``|y_i - P x_N - sum_j mu_ij P G_N s_j|``), ``sum``
        (``|sum_j mu_ij - R|``), ``sign`` (negative ``mu`` or ``R``), ``obstacles``, and
        ``trajectory`` (the returned states against the rollout of ``u``) when states are given.
    """

    items: dict[str, float]

    @property
    def max(self) -> float:
        """The largest violation."""
        return max(self.items.values())

    @property
    def worst(self) -> str:
        """The family of the largest violation."""
        return max(self.items, key=self.items.__getitem__)


def residuals(
    problem: RGOCP,
    u: object,
    R: float,
    mu: object,
    x: object = None,
) -> Residuals:
    """Violations of every constraint of the convex RG-OCP at ``(u, R, mu)``.

    Independent of any solver's status and of the formulation it solved: the nominal trajectory
    is rolled out from ``x0`` through ``x_{k+1} = A_d x_k + B_d u_k``, the worst case of each
    limit over the whole control set is the dual-norm bound ``c.x_k + R |G_k^T c|_2``, and the
    containment is checked in its lifted form (``mu = R Lambda``) for the sampled form, and by
    its exact re-check (:meth:`~rgocp.ocp.containment.Containment.check`, in units of ``R``)
    for the others, whose answers carry no ``mu``.

    Parameters
    ----------
    problem : RGOCP
        With linear dynamics.
    u : array_like, shape (N, m)
    R : float
    mu : array_like, shape (V, M), or None
        The sampled form's ``R Lambda``; None for the exact and facet forms.
    x : array_like, shape (N+1, n), optional
        The solver's states, compared with the rollout (``trajectory``).

    Returns
    -------
    Residuals
    """
    if not isinstance(problem, RGOCP) or not isinstance(problem.dynamics, LinearDynamics):
        raise InvalidInputError("Expected `problem` to be an RGOCP with LinearDynamics.")
    p = problem
    N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
    V, M = len(p.target_vertices), len(p.directions)
    u = np.asarray(u, dtype=float)
    sampled = p.containment == "sampled"
    mu = np.asarray(mu, dtype=float) if sampled else np.zeros((V, M))
    if u.shape != (N, m) or mu.shape != (V, M):
        raise InvalidInputError(
            f"Expected `u` of shape {(N, m)} and `mu` of shape {(V, M)}, got {u.shape} and "
            f"{mu.shape}."
        )
    R = float(R)
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(mu)) and np.isfinite(R)):
        return Residuals({"finite": float("inf")})
    Ad, Bd = p.dynamics.discretize(p.dt)
    traj = np.empty((N + 1, n))
    traj[0] = p.x0
    for k in range(N):
        traj[k + 1] = Ad @ traj[k] + Bd @ u[k]
    response = OffsetResponse(*discrete_model(p)[:2], p.offsets, p.offset_start)
    G = response.constant
    spread = response.spread()
    Rp = max(R, 0.0)

    def over(values: np.ndarray) -> float:
        return float(np.max(values, initial=0.0)) if values.size else 0.0

    out: dict[str, float] = {}
    if p.control_set == "box":
        out["control"] = over(np.abs(u) + Rp - p.u_max)
    else:
        out["control"] = over(np.linalg.norm(u, axis=1) + Rp - p.u_max)
    out["velocity"] = 0.0
    if p.v_max is not None:
        vel = np.asarray(p.dynamics.velocity_indices)
        out["velocity"] = over(np.abs(traj[:, vel]) + Rp * spread[:, vel] - p.v_max)
    state = [0.0]
    if p.state_upper is not None:
        state.append(over(traj + Rp * spread - p.state_upper))
    if p.state_lower is not None:
        state.append(over(p.state_lower - traj + Rp * spread))
    out["state"] = max(state)
    pos = np.asarray(p.position_indices)
    out["endpoint"] = over(np.abs(traj[N, pos] - p.nominal_endpoint) - p.delta_nom)
    if sampled:
        reach = p.directions @ G[N][pos].T
        out["containment"] = float(
            np.max(np.abs(p.target_vertices - traj[N, pos] - mu @ reach), initial=0.0)
        )
        out["sum"] = float(np.max(np.abs(mu.sum(axis=1) - R), initial=0.0))
    else:
        containment = make_containment(p, response.endpoint(pos))
        violation, _ = containment.check(p.target, traj[N, pos], Rp)
        out["containment"] = max(violation, 0.0) * max(Rp, 1.0)
    out["sign"] = max(over(-mu), max(-R, 0.0))
    obstacle = [0.0]
    if p.obstacles:
        semi_major = 0.5 * p.speed_bound() * p.dt
        for o in p.obstacles:
            centre = 0.5 * (traj[:-1, pos] + traj[1:, pos]) @ o.normal
            worst = response.interval_spread(o.normal, pos)
            obstacle.append(over(centre + Rp * worst + semi_major + o.offset))
    out["obstacles"] = max(obstacle)
    if x is not None:
        xs = np.asarray(x, dtype=float)
        out["trajectory"] = (
            float(np.max(np.abs(xs - traj))) if xs.shape == traj.shape else float("inf")
        )
    return Residuals(out)


def compare(problem: RGOCP, answer: Answer, best: Answer | None) -> tuple[float, float, float]:
    """Relative cost difference and largest control difference of ``answer`` against ``best``.

    Returns
    -------
    (cost, cost_diff, u_diff)
        The answer's cost ``sum (w_u u.u + w_R R^2) / 2`` recomputed from ``(u, R)``, its
        relative difference ``(cost - best) / max(|best|, 1e-12)`` (negative: lower than the
        best, which only an infeasible answer can be), and ``max |u - u_best|`` in control
        units (the optimum's ``u`` is unique: the cost is strictly convex in it). NaN without
        a best answer.
    """
    p = problem
    cost = p.cost(answer.u, answer.R)
    if best is None:
        return cost, float("nan"), float("nan")
    best_cost = p.cost(best.u, best.R)
    diff = (cost - best_cost) / max(abs(best_cost), 1e-12)
    return cost, float(diff), float(np.max(np.abs(answer.u - best.u)))
