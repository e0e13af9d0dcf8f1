r"""Backends of the convex RG-OCP: one naming scheme, their capabilities and options, as data.

Three families, named ``"<family>:<solver>"`` as in the table of ``rgocp bench``:

- ``cvxpy:*``, the conic program :class:`~rgocp.ocp.ConvexRGOCP` through cvxpy (Clarabel by
  default, ECOS, SCS): every convex RG-OCP (ball controls, obstacles).
- ``qp:*``, the sparse QP :class:`~rgocp.ocp.qp.QPRGOCP` through qpsolvers (PIQP, OSQP, ProxQP,
  HiGHS, DAQP, Clarabel): box controls without obstacles only.
- ``conic:clarabel``, the exact (second-order cone) containment written straight in
  Clarabel's form (:class:`~rgocp.ocp.conic.ConicRGOCP`): box controls without obstacles.
- ``nlp:ipopt``, the baseline: the paper's problem as one NLP in CasADi, solved by IPOPT
  (:func:`~rgocp.ocp.nlp.solve_nlp`), with rgocp's whole-set velocity limits so that its optimum
  is the convex one and its answer can be checked like the others.

These names are the ones :func:`rgocp.ocp.solve`, the solver objects, ``rgocp solve --solver``,
a scenario's ``solver.solver`` key and ``rgocp bench --backends`` take. A bare cvxpy name
(``"clarabel"``, ``"SCS"``) is an alias of its ``cvxpy:`` entry; :func:`get_backend` answers an
unknown name with the closest known ones. A backend whose package is missing is listed by
:func:`missing_backends` with the command that installs it; asking for it raises
:class:`~rgocp.errors.SolverNotAvailableError` with that hint. Nothing here imports a solver at
import time.

What a family can solve and how it is built lives in its :class:`Family` entry (capabilities as
data, read by :class:`BackendSolver` and :func:`rgocp.ocp.solve`, never an ``if family == ...``
chain); the names a solver accepts as options come from the solver's own settings object where
it has one (Clarabel's ``DefaultSettings``, PIQP's and ProxQP's ``Settings``, OSQP's
``OSQPSettings``, HiGHS' ``HighsOptions``, DAQP's signature) and from its documentation
otherwise (ECOS, SCS); IPOPT checks its own names when CasADi builds the solver.

:func:`~rgocp.ocp.residuals.residuals` recomputes an answer's constraint violations;
:func:`compare` measures an answer against the best one.
"""

from __future__ import annotations

import difflib
import importlib.util
import inspect
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from time import perf_counter
from typing import Any, NamedTuple

import numpy as np

from ..errors import InvalidInputError, SolverNotAvailableError
from .problem import RGOCP
from .residuals import Residuals, residuals
from .resolve import Resolvable
from .result import RGOCPResult

__all__ = [
    "BACKENDS",
    "DEFAULT_BACKEND",
    "FAMILIES",
    "Answer",
    "Backend",
    "BackendSolver",
    "Family",
    "Residuals",
    "available_backends",
    "check_options",
    "compare",
    "get_backend",
    "make_solver",
    "missing_backends",
    "residuals",
    "solve_with",
    "with_values",
]

#: The backend used when none is named.
DEFAULT_BACKEND = "cvxpy:clarabel"


def _check_cvxpy(problem: RGOCP) -> None:
    from ..dynamics import LinearDynamics

    if not isinstance(problem.dynamics, LinearDynamics):
        raise InvalidInputError(
            "Expected linear dynamics for the convex method, got "
            f"{type(problem.dynamics).__name__}: use method='scp'."
        )


def _build_cvxpy(problem: RGOCP, backend: Backend, options: Mapping[str, Any]) -> Any:
    from .convex import ConvexRGOCP

    return ConvexRGOCP(problem, backend.name, **options)


def _check_qp(problem: RGOCP) -> None:
    from .qp import check_qp_problem

    check_qp_problem(problem)


def _build_qp(problem: RGOCP, backend: Backend, options: Mapping[str, Any]) -> Any:
    from .qp import QPRGOCP

    return QPRGOCP(problem, backend.name, **options)


def _check_conic(problem: RGOCP) -> None:
    from .qp import check_qp_problem

    check_qp_problem(problem, conic=True)
    if problem.containment != "exact":
        raise InvalidInputError(
            "Expected `problem.containment` to be 'exact' for the conic path, got "
            f"{problem.containment!r}: use a qp backend (e.g. solver='qp:piqp') for it."
        )


def _build_conic(problem: RGOCP, backend: Backend, options: Mapping[str, Any]) -> Any:
    from .conic import ConicRGOCP

    return ConicRGOCP(problem, **options)


def _check_nlp(problem: RGOCP) -> None:
    from .nlp import check_nlp_problem

    check_nlp_problem(problem)


def _build_nlp(problem: RGOCP, backend: Backend, options: Mapping[str, Any]) -> Any:
    return _NLP(problem, **options)


@dataclass(frozen=True)
class Family:
    """One formulation of the convex RG-OCP, and what it can solve.

    Attributes
    ----------
    name : str
        The prefix of its backends' names.
    modules : tuple of str
        Modules it needs besides the solver's own.
    exact : bool
        Whether its optimum is the convex RG-OCP's (every family here: the NLP baseline is
        posed with rgocp's whole-set limits).
    check : callable
        ``check(problem)`` raises :class:`~rgocp.errors.InvalidInputError` naming what the
        formulation cannot take (ball controls and obstacles for the QP, ...).
    build : callable
        ``build(problem, backend, options)``: the solver object, with ``solve(target,
        nominal_endpoint, x0) -> RGOCPResult`` and, after a solve, ``solver_ms``,
        ``solver_iterations`` and (when it keeps one) ``answer``, the raw ``(u, x, R, mu)``.
    """

    name: str
    modules: tuple[str, ...]
    exact: bool
    check: Callable[[RGOCP], None]
    build: Callable[[RGOCP, Backend, Mapping[str, Any]], Any]

    def supports(self, problem: RGOCP) -> str | None:
        """None if the formulation takes ``problem``, else why not."""
        try:
            self.check(problem)
        except InvalidInputError as exc:
            return str(exc)
        return None


#: The formulations, by name.
FAMILIES: dict[str, Family] = {
    "cvxpy": Family("cvxpy", ("cvxpy",), True, _check_cvxpy, _build_cvxpy),
    "qp": Family("qp", ("qpsolvers",), True, _check_qp, _build_qp),
    "conic": Family("conic", (), True, _check_conic, _build_conic),
    "nlp": Family("nlp", (), True, _check_nlp, _build_nlp),
}


def _public(settings: object) -> frozenset[str]:
    return frozenset(a for a in dir(settings) if not a.startswith("_") and a != "default")


def _clarabel_options() -> frozenset[str]:
    import clarabel

    return _public(clarabel.DefaultSettings())


def _piqp_options() -> frozenset[str]:
    import piqp

    return _public(piqp.SparseSolver().settings)


def _osqp_options() -> frozenset[str]:
    import osqp

    try:
        names = _public(osqp.ext_builtin.OSQPSettings())
    except AttributeError:  # osqp < 1.0
        names = frozenset(
            "rho sigma max_iter eps_abs eps_rel eps_prim_inf eps_dual_inf alpha "
            "linsys_solver delta polish polish_refine_iter verbose scaled_termination "
            "check_termination warm_start scaling adaptive_rho adaptive_rho_interval "
            "adaptive_rho_tolerance adaptive_rho_fraction time_limit".split()
        )
    # Names osqp's setup also takes: its renamed ones and its own switches.
    return names | {"polish", "warm_start", "solver_type", "cg_preconditioner"}


def _proxqp_options() -> frozenset[str]:
    # The keywords of proxsuite.proxqp.sparse.solve, which qpsolvers forwards (its signature is
    # not introspectable), and qpsolvers' `backend` switch.
    return frozenset(
        "eps_abs eps_rel rho mu_eq mu_in verbose compute_preconditioner compute_timings "
        "max_iter initial_guess sparse_backend check_duality_gap eps_duality_gap_abs "
        "eps_duality_gap_rel primal_infeasibility_solving default_H_eigenvalue_estimate "
        "backend".split()
    )


def _highs_options() -> frozenset[str]:
    import highspy

    return _public(highspy.HighsOptions())


def _daqp_options() -> frozenset[str]:
    import daqp

    data = {"H", "f", "A", "bupper", "blower", "sense", "break_points", "is_avi"}
    data |= {"primal_start", "dual_start"}
    return frozenset(inspect.signature(daqp.solve).parameters) - data


def _ecos_options() -> frozenset[str]:
    return frozenset(
        "max_iters abstol reltol feastol abstol_inacc reltol_inacc feastol_inacc".split()
    )


def _scs_options() -> frozenset[str]:
    return frozenset(
        "max_iters eps_abs eps_rel eps_infeas alpha rho_x scale adaptive_scale normalize "
        "acceleration_lookback acceleration_interval time_limit_secs warm_start "
        "write_data_filename log_csv_filename".split()
    )


@dataclass(frozen=True)
class Backend:
    """One solver behind one formulation.

    Attributes
    ----------
    name : str
        ``"cvxpy:<solver>"``, ``"qp:<solver>"`` or ``"nlp:ipopt"``.
    family : {"cvxpy", "qp", "conic", "nlp"}
        A key of :data:`FAMILIES`.
    solver : str
        The solver's name in cvxpy (upper case), in qpsolvers, or "ipopt".
    module : str
        The Python module that must be importable.
    package : str
        The pip package that provides it.
    settings : mapping
        Defaults passed to the solver, overridden by the caller's options. They are what
        the benchmark measures; see each entry for why.
    option_names : callable or None
        Returns the option names the solver takes; None when the solver checks them itself
        up front (IPOPT, through CasADi).
    """

    name: str
    family: str
    solver: str
    module: str
    package: str
    settings: Mapping[str, Any] = field(default_factory=dict)
    option_names: Callable[[], Collection[str]] | None = None

    @property
    def formulation(self) -> Family:
        """Its :class:`Family`."""
        return FAMILIES[self.family]

    @property
    def installed(self) -> bool:
        """Whether the solver's module can be imported (and its family's modules)."""
        needed = [self.module, *self.formulation.modules]
        return all(importlib.util.find_spec(name) is not None for name in needed)

    @property
    def install_hint(self) -> str:
        """The command that installs the missing piece."""
        return f"pip install {self.package}"


def _entries() -> dict[str, Backend]:
    entries = [
        Backend(
            "cvxpy:clarabel",
            "cvxpy",
            "CLARABEL",
            "clarabel",
            "clarabel",
            option_names=_clarabel_options,
        ),
        Backend("cvxpy:ecos", "cvxpy", "ECOS", "ecos", "ecos", option_names=_ecos_options),
        # SCS's defaults (1e-4) leave a relative cost error of 4e-5 on the paper problem;
        # 1e-8 agrees with the interior-point solvers to 2e-9.
        Backend(
            "cvxpy:scs",
            "cvxpy",
            "SCS",
            "scs",
            "scs",
            {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iters": 200_000},
            _scs_options,
        ),
        Backend("qp:piqp", "qp", "piqp", "piqp", "piqp", option_names=_piqp_options),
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
            _osqp_options,
        ),
        # qpsolvers' ProxQP default leaves a relative cost error of 3e-4 while reporting success.
        Backend(
            "qp:proxqp",
            "qp",
            "proxqp",
            "proxsuite",
            "proxsuite",
            {"eps_abs": 1e-9},
            _proxqp_options,
        ),
        Backend(
            "qp:highs", "qp", "highs", "highspy", "highspy", {"output_flag": False}, _highs_options
        ),
        Backend("qp:daqp", "qp", "daqp", "daqp", "daqp", option_names=_daqp_options),
        Backend(
            "qp:clarabel", "qp", "clarabel", "clarabel", "clarabel", option_names=_clarabel_options
        ),
        # The exact containment's cones straight to Clarabel (rgocp.ocp.conic), no cvxpy.
        Backend(
            "conic:clarabel",
            "conic",
            "clarabel",
            "clarabel",
            "clarabel",
            option_names=_clarabel_options,
        ),
        Backend("nlp:ipopt", "nlp", "ipopt", "casadi", "casadi"),
    ]
    return {b.name: b for b in entries}


#: Every backend rgocp knows, installed or not.
BACKENDS: dict[str, Backend] = _entries()

#: Bare cvxpy solver names, aliases of their ``cvxpy:`` entry.
_ALIASES = {b.solver.lower(): b.name for b in BACKENDS.values() if b.family == "cvxpy"}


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


def get_backend(name: object, argument: str = "solver") -> Backend:
    """The installed backend called ``name`` (a registry name, or a bare cvxpy name).

    Parameters
    ----------
    name : str
        ``"qp:piqp"``, ``"cvxpy:clarabel"``, ``"nlp:ipopt"``, ... (any case), or a bare cvxpy
        solver name of the registry (``"clarabel"``, ``"SCS"``), an alias of ``"cvxpy:<name>"``.
    argument : str
        The argument's name in error messages.

    Raises
    ------
    InvalidInputError
        For a name rgocp does not know; the message names the closest known ones.
    SolverNotAvailableError
        For a known backend that is not installed (the message says how to install it).
    """
    key = name.strip().lower() if isinstance(name, str) else None
    key = _ALIASES.get(key, key) if key is not None else None
    if key not in BACKENDS:
        known = [*BACKENDS, *_ALIASES]
        close = difflib.get_close_matches(key or "", known, n=3, cutoff=0.5)
        # A bare name of another family's solver ("piqp") is closest to its registry name.
        close += [n for n in BACKENDS if key and n.split(":")[1] == key and n not in close]
        hint = f" Did you mean {', '.join(map(repr, close))}?" if close else ""
        raise InvalidInputError(
            f"Expected `{argument}` to be one of {', '.join(BACKENDS)} (or a bare cvxpy name: "
            f"{', '.join(_ALIASES)}), got {name!r}.{hint}"
        )
    backend = BACKENDS[key]
    if not backend.installed:
        raise SolverNotAvailableError(
            f"Backend {backend.name!r} needs the {backend.module!r} module: {backend.install_hint}."
        )
    return backend


def check_options(backend: Backend, options: Mapping[str, Any] | None) -> dict[str, Any]:
    """The backend's default settings overridden by ``options``, every name checked.

    Raises
    ------
    InvalidInputError
        For an option the solver does not take, naming it, the closest valid names and all
        of them; for IPOPT, the name CasADi reports.
    """
    options = {} if options is None else options
    if not isinstance(options, Mapping) or not all(isinstance(k, str) for k in options):
        raise InvalidInputError(
            f"Expected the options of {backend.name} to be a mapping of names to values, got "
            f"{options!r}."
        )
    if "callback" in options:
        raise InvalidInputError(
            f"`callback` is not an option of {backend.name}: a convex solve is one step; "
            "a callback is called per iteration by method='scp' only."
        )
    if backend.option_names is None:
        if backend.name == "nlp:ipopt":
            _check_ipopt_options(options)
        return {**backend.settings, **options}
    valid = sorted(backend.option_names())
    unknown = [key for key in options if key not in valid]
    if unknown:
        close = difflib.get_close_matches(unknown[0], valid, n=3)
        hint = f" Did you mean {', '.join(f'`{c}`' for c in close)}?" if close else ""
        raise InvalidInputError(
            f"Unknown option `{unknown[0]}` for {backend.name}.{hint} Valid options: "
            f"{', '.join(valid)}."
        )
    return {**backend.settings, **options}


#: Options of the IPOPT baseline that are not IPOPT's.
_NLP_OWN = ("initial_radius",)


def _check_ipopt_options(options: Mapping[str, Any]) -> None:
    """Build a one-variable IPOPT solver with ``options``: CasADi rejects an unknown name."""
    import casadi as ca

    ipopt = {k: v for k, v in options.items() if k not in _NLP_OWN}
    if not ipopt:
        return
    x = ca.SX.sym("x")
    try:
        ca.nlpsol("check", "ipopt", {"x": x, "f": x**2}, {"ipopt": ipopt, "print_time": False})
    except RuntimeError as exc:
        message = str(exc).strip().splitlines()[-1].split(": ", 1)[-1]
        raise InvalidInputError(
            f"Invalid option for nlp:ipopt: {message} (IPOPT's options: "
            "https://coin-or.github.io/Ipopt/OPTIONS.html; rgocp's own: initial_radius)."
        ) from exc


def with_values(problem: RGOCP, target: Any, nominal_endpoint: Any, x0: Any) -> RGOCP:
    """``problem`` with the checked values of a re-solve (None keeps the problem's own).

    A solver object built once keeps its problem; the result of a re-solve is built and
    re-checked against this one, the problem that was actually solved.
    """
    changes = {"target": target, "nominal_endpoint": nominal_endpoint, "x0": x0}
    changes = {k: v for k, v in changes.items() if v is not None}
    return problem.replace(**changes) if changes else problem


class Answer(NamedTuple):
    """The raw point a backend returned (before any clipping or normalisation).

    ``mu`` is the sampled containment's ``R Lambda``; None for the exact and facet forms.
    """

    u: np.ndarray
    x: np.ndarray
    R: float
    mu: np.ndarray | None


class BackendSolver(Resolvable):
    """A convex RG-OCP built once for one backend; :meth:`solve` may move the target.

    Parameters
    ----------
    problem : RGOCP
    backend : str
        A name of :data:`BACKENDS` (or a bare cvxpy alias).
    **settings
        Solver options over the backend's defaults, checked by :func:`check_options`.

    Attributes
    ----------
    answer : Answer or None
        The raw point of the last solve, for :func:`residuals`; None after a solve that found
        none.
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
        family = self.backend.formulation
        family.check(problem)
        options = check_options(self.backend, settings)
        start = perf_counter()
        self._impl = family.build(problem, self.backend, options)
        self.build_ms = 1e3 * (perf_counter() - start)
        self.answer: Answer | None = None
        self.solver_ms = float("nan")
        self.solver_iterations: int | None = None

    def _solve(
        self, target: object, nominal_endpoint: np.ndarray | None, x0: np.ndarray | None
    ) -> RGOCPResult:
        """See :meth:`Resolvable.solve`. ``backend`` is the registry name; ``timings_ms``
        holds ``build`` (first solve only), ``solve``, ``total`` and ``solver``, as the solver
        object measured them."""
        result = self._impl.solve(target, nominal_endpoint, x0)
        # Read after every solve, whatever its outcome, so nothing of an earlier solve survives.
        # (The conic path keeps no raw point: its answer is re-checked exactly inside.)
        raw = getattr(self._impl, "answer", None)
        self.answer = None if raw is None else Answer(*raw)
        self.solver_ms = self._impl.solver_ms
        self.solver_iterations = self._impl.solver_iterations
        return result


class _NLP:
    """The IPOPT baseline behind the interface of :class:`BackendSolver` (built at each solve).

    CasADi builds its graph inside :func:`~rgocp.ocp.nlp.solve_nlp`, so the baseline's build
    time is in its ``solve`` time, and ``solver_ms`` is IPOPT's own time.
    """

    def __init__(self, problem: RGOCP, **options: Any) -> None:
        self.problem = problem
        self.options = options
        self.answer: tuple[np.ndarray, np.ndarray, float, np.ndarray] | None = None
        self.solver_ms = float("nan")
        self.solver_iterations: int | None = None

    def solve(self, target_vertices: object, nominal_endpoint: object, x0: object) -> RGOCPResult:
        from .assemble import Certifier, RawAnswer, assemble
        from .nlp import solve_nlp
        from .result import normalise_rows, timings

        # Values persist to the next solve, as in the programs built once.
        self.problem = problem = with_values(
            self.problem, *self.problem.checked_update(target_vertices, nominal_endpoint, x0)
        )
        start = perf_counter()
        out = solve_nlp(problem, whole_set=True, **self.options)
        elapsed = perf_counter() - start
        self.solver_ms = 1e3 * out["solve_s"]
        self.solver_iterations = out["iterations"]
        answer = None
        if out["u"] is not None:
            R = float(out["R_delta"])
            answer = (np.asarray(out["u"]), np.asarray(out["x_nominal"]), R, R * out["Lambda"])
        self.answer = answer if out["status"].value in ("solved", "inaccurate") else None
        reason = f"IPOPT: {out['return_status']}"
        if out["status"].value == "infeasible":
            from .convex import diagnose

            reason = f"{diagnose(problem)} ({reason})"
        raw = RawAnswer(
            status=out["status"],
            message=reason,
            u=None if answer is None else answer[0],
            R=float("nan") if answer is None else answer[2],
            Lambda=None if answer is None else normalise_rows(out["Lambda"]),
            method="nlp",
            backend="nlp:ipopt",
            iterations=max(int(out["iterations"]), 0),
            timings_ms=timings(0.0, elapsed, out["solve_s"]),
        )
        return assemble(raw, Certifier(problem))


def make_solver(problem: RGOCP, backend: str = DEFAULT_BACKEND, **settings: Any) -> BackendSolver:
    """Build the convex RG-OCP for ``backend`` once (see :class:`BackendSolver`)."""
    return BackendSolver(problem, backend, **settings)


def solve_with(problem: RGOCP, backend: str = DEFAULT_BACKEND, **settings: Any) -> RGOCPResult:
    """Build and solve the convex RG-OCP with ``backend``; an :class:`RGOCPResult`."""
    return BackendSolver(problem, backend, **settings).solve()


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
