"""Problem statement for sequential convex programming.

The user writes the convex part in cvxpy (variables, a convex objective, convex constraints, which
may use the user's own Parameters) and declares each smooth nonconvex constraint ``g(z) <= 0`` or
``g(z) = 0`` as a :class:`NonconvexConstraint`. The engine knows nothing else about the problem.

A nonconvex constraint gives its linearisation in one of two ways:

- ``jac``: a callable returning the Jacobian of ``g`` at the reference point, over a chosen list of
  variables. The engine holds the Jacobian in cvxpy Parameters: one dense block per variable, or,
  when ``sparsity`` fixes the pattern, one Parameter entry per structural nonzero (a dense Parameter
  matrix times a Variable is slow to compile at size).
- ``model``: a cvxpy expression, written by the user with the user's own Parameters, that models
  ``g`` near the reference (affine for an equality, convex for an inequality). The problem's
  ``update`` hook refreshes those Parameters at each new reference.

Either way ``fun`` evaluates the true ``g``, which the engine uses to measure the true violation.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from ..checks import as_positive_float
from ..errors import InvalidInputError

__all__ = ["NONCONVEX_KINDS", "NonconvexConstraint", "SCPProblem"]

#: Kinds of nonconvex constraint: ``g(z) <= 0`` and ``g(z) = 0``.
NONCONVEX_KINDS = ("ineq", "eq")

Values = Mapping[str, np.ndarray]


@dataclass(frozen=True, eq=False)
class NonconvexConstraint:
    """A smooth nonconvex constraint ``g(z) <= 0`` (``kind="ineq"``) or ``g(z) = 0`` (``"eq"``).

    Parameters
    ----------
    fun : callable
        ``fun(values) -> array_like, shape (m,)`` (any shape, read in C order): the true ``g`` at
        ``values``, a mapping from every problem variable's name to its value (an array shaped like
        the variable).
    variables : sequence of cvxpy.Variable, optional
        The variables the Jacobian's columns refer to, in order; each contributes ``size`` columns,
        its value flattened in C (row-major) order. Required with ``jac``.
    jac : callable, optional
        ``jac(values)``: the Jacobian of ``g`` at ``values``, either a list of blocks, one per
        variable, of shape ``(m, variable.size)``, or one matrix of shape ``(m, n)`` over the
        stacked variables; dense or scipy sparse.
    kind : {"ineq", "eq"}
        Inequality ``g <= 0`` or equality ``g = 0``.
    name : str, optional
        Name used in messages and in the names of the engine's Parameters.
    sparsity : array_like or scipy sparse matrix, shape (m, n), optional
        Structural nonzeros of the stacked Jacobian. With it the engine keeps one Parameter entry
        per nonzero; a Jacobian with a nonzero outside the pattern is an error.
    model : cvxpy.Expression, optional
        The user's own model of ``g`` near the reference, instead of ``jac`` (affine for ``"eq"``,
        convex for ``"ineq"``; DPP in the user's Parameters), refreshed by the problem's ``update``.
    weight : float
        Scale of this constraint's l1 penalty relative to the global penalty weight.

    Notes
    -----
    With ``jac`` the engine imposes ``g(z_ref) + Dg(z_ref) (z - z_ref) <= nu`` with a virtual
    control ``nu >= 0`` (``= nu`` with ``nu`` free for ``"eq"``), and adds ``w * weight * ||nu||_1``
    to the objective, so a linearisation that is infeasible still yields a step.
    """

    fun: Callable[[Values], Any]
    variables: Sequence[cp.Variable] = ()
    jac: Callable[[Values], Any] | None = None
    kind: str = "ineq"
    name: str = ""
    sparsity: Any = None
    model: cp.Expression | None = None
    weight: float = 1.0

    def __post_init__(self) -> None:
        put = object.__setattr__
        label = f"NonconvexConstraint {self.name!r}" if self.name else "NonconvexConstraint"
        if not callable(self.fun):
            raise InvalidInputError(f"Expected `fun` of {label} to be callable, got {self.fun!r}.")
        if self.kind not in NONCONVEX_KINDS:
            raise InvalidInputError(
                f"Expected `kind` of {label} to be 'ineq' or 'eq', got {self.kind!r}."
            )
        if not isinstance(self.name, str):
            raise InvalidInputError(f"Expected `name` to be a str, got {self.name!r}.")
        put(self, "weight", as_positive_float(self.weight, "weight"))
        if (self.jac is None) == (self.model is None):
            raise InvalidInputError(
                f"Expected exactly one of `jac` and `model` for {label}, got "
                f"{'neither' if self.jac is None else 'both'}."
            )
        variables = tuple(self.variables)
        if not all(isinstance(v, cp.Variable) for v in variables):
            raise InvalidInputError(
                f"Expected `variables` of {label} to be cvxpy Variables, got {self.variables!r}."
            )
        put(self, "variables", variables)
        if self.jac is not None:
            if not callable(self.jac):
                raise InvalidInputError(
                    f"Expected `jac` of {label} to be callable, got {self.jac!r}."
                )
            if not variables:
                raise InvalidInputError(
                    f"Expected `variables` of {label} to list the Jacobian's variables, got none."
                )
            if self.sparsity is not None:
                given = self.sparsity
                dense = None if sp.issparse(given) else np.asarray(given)
                n = sum(v.size for v in variables)
                if dense is not None and dense.ndim != 2:
                    raise InvalidInputError(
                        f"Expected `sparsity` of {label} to have shape (m, {n}), got {dense.shape}."
                    )
                pattern = sp.csr_matrix((given if dense is None else dense) != 0)
                if pattern.shape[1] != n:
                    raise InvalidInputError(
                        f"Expected `sparsity` of {label} to have shape (m, {n}), "
                        f"got {pattern.shape}."
                    )
                put(self, "sparsity", pattern)
        else:
            if self.sparsity is not None:
                raise InvalidInputError(
                    f"Expected no `sparsity` with `model` for {label}, got one."
                )
            if not isinstance(self.model, cp.Expression):
                raise InvalidInputError(
                    f"Expected `model` of {label} to be a cvxpy Expression, got {self.model!r}."
                )


def _objective_expression(objective: object) -> cp.Expression:
    if isinstance(objective, cp.Maximize):
        raise InvalidInputError(
            "Expected `objective` to be minimised (cvxpy.Minimize or a scalar expression), "
            "got cvxpy.Maximize: minimise the negated expression."
        )
    if isinstance(objective, cp.Minimize):
        objective = objective.args[0]
    if not isinstance(objective, cp.Expression) or objective.size != 1:
        raise InvalidInputError(
            f"Expected `objective` to be a scalar cvxpy expression, got {objective!r}."
        )
    return objective


def _check_dpp(part: cp.Expression | cp.Constraint, label: str, convex_word: str) -> None:
    if not part.is_dcp():
        raise InvalidInputError(f"Expected {label} to be {convex_word} by cvxpy's DCP rules.")
    if not part.is_dcp(dpp=True):
        raise InvalidInputError(
            f"Expected {label} to follow cvxpy's DPP rules, so that the subproblem can be "
            "compiled once; it breaks them (typically a product of two Parameters, or a "
            "Parameter inside a nonlinear atom's non-constant argument): precompute the product "
            "into one Parameter."
        )


class SCPProblem:
    """A problem for sequential convex programming.

    Minimise a convex ``objective`` subject to convex ``constraints`` and smooth nonconvex
    constraints, over ``variables``.

    Parameters
    ----------
    variables : sequence of cvxpy.Variable
        Every variable of the problem, with distinct names (the keys of value mappings).
    objective : cvxpy.Minimize or scalar cvxpy.Expression
        Convex cost, DPP in any of the user's Parameters.
    constraints : sequence of cvxpy.Constraint, optional
        Convex constraints, DPP in any of the user's Parameters.
    nonconvex : sequence of NonconvexConstraint, optional
        The nonconvex constraints, linearised at each reference point.
    trust_region_variables : sequence of cvxpy.Variable, optional
        Variables whose step the trust region bounds (all variables by default). In an optimal
        control problem these are typically the controls, the states following from the dynamics.
    update : callable, optional
        ``update(reference)`` with ``reference`` mapping each variable's name to its value, called
        whenever the reference point changes, before the subproblem is solved: refresh the user's
        own Parameters there (those of ``model`` constraints, or a linearised cost).
    cost : callable, optional
        ``cost(values) -> float``: the true cost, when it differs from ``objective`` (which then is
        its convex model at the reference). By default the objective is evaluated.
    """

    def __init__(
        self,
        variables: Sequence[cp.Variable],
        objective: cp.Minimize | cp.Expression,
        constraints: Sequence[cp.Constraint] = (),
        nonconvex: Sequence[NonconvexConstraint] = (),
        trust_region_variables: Sequence[cp.Variable] | None = None,
        *,
        update: Callable[[Values], None] | None = None,
        cost: Callable[[Values], float] | None = None,
    ) -> None:
        variables = tuple(variables) if isinstance(variables, Sequence) else (variables,)
        if not variables or not all(isinstance(v, cp.Variable) for v in variables):
            raise InvalidInputError(
                f"Expected `variables` to be a non-empty sequence of cvxpy Variables, got "
                f"{variables!r}."
            )
        names = [v.name() for v in variables]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise InvalidInputError(
                f"Expected `variables` to have distinct names, got {', '.join(duplicates)} twice "
                "or more: name them with cvxpy.Variable(..., name=...)."
            )
        ids = {v.id for v in variables}

        self.objective = _objective_expression(objective)
        if not self.objective.is_convex():
            raise InvalidInputError(
                "Expected `objective` to be convex by cvxpy's DCP rules, got a nonconvex one: "
                "move its nonconvex part into a NonconvexConstraint on an epigraph variable."
            )
        _check_dpp(self.objective, "`objective`", "convex")
        constraints = tuple(constraints)
        for i, c in enumerate(constraints):
            if not isinstance(c, cp.Constraint):
                raise InvalidInputError(
                    f"Expected `constraints[{i}]` to be a cvxpy Constraint, got {c!r}."
                )
            _check_dpp(c, f"`constraints[{i}]`", "convex")
        nonconvex = tuple(nonconvex)
        labels = []
        for i, g in enumerate(nonconvex):
            if not isinstance(g, NonconvexConstraint):
                raise InvalidInputError(
                    f"Expected `nonconvex[{i}]` to be a NonconvexConstraint, got {g!r}."
                )
            labels.append(g.name or f"nonconvex_{i}")
            if g.model is not None:
                shape = "affine" if g.kind == "eq" else "convex"
                model_ok = g.model.is_affine() if g.kind == "eq" else g.model.is_convex()
                if not model_ok:
                    raise InvalidInputError(
                        f"Expected `model` of nonconvex constraint {labels[-1]!r} to be {shape}."
                    )
                _check_dpp(g.model, f"`model` of nonconvex constraint {labels[-1]!r}", shape)
        repeated = sorted({n for n in labels if labels.count(n) > 1})
        if repeated:
            raise InvalidInputError(
                f"Expected the nonconvex constraints to have distinct names, got "
                f"{', '.join(map(repr, repeated))} twice or more."
            )

        parts: list[tuple[str, list[cp.Variable]]] = [("`objective`", self.objective.variables())]
        parts += [(f"`constraints[{i}]`", c.variables()) for i, c in enumerate(constraints)]
        for label, g in zip(labels, nonconvex, strict=True):
            used = list(g.variables) + (g.model.variables() if g.model is not None else [])
            parts.append((f"nonconvex constraint {label!r}", used))
        for label, used in parts:
            for v in used:
                if v.id not in ids:
                    raise InvalidInputError(
                        f"Expected every variable of {label} to be listed in `variables`, got "
                        f"{v.name()!r} which is not."
                    )

        if trust_region_variables is None:
            trust = variables
        else:
            trust = tuple(trust_region_variables)
            if not trust or not all(isinstance(v, cp.Variable) and v.id in ids for v in trust):
                raise InvalidInputError(
                    "Expected `trust_region_variables` to be a non-empty sequence of variables "
                    f"listed in `variables`, got {trust_region_variables!r}."
                )
            if len({v.id for v in trust}) != len(trust):
                raise InvalidInputError(
                    "Expected `trust_region_variables` to list each variable once, got repeats."
                )
        for label, hook in (("update", update), ("cost", cost)):
            if hook is not None and not callable(hook):
                raise InvalidInputError(f"Expected `{label}` to be callable, got {hook!r}.")

        self.variables: tuple[cp.Variable, ...] = variables
        self.constraints: tuple[cp.Constraint, ...] = constraints
        self.nonconvex: tuple[NonconvexConstraint, ...] = nonconvex
        self.nonconvex_names: tuple[str, ...] = tuple(labels)
        self.trust_region_variables: tuple[cp.Variable, ...] = trust
        self.update = update
        self.cost = cost

    @property
    def variable_names(self) -> tuple[str, ...]:
        """Names of the variables, in order."""
        return tuple(v.name() for v in self.variables)
