r"""The registry of the convex RG-OCP's backends: names, capabilities and options, as data.

Every backend is named ``"<family>:<solver>"`` (the names of ``rgocp bench``, of
:func:`rgocp.ocp.solve`, of ``rgocp solve --solver`` and of a scenario's ``solver.solver``),
and its entry says what it needs (modules, the pip package), what its family can take (as data,
:class:`Family`, matched against the problem by :meth:`Family.supports`) and which options its
solver accepts (read from the solver's settings object or signature where it has one, from its
documentation otherwise; IPOPT checks its own names when CasADi builds the solver).

This module imports no formulation and no solver at import time: the formulations
(:mod:`~rgocp.ocp.convex`, :mod:`~rgocp.ocp.qp`, :mod:`~rgocp.ocp.conic`, :mod:`~rgocp.ocp.nlp`)
may use it, and :mod:`~rgocp.ocp.solve`, which builds them, sits above both.
"""

from __future__ import annotations

import difflib
import importlib.util
import inspect
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from typing import Any

from ..errors import InvalidInputError, SolverNotAvailableError

__all__ = [
    "BACKENDS",
    "DEFAULT_BACKEND",
    "FAMILIES",
    "Backend",
    "Family",
    "as_options",
    "available_backends",
    "check_options",
    "get_backend",
    "lookup_backend",
    "missing_backends",
]

#: The backend used when none is named.
DEFAULT_BACKEND = "cvxpy:clarabel"

#: What to use instead, for a problem a structured family cannot take.
_CONIC_HINT = "use a cvxpy backend (e.g. solver='cvxpy:clarabel'), which solves the conic program"


def dynamics_kind(dynamics: object) -> str:
    """``"linear"``, ``"drag"`` (:class:`~rgocp.dynamics.QuadraticDrag`) or ``"nonlinear"``."""
    from ..dynamics import LinearDynamics, QuadraticDrag

    if isinstance(dynamics, LinearDynamics):
        return "linear"
    return "drag" if isinstance(dynamics, QuadraticDrag) else "nonlinear"


#: Modules found importable, kept for the process (every build asks, and ``find_spec`` searches
#: the path for one not imported); a missing one is looked for again.
_FOUND: set[str] = set()


@dataclass(frozen=True)
class Family:
    """One formulation of the convex RG-OCP, and what it can take, as data.

    Attributes
    ----------
    name : str
        The prefix of its backends' names.
    modules : tuple of str
        Modules it needs besides the solver's own.
    dynamics : tuple of str
        The kinds of :func:`dynamics_kind` it can pose.
    control_sets, containments : tuple of str
        The problem's ``control_set`` and ``containment`` values it takes.
    obstacles, state_limits : bool
        Whether it takes obstacles, and state bounds.
    why : mapping of str to str
        Per feature, why it cannot and what to use instead.
    """

    name: str
    modules: tuple[str, ...]
    dynamics: tuple[str, ...] = ("linear",)
    control_sets: tuple[str, ...] = ("box", "ball")
    containments: tuple[str, ...] = ("exact", "facets", "sampled")
    obstacles: bool = True
    state_limits: bool = True
    why: Mapping[str, str] = field(default_factory=dict)

    def supports(self, problem: Any, *, affine_model: bool = False) -> str | None:
        """None if the family takes ``problem``, else why not (the first feature it lacks).

        ``affine_model``: the program is posed on a given affine model, so the problem's own
        dynamics are not asked about.
        """
        p = problem
        kind = dynamics_kind(p.dynamics)
        found = []
        if kind not in self.dynamics and not affine_model:
            allowed = " or ".join(self.dynamics)
            found.append(("dynamics", f"{allowed} dynamics", type(p.dynamics).__name__))
        if p.control_set not in self.control_sets:
            found.append(("control_set", _words(self.control_sets), repr(p.control_set)))
        if not self.obstacles and p.obstacles:
            found.append(("obstacles", "empty", f"{len(p.obstacles)} obstacle(s)"))
        if not self.state_limits and (p.state_lower is not None or p.state_upper is not None):
            found.append(("state_upper", "None (and `state_lower`)", "state limits"))
        if p.containment not in self.containments:
            asked = "'auto' (posed as facets)" if p.auto_containment else repr(p.containment)
            found.append(("containment", _words(self.containments), asked))
        if not found:
            return None
        key, expected, got = found[0]
        reason = self.why.get(key, _WHY.get(key, ""))
        return (
            f"Expected `problem.{key}` to be {expected} for the {self.name} backends, got {got}"
            + (f": {reason}." if reason else ".")
        )

    def require(self, problem: Any, *, affine_model: bool = False, backend: str = "") -> None:
        """Raise :class:`~rgocp.errors.InvalidInputError` unless ``problem`` is an RGOCP that
        the family takes (the reason of :meth:`supports`, after the ``backend``'s name)."""
        from .problem import RGOCP

        if not isinstance(problem, RGOCP):
            raise InvalidInputError(
                f"Expected `problem` to be an RGOCP, got {type(problem).__name__}."
            )
        why = self.supports(problem, affine_model=affine_model)
        if why is not None:
            raise InvalidInputError(
                f"Backend {backend} cannot take this problem: {why}" if backend else why
            )


def _words(values: tuple[str, ...]) -> str:
    return " or ".join(repr(v) for v in values)


#: Why a family cannot take a feature, unless it says otherwise.
_WHY = {"dynamics": "nonlinear dynamics need method='scp'"}

#: The formulations, by name.
FAMILIES: dict[str, Family] = {
    "cvxpy": Family("cvxpy", ("cvxpy",)),
    "qp": Family(
        "qp",
        ("qpsolvers",),
        control_sets=("box",),
        containments=("facets", "sampled"),
        obstacles=False,
        why={
            "control_set": f"a ball control set is a second-order cone; {_CONIC_HINT}",
            "obstacles": f"their RTC rows hold norms; {_CONIC_HINT}",
            "containment": (
                f"the exact containment is a second-order cone; {_CONIC_HINT}, or "
                "solver='conic:clarabel', or containment='facets' (within 2 % of it with 256 "
                "directions)"
            ),
        },
    ),
    "conic": Family(
        "conic",
        (),
        control_sets=("box",),
        containments=("exact",),
        obstacles=False,
        why={
            "control_set": _CONIC_HINT,
            "obstacles": _CONIC_HINT,
            "containment": "use a qp backend (e.g. solver='qp:piqp') for it",
        },
    ),
    "nlp": Family(
        "nlp",
        (),
        dynamics=("linear", "drag"),
        control_sets=("box",),
        containments=("sampled",),
        obstacles=False,
        state_limits=False,
        why={
            "dynamics": "a bare callable has no symbolic form for the paper's NLP",
            "control_set": "the paper's problem has box controls",
            "obstacles": "the paper's problem has none",
            "state_upper": "the paper's problem has none",
            "containment": (
                "the NLP poses the paper's convex combinations of sampled endpoints; set "
                "containment='sampled' (scenario key chaser.containment)"
            ),
        },
    ),
}


def _public(module: str, settings: Callable[[Any], object]) -> Callable[[], frozenset[str]]:
    """What reads the public names of ``settings(module)``, the solver's settings object."""

    def names() -> frozenset[str]:
        found = dir(settings(importlib.import_module(module)))
        return frozenset(a for a in found if not a.startswith("_") and a != "default")

    return names


_clarabel_options = _public("clarabel", lambda clarabel: clarabel.DefaultSettings())


def _osqp_options() -> frozenset[str]:
    try:
        names = _public("osqp", lambda osqp: osqp.ext_builtin.OSQPSettings())()
    except AttributeError:  # osqp < 1.0
        names = frozenset(
            "rho sigma max_iter eps_abs eps_rel eps_prim_inf eps_dual_inf alpha "
            "linsys_solver delta polish polish_refine_iter verbose scaled_termination "
            "check_termination warm_start scaling adaptive_rho adaptive_rho_interval "
            "adaptive_rho_tolerance adaptive_rho_fraction time_limit".split()
        )
    # Names osqp's setup also takes: its renamed ones and its own switches.
    return names | {"polish", "warm_start", "solver_type", "cg_preconditioner"}


#: The keywords of proxsuite.proxqp.sparse.solve, which qpsolvers forwards (its signature is not
#: introspectable), and qpsolvers' `backend` switch.
_PROXQP_OPTIONS = frozenset(
    "eps_abs eps_rel rho mu_eq mu_in verbose compute_preconditioner compute_timings "
    "max_iter initial_guess sparse_backend check_duality_gap eps_duality_gap_abs "
    "eps_duality_gap_rel primal_infeasibility_solving default_H_eigenvalue_estimate "
    "backend".split()
)


def _daqp_options() -> frozenset[str]:
    import daqp

    data = {"H", "f", "A", "bupper", "blower", "sense", "break_points", "is_avi"}
    data |= {"primal_start", "dual_start"}
    return frozenset(inspect.signature(daqp.solve).parameters) - data


#: ECOS' and SCS' options, from their documentation (neither has a settings object).
_ECOS_OPTIONS = frozenset(
    "max_iters abstol reltol feastol abstol_inacc reltol_inacc feastol_inacc".split()
)
_SCS_OPTIONS = frozenset(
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
    option_names : callable, collection or None
        The option names the solver takes (or what returns them, read from the solver's
        settings); None when the solver checks them itself up front (IPOPT, through CasADi).
    """

    name: str
    family: str
    solver: str
    module: str
    package: str
    settings: Mapping[str, Any] = field(default_factory=dict)
    option_names: Callable[[], Collection[str]] | Collection[str] | None = None

    @property
    def formulation(self) -> Family:
        """Its :class:`Family`."""
        return FAMILIES[self.family]

    @property
    def installed(self) -> bool:
        """Whether the solver's module can be imported (and its family's modules)."""
        needed = [self.module, *self.formulation.modules]
        _FOUND.update(n for n in needed if n not in _FOUND and importlib.util.find_spec(n))
        return all(name in _FOUND for name in needed)

    @property
    def install_hint(self) -> str:
        """The command that installs the missing piece."""
        return f"pip install {self.package}"


def _entry(
    name: str, module: str | None = None, *, options: Any = None, **settings: Any
) -> Backend:
    """The backend ``"<family>:<solver>"``: the solver's name is cvxpy's upper case in the cvxpy
    family, its module (``module``, default the solver's name) is also its pip package."""
    family, solver = name.split(":")
    module = module or solver
    solver = solver.upper() if family == "cvxpy" else solver
    return Backend(name, family, solver, module, module, settings, options)


#: Every backend rgocp knows, installed or not.
BACKENDS: dict[str, Backend] = {
    b.name: b
    for b in (
        _entry("cvxpy:clarabel", options=_clarabel_options),
        _entry("cvxpy:ecos", options=_ECOS_OPTIONS),
        # SCS's defaults (1e-4) leave a relative cost error of 4e-5 on the paper problem;
        # 1e-8 agrees with the interior-point solvers to 2e-9.
        _entry("cvxpy:scs", options=_SCS_OPTIONS, eps_abs=1e-8, eps_rel=1e-8, max_iters=200_000),
        _entry("qp:piqp", options=_public("piqp", lambda piqp: piqp.SparseSolver().settings)),
        # Defaults stop OSQP at 4000 iterations, inaccurate; its polish step fails on this
        # degenerate problem (many mu at their bound), so accuracy must come from ADMM itself:
        # 1e-7 takes about 38k iterations on the paper problem.
        _entry(
            "qp:osqp",
            options=_osqp_options,
            eps_abs=1e-7,
            eps_rel=1e-7,
            polish=True,
            max_iter=200_000,
        ),
        # qpsolvers' ProxQP default leaves a relative cost error of 3e-4 while reporting success.
        _entry("qp:proxqp", "proxsuite", options=_PROXQP_OPTIONS, eps_abs=1e-9),
        _entry(
            "qp:highs",
            "highspy",
            options=_public("highspy", lambda highspy: highspy.HighsOptions()),
            output_flag=False,
        ),
        _entry("qp:daqp", options=_daqp_options),
        _entry("qp:clarabel", options=_clarabel_options),
        # The exact containment's cones straight to Clarabel (rgocp.ocp.conic), no cvxpy.
        _entry("conic:clarabel", options=_clarabel_options),
        _entry("nlp:ipopt", "casadi"),
    )
}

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
    backend = lookup_backend(name, argument)
    if not backend.installed:
        raise SolverNotAvailableError(
            f"Backend {backend.name!r} needs the {backend.module!r} module: {backend.install_hint}."
        )
    return backend


def lookup_backend(name: object, argument: str = "solver") -> Backend:
    """The backend called ``name``, installed or not (see :func:`get_backend`)."""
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
    return BACKENDS[key]


def as_options(backend: Backend, options: Mapping[str, Any] | None) -> dict[str, Any]:
    """``options`` (None: none) as a dict of names to values, or an error saying why not."""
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
    return dict(options)


def check_options(backend: Backend, options: Mapping[str, Any] | None) -> dict[str, Any]:
    """The backend's default settings overridden by ``options``, every name checked.

    Raises
    ------
    InvalidInputError
        For an option the solver does not take, naming it, the closest valid names and all
        of them; for IPOPT, the name CasADi reports.
    """
    options = as_options(backend, options)
    names = backend.option_names
    if names is None:  # IPOPT's, which CasADi checks
        _check_ipopt_options(options)
    else:
        valid = sorted(names() if callable(names) else names)
        unknown = [key for key in options if key not in valid]
        if unknown:
            close = difflib.get_close_matches(unknown[0], valid, n=3)
            hint = f" Did you mean {', '.join(f'`{c}`' for c in close)}?" if close else ""
            raise InvalidInputError(
                f"Unknown option `{unknown[0]}` for {backend.name}.{hint} Valid options: "
                f"{', '.join(valid)}."
            )
    return {**backend.settings, **options}


def _check_ipopt_options(options: Mapping[str, Any]) -> None:
    """Build a one-variable IPOPT solver with ``options``: CasADi rejects an unknown name."""
    import casadi as ca

    if not options:
        return
    x = ca.SX.sym("x")
    try:
        ca.nlpsol("check", "ipopt", {"x": x, "f": x**2}, {"ipopt": options, "print_time": False})
    except RuntimeError as exc:
        message = str(exc).strip().splitlines()[-1].split(": ", 1)[-1]
        raise InvalidInputError(
            f"Invalid option for nlp:ipopt: {message} (IPOPT's options: "
            "https://coin-or.github.io/Ipopt/OPTIONS.html; rgocp's own: initial_radius)."
        ) from exc
