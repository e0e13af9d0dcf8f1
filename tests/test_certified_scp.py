"""The certified (Brouwer) SCP for a quadratic-drag chaser, checked by independent simulation.

Every check integrates ``p' = v, v' = u/m - c|v|v`` with solve_ivp (DOP853, rtol 1e-10) from
``ocp_reference``: nothing of rgocp's integrator, Jacobians or bounds is reused. Witnesses are
found independently by Newton's method on the simulated endpoint map, with finite-difference
Jacobians of the simulation.
"""

import dataclasses

import numpy as np
import pytest
from ocp_reference import nonlinear_states, unit_ball, unit_sphere

import rgocp.scenario as scenarios
from rgocp.dynamics import QuadraticDrag
from rgocp.geometry import TargetSet
from rgocp.ocp import SCPRGOCP
from rgocp.reach.nonlinear_bounds import SecondOrderBound, drag_second_order_bound

MASS, DRAG, V_MAX, U_MAX = 32.0, 0.05, 0.4, 0.5


def field(x, u):
    v = x[:, 3:]
    return np.hstack([v, u / MASS - DRAG * np.linalg.norm(v, axis=1, keepdims=True) * v])


@pytest.fixture(scope="module")
def problem():
    paper = scenarios.build(scenarios.load("paper"))[1]
    return dataclasses.replace(paper, dynamics=QuadraticDrag(MASS, DRAG), v_max=V_MAX)


@pytest.fixture(scope="module")
def certified(problem):
    return SCPRGOCP(problem).solve()  # auto: certified, the drag model's bound is known


def endpoints(problem, u, R, offsets):
    """Simulated end positions of the constant offsets ``offsets`` (K, 3): (K, 3)."""
    controls = u[None] + R * offsets[:, None, :]
    return nonlinear_states(field, problem.x0, controls, problem.dt)[:, -1, :3]


def newton_witness(problem, u, R, y, iterations=8, h=1e-6):
    """``s`` with simulated ``E(s) = y`` for each target point ``y`` (M, 3): Newton from 0 with
    central-difference Jacobians, each point stopping on its own once its miss is below 1e-9;
    the probes of every point still iterating go into one stacked simulation (one solve_ivp
    per interval for all of them, not one per point). Returns ``s`` (M, 3) and the residuals
    ``|E(s) - y|`` (M,) of a fresh simulation of every ``s``."""
    y = np.atleast_2d(y)
    s = np.zeros_like(y)
    active = np.ones(len(y), dtype=bool)
    steps = np.vstack([np.zeros(3), h * np.eye(3), -h * np.eye(3)])
    for _ in range(iterations):
        if not np.any(active):
            break
        probes = (s[active][:, None] + steps[None]).reshape(-1, 3)
        ends = endpoints(problem, u, R, probes).reshape(-1, 7, 3)
        miss = ends[:, 0] - y[active]
        going = np.linalg.norm(miss, axis=1) >= 1e-9
        J = np.swapaxes(ends[:, 1:4] - ends[:, 4:7], 1, 2) / (2 * h)
        index = np.flatnonzero(active)
        s[index[going]] -= np.linalg.solve(J[going], miss[going][..., None])[..., 0]
        active[index[~going]] = False
    return s, np.linalg.norm(endpoints(problem, u, R, s) - y, axis=1)


def test_drag_is_certified(certified):
    r = certified
    assert r.status == "solved" and r.certified, r.reason
    assert "Brouwer" in r.reason and "constant over the horizon" in r.reason
    # what is proved: the ODE, through its distance to the RK4 map (README)
    assert "for the ODE itself" in r.reason
    assert r.R_delta > 0.01 and np.isfinite(r.cost)


def test_every_control_of_the_set_meets_the_limits(problem, certified):
    r = certified
    rng = np.random.default_rng(3)
    offsets = np.vstack([unit_sphere(150, 3, rng), unit_ball(150, 3, rng), np.eye(3), -np.eye(3)])
    controls = r.u_nominal[None] + r.R_delta * offsets[:, None, :]
    assert np.max(np.abs(controls)) <= U_MAX + 1e-12
    X = nonlinear_states(field, problem.x0, controls, problem.dt)
    assert np.max(np.abs(X[:, :, 3:])) <= V_MAX + 1e-9
    nominal = nonlinear_states(field, problem.x0, r.u_nominal[None], problem.dt)[0]
    gap = np.max(np.abs(nominal[-1, :3] - problem.nominal_endpoint))
    assert gap <= problem.delta_nom + 1e-8
    assert np.abs(r.x_nominal - nominal).max() <= 1e-8  # the result's nominal is the motion's


@pytest.mark.slow
def test_newton_finds_a_witness_in_the_ball_for_every_target_point(problem, certified):
    r = certified
    s, residual = newton_witness(problem, r.u_nominal, r.R_delta, problem.target_vertices)
    assert np.all(residual <= 1e-6), residual
    assert np.all(np.linalg.norm(s, axis=1) <= 1.0), np.linalg.norm(s, axis=1)


def test_second_order_bound_holds_on_simulated_endpoints(problem, certified):
    """``|E(s) - E(0) - R G s| <= K R^2 |s|^2 / 2`` on random offsets, by simulation."""
    r = certified
    bound = drag_second_order_bound(
        problem.dynamics, problem.N, problem.dt, np.sqrt(3) * V_MAX, np.sqrt(3) * U_MAX
    )
    K = bound.position[-1]
    h = 1e-5
    base = endpoints(problem, r.u_nominal, r.R_delta, np.vstack([np.zeros(3), h * np.eye(3)]))
    G = (base[1:] - base[0]).T / (h * r.R_delta)  # per unit offset times R
    rng = np.random.default_rng(5)
    offsets = np.vstack([unit_sphere(40, 3, rng), unit_ball(20, 3, rng)])
    ends = endpoints(problem, r.u_nominal, r.R_delta, offsets)
    remainder = np.linalg.norm(ends - base[0] - r.R_delta * offsets @ G.T, axis=1)
    allowed = K * r.R_delta**2 * np.sum(offsets**2, axis=1) / 2
    assert np.all(remainder <= allowed + 1e-8)
    assert np.max(remainder) > 0  # the drag matters: a linear model would leave no remainder


@pytest.mark.slow
def test_too_small_bound_is_caught_by_the_independent_witness_check(problem):
    """K = 0 (first order only) claims more than the dynamics give: Newton needs |s| > 1."""
    N = problem.N
    zero = SecondOrderBound(
        position=np.zeros(N + 1),
        velocity=np.zeros(N + 1),
        first_position=np.zeros(N + 1),
        first_velocity=np.zeros(N + 1),
        speed_bound=np.nan,
        description="deliberately too small (K = 0)",
    )
    r = SCPRGOCP(problem, formulation="certified", bound=zero).solve()
    assert r.status == "solved"
    norms = np.linalg.norm(
        newton_witness(problem, r.u_nominal, r.R_delta, problem.target_vertices)[0], axis=1
    )
    assert norms.max() > 1.0, norms


@pytest.mark.slow
def test_resolve_with_moved_target(problem, certified):
    program = SCPRGOCP(problem)
    first = program.solve()
    moved = program.solve(target=problem.target.translated([0.05, 0.0, 0.0]))
    assert moved.status == "solved" and moved.certified
    assert not np.allclose(moved.u_nominal, first.u_nominal)
    back = program.solve(target=problem.target)
    assert back.cost == pytest.approx(certified.cost, rel=1e-5)


def test_the_brouwer_certificate_refuses_what_it_cannot_prove(problem, certified):
    """Shown bad answers, the exact re-check at the final u* says no: a radius a hair too
    small for the target, and a v_max between the answer's first-order worst case and that
    plus the second-order term (only a check that keeps ``K`` in its limit rows refuses it;
    the first-order part is evaluated here from the simulated endpoint Jacobian)."""
    from rgocp.ocp.brouwer import BrouwerCertifier
    from rgocp.ocp.scp import known_bound

    assert certified.certified, certified.reason
    u, R = certified.u_nominal, certified.R_delta
    certifier = BrouwerCertifier(problem, known_bound(problem))

    def holds(c, radius):
        return c.check(u, radius, c.problem.target, c.problem.nominal_endpoint, c.problem.x0).holds

    assert holds(certifier, R)
    assert not holds(certifier, R * (1 - 1e-3))
    # A radius 1 % short: refused at the containment row, by its own value, relative to
    # u_max: max over the target points of |G^+ (y - E(0))| + |G^+|_2 (K R^2 / 2 + pad) - R,
    # with G by central differences of the simulation.
    short = 0.99 * R
    check = certifier.check(u, short, problem.target, problem.nominal_endpoint, problem.x0)
    h = 1e-6
    ends = endpoints(problem, u, 1.0, np.vstack([np.zeros(3), h * np.eye(3), -h * np.eye(3)]))
    pinv = np.linalg.pinv((ends[1:4] - ends[4:7]).T / (2 * h))
    K = float(known_bound(problem).position[-1])
    reach = np.linalg.norm((problem.target.vertices - ends[0]) @ pinv.T, axis=1)
    reach += np.linalg.norm(pinv, 2) * (0.5 * K * short**2 + problem.target.pad) - short
    assert check.where == "containment"
    assert check.worst == pytest.approx(reach.max() / problem.u_max, rel=1e-3)
    # First-order worst velocity over constant offsets, |v_nom| + R |dv/ds|, by finite
    # differences of the independent simulation.
    first = float(_velocity_rows(problem, u, R).max())
    assert first < V_MAX  # the answer keeps its limit with room for the second-order term
    squeezed = dataclasses.replace(problem, v_max=first + 1e-6)
    # The same K as the answer's (the squeezed limit would also shrink the stage speeds).
    assert not holds(BrouwerCertifier(squeezed, known_bound(problem)), R)


@pytest.mark.parametrize("row", ["u_max", "delta_nom"])
def test_the_brouwer_gate_refuses_a_control_or_endpoint_limit_a_hair_inside(
    problem, certified, row
):
    """The gate re-checks the controls and the nominal endpoint of its own rollout too: moved to
    a hair inside the answer's worst case (the box controls' ``max |u_i| + R``; the simulated
    nominal's endpoint offset), each is refused by name, and the unchanged problem passes."""
    from rgocp.ocp.assemble import RawAnswer, assemble
    from rgocp.ocp.brouwer import BrouwerCertifier
    from rgocp.ocp.scp import known_bound
    from rgocp.status import Status

    u, R = certified.u_nominal, certified.R_delta
    nominal = nonlinear_states(field, problem.x0, u[None], problem.dt)[0]
    worst = {
        "u_max": float(np.abs(u).max() + R),
        "delta_nom": float(np.abs(nominal[-1, :3] - problem.nominal_endpoint).max()),
    }[row]
    raw = RawAnswer(Status.OPTIMAL, "optimal", u, R, method="scp", backend="test")
    bound = known_bound(problem)
    assert assemble(raw, BrouwerCertifier(problem, bound)).certified
    hair = 1e-7 if row == "u_max" else 1e-8  # above rounding and the 1e-9 m allowance
    squeezed = dataclasses.replace(problem, **{row: worst - hair})
    verdict = assemble(raw, BrouwerCertifier(squeezed, bound))
    assert not verdict.certified and verdict.status == "inaccurate"
    assert {"u_max": "control", "delta_nom": "endpoint"}[row] in verdict.reason
    # The row by its name, and its slack relative to the limit it breaks (the endpoint's less
    # its 1e-9 m allowance, relative to delta_nom).
    check = _check(BrouwerCertifier(squeezed, bound), u, R)
    assert check.where == {"u_max": "control limits", "delta_nom": "nominal endpoint"}[row]
    slack = hair / (worst - hair) if row == "u_max" else (hair - 1e-9) / (worst - hair)
    assert check.worst == pytest.approx(slack, rel=0.05)


def test_the_brouwer_gate_takes_the_ball_control_sets_norm(problem, certified):
    """With a ball control set the control row is ``max_k |u_k|_2 + R``: a u_max a hair
    above it is certified, a hair below is refused (the box's ``|u_k|_inf`` is smaller, and one
    norm over all steps larger)."""
    from rgocp.ocp.brouwer import BrouwerCertifier
    from rgocp.ocp.scp import known_bound

    u, R = certified.u_nominal, certified.R_delta
    worst = float(np.linalg.norm(u, axis=1).max() + R)
    assert worst > np.abs(u).max() + R + 1e-3  # the two norms differ on this answer
    bound = known_bound(problem)
    for hair, expected in ((1e-7, True), (-1e-7, False)):
        ball = dataclasses.replace(problem, control_set="ball", u_max=worst + hair)
        check = _check(BrouwerCertifier(ball, bound), u, R)
        assert check.holds is expected, (hair, check.worst, check.where)
    assert check.where == "control limits"


def test_the_brouwer_gate_reports_a_state_row_relative_to_its_bound(problem, certified):
    """A position bound 0.1 mm inside the answer's worst case (first order by differences of
    the simulation, plus the bound's ``K_p R^2 / 2``) is refused at the state rows, by 0.1 mm
    relative to ``max(1, |b|)``: x's upper bound (about 5 m) and z's lower one (about -0.8 m)."""
    from rgocp.ocp.brouwer import BrouwerCertifier
    from rgocp.ocp.scp import known_bound

    u, R = certified.u_nominal, certified.R_delta
    bound = known_bound(problem)
    base, jac = _state_jacobian(problem, u)
    second = 0.5 * np.asarray(bound.position) * R**2
    hair = 1e-4
    for c, sign, side in ((0, 1.0, "state_upper"), (2, -1.0, "state_lower")):
        rows = sign * base[:, c] + R * np.linalg.norm(jac[:, c], axis=1) + second
        b = sign * (rows.max() - hair)  # the limit on x_c itself
        limit = np.full(6, sign * np.inf)
        limit[c] = b
        check = _check(BrouwerCertifier(dataclasses.replace(problem, **{side: limit}), bound), u, R)
        assert not check.holds and check.where == "state limits"
        assert check.worst == pytest.approx(hair / max(1.0, abs(b)), rel=1e-2), (c, b)


def _worst_rows(problem, u, R, K, x0=None):
    """Per state component, the worst of ``x_c`` and of ``-x_c`` over the set and the samples:
    first order by differences of the simulation plus ``K_k R^2 / 2`` (K per step and
    component, (N+1, 6)); (6,) each."""
    base, jac = _state_jacobian(problem, u, x0)
    spread = R * np.linalg.norm(jac, axis=2) + 0.5 * K * R**2
    return (base + spread).max(axis=0), (-base + spread).max(axis=0)


def _kinds(bound):
    """The bound's K per step for each of the drag chaser's rows: positions, then velocities."""
    return np.repeat(np.stack([bound.position, bound.velocity], axis=1), 3, axis=1)


def test_the_brouwer_gate_keeps_v_max_on_both_sides(problem, certified):
    """Mirrored through the origin (``x0``, ``u``, the target and the endpoint; drag is odd in
    ``v``) the answer's fastest velocity is negative: a v_max a hair above its worst case
    (first order by the simulation plus ``K_v R^2 / 2``) is certified, a hair below refused at
    the state rows, which only the row ``-v_c <= v_max`` can see."""
    from rgocp.ocp.brouwer import BrouwerCertifier
    from rgocp.ocp.scp import known_bound

    u, R, x0 = -certified.u_nominal, certified.R_delta, -problem.x0
    bound = known_bound(problem)
    up, down = _worst_rows(problem, u, R, _kinds(bound), x0)
    worst = float(down[3:].max())
    assert worst > up[3:].max() + 1e-3  # the lower side decides
    target = TargetSet(-problem.target.vertices, problem.target.pad)
    hair = 1e-5
    for v_max, expected in ((worst + hair, True), (worst - hair, False)):
        certifier = BrouwerCertifier(dataclasses.replace(problem, v_max=v_max), bound)
        check = certifier.check(u, R, target, -problem.nominal_endpoint, x0)
        assert check.holds is expected, (v_max, check.worst, check.where)
    assert check.where == "state limits"
    assert check.worst == pytest.approx(hair / max(1.0, worst - hair), rel=0.05)


def test_the_brouwer_gate_keeps_the_bounds_validity_region(problem, certified):
    """``K`` holds only while the whole set stays in the bound's region, so the region is a
    state limit too, the tighter of the two per side: a region edge a hair inside the
    answer's worst case (first order by the simulation plus ``K R^2 / 2``) is refused at the
    state rows by its own slack under a state limit 1 m further out (x, upper side); a state
    limit a hair inside under a region edge 0.1 m/s further out, the same (v_z, lower side)."""
    from rgocp.ocp.brouwer import BrouwerCertifier
    from rgocp.ocp.scp import known_bound

    u, R = certified.u_nominal, certified.R_delta
    bound = known_bound(problem)
    up, down = _worst_rows(problem, u, R, _kinds(bound))
    hair = 1e-4
    for c, sign, side, room, region_binds in ((0, 1.0, "state_upper", 1.0, True),
                                              (5, -1.0, "state_lower", 0.1, False)):  # fmt: skip
        edge = sign * (float((up if sign > 0 else down)[c]) - hair)
        region_edge, limit_edge = edge, edge + sign * room
        if not region_binds:
            region_edge, limit_edge = limit_edge, region_edge
        lower, upper = np.full(6, -np.inf), np.full(6, np.inf)
        (upper if sign > 0 else lower)[c] = region_edge
        limit = np.full(6, sign * np.inf)
        limit[c] = limit_edge
        squeezed = dataclasses.replace(problem, v_max=None, **{side: limit})
        fenced = dataclasses.replace(bound, region=(lower, upper))
        check = _check(BrouwerCertifier(squeezed, fenced), u, R)
        assert not check.holds and check.where == "state limits", (c, check.where)
        assert check.worst == pytest.approx(hair / max(1.0, abs(edge)), rel=0.05), c


def _state_jacobian(problem, u, x0=None):
    """The simulated nominal states (N+1, 6) and their forward-difference Jacobian in a
    constant offset of the controls (N+1, 6, 3), per N (from ``x0``, default the problem's)."""
    h = 1e-6
    controls = u[None] + np.vstack([np.zeros(3), h * np.eye(3)])[:, None, :]
    X = nonlinear_states(field, problem.x0 if x0 is None else x0, controls, problem.dt)
    return X[0], np.stack([(X[1 + c] - X[0]) / h for c in range(3)], axis=-1)


def _velocity_rows(problem, u, R):
    """Per step, ``|v_c|`` plus ``R |dv_c/ds|`` (first order, by finite differences of the
    independent simulation), worst component: (N+1,)."""
    base, jac = _state_jacobian(problem, u)
    return (np.abs(base[:, 3:]) + R * np.linalg.norm(jac[:, 3:], axis=2)).max(axis=1)


def _check(certifier, u, R, problem=None):
    p = certifier.problem if problem is None else problem
    return certifier.check(u, R, p.target, p.nominal_endpoint, p.x0)


def test_the_brouwer_certificate_takes_a_limit_it_can_prove(problem, certified):
    """A v_max just above the answer's certified worst case (first order by simulation plus
    the bound's ``K_v R^2 / 2``, per step) is certified; one that leaves a quarter of the
    second-order term out is not. With no limit row at all (drag: no validity region) the
    answer is certified, and its witnesses reach the target points in the simulation."""
    from rgocp.ocp.brouwer import BrouwerCertifier
    from rgocp.ocp.scp import known_bound

    u, R = certified.u_nominal, certified.R_delta
    bound = known_bound(problem)
    second = 0.5 * np.asarray(bound.velocity) * R**2
    rows = _velocity_rows(problem, u, R) + second
    k = int(np.argmax(rows))
    for v_max, expected in ((rows[k] + 1e-6, True), (rows[k] - 0.25 * second[k], False)):
        squeezed = dataclasses.replace(problem, v_max=v_max)
        check = _check(BrouwerCertifier(squeezed, bound), u, R)
        assert check.holds is expected, (v_max, check.worst, check.where)
    free = dataclasses.replace(problem, v_max=None)
    check = _check(BrouwerCertifier(free, bound), u, R)
    assert check.holds and check.worst <= 0.0
    s = np.asarray(check.witnesses)
    assert np.linalg.norm(s, axis=1).max() <= 1.0
    reached = endpoints(problem, u, R, s)
    assert np.abs(reached - problem.target.vertices).max() <= 1e-6
    # The note states the largest witness; the weights are convex and give the witnesses
    # (each lies in the hull of the directions here).
    assert f"|s| <= {np.linalg.norm(s, axis=1).max():.4f}," in check.note
    weights = check.Lambda
    assert weights.shape == (len(s), len(problem.directions)) and weights.min() >= 0.0
    assert np.abs(weights.sum(axis=1) - 1.0).max() <= 1e-12
    assert np.abs(weights @ problem.directions - s).max() <= 1e-9


class _CutThruster:
    """The drag chaser with its third thruster cut: the offsets cannot move z."""

    def __init__(self, inner):
        self.inner, self.n_state, self.n_control = inner, inner.n_state, inner.n_control

    @staticmethod
    def _cut(u):
        u = np.array(u, dtype=float)
        u[..., 2] = 0.0
        return u

    def rollout(self, x0, u, dt):
        return self.inner.rollout(x0, self._cut(u), dt)

    def step(self, x, u, dt):
        after, A, B = self.inner.step(x, self._cut(u), dt)
        B = np.array(B)
        B[..., 2] = 0.0
        return after, A, B


def test_the_brouwer_certificate_needs_a_full_rank_jacobian(problem, certified):
    """With one thruster cut the offset Jacobian has rank 2 and the pseudo-inverse reaches
    only the points in its range: no certificate, whatever the containment row says."""
    from types import SimpleNamespace

    from rgocp.ocp.brouwer import BrouwerCertifier
    from rgocp.ocp.scp import known_bound

    u = certified.u_nominal.copy()
    u[:, 2] = 0.0
    R = certified.R_delta
    cut = _CutThruster(problem.dynamics)
    end = cut.rollout(problem.x0, u[None], problem.dt)[0, -1, :3]
    # The target points in the reachable plane z = z_nominal, so containment alone holds.
    plane = TargetSet(end + np.array([[0.0, 0.0, 0.0], [1e-3, 0.0, 0.0], [0.0, 1e-3, 0.0]]))
    fields = {name: getattr(problem, name) for name in (
        "x0", "dt", "N", "position_indices", "control_set", "u_max", "delta_nom", "directions"
    )}  # fmt: skip
    certifier = BrouwerCertifier(problem, known_bound(problem))
    certifier.problem = SimpleNamespace(dynamics=cut, **fields)
    check = certifier.check(u, R, plane, end, problem.x0)
    assert not check.holds and "rank" in check.where
    assert check.worst > 0.0  # a refusal never reports a slack
    # It names the lost singular value (the other two are those of two healthy thrusters).
    assert float(check.where.split("sigma_min ")[1].rstrip(")")) < 1e-9


def test_a_sampled_answer_without_coefficients_is_a_result_not_an_exception(problem, certified):
    """An SCP run whose last subproblem was not solved hands the gate controls without convex
    coefficients (``Lambda`` None); the sampled certifier has no witnesses of its own. The gate
    made witnesses from the missing coefficients and raised a ValueError (rtflow37: 3 of 1100
    random drag solves); it is a result, not certified, without witnesses."""
    from rgocp.ocp.assemble import RawAnswer, assemble
    from rgocp.ocp.brouwer import SampledCertifier
    from rgocp.status import Status

    sampled = dataclasses.replace(problem, containment="sampled")
    raw = RawAnswer(Status.OPTIMAL_INACCURATE, "subproblem inaccurate", certified.u_nominal, 0.01)
    result = assemble(raw, SampledCertifier(sampled))
    assert result.status == "inaccurate" and not result.certified
    assert result.witnesses is None
