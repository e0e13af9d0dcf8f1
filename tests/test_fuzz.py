"""Fuzzing over scenario parameters: no unexpected exception, and every solved result verifies."""

import pytest
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st

from rgocp import RGOCPError
from rgocp.ocp import solve
from rgocp.scenario import build, load, target_body
from rgocp.verify import verify

parameters = st.fixed_dictionaries(
    {
        "orientation_radius": st.floats(0.02, 0.4),
        "omega_frame": st.sampled_from(["world", "body"]),
        "center_x": st.floats(3.0, 8.0),
        "mass": st.floats(10.0, 60.0),
        "u_max": st.floats(0.2, 1.0),
        "v_max": st.floats(0.1, 0.5),
        "N": st.sampled_from([10, 20, 30]),
        "directions": st.sampled_from([12, 32]),
        "floor": st.one_of(st.none(), st.floats(-2.0, -1.0)),
    }
)


@pytest.mark.slow
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(parameters)
# Found by the fuzzer on a fresh install: the facet program is proved infeasible, the RG-OCP's
# necessary conditions are not, and their answer fails the exact re-check ("inaccurate" with
# an explicit containment = "facets"); the default "auto" certifies it in the exact form
# (test_auto_containment).
@example(
    {"orientation_radius": 0.25, "omega_frame": "world", "center_x": 3.0, "mass": 10.0,
     "u_max": 0.25, "v_max": 0.1015625, "N": 10, "directions": 12, "floor": None}
)  # fmt: skip
def test_random_scenarios_solve_or_explain_and_solutions_verify(values):
    data = load("paper")
    data["target"].update(
        orientation_radius=values["orientation_radius"],
        omega_frame=values["omega_frame"],
        center=[values["center_x"], 0.0, 0.0],
        samples=300,
    )
    data["chaser"].update(
        mass=values["mass"],
        u_max=values["u_max"],
        v_max=values["v_max"],
        N=values["N"],
        dt=30.0 / values["N"],
        directions=values["directions"],
    )
    if values["floor"] is not None:
        data["chaser"]["obstacles"] = [{"normal": [0.0, 0.0, -1.0], "offset": values["floor"]}]
    try:
        tube, problem = build(load(data))
    except RGOCPError as exc:  # only the documented refusal: a set spreading past pi/2
        assert "convexity radius" in str(exc)
        return
    result = solve(problem)
    event(result.status)
    assert result.status in {
        "solved", "inaccurate", "infeasible", "converged_infeasible", "iteration_limit"
    }  # fmt: skip
    assert result.reason
    assert result.certified == result.success  # an unsolved answer is never certified
    if result.success:
        body, ball = target_body(load(data))
        report = verify(
            tube, body, ball, problem, result, samples=500, controls=100, lp_samples=10, points=10
        )
        assert report.verified, report.format()
