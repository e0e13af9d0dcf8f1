"""Settings of the sequential convex programming engine.

:class:`SCPSettings` gathers every number the SCvx loop reads (trust region, acceptance thresholds,
penalty weight, tolerances, iteration cap) and the convex solver's name and options. It validates
itself on construction, so a bad value fails before any subproblem is built.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.util
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ..checks import as_positive_float, as_positive_int
from ..errors import InvalidInputError, SolverNotAvailableError

__all__ = ["TRUST_REGION_KINDS", "SCPSettings", "check_solver"]

#: Trust-region kinds: hard infinity-norm ball, hard 2-norm ball, soft quadratic penalty.
TRUST_REGION_KINDS = ("inf", "2", "soft")


@functools.lru_cache(maxsize=1)
def _installed_solvers() -> tuple[str, ...]:
    """cvxpy's installed solvers, asked once: cvxpy probes every solver it knows on each ask
    (about 1.3 ms), and every :class:`SCPSettings` (each ``replace`` too) checks its solver."""
    import cvxpy as cp

    return tuple(cp.installed_solvers())


def check_solver(solver: object, name: str = "solver") -> str:
    """Return the upper-case name of an installed cvxpy solver or raise.

    Raises
    ------
    InvalidInputError
        When ``solver`` is not a string.
    SolverNotAvailableError
        When no installed cvxpy solver has that name.
    """
    if not isinstance(solver, str):
        raise InvalidInputError(f"Expected `{name}` to be a solver name (str), got {solver!r}.")
    upper = solver.upper()
    if upper == "CLARABEL" and importlib.util.find_spec("clarabel") is not None:
        # The default, and the direct subproblems' solver: cvxpy's interface to it needs only
        # the module, so asking cvxpy (0.5 s to import) would say nothing more.
        return upper
    installed = _installed_solvers()
    if upper not in installed:  # perhaps installed since the list was made: ask cvxpy again
        _installed_solvers.cache_clear()
        installed = _installed_solvers()
    if upper not in installed:
        raise SolverNotAvailableError(
            f"Expected `{name}` to be an installed cvxpy solver ({', '.join(installed)}), "
            f"got {solver!r}."
        )
    return upper


def _as_factor(value: object, name: str) -> float:
    number = as_positive_float(value, name)
    if number <= 1.0:
        raise InvalidInputError(f"Expected `{name}` to be a number > 1, got {value!r}.")
    return number


@dataclass(frozen=True)
class SCPSettings:
    """Validated settings of :class:`~rgocp.sequential.SCPSolver`.

    Parameters
    ----------
    trust_region : {"inf", "2", "soft"}
        Hard ball ``||z - z_ref||_inf <= r`` or ``||z - z_ref||_2 <= r`` on the trust-region
        variables, or the soft penalty ``trust_weight * ||z - z_ref||_2^2 / r^2`` added to the
        subproblem's objective (a step of length ``r`` costs ``trust_weight``).
    trust_radius : float
        Initial trust radius ``r``, in the units of the trust-region variables.
    min_trust_radius, max_trust_radius : float
        Bounds of the radius. A step rejected at the minimum radius ends the run (stalled).
    trust_weight : float
        Weight of the soft trust-region penalty (``trust_region="soft"`` only).
    shrink, grow : float
        Factors (> 1) by which the radius is divided or multiplied.
    rho0, rho1, rho2 : float
        Acceptance thresholds on the ratio of actual to predicted improvement, with
        ``0 <= rho0 < rho1 < rho2 <= 1``: reject and shrink below ``rho0``; accept and shrink below
        ``rho1``; accept and keep below ``rho2``; accept and grow above.
    penalty : float
        Weight ``w`` of the exact l1 penalty on the virtual controls and on the true violation of
        the nonconvex constraints. It must exceed the constraints' Lagrange multipliers for the
        penalty to be exact; too small a value ends as ``converged_infeasible``.
    max_iter : int
        Cap on the number of subproblems solved.
    step_tol : float
        An accepted step whose infinity norm over all variables is at most this (in the variables'
        units) ends the run.
    cost_tol : float
        Relative cost tolerance: when the predicted and actual improvements are both at most
        ``cost_tol * max(1, |J|)`` the run ends.
    feas_tol : float
        Largest violation of the true constraints, convex and nonconvex, accepted as feasible.
    infeasible_patience : int
        Stop as ``infeasible`` when, over this many iterations, the virtual controls stay at
        least half as large while the trust radius does not grow and the reference stays
        infeasible (0 disables the test).
    solver : str
        Name of an installed cvxpy solver for the subproblems (``"CLARABEL"`` by default).
    solver_settings : mapping
        Keyword arguments passed to ``cvxpy.Problem.solve`` on every subproblem.
    verbose : bool
        Log each iteration at INFO instead of DEBUG on the logger ``rgocp.sequential``.
    """

    trust_region: str = "inf"
    trust_radius: float = 1.0
    min_trust_radius: float = 1e-7
    max_trust_radius: float = 1e6
    trust_weight: float = 1.0
    shrink: float = 2.0
    grow: float = 2.0
    rho0: float = 0.0
    rho1: float = 0.25
    rho2: float = 0.7
    penalty: float = 1e3
    max_iter: int = 50
    step_tol: float = 1e-6
    cost_tol: float = 1e-6
    feas_tol: float = 1e-6
    infeasible_patience: int = 5
    solver: str = "CLARABEL"
    solver_settings: Mapping[str, Any] = field(default_factory=dict)
    verbose: bool = False

    def __post_init__(self) -> None:
        if self.trust_region not in TRUST_REGION_KINDS:
            raise InvalidInputError(
                f"Expected `trust_region` to be one of {', '.join(map(repr, TRUST_REGION_KINDS))}, "
                f"got {self.trust_region!r}."
            )
        put = object.__setattr__
        for name in (
            "trust_radius",
            "min_trust_radius",
            "max_trust_radius",
            "trust_weight",
            "penalty",
            "step_tol",
            "cost_tol",
            "feas_tol",
        ):
            put(self, name, as_positive_float(getattr(self, name), name))
        if not self.min_trust_radius <= self.trust_radius <= self.max_trust_radius:
            raise InvalidInputError(
                "Expected `trust_radius` to lie in [min_trust_radius, max_trust_radius] = "
                f"[{self.min_trust_radius!r}, {self.max_trust_radius!r}], "
                f"got {self.trust_radius!r}."
            )
        put(self, "shrink", _as_factor(self.shrink, "shrink"))
        put(self, "grow", _as_factor(self.grow, "grow"))
        rhos = []
        for name in ("rho0", "rho1", "rho2"):
            rhos.append(as_positive_float(getattr(self, name), name, allow_zero=True))
            put(self, name, rhos[-1])
        if not (rhos[0] < rhos[1] < rhos[2] <= 1.0):
            raise InvalidInputError(
                "Expected `rho0`, `rho1`, `rho2` to satisfy 0 <= rho0 < rho1 < rho2 <= 1, "
                f"got {rhos[0]!r}, {rhos[1]!r}, {rhos[2]!r}."
            )
        put(self, "max_iter", as_positive_int(self.max_iter, "max_iter"))
        put(
            self,
            "infeasible_patience",
            as_positive_int(self.infeasible_patience, "infeasible_patience", 0),
        )
        put(self, "solver", check_solver(self.solver, "solver"))
        if not isinstance(self.solver_settings, Mapping) or not all(
            isinstance(key, str) for key in self.solver_settings
        ):
            raise InvalidInputError(
                "Expected `solver_settings` to be a mapping of keyword arguments, "
                f"got {self.solver_settings!r}."
            )
        put(self, "solver_settings", dict(self.solver_settings))
        if not isinstance(self.verbose, bool):
            raise InvalidInputError(f"Expected `verbose` to be a bool, got {self.verbose!r}.")

    def replace(self, **changes: Any) -> SCPSettings:
        """Return a copy with ``changes`` applied; keys that are not settings go to the solver.

        Keyword arguments named like a field of :class:`SCPSettings` replace that field; every
        other keyword is merged into ``solver_settings``.
        """
        names = {f.name for f in dataclasses.fields(self)}
        own = {key: value for key, value in changes.items() if key in names}
        extra = {key: value for key, value in changes.items() if key not in names}
        if extra:
            own["solver_settings"] = {**own.get("solver_settings", self.solver_settings), **extra}
        return dataclasses.replace(self, **own)
