"""``rgocp bench --scenario drag`` poses its IPOPT row on a problem the NLP family takes."""

from rgocp.bench.nonlinear import nlp_problem
from rgocp.ocp.registry import FAMILIES
from rgocp.scenario import build, load


def test_the_ipopt_row_poses_a_problem_the_nlp_family_takes():
    """The built-in drag scenario states the exact containment (its certificate's), which the
    NLP cannot pose; the row solves the sampled one, as the sampled SCP does."""
    problem = build(load("drag"))[1]
    assert FAMILIES["nlp"].supports(problem) is not None
    assert FAMILIES["nlp"].supports(nlp_problem(problem)) is None
