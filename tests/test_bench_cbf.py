"""The exact-form SOCPs in CBF: a file round-trips, and its optimum is the certified one."""

import importlib.util

import numpy as np
import pytest

from rgocp.bench import cbf
from rgocp.bench.qp_problems import GRID
from rgocp.errors import InvalidInputError


@pytest.fixture(scope="module")
def program():
    case = {k: v[0] for k, v in GRID.items()} | {"chaser.model": "hcw"}
    built = cbf.exact_program(case)
    assert built is not None
    return built


def test_cbf_round_trip(program, tmp_path):
    path = cbf.write_cbf(tmp_path / f"{program.name}.cbf", program)
    assert path.read_text(encoding="ascii").startswith("VER\n3\n")
    back = cbf.read_cbf(path, program.optimum)
    assert back.name == program.name and back.cones == program.cones
    assert np.array_equal(back.c, program.c) and np.array_equal(back.b, program.b)
    assert abs(back.A - program.A).max() == 0.0
    # One rotated cone for the quadratic cost, a second-order cone per target point.
    assert program.cones[-1][0] == "rsoc" and sum(k == "soc" for k, _ in program.cones) > 8


@pytest.mark.parametrize("solver", ["clarabel", "scs"])
def test_cbf_optimum_is_the_certified_one(program, tmp_path, solver):
    if importlib.util.find_spec(solver) is None:
        pytest.skip(f"{solver} is not installed")
    back = cbf.read_cbf(cbf.write_cbf(tmp_path / "p.cbf", program), program.optimum)
    got = cbf.solve_conic(back, solver)
    assert got["found"]
    assert got["objective"] == pytest.approx(program.optimum, rel=1e-6)
    assert got["primal_residual"] <= 1e-6


def test_cbf_rejects_what_it_does_not_read(tmp_path):
    path = tmp_path / "bad.cbf"
    path.write_text("VER\n3\nPSDCON\n1\n2\n", encoding="ascii")
    with pytest.raises(InvalidInputError, match="PSDCON"):
        cbf.read_cbf(path)
    with pytest.raises(InvalidInputError, match="solver"):
        cbf.solve_conic(cbf.ConicProgram("x", np.zeros(1), None, np.zeros(0), ()), "ecos")
