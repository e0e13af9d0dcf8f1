"""The RG-OCP's facet-form QPs as a qpbenchmark test set (the optional extra ``qpbenchmark``).

qpbenchmark (the qpsolvers project's benchmark) runs a test set given as a Python script that
defines a subclass of its ``TestSet``, named after the file (``rgocp_facets.py`` defines
``RgocpFacets``); it solves every problem with every installed qpsolvers backend under each of
the set's solver settings and writes a report of success rates and shifted geometric means of
runtime, primal and dual residuals and duality gap. This module defines the set,
:class:`RgocpFacets`, over the problems of :mod:`rgocp.bench.qp_problems` (each with its
certified optimum in :attr:`RgocpFacets.optima`), and the script
``src/bench/rgocp_facets.py`` gives it to qpbenchmark. One command runs it and writes the
report::

    python -m rgocp.bench.qpbenchmark run --author rgocp --results-path results/rgocp_facets.csv

(any ``qpbenchmark`` command and option after the module name: ``list_problems``, ``report``,
``run --solver piqp``, ...). The report is ``results/rgocp_facets.md``.

Settings: qpbenchmark's *default* (each solver's own defaults; a solution counts when found)
and *high_accuracy* (absolute tolerances 1e-9, relative 0, duality gap checked where the solver
can; primal, dual and gap tolerances 1e-9), each with a 10 s time limit. Its *low* and *mid*
accuracy settings are left out to keep a run within minutes on two cores.
"""

from __future__ import annotations

import fnmatch
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path

from ..errors import SolverNotAvailableError

try:
    import qpbenchmark as _qpbenchmark
except ImportError as exc:  # the optional extra
    raise SolverNotAvailableError(
        "rgocp.bench.qpbenchmark needs qpbenchmark: pip install rgocp[qpbenchmark]"
    ) from exc

from .qp_problems import GRID, FacetQP, facet_qps

__all__ = ["KEPT_SETTINGS", "KNOWN_TIMEOUTS", "SCRIPT", "TIME_LIMIT_S", "RgocpFacets", "main"]

#: The script qpbenchmark loads (it names the class after the file).
SCRIPT = Path(__file__).with_name("rgocp_facets.py")
#: qpbenchmark's settings this set keeps.
KEPT_SETTINGS = ("default", "high_accuracy")
#: Time limit of one solve, s (qpbenchmark counts a failure at it in the runtime means).
TIME_LIMIT_S = 10.0
#: Solves known to run past any time limit, for solvers that take none, by problem-name
#: fragment: ProxQP ran over 15 minutes without returning on the HCW N = 300, M = 256 problem
#: (r = 0.10, v = 0.25) and is not run on the four of that size (qpbenchmark records them as
#: failures at the time limit).
KNOWN_TIMEOUTS: dict[str, tuple[str, float]] = {"rgocp_hcw_*_N300_M256": ("proxqp", 900.0)}


class RgocpFacets(_qpbenchmark.TestSet):
    """Facet-form QPs of the RG-OCP over :data:`~rgocp.bench.qp_problems.GRID`.

    The problems are built, and their optima certified, once per instance (about 10 s for the
    48 of the grid); qpbenchmark iterates the set several times.

    Attributes
    ----------
    problems : list of FacetQP
        The built problems, in grid order.
    optima : dict of str to float
        Each problem's certified optimal objective, by name.
    """

    def __init__(self, grid: dict[str, Sequence[object]] | None = None) -> None:
        self.problems: list[FacetQP] = list(facet_qps(GRID if grid is None else grid))
        self.optima = {p.name: p.optimum for p in self.problems}
        super().__init__()
        for pattern, (solver, seconds) in KNOWN_TIMEOUTS.items():
            for p in self.problems:
                if fnmatch.fnmatchcase(p.name, pattern):
                    self.known_solver_timeouts[(p.name, solver, "*")] = seconds

    @property
    def description(self) -> str:
        """What the set holds, for the report."""
        axes = "; ".join(f"{k} in {list(v)}" for k, v in GRID.items())
        return (
            "Facet-form quadratic programs of the Reachability-Guaranteed Optimal Control "
            "problem (rgocp, built-in `paper` scenario: lifted target set, box controls, "
            f"T_f = 30 s), one per grid point: {axes}. Every problem's optimum is certified "
            "by rgocp's exact re-check; see rgocp.bench.qp_problems."
        )

    @property
    def title(self) -> str:
        """The report's title."""
        return "rgocp facet-form RG-OCP test set"

    @property
    def sparse_only(self) -> bool:
        """False: the dense solvers (DAQP) take part too, on the matrices made dense."""
        return False

    def define_tolerances(self, runtime: float = TIME_LIMIT_S) -> None:
        """qpbenchmark's tolerances of :data:`KEPT_SETTINGS`, at :data:`TIME_LIMIT_S`."""
        super().define_tolerances(runtime=TIME_LIMIT_S)
        self.tolerances = {k: self.tolerances[k] for k in KEPT_SETTINGS}

    def define_solver_settings(self) -> None:
        """qpbenchmark's solver settings of :data:`KEPT_SETTINGS`."""
        # The base builds every settings group from its tolerances: give it all four, keep two.
        kept = self.tolerances
        super().define_tolerances(runtime=TIME_LIMIT_S)
        super().define_solver_settings()
        self.tolerances = kept
        self.solver_settings = {k: self.solver_settings[k] for k in KEPT_SETTINGS}

    def __iter__(self) -> Iterator[_qpbenchmark.Problem]:
        """Each problem as qpbenchmark's ``Problem`` (sparse matrices, no variable bounds)."""
        for p in self.problems:
            yield _qpbenchmark.Problem(p.P, p.q, p.G, p.h, p.A, p.b, None, None, p.name)


def main(argv: Sequence[str] | None = None) -> int:
    """Run qpbenchmark's command line on this test set (``argv`` as after the script path)."""
    from qpbenchmark.benchmark import main as qpbenchmark_main

    args = list(sys.argv[1:] if argv is None else argv)
    saved = sys.argv
    sys.argv = [f"{sys.executable} -m rgocp.bench.qpbenchmark", *args]
    try:
        qpbenchmark_main(test_set_path=SCRIPT)
    finally:
        sys.argv = saved
    return 0


if __name__ == "__main__":
    sys.exit(main())
