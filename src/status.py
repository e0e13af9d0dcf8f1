"""How a solve ended: one set of statuses for every path, and the per-solver tables that map to it.

Each backend keeps a table from its solver's own codes (cvxpy's status strings, PIQP's and
ProxQP's enums, OSQP's status text, Clarabel's ``SolverStatus``, IPOPT's return status, the SCP
loop's :class:`~rgocp.sequential.SCPStatus`) to :class:`Status`; :func:`map_status` reads it. A
code missing from a table is a defect of the table and raises :class:`~rgocp.errors.SolverError`
naming the solver and the code: a status is never guessed from the words of a message.

The names follow cvxpy's (``OPTIMAL``, ``OPTIMAL_INACCURATE``, ``INFEASIBLE``, ``USER_LIMIT``,
``SOLVER_ERROR``), plus ``CONVERGED_INFEASIBLE`` for a sequential method that stalls at a point
violating the true constraints. The values are the words ``result.json`` (format
``rgocp.result/1``) has always written ("solved", "inaccurate", ...), so documents stay readable
and comparable; :meth:`Status.parse` also reads the member names and the two retired words
("iteration_limit", "solver_failure").

This module is the lowest layer: it imports nothing of rgocp but its errors.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping
from enum import Enum

from .errors import InvalidInputError, SolverError

__all__ = ["Status", "map_status"]


class Status(str, Enum):
    """Why a solve ended. Only :attr:`OPTIMAL` is a success.

    A ``str`` subclass: ``str(status)`` and its JSON value are the lower-case word in the second
    column, and ``status == "solved"`` holds for :attr:`OPTIMAL`.
    """

    #: Solved to the solver's tolerances, and the answer passed rgocp's own re-check.
    OPTIMAL = "solved"
    #: A point was found but it misses a tolerance: the solver's, or rgocp's re-check of the
    #: constraints (the reason gives the residual). Not a success.
    OPTIMAL_INACCURATE = "inaccurate"
    #: rgocp proved that no control set meets every limit: a solver found the RG-OCP's
    #: necessary conditions infeasible (:func:`rgocp.ocp.resolve.relax`). Never from a
    #: restriction, a linearisation or a stall alone.
    INFEASIBLE = "infeasible"
    #: A sequential method stalled at a point that violates the true constraints.
    CONVERGED_INFEASIBLE = "converged_infeasible"
    #: An iteration or time cap, or a callback, stopped the solve before convergence.
    USER_LIMIT = "user_limit"
    #: The solver failed (numerical trouble, an exception, a report that makes no sense here).
    SOLVER_ERROR = "solver_error"

    def __str__(self) -> str:
        return self.value

    @property
    def success(self) -> bool:
        """True only for :attr:`OPTIMAL`."""
        return self is Status.OPTIMAL

    @classmethod
    def parse(cls, value: object) -> Status:
        """The status called ``value``: a member, its value, its name, or a retired word.

        Raises
        ------
        InvalidInputError
            For anything else.
        """
        if isinstance(value, Status):
            return value
        if isinstance(value, str):
            text = value.strip()
            for member in cls:
                if text in (member.value, member.name, member.name.lower()):
                    return member
            if text in _RETIRED:
                return _RETIRED[text]
        words = ", ".join(member.value for member in cls)
        raise InvalidInputError(f"Expected a status ({words}), got {value!r}.")


#: Words earlier versions wrote for what is now :attr:`Status.USER_LIMIT` and
#: :attr:`Status.SOLVER_ERROR`.
_RETIRED = {"iteration_limit": Status.USER_LIMIT, "solver_failure": Status.SOLVER_ERROR}


def map_status(table: Mapping[Hashable, Status], code: Hashable, solver: str) -> Status:
    """``table[code]``, the status of solver code ``code``.

    Raises
    ------
    SolverError
        When the table has no entry for ``code``: the table is incomplete (a solver version
        with a new code), which is rgocp's defect to fix, not something to guess around.
    """
    try:
        return table[code]
    except (KeyError, TypeError):
        raise SolverError(
            f"{solver} returned status {code!r}, which rgocp's status table for it does not "
            "map; please report it (the tables are in rgocp.ocp)."
        ) from None
