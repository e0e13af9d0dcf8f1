"""The one re-solve call of every RG-OCP solver built once.

A solver object (the cvxpy program, the sparse QP, the conic program, a registry backend) is
built for a problem's structure and re-solved with new values: the target set, the target's
nominal endpoint, the initial state. :class:`Resolvable` holds that call, validates the values
against the problem (:meth:`~rgocp.ocp.RGOCP.checked_update`) and hands them to the solver's own
``_solve``; the values given persist to the next solve.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .result import RGOCPResult

__all__ = ["Resolvable"]


class Resolvable:
    """Base of the solvers built once: ``solve(target, nominal_endpoint, x0)``.

    Subclasses set ``problem`` (an RGOCP) and implement ``_solve(target, nominal_endpoint, x0)``,
    which receives validated values (None where unchanged).

    Attributes
    ----------
    diagnose : bool
        Explain an infeasible answer by the limits that would make it feasible (a cvxpy solve
        per limit, about 100 ms); a caller with a deadline sets it False on its instance and
        gets the solver's own words.
    answer : tuple or None
        The raw point of the last solve as the solver returned it (``(u, x, R, mu)``, ``mu``
        None but for the sampled containment), for :func:`~rgocp.ocp.residuals.residuals`;
        None after a solve that found no point (never a point of an earlier solve). Solvers
        that re-check inside (the conic one) keep none.
    solver_ms : float
        The solver's own setup and solve time in the last solve, ms; NaN when unknown.
    solver_iterations : int or None
        The solver's iterations in the last solve, when it reports them.
    """

    problem: Any
    diagnose: bool = True

    def solve(
        self,
        target: object = None,
        nominal_endpoint: object = None,
        x0: object = None,
        *,
        target_vertices: object = None,
    ) -> RGOCPResult:
        """Solve, optionally with a moved target or another initial state, without a rebuild.

        Parameters
        ----------
        target : TargetSet or array_like, shape (V, d), optional
            The target set at ``T_f`` (or a polytope's vertices), m; ``target_vertices=`` is an
            alias.
        nominal_endpoint : array_like, shape (d,), optional
            The target's nominal position at ``T_f``, m.
        x0 : array_like, shape (n,), optional
            Initial state.

        Returns
        -------
        RGOCPResult
            Never raises for an infeasible or failed solve: see ``status`` and ``reason``.
        """
        new_target, endpoint, state = self.problem.checked_update(
            target if target is not None else target_vertices, nominal_endpoint, x0
        )
        return self._solve(new_target, endpoint, state)

    def _solve(
        self, target: object, nominal_endpoint: np.ndarray | None, x0: np.ndarray | None
    ) -> RGOCPResult:  # pragma: no cover - every subclass implements it
        raise NotImplementedError
