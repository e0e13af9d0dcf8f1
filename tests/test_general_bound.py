"""The general second-order bound (user derivative bounds on a box), checked by dense sampling.

The model is :class:`SpringChaser` below (a hardening spring with damping and an effort state:
not a mechanical-with-drag model, and nonlinear in both the state and the control), whose
derivative bounds on a box are derived in closed form in its docstring. Every check measures
the second variation of the endpoint map by central second differences, once on rgocp's
discrete RK4 rollout (what ``K`` bounds) and once on the continuous flow integrated by
scipy's solve_ivp (DOP853, rtol 1e-10, from ``ocp_reference``), and the certified SCP's answer
is checked by simulating random controls of its set with solve_ivp.

A central second difference ``(x(w + d e) - 2 x(w) + x(w - d e)) / d^2`` is the average of
``D^2 x[e, e]`` over the segment ``[w - d e, w + d e]`` (with hat-shaped weights of total 1),
so it never exceeds ``sup |D^2 x[e, e]|`` there, whatever ``d``: no truncation allowance is
needed, only rounding (about ``1e-16 |x| / d^2`` for the rollout, ``1e-10 |x| / d^2`` for
solve_ivp).
"""

import numpy as np
import pytest
from ocp_reference import nonlinear_states, unit_ball, unit_sphere

from rgocp.dynamics import Dynamics, QuadraticDrag
from rgocp.errors import InvalidInputError
from rgocp.geometry import TargetSet
from rgocp.ocp import RGOCP, SCPRGOCP
from rgocp.ocp.brouwer import newton_witnesses
from rgocp.ocp.scp import known_bound
from rgocp.reach.nonlinear_bounds import (
    DerivativeBounds,
    SecondOrderBound,
    general_bound,
    mechanical_bound,
)

MASS, STIFFNESS, CUBIC, DAMPING = 1.0, 0.5, 0.05, 0.3  # kg, 1/s^2, 1/(m^2 s^2), 1/s
P_BOX, V_BOX, E_BOX = 1.5, 1.0, 2.0  # m, m/s, N^2 s: |p_i| <= P, |v_i| <= V, -E <= e <= E
U_MAX, DT, N = 0.5, 0.1, 10  # N, s
X0 = np.array([0.8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
EFFORT_MAX = 0.01  # N^2 s, an effort budget: a limit on a state that is no position or velocity
#: ``e' = GAMMA |u|^2 / 2``: the effort in units where its second variation is of the size of the
#: positions', since the general bound's K is one 2-norm over the whole state (step 5 of
#: general_bound's derivation).
GAMMA = 0.1


def spring_field(x, u, gamma=GAMMA):
    """``f(x, u)`` on a batch: x (B, 7) = [p, v, e], u (B, 3) -> (B, 7)."""
    p, v = x[:, :3], x[:, 3:6]
    r2 = np.sum(p * p, axis=1, keepdims=True)
    accel = u / MASS - STIFFNESS * p - CUBIC * r2 * p - DAMPING * v
    return np.hstack([v, accel, 0.5 * gamma * np.sum(u * u, axis=1, keepdims=True)])


class SpringChaser(Dynamics):
    r"""3-D point mass on a hardening spring with damping, and its control effort.

    State ``[p, v, e]`` (m, m/s, N^2 s), control a force ``u`` (N):

    .. math:: p' = v, \quad v' = u / m - k p - \epsilon |p|^2 p - c v,
              \quad e' = \gamma |u|^2 / 2.

    Derivative bounds on the box ``|p_i| <= P``, ``|v_i| <= V`` (any ``e``: nothing depends on
    it) and controls ``|u_i| <= u_max``; with ``rho = sqrt(3) P >= |p|``, ``nu = sqrt(3) V``,
    ``mu = sqrt(3) u_max``:

    1. ``|f|^2 = |v|^2 + |v'|^2 + e'^2 <= nu^2 + (mu / m + k rho + eps rho^3 + c nu)^2 +
       (gamma mu^2 / 2)^2``.
    2. ``f_x``: the ``e`` row and column are zero; on ``(p, v)`` it is ``[[0, I], [-A, -c I]]``
       with ``A = (k + eps |p|^2) I + 2 eps p p^T`` (eigenvalues ``a = k + eps |p|^2``, twice,
       and ``k + 3 eps |p|^2``). In an orthonormal eigenbasis of ``A`` it splits into
       orthogonal 2-D blocks ``M(a) = [[0, 1], [-a, -c]]``, whose largest singular value
       ``sigma(a)^2 = (S + sqrt(S^2 - 4 a^2)) / 2`` (``S = a^2 + 1 + c^2``) is non-decreasing in
       ``a >= 0`` (its derivative has the sign of ``1 + (S - 2) / sqrt(S^2 - 4 a^2)``, which is
       >= 0 since ``S^2 - 4 a^2 - (2 - S)^2 = 4 c^2 >= 0`` where ``S < 2``). So
       ``L_x = sigma(k + 3 eps rho^2)``.
    3. ``f_u = [0; I / m; gamma u^T]``, ``f_u^T f_u = I / m^2 + gamma^2 u u^T``:
       ``L_u = sqrt(1 / m^2 + gamma^2 mu^2)``.
    4. ``f_xx[a, b] = -(0, D^2 g(p)[a_p, b_p], 0)`` with ``g(p) = eps |p|^2 p``,
       ``D^2 g(p)[a, b] = 2 eps ((p.b) a + (a.b) p + (p.a) b)``, of norm at most
       ``6 eps |p| |a| |b|``: ``H_xx = 6 eps rho``.
    5. ``f_xu = 0`` (``H_xu = 0``); ``f_uu[a, b] = (0, 0, gamma a.b)``: ``H_uu = gamma``.
    """

    def __init__(self, gamma=GAMMA, box=(P_BOX, V_BOX, E_BOX), u_max=U_MAX):
        self.gamma = gamma
        P, V, E = box
        rho, nu, mu = np.sqrt(3) * P, np.sqrt(3) * V, np.sqrt(3) * u_max
        accel = mu / MASS + STIFFNESS * rho + CUBIC * rho**3 + DAMPING * nu
        a = STIFFNESS + 3 * CUBIC * rho**2
        S = a * a + 1 + DAMPING**2
        bounds = DerivativeBounds(
            lower=[-P] * 3 + [-V] * 3 + [-E],
            upper=[P] * 3 + [V] * 3 + [E],
            field=float(np.sqrt(nu**2 + accel**2 + (gamma * mu**2 / 2) ** 2)),  # step 1
            state_jacobian=float(np.sqrt((S + np.sqrt(S * S - 4 * a * a)) / 2)),  # step 2
            control_jacobian=float(np.sqrt(1 / MASS**2 + (gamma * mu) ** 2)),  # step 3
            state_hessian=6 * CUBIC * rho,  # step 4
            mixed_hessian=0.0,  # step 5
            control_hessian=gamma,
        )
        super().__init__(
            self.field_of,
            7,
            3,
            self._jacobian_of,
            vectorized=True,
            position_indices=[0, 1, 2],
            velocity_indices=[3, 4, 5],
            derivative_bounds=bounds,
        )

    def field_of(self, x, u):
        return spring_field(x, u, self.gamma)

    def _jacobian_of(self, x, u):
        batch, p = x.shape[0], x[:, :3]
        r2 = np.sum(p * p, axis=1)
        Fx = np.zeros((batch, 7, 7))
        Fx[:, :3, 3:6] = np.eye(3)
        Fx[:, 3:6, :3] = -(STIFFNESS + CUBIC * r2)[:, None, None] * np.eye(3)
        Fx[:, 3:6, :3] -= 2 * CUBIC * np.einsum("bi,bj->bij", p, p)
        Fx[:, 3:6, 3:6] = -DAMPING * np.eye(3)
        Fu = np.zeros((batch, 7, 3))
        Fu[:, 3:6] = np.eye(3) / MASS
        Fu[:, 6] = self.gamma * u
        return Fx, Fu


@pytest.fixture(scope="module")
def model():
    return SpringChaser(gamma=GAMMA)


@pytest.fixture(scope="module")
def bound(model):
    return general_bound(model.derivative_bounds, DT, N, model.substeps)


def nominal_control():
    """A smooth nominal force within the control box, (N, 3)."""
    t = DT * np.arange(N)
    return np.stack([0.2 * np.sin(2 * t), 0.2 * np.cos(3 * t), -0.15 + 0.0 * t], axis=1)


def second_differences(states, M):
    """``|x(w + d e) - 2 x(w) + x(w - d e)|_2 / d^2`` per sample and step from (3 M, N+1, n)."""
    minus, centre, plus = states.reshape(3, M, *states.shape[1:])
    return np.linalg.norm(plus - 2 * centre + minus, axis=2)


def measured_second_variation(dynamics, u, R, M, continuous, seed=0, delta=0.02):
    """The largest measured ``|D^2 x_k[e, e]|`` per step over random unit ``e`` and ``|w| <= R``.

    Also returns the sampled states (to check that the set stayed in the bound's region).
    """
    rng = np.random.default_rng(seed)
    e = unit_sphere(M, 3, rng)
    w = (R - delta) * np.vstack([unit_ball(M - M // 4, 3, rng), unit_sphere(M // 4, 3, rng)])
    offsets = np.concatenate([w - delta * e, w, w + delta * e])
    controls = u[None] + offsets[:, None, :]
    if continuous:
        X = nonlinear_states(dynamics.field_of, X0, controls, DT)
    else:
        X = dynamics.rollout(np.broadcast_to(X0, (3 * M, len(X0))), controls, DT)
    return np.max(second_differences(X, M) / delta**2, axis=0), X


def exceeds(K, measured):
    """Steps where the measured second variation exceeds ``K`` (rounding allowance 1e-9)."""
    return np.flatnonzero(measured > K + 1e-9)


# (a) The bound holds on dense samples of the discrete map and of the continuous flow, for the
# spring alone (gamma = 0: the second variation comes from the cubic term through the state) and
# with the effort state (gamma > 0: also from the control directly).


@pytest.fixture(scope="module", params=[0.0, GAMMA], ids=["spring", "spring+effort"])
def sampled(request):
    chaser = SpringChaser(gamma=request.param)
    K = general_bound(chaser.derivative_bounds, DT, N, chaser.substeps)
    R, u = 0.3, nominal_control()
    discrete, Xd = measured_second_variation(chaser, u, R, 400, continuous=False)
    continuous, Xc = measured_second_variation(chaser, u, R, 120, continuous=True, seed=1)
    return chaser, K, discrete, continuous, (Xd, Xc)


def test_sampled_set_stays_in_the_region(sampled):
    """The constants apply only while the set stays in the region: the test's precondition."""
    _, bound, _, _, states = sampled
    lower, upper = bound.region
    for X in states:
        assert np.all(X[:, :-1] >= lower) and np.all(X[:, :-1] <= upper)


def test_second_variation_of_the_discrete_map_is_within_K(sampled):
    _, bound, discrete, _, _ = sampled
    K = bound.full_state
    assert np.all(bound.position == K) and np.all(bound.velocity == K)
    bad = exceeds(K, discrete)
    assert bad.size == 0, f"K exceeded at steps {bad}: K {K[bad]}, measured {discrete[bad]}"
    assert np.all(discrete[1:] > 0), discrete  # the model is nonlinear: a zero would be a bug
    # The conservatism, reported (-s shows it): K / measured per step.
    print("\nK / measured (discrete) per step:", np.round(K[1:] / discrete[1:], 1))


def test_second_variation_of_the_continuous_flow_is_within_K(sampled):
    _, bound, discrete, continuous, _ = sampled
    K = bound.full_state
    bad = exceeds(K, continuous)
    assert bad.size == 0, f"K exceeded at steps {bad}: K {K[bad]}, measured {continuous[bad]}"
    # The library's rollout and solve_ivp measure the same second variation (on different
    # samples, so the maxima agree only roughly): the discrete check rests on no wrong rollout.
    assert np.allclose(discrete[1:], continuous[1:], rtol=0.25), (discrete, continuous)
    print("\nK / measured (solve_ivp) per step:", np.round(K[1:] / continuous[1:], 1))


# (b) A bound that forgets the nonlinearity fails the same check.


def test_too_small_bound_fails_the_check(sampled):
    chaser, _, discrete, continuous, _ = sampled
    given = chaser.derivative_bounds
    wrong = DerivativeBounds(
        lower=given.lower,
        upper=given.upper,
        field=given.field,
        state_jacobian=given.state_jacobian,
        control_jacobian=given.control_jacobian,
        state_hessian=0.0,  # the spring's cubic term and the effort's square forgotten
        mixed_hessian=0.0,
        control_hessian=0.0,
    )
    K = general_bound(wrong, DT, N, chaser.substeps).full_state
    assert exceeds(K, discrete).size > 0
    assert exceeds(K, continuous).size > 0


# (c) The certified SCP, checked by simulating its control set with solve_ivp.


@pytest.fixture(scope="module")
def problem(model):
    centre = np.array([0.62, 0.05, -0.02])
    half = 0.02
    cube = centre + half * np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    return RGOCP(
        dynamics=model,
        x0=X0,
        N=N,
        dt=DT,
        u_max=U_MAX,
        target=TargetSet(cube),
        nominal_endpoint=centre,
        delta_nom=0.01,
        state_upper=np.r_[np.full(6, np.inf), EFFORT_MAX],
    )


@pytest.fixture(scope="module")
def certified(problem):
    return SCPRGOCP(problem).solve()  # auto: certified from the model's derivative bounds


def test_known_bound_uses_the_models_derivative_bounds(problem, bound):
    chosen = known_bound(problem)
    assert np.array_equal(chosen.full_state, bound.full_state)
    assert all(np.array_equal(a, b) for a, b in zip(chosen.region, bound.region, strict=True))


def test_certified_scp_is_certified(certified):
    r = certified
    assert r.status == "solved" and r.certified, r.reason
    assert "Brouwer" in r.reason and "user derivative bounds" in r.reason
    assert r.R_delta > 0


def test_every_control_of_the_set_meets_limits_and_region(problem, certified, bound):
    r = certified
    rng = np.random.default_rng(7)
    offsets = np.vstack([unit_sphere(200, 3, rng), unit_ball(100, 3, rng), np.eye(3), -np.eye(3)])
    controls = r.u_nominal[None] + r.R_delta * offsets[:, None, :]
    assert np.max(np.abs(controls)) <= U_MAX + 1e-12
    X = nonlinear_states(spring_field, X0, controls, DT)
    lower, upper = bound.region
    assert np.all(X >= lower - 1e-9) and np.all(X <= upper + 1e-9)
    assert np.max(X[:, :, 6]) <= EFFORT_MAX + 1e-9
    nominal = nonlinear_states(spring_field, X0, r.u_nominal[None], DT)[0]
    assert np.max(np.abs(nominal[-1, :3] - problem.nominal_endpoint)) <= problem.delta_nom + 1e-8


def test_newton_witnesses_reach_every_target_point(problem, certified):
    r = certified
    points = problem.target.vertices
    s, residual = newton_witnesses(problem, r.u_nominal, r.R_delta, points, np.zeros_like(points))
    assert residual <= 1e-9, residual
    norms = np.linalg.norm(s, axis=1)
    assert np.all(norms <= 1.0), norms
    # Independently: the witness controls, simulated by solve_ivp, end at the points.
    ends = nonlinear_states(spring_field, X0, r.u_nominal[None] + r.R_delta * s[:, None], DT)
    assert np.max(np.linalg.norm(ends[:, -1, :3] - points, axis=1)) <= 1e-6


# (d) Bad inputs name the argument.


def good(**changes):
    base = dict(
        lower=[-1.0, -1.0],
        upper=[1.0, 1.0],
        field=1.0,
        state_jacobian=1.0,
        control_jacobian=1.0,
        state_hessian=0.0,
        mixed_hessian=0.0,
        control_hessian=0.0,
    )
    return {**base, **changes}


@pytest.mark.parametrize(
    ("changes", "name"),
    [
        ({"state_jacobian": -1.0}, "state_jacobian"),
        ({"control_hessian": np.nan}, "control_hessian"),
        ({"mixed_hessian": np.inf}, "mixed_hessian"),
        ({"field": np.inf}, "field"),
        ({"field": "big"}, "field"),
        ({"lower": [-1.0]}, "lower"),
        ({"lower": [[-1.0, -1.0]]}, "lower"),
        ({"upper": [1.0, np.nan]}, "upper"),
        ({"lower": [np.inf, -1.0]}, "lower"),
        ({"lower": [1.0, -1.0]}, "lower"),
    ],
)
def test_bad_derivative_bounds_name_the_argument(changes, name):
    with pytest.raises(InvalidInputError, match=f"`{name}`"):
        DerivativeBounds(**good(**changes))


def test_open_box_allows_an_infinite_field_and_has_no_region():
    bounds = DerivativeBounds(**good(lower=[-np.inf] * 2, upper=[np.inf] * 2, field=np.inf))
    assert general_bound(bounds, 0.1, 3, 2).region is None


def test_bad_general_bound_inputs():
    with pytest.raises(InvalidInputError, match="`bounds`"):
        general_bound({"field": 1.0}, 0.1, 3, 2)
    with pytest.raises(InvalidInputError, match="`dt`"):
        general_bound(DerivativeBounds(**good()), -0.1, 3, 2)
    with pytest.raises(InvalidInputError, match="shrunk by dt F"):
        general_bound(DerivativeBounds(**good()), 2.0, 3, 2)  # 2 dt F wider than the box


def test_bad_dynamics_derivative_bounds():
    def f(x, u):
        return np.concatenate([x[1:], u])

    with pytest.raises(InvalidInputError, match="`derivative_bounds`"):
        Dynamics(f, 2, 1, derivative_bounds={"field": 1.0}, position_indices=[0])
    with pytest.raises(InvalidInputError, match="`derivative_bounds` on a box of n_state = 3"):
        Dynamics(
            lambda x, u: np.r_[x[1:], u],
            3,
            1,
            derivative_bounds=DerivativeBounds(**good()),
            position_indices=[0],
        )


def test_initial_state_outside_the_region_raises(problem):
    outside = problem.replace(x0=np.r_[1.45, X0[1:]])  # inside the box, outside the shrunk box
    with pytest.raises(InvalidInputError, match="`x0` inside the validity region"):
        SCPRGOCP(outside)


def test_limit_on_another_state_needs_a_full_state_bound(problem):
    mech = mechanical_bound(1.0, 1.0, 1.0, DT, N, 4, description="position/velocity only")
    assert mech.full_state is None and mech.region is None
    with pytest.raises(InvalidInputError, match="full-state bound"):
        SCPRGOCP(problem, formulation="certified", bound=mech)


def test_drag_path_unchanged(paper_problem):
    """QuadraticDrag keeps its own (tighter) mechanical bound, without a region."""
    drag = paper_problem.replace(dynamics=QuadraticDrag(32.0, 0.05), v_max=0.4)
    chosen = known_bound(drag)
    assert isinstance(chosen, SecondOrderBound)
    assert "quadratic drag" in chosen.description
    assert chosen.region is None and chosen.full_state is None
