r"""The exact-form RG-OCPs as second-order cone programs in the Conic Benchmark Format (CBF).

The exact containment (:class:`~rgocp.ocp.containment.ExactContainment`) makes the RG-OCP a
second-order cone program. :class:`~rgocp.ocp.conic.ConicRGOCP` holds it in Clarabel's form

.. math:: \min_z \tfrac12 z^T P z \quad \text{s.t.} \quad b - A z \in K,

``K`` a product of a zero cone (equalities), a non-negative cone (inequalities and bounds) and
one second-order cone ``{(t, w) : |w| <= t}`` per target point. CBF (version 3, the format of
the conic benchmark library CBLIB) has a linear objective, so the file holds the epigraph form

.. math:: \min_{z, t} t \quad \text{s.t.} \quad b - A z \in K, \quad
          (t, 1, P^{1/2} z) \in Q_r,

with ``Q_r = {(x_1, x_2, w) : 2 x_1 x_2 >= |w|^2, x_1, x_2 >= 0}`` the rotated cone (``P`` is
diagonal here: ``w_u`` on the controls, ``N w_R`` on ``R``), so its optimum is the RG-OCP's
cost. A CBF constraint block is ``A x + b`` in a cone: here ``-A z + b``. Sections written:
``VER``, ``OBJSENSE``, ``VAR``, ``CON``, ``OBJACOORD``, ``ACOORD``, ``BCOORD``.

:func:`read_cbf` reads such a file back (the sections above only, which is what this module
writes) into a :class:`ConicProgram`; :func:`solve_conic` solves one with Clarabel or SCS
(a rotated cone rewritten as a second-order one, ``|(x_1 - x_2, sqrt(2) w)| <= x_1 + x_2``).
``python -m rgocp.bench.cbf DIR`` writes the grid's files, solves each with every installed
conic solver, and prints qpbenchmark's metrics against each problem's certified optimum.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from time import perf_counter
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..errors import InvalidInputError

__all__ = [
    "CONES",
    "ConicProgram",
    "exact_program",
    "exact_programs",
    "main",
    "read_cbf",
    "solve_conic",
    "write_cbf",
]

#: CBF cone names of the cone kinds used here.
CONES = {"zero": "L=", "nonneg": "L+", "soc": "Q", "rsoc": "QR"}
_KINDS = {v: k for k, v in CONES.items()}


@dataclass(frozen=True)
class ConicProgram:
    """``min c.x  s.t.  b - A x in K`` (linear objective; ``K`` a product of cones).

    Attributes
    ----------
    name : str
    c : ndarray, shape (n,)
    A : csc_matrix, shape (m, n)
    b : ndarray, shape (m,)
    cones : tuple of (str, int)
        ``(kind, dimension)`` in row order, kind one of :data:`CONES`.
    optimum : float
        The certified optimal value (NaN when unknown).
    """

    name: str
    c: np.ndarray
    A: sp.csc_matrix
    b: np.ndarray
    cones: tuple[tuple[str, int], ...]
    optimum: float = float("nan")


def exact_program(case: dict[str, Any]) -> ConicProgram | None:
    """The epigraph SOCP of one grid point of :data:`~rgocp.bench.qp_problems.GRID` with the
    exact containment, and its optimum certified through ``conic:clarabel``; None without one.
    """
    from ..ocp.solve import make_solver
    from .qp_problems import case_name, case_problem

    problem = case_problem(case).replace(containment="exact")
    solver = make_solver(problem, "conic:clarabel")
    result = solver.solve()
    if result.status != "solved" or not result.certified:
        return None
    conic = solver  # the ConicRGOCP: its assembled data, read only
    A, b, P = conic._A, conic._b, conic.qp.P
    n = A.shape[1]
    diag = P.diagonal()
    if sp.triu(P, 1).nnz or np.any(diag < 0):
        raise InvalidInputError("Expected a diagonal, positive semidefinite P for the epigraph.")
    cones = [("zero", conic._n_eq), ("nonneg", conic._n_in)]
    m = problem.dynamics.n_control
    cones += [("soc", m + 1)] * conic._capacity
    # The epigraph row block (t, 1, sqrt(p) z) written as b - A [z, t]: rows -t, -1, -sqrt(p) z.
    used = np.flatnonzero(diag > 0)
    epi = sp.lil_matrix((2 + used.size, n + 1))
    epi[0, n] = -1.0
    for row, j in enumerate(used, start=2):
        epi[row, j] = -np.sqrt(diag[j])
    A_full = sp.vstack([sp.hstack([A, sp.csc_matrix((A.shape[0], 1))]), epi], format="csc")
    b_full = np.concatenate([b, [0.0, 1.0], np.zeros(used.size)])
    cones.append(("rsoc", 2 + used.size))
    c = np.zeros(n + 1)
    c[n] = 1.0
    name = case_name(case).replace("rgocp_", "rgocp_exact_")
    return ConicProgram(name, c, A_full, b_full, tuple(cones), float(result.cost))


def exact_programs(grid: dict[str, Sequence[Any]] | None = None) -> Iterator[ConicProgram]:
    """Every grid point's exact-form SOCP that has a certified optimum."""
    from .qp_problems import grid_cases

    for case in grid_cases(grid):
        program = exact_program(case)
        if program is not None:
            yield program


def write_cbf(path: str | Path, program: ConicProgram) -> Path:
    """Write ``program`` as a CBF version 3 file; returns the path."""
    path = Path(path)
    A = (-program.A).tocoo()
    lines = ["VER", "3", "", "OBJSENSE", "MIN", "", "VAR", f"{A.shape[1]} 1", f"F {A.shape[1]}"]
    lines += ["", "CON", f"{A.shape[0]} {len(program.cones)}"]
    lines += [f"{CONES[kind]} {dim}" for kind, dim in program.cones]
    nz_c = np.flatnonzero(program.c)
    lines += ["", "OBJACOORD", str(nz_c.size)] + [f"{j} {float(program.c[j])!r}" for j in nz_c]
    lines += ["", "ACOORD", str(A.nnz)]
    lines += [f"{i} {j} {float(v)!r}" for i, j, v in zip(A.row, A.col, A.data, strict=True)]
    nz_b = np.flatnonzero(program.b)
    lines += ["", "BCOORD", str(nz_b.size)] + [f"{i} {float(program.b[i])!r}" for i in nz_b]
    path.write_text("\n".join(lines) + "\n", encoding="ascii")
    return path


def read_cbf(path: str | Path, optimum: float = float("nan")) -> ConicProgram:
    """Read a CBF file of the sections :func:`write_cbf` writes (free variables only)."""
    path = Path(path)
    tokens = iter(
        line.strip()
        for line in path.read_text(encoding="ascii").splitlines()
        if line.strip() and not line.startswith("#")
    )
    n = m = 0
    cones: list[tuple[str, int]] = []
    c_entries: list[tuple[int, float]] = []
    a_entries: list[tuple[int, int, float]] = []
    b_entries: list[tuple[int, float]] = []
    for head in tokens:
        if head == "VER":
            if int(next(tokens)) != 3:
                raise InvalidInputError(f"Expected CBF version 3 in {str(path)!r}.")
        elif head == "OBJSENSE":
            if next(tokens) != "MIN":
                raise InvalidInputError(f"Expected OBJSENSE MIN in {str(path)!r}.")
        elif head == "VAR":
            n, blocks = map(int, next(tokens).split())
            for _ in range(blocks):
                kind, _size = next(tokens).split()
                if kind != "F":
                    raise InvalidInputError(
                        f"Expected free variables in {str(path)!r}, got {kind}."
                    )
        elif head == "CON":
            m, blocks = map(int, next(tokens).split())
            for _ in range(blocks):
                kind, size = next(tokens).split()
                if kind not in _KINDS:
                    raise InvalidInputError(f"Unsupported cone {kind!r} in {str(path)!r}.")
                cones.append((_KINDS[kind], int(size)))
        elif head in ("OBJACOORD", "ACOORD", "BCOORD"):
            count = int(next(tokens))
            for _ in range(count):
                parts = next(tokens).split()
                if head == "ACOORD":
                    a_entries.append((int(parts[0]), int(parts[1]), float(parts[2])))
                elif head == "OBJACOORD":
                    c_entries.append((int(parts[0]), float(parts[1])))
                else:
                    b_entries.append((int(parts[0]), float(parts[1])))
        else:
            raise InvalidInputError(f"Unsupported CBF section {head!r} in {str(path)!r}.")
    c = np.zeros(n)
    for j, v in c_entries:
        c[j] = v
    b = np.zeros(m)
    for i, v in b_entries:
        b[i] = v
    rows, cols, vals = zip(*a_entries, strict=True) if a_entries else ((), (), ())
    # The file's block is  A_f x + b in K; ConicProgram's is  b - A x in K, so A = -A_f.
    A = sp.csc_matrix((-np.asarray(vals, dtype=float), (rows, cols)), shape=(m, n))
    return ConicProgram(path.stem, c, A, b, tuple(cones), optimum)


def _second_order(program: ConicProgram) -> tuple[sp.csc_matrix, np.ndarray, list[tuple[str, int]]]:
    """``A, b, cones`` with each rotated cone rewritten as a second-order one of equal size."""
    A, b = program.A.tocsr(), program.b
    blocks_A, blocks_b, cones = [], [], []
    start = 0
    for kind, dim in program.cones:
        rows_A, rows_b = A[start : start + dim], b[start : start + dim]
        if kind == "rsoc":
            # (x1, x2, w) -> (x1 + x2, x1 - x2, sqrt(2) w): linear in the slack, so in (A, b).
            T = sp.lil_matrix((dim, dim))
            T[0, 0] = T[0, 1] = T[1, 0] = 1.0
            T[1, 1] = -1.0
            for k in range(2, dim):
                T[k, k] = np.sqrt(2.0)
            T = T.tocsr()
            rows_A, rows_b, kind = T @ rows_A, T @ rows_b, "soc"
        blocks_A.append(rows_A)
        blocks_b.append(rows_b)
        cones.append((kind, dim))
        start += dim
    return sp.vstack(blocks_A, format="csc"), np.concatenate(blocks_b), cones


def solve_conic(program: ConicProgram, solver: str = "clarabel", **settings: Any) -> dict:
    """Solve ``program`` with ``"clarabel"`` or ``"scs"``.

    Returns
    -------
    dict
        ``found`` (the solver's success status), ``x`` (shape (n,) or None), ``objective``,
        ``runtime`` (s, the solver's setup and solve measured here) and ``primal_residual``
        (the largest distance of ``b - A x`` to its cone, per block, in the rows' units).
    """
    if solver not in ("clarabel", "scs"):
        raise InvalidInputError(f"Expected `solver` to be 'clarabel' or 'scs', got {solver!r}.")
    A, b, cones = _second_order(program)
    start = perf_counter()
    if solver == "clarabel":
        import clarabel

        kinds = {
            "zero": clarabel.ZeroConeT,
            "nonneg": clarabel.NonnegativeConeT,
            "soc": clarabel.SecondOrderConeT,
        }
        options = clarabel.DefaultSettings()
        options.verbose = False
        for key, value in settings.items():
            setattr(options, key, value)
        n = A.shape[1]
        out = clarabel.DefaultSolver(
            sp.csc_matrix((n, n)), program.c, A, b, [kinds[k](d) for k, d in cones], options
        ).solve()
        found = str(out.status) == "Solved"
        x = np.asarray(out.x) if found else None
    else:
        import scs

        order = [k for k, _ in cones]
        if order != sorted(order, key=["zero", "nonneg", "soc"].index):
            raise InvalidInputError("Expected the zero, non-negative and SOC blocks in order.")
        cone = {
            "z": sum(d for k, d in cones if k == "zero"),
            "l": sum(d for k, d in cones if k == "nonneg"),
            "q": [d for k, d in cones if k == "soc"],
        }
        options = {"verbose": False, "eps_abs": 1e-8, "eps_rel": 1e-8, **settings}
        out = scs.SCS({"A": A, "b": b, "c": program.c}, cone, **options).solve()
        found = out["info"]["status"] == "solved"
        x = np.asarray(out["x"]) if found else None
    runtime = perf_counter() - start
    objective = float(program.c @ x) if x is not None else float("nan")
    residual = _cone_residual(A, b, cones, x) if x is not None else float("inf")
    return {
        "found": found,
        "x": x,
        "objective": objective,
        "runtime": runtime,
        "primal_residual": residual,
    }


def _cone_residual(A: sp.spmatrix, b: np.ndarray, cones: list[tuple[str, int]], x: np.ndarray):
    s = b - A @ x
    worst, start = 0.0, 0
    for kind, dim in cones:
        block = s[start : start + dim]
        if kind == "zero":
            worst = max(worst, float(np.abs(block).max(initial=0.0)))
        elif kind == "nonneg":
            worst = max(worst, float(np.maximum(-block, 0.0).max(initial=0.0)))
        else:  # |w| <= t: the distance to the cone is at most (|w| - t)^+
            worst = max(worst, max(0.0, float(np.linalg.norm(block[1:]) - block[0])))
        start += dim
    return worst


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m rgocp.bench.cbf DIR [--quick]``: write, solve and report."""
    from .metrics import normalized, shifted_geometric_mean, success_rate
    from .qp_problems import GRID

    parser = argparse.ArgumentParser(prog="python -m rgocp.bench.cbf", description=__doc__)
    parser.add_argument("directory", help="where the .cbf files go")
    parser.add_argument("--quick", action="store_true", help="the N = 30 problems only")
    parser.add_argument("--time-limit", type=float, default=10.0, help="s, failures count at it")
    args = parser.parse_args(argv)
    grid = dict(GRID) | ({"N": (30,)} if args.quick else {})
    out = Path(args.directory)
    out.mkdir(parents=True, exist_ok=True)
    programs = []
    for program in exact_programs(grid):
        write_cbf(out / f"{program.name}.cbf", program)
        programs.append(read_cbf(out / f"{program.name}.cbf", program.optimum))
    print(f"wrote {len(programs)} CBF files to {out}", file=sys.stderr)
    solvers = ["clarabel"] + (["scs"] if _installed("scs") else [])
    rows: dict[str, dict[str, list[float]]] = {}
    for solver in solvers:
        limit = (
            {"time_limit_secs": args.time_limit}
            if solver == "scs"
            else {"time_limit": args.time_limit}
        )
        record: dict[str, list[float]] = {"ok": [], "runtime": [], "residual": []}
        for program in programs:
            got = solve_conic(program, solver, **limit)
            ok = got["found"] and got["primal_residual"] <= 1e-6
            ok = ok and abs(got["objective"] - program.optimum) <= 1e-6 * max(1.0, program.optimum)
            record["ok"].append(ok)
            record["runtime"].append(got["runtime"] if ok else args.time_limit)
            record["residual"].append(got["primal_residual"] if ok else 1e-6)
        rows[solver] = record
    runtime = normalized({s: shifted_geometric_mean(r["runtime"], 10.0) for s, r in rows.items()})
    runtime_ms = {s: 1e3 * shifted_geometric_mean(r["runtime"], 1e-3) for s, r in rows.items()}
    residual = normalized({s: shifted_geometric_mean(r["residual"], 10.0) for s, r in rows.items()})
    print(
        "| solver | problems | success % | runtime x best (sh 10 s) | runtime shm ms (sh 1 ms) "
        "| residual x best (sh 10) |"
    )
    print("|---|---|---|---|---|---|")
    for s, r in rows.items():
        print(
            f"| {s} | {len(r['ok'])} | {success_rate(r['ok']):.0f} | {runtime[s]:.3g} | "
            f"{runtime_ms[s]:.3g} | {residual[s]:.3g} |"
        )
    return 0


def _installed(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


if __name__ == "__main__":
    sys.exit(main())
