"""Small promises of the public API: top-level names, short reprs, clear index errors, and
``load_solution`` taking a path as well as a document."""

import numpy as np
import pytest

import rgocp
from rgocp import scenario
from rgocp.errors import InvalidInputError
from rgocp.ocp import solve
from rgocp.results import load_solution, read_result, result_document, write_result


@pytest.fixture(scope="module")
def lifted():
    config = scenario.load("paper")
    config["target"]["samples"] = 40  # small and fast; still a certified lifted tube
    tube, problem = scenario.build(config)
    return config, tube, problem


@pytest.fixture(scope="module")
def prism():
    config = scenario.load("paper")
    config["target"].update(enclosure="prism", samples=60)
    return scenario.build(config)[0]


def test_both_tube_builders_are_top_level_names():
    assert rgocp.lifted_tube is rgocp.reach.lifted_tube
    assert rgocp.target_tube is rgocp.reach.target_tube
    assert {"lifted_tube", "LiftedTube", "target_tube", "TargetTube"} <= set(rgocp.__all__)


@pytest.mark.parametrize("name", ["lifted", "prism"])
def test_tube_repr_is_one_short_line(name, lifted, prism):
    tube = lifted[1] if name == "lifted" else prism
    text = repr(tube)
    assert text.startswith(type(tube).__name__ + "(") and "\n" not in text
    assert len(text) < 160  # not the arrays: the dataclass repr ran to megabytes
    assert f"{tube.times[-1]:g} s" in text


def test_problem_repr_is_one_short_line_with_its_structure(lifted):
    problem = lifted[2]
    text = repr(problem)
    assert "\n" not in text and len(text) < 400  # the dataclass repr printed every array: 12.8 kB
    for part in (f"N={problem.N}", "u_max=0.5", "v_max=0.25", "containment='facets'", "Double"):
        assert part in text
    assert repr(problem.dynamics) == "DoubleIntegrator(n_state=6, n_control=3)"


def test_results_carry_scipys_names_and_the_time_grid(lifted):
    problem = lifted[2]
    for result in (solve(problem), solve(problem.replace(u_max=1e-4))):  # solved, infeasible
        np.testing.assert_array_equal(result.t, problem.dt * np.arange(problem.N + 1))
        assert len(result.t) == len(result.x_nominal) == result.rollouts.shape[1]
        assert result.message == result.reason and result.nit == result.iterations


@pytest.mark.parametrize("name", ["lifted", "prism"])
def test_target_set_out_of_range_names_the_argument(name, lifted, prism):
    tube = lifted[1] if name == "lifted" else prism
    T = len(tube.times)
    with pytest.raises(InvalidInputError, match=rf"`index`.*\[-{T}, {T}\).*got 100"):
        tube.target_set(100)
    with pytest.raises(InvalidInputError, match="`index`"):
        tube.target_set(1.5)
    # In range, negative from the end, as for a sequence.
    np.testing.assert_array_equal(tube.target_set(-1).vertices, tube.target_set(T - 1).vertices)


def test_load_solution_takes_a_path(lifted, tmp_path):
    config, tube, problem = lifted
    result = solve(problem)
    assert result.success
    document = result_document(config, tube, problem, result, 0.0)
    path = write_result(tmp_path / "result.json", document)
    for source in (path, str(path)):
        _, _, again, loaded = load_solution(source)
        np.testing.assert_allclose(loaded.u_nominal, result.u_nominal, rtol=0, atol=1e-12)
        assert loaded.R_delta == pytest.approx(result.R_delta, rel=1e-12)
        assert again.N == problem.N
    np.testing.assert_array_equal(
        load_solution(read_result(path))[3].u_nominal, load_solution(path)[3].u_nominal
    )
    with pytest.raises(InvalidInputError, match="`document`"):
        load_solution(42)


def test_a_loaded_result_is_certified_by_the_gate_not_by_the_document(lifted):
    """``certified`` of a loaded result is decided again from (u*, R): a document claiming it
    for a radius a hair too small for its own target loads uncertified, and one that denies it
    for a sound answer loads certified."""
    config, tube, problem = lifted
    result = solve(problem)
    assert result.certified, result.reason
    document = result_document(config, tube, problem, result, 0.0)
    assert load_solution(document)[3].certified
    shrunk = dict(document, R_delta=result.R_delta * (1 - 1e-4))
    loaded = load_solution(shrunk)[3]
    assert not loaded.certified and loaded.status == "inaccurate"
    assert "containment" in loaded.reason
    assert load_solution(dict(document, certified=False))[3].certified
