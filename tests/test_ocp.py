"""The RG-OCP on the built-in scenarios, checked by independent dense sampling.

Every guarantee of a solution (limits for the whole control set, containment of the target,
obstacle clearance between samples) is checked against closed-form double-integrator motion and
scipy's linprog / ConvexHull from ``ocp_reference``, never against the formulation's own rows.
"""

import dataclasses
import re

import numpy as np
import pytest
from ocp_reference import (
    axis_offsets,
    convex_weights,
    double_integrator_along,
    double_integrator_states,
    hull_margin,
    offset_gain_velocity,
    unit_ball,
    unit_sphere,
)
from reference import propagate_attitude, random_tangent_ball
from scipy.spatial.transform import Rotation

import rgocp.scenario as scenarios
from rgocp.ocp import RGOCP, ConvexRGOCP, solve

# The paper scenario's values, restated here so that the checks do not read them back from the
# problem they check.
MASS, DT, N = 32.0, 1.0, 30
U_MAX, V_MAX, DELTA_NOM = 0.5, 0.25, 0.05
X0 = np.zeros(6)
INERTIA = np.array([29.2, 30.0, 38.4])
OMEGA_WORLD = np.array([0.0, 0.0698, 0.0])
RHO, GRASP, CENTER = 0.17, np.array([1.0, 0.0, 0.0]), np.array([5.5, 0.0, 0.0])


@pytest.fixture(scope="module")
def paper():
    # The paper's chain: a padded geodesic ball lifted to its 8-vertex prism (2000 samples keep
    # it feasible), and its sampled containment with 32 directions, which both methods pose (the
    # other forms and the lifted set: test_containment, test_lifted, test_scp_obstacles).
    scenario = scenarios.load("paper_prism")
    tube, problem = scenarios.build(scenario)
    return scenario, tube, problem


@pytest.fixture(scope="module")
def results(paper):
    problem = paper[2]
    return {method: solve(problem, method) for method in ("convex", "scp")}


@pytest.fixture(scope="module")
def offsets():
    """Offsets of the unit ball: uniform inside, uniform on the sphere, and the axis extremes."""
    rng = np.random.default_rng(20240531)
    return np.vstack([unit_ball(2000, 3, rng), unit_sphere(2000, 3, rng), axis_offsets(3)])


def sampled_controls(result):
    """The controls ``u* + R s_j`` of the result's directions, shape (M, N, 3)."""
    return result.u_nominal[None] + result.R_delta * result.directions[:, None, :]


def endpoints(controls):
    return double_integrator_states(X0, controls, DT, MASS)[:, -1, :3]


def test_scenario_matches_the_paper_values(paper):
    _, tube, problem = paper
    assert problem.N == N and problem.dt == DT and problem.dynamics.mass == MASS
    assert (problem.u_max, problem.v_max, problem.delta_nom) == (U_MAX, V_MAX, DELTA_NOM)
    assert np.array_equal(problem.x0, X0)
    assert problem.target_vertices.shape == (8, 3)
    # The same vertices (the target set lists its hull vertices in its own order).
    assert np.array_equal(
        np.unique(problem.target_vertices, axis=0), np.unique(tube.polytopes[-1].vertices, axis=0)
    )


# -- convex and SCP agree ------------------------------------------------------------------------


def test_convex_and_scp_reach_the_same_optimum(results):
    convex, scp = results["convex"], results["scp"]
    assert convex.status == scp.status == "solved"
    assert convex.success and scp.success
    assert abs(scp.cost - convex.cost) <= 1e-6 * convex.cost
    assert np.max(np.abs(scp.u_nominal - convex.u_nominal)) <= 1e-5
    assert abs(scp.R_delta - convex.R_delta) <= 1e-6
    assert convex.R_delta > 0.01  # a genuine control set, not a single trajectory
    # The cost is the documented one, recomputed from the solution.
    recomputed = 0.5 * (np.sum(convex.u_nominal**2) + N * convex.R_delta**2)
    assert recomputed == pytest.approx(convex.cost, rel=1e-7)


# -- containment ---------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["convex", "scp"])
def test_vertices_are_convex_combinations_with_lambda(paper, results, method):
    result = results[method]
    lam = result.Lambda
    assert lam.shape == (8, 32)
    assert np.all(lam >= 0) and np.allclose(lam.sum(axis=1), 1.0, atol=1e-12)
    ends = endpoints(sampled_controls(result))
    # The library's rollouts are those of the exact double integrator.
    assert np.max(np.abs(result.rollouts[:, -1, :3] - ends)) <= 1e-10
    assert np.max(np.abs(lam @ ends - paper[2].target_vertices)) <= 1e-6


@pytest.mark.parametrize("method", ["convex", "scp"])
def test_vertices_lie_in_the_hull_of_fresh_endpoints(paper, results, method):
    vertices = paper[2].target_vertices
    result = results[method]
    ends = endpoints(sampled_controls(result))
    misfit = [convex_weights(ends, y)[1] for y in vertices]
    assert max(misfit) <= 1e-6, f"a vertex lies {max(misfit):.3g} m outside the hull"
    # Not vacuous: a control ball shrunk by 0.1 % no longer contains the target.
    shrunk = result.u_nominal[None] + 0.999 * result.R_delta * result.directions[:, None, :]
    ends = endpoints(shrunk)
    assert max(convex_weights(ends, y)[1] for y in vertices) > 1e-5


# -- limits over the whole control set -----------------------------------------------------------


@pytest.mark.parametrize("method", ["convex", "scp"])
def test_every_control_of_the_set_respects_the_limits(paper, results, offsets, method):
    problem, result = paper[2], results[method]
    controls = result.u_nominal[None] + result.R_delta * offsets[:, None, :]
    assert np.max(np.abs(controls)) <= U_MAX + 1e-9
    states = double_integrator_states(X0, controls, DT, MASS)
    # Velocity is affine within each interval, so its extremes are at the sample times.
    speed = np.abs(states[:, :, 3:]).max()
    assert speed <= V_MAX + 1e-7
    nominal = double_integrator_states(X0, result.u_nominal[None], DT, MASS)[0]
    assert np.max(np.abs(nominal - result.x_nominal)) <= 1e-9
    assert np.max(np.abs(nominal[-1, :3] - problem.nominal_endpoint)) <= DELTA_NOM + 1e-9
    # The axis offsets attain the worst case of the box limits: the limits are reached.
    assert speed >= V_MAX - 1e-6
    assert np.max(np.abs(controls)) >= U_MAX - 1e-6


# -- the target tube, end to end -----------------------------------------------------------------


@pytest.fixture(scope="module")
def target_endpoints():
    """10^4 grasp points of the target at T_f by solve_ivp, plus the nominal one (first)."""
    rng = np.random.default_rng(7)
    xi = np.vstack([np.zeros(3), random_tangent_ball(10_000, RHO, rng)])
    R0 = Rotation.from_rotvec(xi).as_matrix()  # the scenario's ball is centred on I
    w0 = np.einsum("kji,j->ki", R0, OMEGA_WORLD)  # the rate is known in the world frame
    R, _ = propagate_attitude(INERTIA, R0, w0, np.array([0.0, N * DT]))
    return CENTER + R[:, -1] @ GRASP


def test_target_polytope_holds_every_configuration(paper, target_endpoints):
    problem = paper[2]
    margin = hull_margin(problem.target_vertices, target_endpoints)
    assert np.all(margin <= 1e-9), f"a grasp point escapes by {margin.max():.3g} m"
    # Not vacuous: the realisations reach the polytope's boundary.
    assert margin.max() > -1e-3
    assert np.max(np.abs(target_endpoints[0] - problem.nominal_endpoint)) <= 1e-8


@pytest.mark.parametrize("method", ["convex", "scp"])
def test_every_polytope_point_is_reached_by_a_control_of_the_set(paper, results, method):
    problem, result = paper[2], results[method]
    vertices = problem.target_vertices
    rng = np.random.default_rng(3)
    # Random convex combinations of the vertices, the vertices themselves, and points uniform in
    # the polytope (rejection from its box) written as combinations of the vertices by linprog.
    weights = [rng.dirichlet(np.ones(8), size=300), np.eye(8)]
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    box = low + (high - low) * rng.random((400, 3))
    inside = box[hull_margin(vertices, box) < 0][:40]
    assert len(inside) == 40
    fits = [convex_weights(vertices, y) for y in inside]
    assert max(misfit for _, misfit in fits) <= 1e-9
    weights.append(np.array([w for w, _ in fits]))
    weights = np.vstack(weights)
    points = weights @ vertices
    # A convex combination of the sampled control sequences: a control of the set.
    controls = np.einsum("qj,jka->qka", weights @ result.Lambda, sampled_controls(result))
    offsets = (controls - result.u_nominal[None]) / result.R_delta
    assert np.all(np.linalg.norm(offsets, axis=2) <= 1 + 1e-9)
    assert np.ptp(offsets, axis=1).max() <= 1e-12  # one offset held over the horizon
    reached = endpoints(controls)
    assert np.max(np.abs(reached - points)) <= 1e-6


# -- active constraints --------------------------------------------------------------------------


def test_control_velocity_and_containment_are_active(paper, results):
    problem, result = paper[2], results["convex"]
    u, R = result.u_nominal, result.R_delta
    assert np.max(np.abs(u) + R) == pytest.approx(U_MAX, abs=1e-6)
    nominal = double_integrator_states(X0, u[None], DT, MASS)[0]
    gain = offset_gain_velocity(N, DT, MASS)  # |G_v(t_k)^T e_c|, derived independently
    worst = np.max(np.abs(nominal[:, 3:]) + R * gain[:, None])
    assert worst == pytest.approx(V_MAX, abs=1e-6)
    ends = endpoints(sampled_controls(result))
    margin = hull_margin(ends, problem.target_vertices)
    assert np.all(margin <= 1e-7)
    assert margin.max() >= -1e-6, "no target vertex on the boundary of the hull"


# -- infeasibility and re-solves -----------------------------------------------------------------


@pytest.mark.parametrize("method", ["auto", "convex", "scp"])
def test_too_strict_velocity_limit_is_infeasible_not_an_error(paper, method):
    problem = dataclasses.replace(paper[2], v_max=0.2)
    result = solve(problem, method)
    assert result.status == "infeasible"
    assert not result.success
    assert isinstance(result.reason, str) and "v_max" in result.reason
    for array in (result.u_nominal, result.x_nominal, result.Lambda, result.rollouts):
        assert np.all(np.isnan(array))
    assert result.u_nominal.shape == (N, 3) and result.Lambda.shape == (8, 32)
    assert np.isnan(result.R_delta) and np.isnan(result.cost)


def test_infeasibility_diagnosis_names_the_limit_that_suffices(paper):
    problem = dataclasses.replace(paper[2], v_max=0.2)
    reason = solve(problem).reason
    match = re.search(
        r"`v_max` of this program \(0.2 m/s\) rises by [0-9.e+-]+ m/s to ([0-9.]+) m/s", reason
    )
    assert match, reason
    needed = float(match.group(1))
    assert 0.2 < needed < V_MAX
    # The loosening is enough and (to its printed precision) no more than enough.
    assert solve(dataclasses.replace(problem, v_max=needed + 1e-4)).status == "solved"
    assert solve(dataclasses.replace(problem, v_max=needed - 1e-3)).status == "infeasible"


def test_moved_target_is_resolved_without_rebuilding(paper, results):
    problem = paper[2]
    shift = np.array([0.03, -0.02, 0.01])
    program = ConvexRGOCP(problem)
    first = program.solve()
    cvxpy_problem = program.program.cvxpy_problem
    compiled = cvxpy_problem._cache.param_prog  # cvxpy's compiled parametric program
    assert compiled is not None
    moved = program.solve(target_vertices=problem.target_vertices + shift)
    fresh = solve(
        dataclasses.replace(problem, target_vertices=problem.target_vertices + shift), "convex"
    )
    assert program.program.cvxpy_problem is cvxpy_problem
    assert cvxpy_problem._cache.param_prog is compiled
    assert moved.status == fresh.status == "solved"
    assert moved.cost == pytest.approx(fresh.cost, rel=1e-7)
    assert np.max(np.abs(moved.u_nominal - fresh.u_nominal)) <= 1e-5
    # Not vacuous: the shift changes the optimum, and going back restores it.
    assert abs(moved.cost - first.cost) > 1e-3 * first.cost
    back = program.solve(target_vertices=problem.target_vertices)
    assert back.cost == pytest.approx(results["convex"].cost, rel=1e-7)


# -- obstacles -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def obstacle_problem():
    scenario = scenarios.load("paper_obstacle")
    scenario["target"].update(enclosure="prism", samples=2000)
    scenario["chaser"]["directions"] = 32
    # The prism's optimum dips lower than the lifted set's: the floor of the earlier scenario.
    scenario["chaser"]["obstacles"] = [{"normal": [0.0, 0.0, -1.0], "offset": -1.4}]
    problem = scenarios.build(scenario)[1]
    return dataclasses.replace(problem, containment="sampled")  # the paper's form


@pytest.fixture(scope="module")
def obstacle_results(obstacle_problem):
    return {method: solve(obstacle_problem, method) for method in ("scp", "convex")}


def clearance(result, offsets, normal, offset, points=60):
    """Largest ``p.x + h`` over the trajectories of ``u* + R s``, 61 times per interval."""
    controls = result.u_nominal[None] + result.R_delta * offsets[:, None, :]
    return float(double_integrator_along(X0, controls, DT, MASS, normal, points).max() + offset)


@pytest.mark.parametrize("method", ["scp", "convex"])
def test_obstacle_holds_between_samples_for_the_whole_set(
    obstacle_problem, obstacle_results, offsets, method
):
    result = obstacle_results[method]
    assert result.status == "solved"
    assert len(obstacle_problem.obstacles) == 1
    for obstacle in obstacle_problem.obstacles:
        worst = clearance(result, offsets, obstacle.normal, obstacle.offset)
        assert worst <= 0.0, f"{method}: a trajectory crosses the obstacle by {worst:.3g} m"


def test_clearance_check_catches_a_crossing(paper, results, offsets):
    # The unobstructed optimum dips to within 6 cm of z = -1.4: a floor 10 cm higher is crossed.
    assert clearance(results["convex"], offsets, np.array([0.0, 0.0, -1.0]), -1.3) > 0.0


def test_scp_obstacle_bound_is_no_worse_and_the_obstacle_is_active(
    paper, obstacle_problem, obstacle_results
):
    scp, convex = obstacle_results["scp"], obstacle_results["convex"]
    assert scp.cost <= convex.cost + 1e-9
    free = solve(dataclasses.replace(obstacle_problem, obstacles=()), "scp")
    assert free.status == "solved"
    assert free.cost < scp.cost - 1e-3
    # The obstacle is the only difference from the paper scenario.
    assert np.array_equal(obstacle_problem.target_vertices, paper[2].target_vertices)


def test_problem_is_a_frozen_dataclass(paper):
    # dataclasses.replace is how the tests derive variants: it must re-validate.
    with pytest.raises(ValueError):
        dataclasses.replace(paper[2], v_max=-1.0)
    assert isinstance(dataclasses.replace(paper[2], v_max=0.3), RGOCP)
