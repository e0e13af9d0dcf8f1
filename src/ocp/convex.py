r"""The lossless convex program of the RG-OCP for linear dynamics, in cvxpy.

For linear dynamics every trajectory of the control set is the nominal plus a linear response to
the offsets (:mod:`rgocp.ocp.control_set`), so every limit holds for the whole set through the
rows of :mod:`~rgocp.ocp.rows` (between samples too), the containment takes one of the forms of
:mod:`rgocp.ocp.containment`, and obstacles the crude RTC bound
(:func:`~rgocp.ocp.rows.obstacle_rows`; :mod:`rgocp.ocp.scp` uses the tighter ellipsoid support).
The program (:class:`~rgocp.ocp.rows.CvxpyProgram`) is built once with Parameters for the initial
state, the target and the nominal endpoint, so a moved target is re-solved without rebuilding
(DPP); a target with more hull vertices than the program has rows for rebuilds it once, larger.
"""

from __future__ import annotations

from time import perf_counter

import numpy as np

from ..status import Status
from .assemble import WITH_POINT, Certifier
from .resolve import Answer, Program
from .result import RGOCPResult
from .rows import CvxpyProgram

__all__ = ["ConvexRGOCP"]


class ConvexRGOCP(Program):
    """The RG-OCP of a linear system as one convex program in cvxpy, built once.

    Every convex RG-OCP (ball controls, obstacles); the constructor is :class:`Program`'s, with
    a ``cvxpy:`` backend (or its bare cvxpy name), Clarabel by default.
    """

    family = "cvxpy"
    default = "cvxpy:clarabel"

    def _build(self, model: tuple | None) -> None:
        p = self.problem
        self.solver = self.diagnosis_solver = self.backend.solver
        # The certifier checks the model and builds its response and containment rows; the
        # program's rows are posed on them.
        self.certifier = c = Certifier(p, model)
        self.model, self.response, self.containment = c.model, c.response, c.target_rows
        self.program = CvxpyProgram(p, c.model, c.response, c.target_rows)

    def _solve(
        self, new_target: object, endpoint: np.ndarray | None, start_state: np.ndarray | None
    ) -> RGOCPResult:
        build = self._build_time()
        rebuild_start = perf_counter()
        self.endpoint = self.endpoint if endpoint is None else endpoint
        self.x0 = self.x0 if start_state is None else start_state
        self.target = self.target if new_target is None else new_target
        if self.program.update(new_target, endpoint, start_state):
            build += perf_counter() - rebuild_start
        start = perf_counter()
        status, words, stats = self.program.run(self.solver, self.settings)
        known = [] if stats is None else [stats.setup_time, stats.solve_time]
        known = [t for t in known if t is not None]
        self.solver_ms = 1e3 * sum(known) if known else float("nan")
        self.solver_iterations = None if stats is None else stats.num_iters
        point = self.program.point() if status in WITH_POINT else None
        self.answer = None if point is None else Answer(*point)
        if self.answer is None and status in WITH_POINT:
            status, words = Status.SOLVER_ERROR, f"{words}, but the solver returned no point"
        return self._finish(status, words, clock=(build, start, 1e-3 * self.solver_ms))
