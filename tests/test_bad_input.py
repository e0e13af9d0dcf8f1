"""Bad input to the library's entry points: the library's error, naming the argument."""

import dataclasses

import numpy as np
import pytest

from rgocp import InvalidInputError, RGOCPError
from rgocp.dynamics import HCW, DoubleIntegrator, Dynamics, RigidBody
from rgocp.geometry import GeodesicBall, Polytope, cap_prism, enclosing_ball, sphere_cover
from rgocp.ocp import RGOCP, Halfspace, solve
from rgocp.reach import rollouts, target_tube, temporal_coverage
from rgocp.scenario import build, load

BODY = RigidBody([29.2, 30.0, 38.4], [0.0, 0.0698, 0.0])
BALL = GeodesicBall(np.eye(3), 0.17)
CUBE = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float) + 5.0


def problem(**changes):
    base = {
        "dynamics": DoubleIntegrator(32.0),
        "x0": np.zeros(6),
        "N": 30,
        "dt": 1.0,
        "u_max": 0.5,
        "target_vertices": 0.1 * CUBE,
        "nominal_endpoint": np.full(3, 0.55),
        "delta_nom": 0.05,
        "v_max": 0.25,
    }
    return RGOCP(**(base | changes))


def scenario(table, key, value):
    data = load("paper")
    data[table][key] = value
    return build(data)


CASES = [
    # geometry
    (lambda: GeodesicBall(np.eye(3), np.pi / 2), "radius"),
    (lambda: GeodesicBall(np.eye(3), -0.1), "radius"),
    (lambda: GeodesicBall(2 * np.eye(3), 0.1), "center"),
    (lambda: GeodesicBall(np.full((3, 3), np.nan), 0.1), "center"),
    (lambda: sphere_cover(3), "m"),
    (lambda: enclosing_ball(np.ones((4, 3, 3))), "Rs"),
    (lambda: cap_prism(BALL, [0.0, 0.0, 0.0]), "point"),
    (lambda: cap_prism(BALL, [1.0, 0.0, 0.0], sides=2), "sides"),
    (lambda: Polytope.from_vertices(np.zeros((4, 3))), "points"),
    # dynamics
    (lambda: RigidBody([1.0, 1.0, 3.0], [0.0, 0.0, 1.0]), "inertia"),
    (lambda: RigidBody([-1.0, 1.0, 1.0], [0.0, 0.0, 1.0]), "inertia"),
    (lambda: RigidBody([1.0, 1.0, 1.0], [0.0, 1.0]), "omega"),
    (lambda: RigidBody([1.0, 1.0, 1.0], [0.0, 0.0, 1.0], omega_frame="inertial"), "omega_frame"),
    (lambda: RigidBody([1.0, 1.0, 1.0], [0.0, 0.0, 1.0], omega_radius=-1.0), "omega_radius"),
    (lambda: DoubleIntegrator(0.0), "mass"),
    (lambda: HCW(-0.001), "mean_motion"),
    (lambda: Dynamics("f", 2, 1), "f"),
    # reach
    (lambda: target_tube(BODY, BALL, [0.0, -1.0], [1.0, 0.0, 0.0]), "times"),
    (lambda: target_tube(BODY, BALL, [0.0, 1.0], [1.0, 0.0, np.inf]), "grasp_point"),
    (lambda: target_tube(BODY, "ball", [0.0, 1.0], [1.0, 0.0, 0.0]), "orientation"),
    (
        lambda: rollouts(
            DoubleIntegrator(1.0), np.zeros(6), np.zeros((3, 3)), -1.0, sphere_cover(8)[0], 1.0
        ),
        "radius",
    ),
    (lambda: temporal_coverage(np.zeros((2, 3)), 0.0, 1.0), "dt"),
    # the RG-OCP
    (lambda: problem(N=0), "N"),
    (lambda: problem(dt=-1.0), "dt"),
    (lambda: problem(u_max=0.0), "u_max"),
    (lambda: problem(x0=np.zeros(5)), "x0"),
    (lambda: problem(target_vertices=np.zeros((4, 2))), "target_vertices"),
    (lambda: problem(nominal_endpoint=[np.nan, 0.0, 0.0]), "nominal_endpoint"),
    (lambda: problem(delta_nom=-0.1), "delta_nom"),
    (lambda: problem(directions=3), "directions"),
    (lambda: problem(control_set="sphere"), "control_set"),
    (lambda: problem(v_max=-0.25), "v_max"),
    (lambda: problem(state_lower=np.ones(6), state_upper=np.zeros(6)), "state_lower"),
    (lambda: problem(obstacles=(Halfspace([1.0, 0.0], 1.0),)), "obstacles[0]"),
    (lambda: problem(state_lower=np.full(6, np.inf)), "state_lower"),
    (lambda: problem(state_upper=["a"] * 6), "state_upper"),
    (lambda: problem(lipschitz=(1.0,)), "lipschitz"),
    (
        lambda: target_tube(
            RigidBody([29.2, 30.0, 38.4], [0.0, 0.07, 0.0], omega_radius=0.01),
            BALL,
            [0.0, 1.0],
            [1.0, 0.0, 0.0],
            omega_cover=3,
        ),
        "omega_cover",
    ),
    (lambda: Halfspace([0.0, 0.0, 0.0], 1.0), "normal"),
    (lambda: solve(problem(), method="newton"), "method"),
    (lambda: solve(problem(), solver="NO_SUCH_SOLVER"), "solver"),
    (lambda: solve("problem"), "problem"),
    # scenarios
    (lambda: load({"target": {"inertai": [1.0, 1.0, 1.0]}}), "target.inertia"),
    (lambda: load({"chaser": {"model": "unicycle"}}), "chaser.model"),
    (lambda: scenario("target", "orientation_radius", 1.7), "radius"),
    (lambda: scenario("chaser", "mass", -32.0), "chaser.mass"),
    (lambda: scenario("chaser", "x0", [0.0, 0.0]), "chaser.x0"),
    (lambda: scenario("target", "samples", 2), "samples"),
]


@pytest.mark.parametrize(("call", "name"), CASES, ids=[c[1] for c in CASES])
def test_bad_input_raises_the_library_error_naming_the_argument(call, name):
    with pytest.raises(RGOCPError) as info:
        call()
    assert isinstance(info.value, InvalidInputError | RGOCPError)
    assert f"`{name}`" in str(info.value) or name in str(info.value), str(info.value)


def test_there_are_at_least_thirty_cases():
    assert len(CASES) >= 30


def test_an_infeasible_problem_is_a_status_not_an_exception():
    tight = problem(v_max=0.01)
    result = solve(tight)
    assert result.status == "infeasible" and not result.success
    assert "v_max" in result.reason
    assert np.all(np.isnan(result.u_nominal))


def test_same_input_same_output_bit_for_bit():
    first = solve(problem())
    second = solve(dataclasses.replace(problem()))
    assert first.status == "solved"
    assert np.array_equal(first.u_nominal, second.u_nominal)
    assert first.cost == second.cost


def test_obstacles_need_the_velocities_to_be_the_positions_derivatives():
    """The RTC's speed bound ``sqrt(d) v_max`` rests on ``p' = v`` (the red team's escapes: a
    chaser in a current, ``p' = v + c``, 81 mm into a floor between samples; a speed limit on
    two of three axes): such models with obstacles are refused, naming `velocity_indices`;
    without obstacles they have no speed bound; the built-in models keep theirs."""
    from rgocp.dynamics import LinearDynamics

    floor = (Halfspace([0.0, 0.0, -1.0], 0.0),)
    A = np.zeros((9, 9))
    A[0:3, 3:6] = A[0:3, 6:9] = np.eye(3)  # p' = v + c, c' = 0
    B = np.zeros((9, 3))
    B[3:6] = np.eye(3)
    current = LinearDynamics(A, B, position_indices=[0, 1, 2], velocity_indices=[3, 4, 5])
    planar = DoubleIntegrator(32.0)
    planar = LinearDynamics(planar.A, planar.B, position_indices=[0, 1, 2], velocity_indices=[3, 4])
    for dynamics, x0 in ((current, np.zeros(9)), (planar, np.zeros(6))):
        with pytest.raises(InvalidInputError, match="`velocity_indices` to be the positions' time"):
            problem(dynamics=dynamics, x0=x0, obstacles=floor)
    assert problem(dynamics=current, x0=np.zeros(9)).speed_bound() is None
    for dynamics in (DoubleIntegrator(32.0), HCW(0.02, 32.0)):
        assert problem(dynamics=dynamics, obstacles=floor).speed_bound() == np.sqrt(3) * 0.25
