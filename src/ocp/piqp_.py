"""PIQP kept across re-solves of one built QP: set up once, then only its vectors updated.

qpsolvers builds a new PIQP solver at every call (its setup copies and scales the matrices and
orders the KKT system). The matrices of :class:`~rgocp.ocp.qp.RGOCPQP` never change between
re-solves, only ``b``, ``h``, ``lb`` and ``ub`` do, so :class:`KeptPIQP` sets up its solver on
the first solve and hands it the new vectors afterwards (PIQP's ``update``, which keeps the
symbolic factorisation). PIQP takes no initial point (an interior-point method restarts from its
own), so there is nothing to warm-start; the answer is returned as a qpsolvers ``Solution``, the
form :mod:`~rgocp.ocp.qp_status` reads, and re-checked like every other
(:func:`~rgocp.ocp.assemble.assemble`).
"""

from __future__ import annotations

from time import perf_counter
from typing import Any

import numpy as np

__all__ = ["KeptPIQP"]


class KeptPIQP:
    """One PIQP sparse solver for one QP structure.

    Parameters
    ----------
    settings : dict
        PIQP settings (names of ``piqp.SparseSolver().settings``), checked by the caller.
    """

    def __init__(self, settings: dict[str, Any]) -> None:
        self.settings = dict(settings)
        self._solver: Any = None

    def solve(self, qp: Any) -> Any:
        """Solve ``qp`` (an :class:`~rgocp.ocp.qp.RGOCPQP`) with its vectors in force.

        Returns
        -------
        qpsolvers.Solution
            ``x``, ``y``, ``z``, ``z_box`` copied out of the solver (the next solve reuses its
            memory), ``extras["info"]`` PIQP's info, ``build_time`` the setup or update, s.
        """
        import piqp
        import qpsolvers

        start = perf_counter()
        if self._solver is None:
            solver = piqp.SparseSolver()
            solver.settings.verbose = False
            for name, value in self.settings.items():
                if name == "kkt_solver" and isinstance(value, str):  # an enum member's name
                    value = getattr(piqp.KKTSolver, value)
                setattr(solver.settings, name, value)
            solver.setup(qp.P, qp.q, qp.A, qp.b, qp.G, None, qp.h, qp.lb, qp.ub)
            self._solver = solver
        else:
            self._solver.update(b=qp.b, h_u=qp.h, x_l=qp.lb, x_u=qp.ub)
        solver = self._solver
        solve_start = perf_counter()
        status = solver.solve()
        end = perf_counter()
        result = solver.result
        solution = qpsolvers.Solution(
            qpsolvers.Problem(qp.P, qp.q, qp.G, qp.h, qp.A, qp.b, qp.lb, qp.ub)
        )
        solution.extras = {"info": result.info}
        solution.found = status == piqp.PIQP_SOLVED
        solution.x = np.array(result.x, dtype=float)
        solution.y = np.array(result.y, dtype=float)
        solution.z = np.array(result.z_u, dtype=float)
        solution.z_box = np.array(result.z_bu, dtype=float) - np.array(result.z_bl, dtype=float)
        solution.build_time = solve_start - start
        solution.solve_time = end - solve_start
        return solution
