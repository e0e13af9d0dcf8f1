"""``rgocp bench --scenario drag`` poses every row on a problem its backend takes."""

from rgocp.bench.nonlinear import format_table, nlp_problem, notes, run
from rgocp.ocp.registry import FAMILIES
from rgocp.scenario import build, load


def test_the_ipopt_row_poses_a_problem_the_nlp_family_takes():
    """The built-in drag scenario states the exact containment (its certificate's), which the
    NLP cannot pose; the row solves the sampled one, as the sampled SCP does."""
    problem = build(load("drag"))[1]
    assert FAMILIES["nlp"].supports(problem) is not None
    assert FAMILIES["nlp"].supports(nlp_problem(problem)) is None
