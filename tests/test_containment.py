"""The containment forms and the control sets of the linear RG-OCP, checked independently.

The reference motion is closed form (double integrator) or an expm discretisation written here
(HCW); the worst cases over the control set are found by brute force over per-step offsets, never
from the formulation's own rows.
"""

import dataclasses

import numpy as np
import pytest
from ocp_reference import double_integrator_states, unit_sphere
from reference import propagate_attitude, random_tangent_ball
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

import rgocp.scenario as scenarios
from rgocp.dynamics import LinearDynamics
from rgocp.errors import InvalidInputError
from rgocp.geometry import TargetSet
from rgocp.ocp import QPRGOCP, RGOCP, ConvexRGOCP
from rgocp.ocp.problem import Halfspace

MASS, DT, N, T = 32.0, 1.0, 30, 30.0


@pytest.fixture(scope="module")
def paper():
    scenario = scenarios.load("paper")
    tube, problem = scenarios.build(scenario)
    body, ball = scenarios.target_body(scenario)
    return tube, body, ball, problem


@pytest.fixture(scope="module")
def true_points():
    """Grasp points at T_f of 3000 target realisations, from the scenario's numbers alone:
    rotation vectors uniform in the orientation ball (a quarter on its boundary), the world
    rate in body axes, solve_ivp (tests/reference.py), nothing of rgocp's propagation."""
    target, chaser = (scenarios.load("paper")[key] for key in ("target", "chaser"))
    # The oracle covers the paper's target: no rate or centre uncertainty, a fixed centre.
    assert target["omega_radius"] == 0 and target["center_radius"] == 0
    assert target["omega_frame"] == "world" and len(np.shape(target["orientation"])) == 1
    rng = np.random.default_rng(7)
    xi = random_tangent_ball(3000, target["orientation_radius"], rng, boundary_fraction=0.25)
    centre = Rotation.from_rotvec(target["orientation"]).as_matrix()
    R0 = centre @ Rotation.from_rotvec(xi).as_matrix()  # R0(xi) = Ro exp(hat xi)
    w0 = np.einsum("kji,j->ki", R0, target["omega"])  # R0^T omega
    T = chaser["N"] * chaser["dt"]
    R, _ = propagate_attitude(target["inertia"], R0, w0, np.array([0.0, T]), 1e-11, 1e-12)
    return np.asarray(target["center"]) + R[:, -1] @ np.asarray(target["grasp_point"])


@pytest.fixture(scope="module")
def on_truth(paper, true_points):
    """The paper problem with the hull of the realisations as its target, in every form."""
    problem = dataclasses.replace(paper[3], target=TargetSet(true_points))
    out = {}
    for form, directions in (("exact", 32), ("facets", 32), ("sampled", 32), ("facets", 256)):
        p = dataclasses.replace(problem, containment=form, directions=directions)
        out[form, directions] = ConvexRGOCP(p).solve()
    return problem, out


def test_facet_form_has_the_sampled_forms_optimum(on_truth):
    _, out = on_truth
    facets, sampled = out["facets", 32], out["sampled", 32]
    assert facets.status == sampled.status == "solved"
    assert facets.certified and sampled.certified
    assert facets.R_delta == pytest.approx(sampled.R_delta, rel=1e-5)
    assert facets.cost == pytest.approx(sampled.cost, rel=1e-6)


def test_exact_form_is_the_limit_of_the_sampled_ones(on_truth):
    _, out = on_truth
    exact = out["exact", 32].R_delta
    coarse, fine = out["facets", 32].R_delta, out["facets", 256].R_delta
    # Sampled endpoints are inside the ellipsoid: more directions, closer from above.
    assert exact < fine < coarse
    assert fine <= 1.03 * exact
    assert coarse >= 1.05 * exact  # the paper's 32 directions do cost something


def test_every_realisation_is_reached_by_an_offset_of_the_exact_answer(on_truth, true_points):
    _, out = on_truth
    result = out["exact", 32]
    u, R = result.u_nominal, result.R_delta
    # Double integrator: the endpoint moves by (T^2 / 2m) s under a constant offset s.
    end = double_integrator_states(np.zeros(6), u[None], DT, MASS)[0, -1, :3]
    s = (true_points - end) / (R * T**2 / (2 * MASS))
    assert np.linalg.norm(s, axis=1).max() <= 1.0
    reached = double_integrator_states(np.zeros(6), u[None] + R * s[:40, None, :], DT, MASS)
    assert np.abs(reached[:, -1, :3] - true_points[:40]).max() <= 1e-9
    # The optimum is tight: some realisation needs the whole ball.
    assert np.linalg.norm(s, axis=1).max() >= 1.0 - 1e-4


def test_the_pad_is_contained_exactly(paper):
    problem = paper[3]
    padded = dataclasses.replace(
        problem, target=TargetSet(problem.target.vertices, 0.02), containment="exact"
    )
    result = ConvexRGOCP(padded).solve()
    assert result.certified
    u, R = result.u_nominal, result.R_delta
    end = double_integrator_states(np.zeros(6), u[None], DT, MASS)[0, -1, :3]
    rng = np.random.default_rng(3)
    sphere = unit_sphere(5000, 3, rng)
    points = padded.target.vertices[rng.integers(len(padded.target.vertices), size=5000)]
    s = (points + 0.02 * sphere - end) / (R * T**2 / (2 * MASS))
    assert np.linalg.norm(s, axis=1).max() <= 1.0
    # Padding costs radius: the same target without the pad needs less.
    assert R > ConvexRGOCP(dataclasses.replace(padded, target=problem.target)).solve().R_delta


def test_qp_facets_match_the_cvxpy_facets(on_truth):
    problem, out = on_truth
    p = dataclasses.replace(problem, containment="facets", directions=256)
    qp = QPRGOCP(p, "piqp").solve()
    assert qp.certified and qp.cost == pytest.approx(out["facets", 256].cost, rel=1e-6)


def test_exact_is_not_a_qp(paper):
    with pytest.raises(InvalidInputError, match=r"containment.*facets"):
        QPRGOCP(dataclasses.replace(paper[3], containment="exact"), "piqp")


def _hcw_steps(n, mass, dt, N):
    """Per-step responses H[k, j] of HCW by an expm written here, shape (N+1, N, 6, 3)."""
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3, 0], A[3, 4], A[4, 3], A[5, 2] = 3 * n**2, 2 * n, -2 * n, -(n**2)
    B = np.vstack([np.zeros((3, 3)), np.eye(3) / mass])
    block = expm(np.block([[A, B], [np.zeros((3, 9))]]) * dt)
    Ad, Bd = block[:6, :6], block[:6, 6:]
    H = np.zeros((N + 1, N, 6, 3))
    for j in range(N):
        H[j + 1, j] = Bd
        for k in range(j + 1, N):
            H[k + 1, j] = Ad @ H[k, j]
    return Ad, Bd, H


def _worst_velocity(u, R, x0, n, mass, dt):
    """max over per-step offsets |s_k| <= 1 of |v| at the samples, by its attaining offsets."""
    Ad, Bd, H = _hcw_steps(n, mass, dt, len(u))
    x = [x0]
    for uk in u:
        x.append(Ad @ x[-1] + Bd @ uk)
    x = np.array(x)
    rows = H[:, :, 3:, :]  # (N+1, N, 3, 3): velocity rows
    worst = np.abs(x[:, 3:]) + R * np.linalg.norm(rows, axis=3).sum(axis=1)
    return float(worst.max())


@pytest.mark.parametrize("offsets", ["constant", "per_step"])
def test_hcw_per_step_offsets_need_the_per_step_limits(offsets):
    n = 0.02
    base = scenarios.load("paper")
    base["chaser"].update(model="hcw", mean_motion=n)
    _, problem = scenarios.build(base)
    result = ConvexRGOCP(dataclasses.replace(problem, offsets=offsets)).solve()
    assert result.status == "solved" and result.certified
    worst = _worst_velocity(result.u_nominal, result.R_delta, problem.x0, n, MASS, DT)
    if offsets == "per_step":
        assert worst <= problem.v_max
    else:
        # Planned for one offset, the paper's per-step control set breaks the limit.
        assert worst > problem.v_max + 1e-4


def test_offset_start_commits_the_first_steps(paper):
    problem = dataclasses.replace(paper[3], offset_start=5)
    result = ConvexRGOCP(problem).solve()
    assert result.certified
    u, R = result.u_nominal, result.R_delta
    # The offset acts from step 5 on: the endpoint moves by sum_{j >= 5} (T - (j + 1/2) dt) dt / m.
    gain = sum((T - (j + 0.5) * DT) * DT / MASS for j in range(5, N))
    end = double_integrator_states(np.zeros(6), u[None], DT, MASS)[0, -1, :3]
    s = (problem.target.vertices - end) / (R * gain)
    assert np.linalg.norm(s, axis=1).max() <= 1.0
    assert R > ConvexRGOCP(paper[3]).solve().R_delta  # fewer steps to act: a larger radius


def test_an_endpoint_the_offset_cannot_move_is_a_clear_error():
    # The control does not act on z: the reachable set is flat.
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    B = np.zeros((6, 3))
    B[3, 0] = B[4, 1] = 1.0
    dynamics = LinearDynamics(A, B, position_indices=[0, 1, 2], velocity_indices=[3, 4, 5])
    problem = RGOCP(
        dynamics=dynamics,
        x0=np.zeros(6),
        N=10,
        dt=1.0,
        u_max=1.0,
        target=TargetSet(np.eye(3)),
        nominal_endpoint=np.zeros(3),
        delta_nom=1.0,
    )
    with pytest.raises(InvalidInputError, match="2 of 3 directions"):
        ConvexRGOCP(problem)


def test_a_loose_solver_is_not_certified_unless_the_recheck_holds(paper):
    # SCS stops at about 1e-4: its answer must pass the exact re-check to be certified, and a
    # certified answer must hold on the independent closed-form motion.
    result = ConvexRGOCP(paper[3], "SCS").solve()
    assert result.status in ("solved", "inaccurate")
    u, R, s = result.u_nominal, result.R_delta, result.witnesses
    states = double_integrator_states(np.zeros(6), u[None] + R * s[:, None, :], DT, MASS)
    reaches = np.abs(states[:, -1, :3] - paper[3].target.vertices).max() <= 1e-9
    holds = (
        np.linalg.norm(s, axis=1).max() <= 1.0 and np.abs(u).max() + R <= paper[3].u_max and reaches
    )
    assert not result.certified or holds


def test_the_recheck_catches_an_answer_a_hair_outside(paper):
    from rgocp.ocp.certificate import recheck

    solver = ConvexRGOCP(paper[3])
    result = solver.solve()
    args = (solver.model, solver.response, solver.containment, solver.target)
    state = (solver.endpoint, solver.x0)
    u, R = result.u_nominal, result.R_delta
    assert recheck(paper[3], *args, *state, u, R).holds
    # Past the margin (1e-6 relative), 1e-9 N more radius breaks the active limits.
    over = R + 1e-6 * paper[3].u_max + 1e-9
    check = recheck(paper[3], *args, *state, u, over)
    assert not check.holds and check.where.split(":")[0] in ("u_max", "v_max")
    # A smaller radius misses the target.
    check = recheck(paper[3], *args, *state, u, 0.99 * R)
    assert not check.holds and "containment" in check.where


def test_the_direct_conic_path_has_the_cvxpy_optimum_and_resolves(paper, true_points):
    from rgocp.ocp import ConicRGOCP

    problem = dataclasses.replace(paper[3], containment="exact")
    conic = ConicRGOCP(problem)
    first = conic.solve()
    reference = ConvexRGOCP(problem).solve()
    assert first.certified and first.cost == pytest.approx(reference.cost, rel=1e-7)
    assert np.abs(first.u_nominal - reference.u_nominal).max() <= 1e-5
    # A re-solve with a larger target (more hull vertices than built cones) rebuilds once and
    # agrees with a fresh build.
    bigger = TargetSet(true_points, 0.005)
    again = conic.solve(target=bigger, x0=np.full(6, 1e-3))
    fresh = ConvexRGOCP(dataclasses.replace(problem, target=bigger, x0=np.full(6, 1e-3))).solve()
    assert again.certified and again.cost == pytest.approx(fresh.cost, rel=1e-7)
    assert again.timings_ms["build"] > 0.0
    # And back to the small one without a rebuild (spare cones repeat a point).
    back = conic.solve(target=problem.target, x0=problem.x0)
    assert back.timings_ms["build"] == 0.0 and back.cost == pytest.approx(first.cost, rel=1e-7)
    with pytest.raises(InvalidInputError, match="tol_feasx"):
        ConicRGOCP(problem, tol_feasx=1e-9)


def _worst_clearance(u, R, x0, n, mass, dt, normal, offset, points=20):
    """max over per-step offsets |s_k| <= 1 and over time of ``normal . p(t) + offset``.

    Exact for the plane: at time ``t`` in interval ``k`` the position is affine in the
    offsets, ``p(t) = p_nom(t) + R sum_j Q_j(t) s_j``, so the worst is attained by
    ``s_j = Q_j^T normal / |Q_j^T normal|``; ``Q_j`` by an expm written here (``points``
    times per interval).
    """
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3, 0], A[3, 4], A[4, 3], A[5, 2] = 3 * n**2, 2 * n, -2 * n, -(n**2)
    B = np.vstack([np.zeros((3, 3)), np.eye(3) / mass])
    Ad, _, H = _hcw_steps(n, mass, dt, len(u))
    x = [x0]
    for uk in u:
        x.append(Ad @ x[-1] + expm(np.block([[A, B], [np.zeros((3, 9))]]) * dt)[:6, 6:] @ uk)
    worst = -np.inf
    for tau in np.linspace(0.0, dt, points + 1)[1:]:
        block = expm(np.block([[A, B], [np.zeros((3, 9))]]) * tau)
        Phi, Gam = block[:6, :6], block[:6, 6:]  # flow and partial-step input over tau
        for k in range(len(u)):
            state = Phi @ x[k] + Gam @ u[k]
            Q = [Phi @ H[k, j] for j in range(k)] + [Gam]  # responses of p(t_k + tau)
            reach = sum(np.linalg.norm(q[:3].T @ normal) for q in Q)
            worst = max(worst, float(normal @ state[:3] + R * reach + offset))
    return worst


@pytest.mark.slow
def test_hcw_scp_obstacle_rows_hold_for_per_step_offsets():
    """The SCP's ellipsoid-support rows bound every per-step trajectory between samples."""
    n = 0.02
    base = scenarios.load("paper")
    base["chaser"].update(model="hcw", mean_motion=n)
    # No a_max: a linear chaser's velocity is within v_max at every time, which bounds its
    # speed between samples; were that wrong, the exact worst case below would show a crossing.
    unobstructed = scenarios.build(base)[1]
    result = ConvexRGOCP(unobstructed).solve()
    down = np.array([0.0, 0.0, -1.0])
    lowest = -_worst_clearance(
        result.u_nominal, result.R_delta, unobstructed.x0, n, MASS, DT, down, 0.0
    )
    # A floor 1 cm above the lowest point of the unobstructed plan's set (about -1.08 m; it
    # moves with the target's pad): without the rows that set crosses it, so they are needed.
    floor = (Halfspace(normal=down, offset=lowest + 0.01),)
    problem = dataclasses.replace(unobstructed, obstacles=floor)
    (obstacle,) = problem.obstacles
    free = _worst_clearance(
        result.u_nominal, result.R_delta, problem.x0, n, MASS, DT, obstacle.normal, obstacle.offset
    )
    assert free == pytest.approx(0.01, abs=1e-9)  # the unobstructed set crosses the floor
    from rgocp.ocp import solve

    planned = solve(problem, "scp")
    assert planned.status == "solved" and planned.certified, planned.reason
    worst = _worst_clearance(
        planned.u_nominal,
        planned.R_delta,
        problem.x0,
        n,
        MASS,
        DT,
        obstacle.normal,
        obstacle.offset,
    )
    # (measured: the closest per-step trajectory stays 6.5 cm above the floor, the price of
    # the ellipsoids' speed bound between samples)
    assert worst <= 0.0, f"a per-step trajectory crosses the floor by {worst:.3g} m"


def test_a_linear_chaser_needs_no_acceleration_bound_for_obstacles():
    """The RTC's speed bound of a linear chaser is sqrt(3) v_max: its velocity components are
    certified within v_max between samples too, so a user's a_max, true or not, changes
    nothing (the red team's a_max = 1e-4 m/s^2 was certified once and rested on it)."""
    honest = scenarios.build(scenarios.load("paper_obstacle"))[1]
    claimed = dataclasses.replace(honest, a_max=1e-4)
    assert honest.speed_bound() == claimed.speed_bound() == pytest.approx(np.sqrt(3) * 0.25)
    hcw = scenarios.load("paper")
    hcw["chaser"].update(model="hcw", mean_motion=0.02)
    floor = (Halfspace(normal=np.array([0.0, 0.0, -1.0]), offset=-1.08),)
    problem = dataclasses.replace(scenarios.build(hcw)[1], obstacles=floor)  # accepted
    assert problem.speed_bound() == pytest.approx(np.sqrt(3) * problem.v_max)


def _ball_exact_hcw(points):
    """HCW with ball controls and the exact containment, its target ``points`` (count) on a
    sphere about the scenario's own target: every one a hull vertex."""
    scenario = scenarios.load("paper")
    scenario["chaser"].update(model="hcw", mean_motion=0.02, control_set="ball")
    scenario["chaser"]["containment"] = "exact"
    problem = scenarios.build(scenario)[1]
    vertices = problem.target.vertices
    centre = vertices.mean(axis=0)
    radius = 0.5 * np.abs(vertices - centre).max()
    sphere = centre + radius * unit_sphere(points, 3, np.random.default_rng(1))
    return dataclasses.replace(problem, target=TargetSet(sphere, pad=problem.target.pad))


def test_an_exact_program_too_large_for_the_memory_is_refused_with_a_status():
    """48,471 points (the red team's target): cvxpy asked for a 52.9 GiB index array and
    raised MemoryError. The estimate refuses it first, with a status and what to change."""
    from rgocp.ocp import solve

    problem = _ball_exact_hcw(48_471)
    assert len(problem.target.vertices) == 48_471
    result = solve(problem)
    assert result.status == "solver_error" and not result.certified
    for words in ("containment = 'exact'", "48471 target points", "GiB", "'facets'", "fewer"):
        assert words in result.reason, result.reason


def test_the_memory_estimate_admits_a_moderate_target_and_a_memory_error_is_a_status(
    monkeypatch,
):
    import cvxpy as cp

    from rgocp.ocp import make_solver
    from rgocp.ocp.containment import CVXPY_MEMORY_BUDGET, cvxpy_compile_bytes

    problem = _ball_exact_hcw(400)
    # The estimate grows with the square of the points: 400 fit, 48,471 do not.
    assert cvxpy_compile_bytes(problem, "exact", 400) < CVXPY_MEMORY_BUDGET
    assert cvxpy_compile_bytes(problem, "exact", 48_471) > 30 * CVXPY_MEMORY_BUDGET
    program = make_solver(problem, "cvxpy:clarabel")
    assert program.solve().certified

    def exhausted(*args, **kwargs):
        raise MemoryError("Unable to allocate 52.9 GiB")

    from rgocp.ocp.clarabel_form import PersistentClarabel

    direct = make_solver(dataclasses.replace(problem, control_set="box"), "conic:clarabel")
    monkeypatch.setattr(cp.Problem, "solve", exhausted)
    monkeypatch.setattr(PersistentClarabel, "solve", exhausted)
    for result in (program.solve(), direct.solve()):
        assert result.status == "solver_error" and not result.certified
        assert "out of memory" in result.reason and "52.9 GiB" in result.reason


@pytest.mark.parametrize("scale", [(1.0, 1.0, 1.0), (1.0, 2.0, 0.5)])
def test_endpoint_facets_are_one_row_per_face_of_a_box(scale):
    """A box's corners and face centres: Qhull splits every face into triangles of one equation,
    and the facets must keep one row per face (6, not the triangles' 12 or more), with the box's
    own unit normals ``+-e_i`` and offsets ``scale_i``, whatever order Qhull gives them in."""
    from rgocp.ocp.control_set import endpoint_facets

    corners = np.array([[a, b, c] for a in (-1, 0, 1) for b in (-1, 0, 1) for c in (-1, 0, 1)])
    normals, offsets = endpoint_facets(np.diag(scale), corners.astype(float))
    truth = {(tuple(sign * np.eye(3)[i]), scale[i]) for i in range(3) for sign in (1.0, -1.0)}
    pairs = zip(normals, offsets, strict=True)
    found = {(tuple(np.round(a, 12) + 0.0), round(float(b), 12)) for a, b in pairs}
    assert len(normals) == 6
    assert found == truth
