"""``rgocp bench --scenario drag`` poses its IPOPT row on a problem the NLP family takes."""

import pytest

from rgocp.bench.nonlinear import nlp_problem, run
from rgocp.errors import InvalidInputError
from rgocp.ocp.registry import FAMILIES
from rgocp.scenario import build, load


def test_the_ipopt_row_poses_a_problem_the_nlp_family_takes():
    """The built-in drag scenario states the exact containment (its certificate's), which the
    NLP cannot pose; the row solves the sampled one, as the sampled SCP does."""
    problem = build(load("drag"))[1]
    assert FAMILIES["nlp"].supports(problem) is not None
    assert FAMILIES["nlp"].supports(nlp_problem(problem)) is None


@pytest.mark.parametrize("name", ["repeat", "nlp_repeat"])
def test_no_timed_run_is_refused_by_name(name):
    """A median of no run is no time: `--nlp-repeat 0` raised a TypeError deep in the table."""
    with pytest.raises(InvalidInputError, match=f"`{name}`"):
        run(**{name: 0})
