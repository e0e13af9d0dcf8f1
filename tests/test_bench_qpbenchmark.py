"""The facet-QP test set: its problems load, and their known optima match an independent solve."""

import importlib.util

import numpy as np
import pytest
import qpsolvers

from rgocp.bench.qp_problems import GRID, case_name, facet_qp, facet_qps, grid_cases

HAS_QPBENCHMARK = importlib.util.find_spec("qpbenchmark") is not None

#: One double-integrator and one HCW problem at the grid's smallest size.
SMALL = {
    "chaser.model": ("double_integrator", "hcw"),
    "target.orientation_radius": (0.3,),
    "chaser.v_max": (0.25,),
    "N": (30,),
    "M": (32,),
}


def objective(qp, x):
    """``1/2 x^T P x + q^T x`` (qpsolvers fills ``Solution.obj`` for some solvers only)."""
    return float(0.5 * x @ (qp.P @ x) + qp.q @ x)


@pytest.fixture(scope="module")
def problems():
    return list(facet_qps(SMALL))


def test_problems_carry_their_certified_optimum(problems):
    assert [p.name for p in problems] == [
        "rgocp_di_r0.30_v0.25_N030_M032",
        "rgocp_hcw_r0.30_v0.25_N030_M032",
    ]
    for p in problems:
        n = p.P.shape[0]
        assert p.q.shape == p.z.shape == (n,) and p.G.shape[1] == p.A.shape[1] == n
        # The stored point is feasible for the stored matrices and has the stored objective.
        assert np.max(p.G @ p.z - p.h) <= 1e-7
        assert np.max(np.abs(p.A @ p.z - p.b)) <= 1e-7
        assert 0.5 * p.z @ (p.P @ p.z) == pytest.approx(p.optimum, rel=1e-12)


# Interior point and simplex: OSQP needs minutes to reach 1e-6 on these degenerate programs.
@pytest.mark.parametrize("solver", ["clarabel", "highs"])
def test_known_optimum_matches_a_solve(problems, solver):
    """An independent solver (not PIQP, which certified it) finds the same optimum."""
    if solver not in qpsolvers.available_solvers:
        pytest.skip(f"{solver} is not installed")
    for p in problems:
        solution = qpsolvers.solve_problem(p.as_qpsolvers(), solver=solver)
        assert solution.found, (p.name, solver)
        assert objective(p, solution.x) == pytest.approx(p.optimum, rel=1e-6), (p.name, solver)
        assert solution.primal_residual() <= 1e-6


def test_hcw_and_double_integrator_differ(problems):
    # The HCW coupling changes the program: a test set of copies would measure nothing twice.
    di, hcw = problems
    assert di.A.shape == hcw.A.shape
    assert abs(di.A - hcw.A).max() > 0
    assert di.optimum != pytest.approx(hcw.optimum, rel=1e-9)


def test_grid_covers_the_campaign_axes():
    assert set(GRID["N"]) >= {30, 300} and set(GRID["M"]) >= {32, 256}
    assert set(GRID["chaser.model"]) == {"double_integrator", "hcw"}
    case = {k: v[0] for k, v in GRID.items()}
    assert case_name(case) == "rgocp_di_r0.10_v0.25_N030_M032"


def test_an_infeasible_point_is_left_out():
    # v_max = 0.05 m/s cannot cover the 5.5 m to the target in 30 s.
    case = {k: v[0] for k, v in GRID.items()} | {"chaser.v_max": 0.05}
    assert facet_qp(case) is None


@pytest.mark.skipif(not HAS_QPBENCHMARK, reason="qpbenchmark is not installed (rgocp[qpbenchmark])")
def test_qpbenchmark_test_set_loads():
    from rgocp.bench import qpbenchmark as qpb

    # qpbenchmark's command line imports the script as a top-level module and takes the class
    # named after the file (building the full set here would take tens of seconds).
    spec = importlib.util.spec_from_file_location(qpb.SCRIPT.stem, qpb.SCRIPT)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    assert getattr(script, qpb.SCRIPT.stem.title().replace("_", "")) is qpb.RgocpFacets
    test_set = qpb.RgocpFacets(SMALL)
    assert set(test_set.tolerances) == set(test_set.solver_settings) == set(qpb.KEPT_SETTINGS)
    assert test_set.tolerances["default"].runtime == qpb.TIME_LIMIT_S
    assert {"piqp", "clarabel"} <= test_set.solvers
    loaded = list(test_set)
    assert [p.name for p in loaded] == list(test_set.optima)
    p = loaded[0]
    solution = qpsolvers.solve_problem(p, solver="piqp")
    assert objective(p, solution.x) == pytest.approx(test_set.optima[p.name], rel=1e-6)
    assert p.lb is None and p.ub is None


@pytest.mark.skipif(not HAS_QPBENCHMARK, reason="qpbenchmark is not installed (rgocp[qpbenchmark])")
def test_known_timeouts_name_grid_problems():
    import fnmatch

    from rgocp.bench import qpbenchmark as qpb

    names = [case_name(c) for c in grid_cases()]
    for pattern in qpb.KNOWN_TIMEOUTS:
        matched = [n for n in names if fnmatch.fnmatchcase(n, pattern)]
        assert len(matched) == 4 and all("_N300_M256" in n for n in matched)
