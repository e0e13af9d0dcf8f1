"""The boundary samples' Jacobians from one more motion each (rgocp.reach.boundary_jacobians)
against central differences of our own solve_ivp motions, and their place in the paper's pad."""

import dataclasses

import numpy as np
import pytest
from reference import propagate_attitude
from scipy.spatial.transform import Rotation

from rgocp import InvalidInputError
from rgocp.dynamics import RigidBody
from rgocp.geometry.geodesic_ball import GeodesicBall
from rgocp.reach.attitude_bounds import variation_bounds
from rgocp.reach.boundary_jacobians import (
    boundary_columns,
    boundary_directions,
    boundary_jacobians,
    difference_step,
    sample_jacobian_bound,
)
from rgocp.reach.lifted import SENSITIVITY_ALLOWANCE, lifted_tube

INERTIA = np.array([29.2, 30.0, 38.4])
OMEGA = np.array([0.0, 0.0698, 0.0])
TIMES = np.arange(31.0)
GRASP = np.array([1.0, 0.0, 0.0])
RHO = 0.17


def _rotated_inertia():
    axes = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()
    return axes, axes @ np.diag([20.0, 26.0, 41.0]) @ axes.T


def _reference_jacobians(moments, axes, center, xi, omega, times, h=1e-4):
    """``P_k(t)`` (K, T, 3, 3), the spatial Jacobian of ``xi -> R(t; center exp(hat(xi)))`` at
    each ``xi``, from central differences ``log(R(xi + h e) R(xi - h e)^T) / (2 h)`` of our own
    solve_ivp motions (principal frame ``axes``): error ``O(h^2)``, about 1e-6 here."""
    K = len(xi)
    shifted = np.concatenate([xi + s * h * e for e in np.eye(3) for s in (1, -1)])  # (6K, 3)
    R0 = center @ Rotation.from_rotvec(shifted).as_matrix()
    R0p = R0 @ axes  # world from principal
    w0 = np.einsum("kji,j->ki", R0p, omega)
    Rp, _ = propagate_attitude(moments, R0p, w0, times, rtol=1e-13, atol=1e-15)
    R = (Rp @ axes.T).reshape(3, 2, K, len(times), 3, 3)
    relative = R[:, 0] @ np.swapaxes(R[:, 1], -1, -2)
    columns = Rotation.from_matrix(relative.reshape(-1, 3, 3)).as_rotvec() / (2 * h)
    return np.moveaxis(columns.reshape(3, K, len(times), 3), 0, -1)  # [..., row, column]


def _tube_jacobians(body, center, xi, times, directions=None):
    R0 = center @ Rotation.from_rotvec(xi).as_matrix()
    rates = body.initial_body_rates(R0)
    momentum = float(np.linalg.norm(rates @ body.inertia, axis=1).max())
    l_1, k_1 = variation_bounds(
        body.principal_moments, np.linalg.norm(body.omega), times, "world", momentum * 1.01
    )
    if directions is None:
        directions = boundary_directions(body, R0, xi, rates, difference_step(k_1[-1]))
    every = np.concatenate([R0, directions.starts])
    grasp, q = body._turned_points(
        every, body.initial_body_rates(every), times, GRASP, quaternions=len(xi)
    )
    K = len(xi)
    P, error = boundary_columns(body, directions, q[:K], q[K:], times, l_1, k_1)
    bounds = boundary_jacobians(
        body, directions, q[:K], q[K:], grasp[:K], times, GRASP, l_1, k_1, SENSITIVITY_ALLOWANCE
    )
    return np.moveaxis(P, (0, 1), (-2, -1)), error, bounds, directions


@pytest.mark.parametrize("where", ["boundary", "interior"])
@pytest.mark.parametrize("body_kind", ["paper", "rotated inertia"])
def test_the_computed_jacobians_are_within_their_bound_of_independent_differences(body_kind, where):
    """``|P_k - P^_k| <= e_k`` (steps 1 to 6) at every sample and time, against central
    differences of solve_ivp motions; on the paper's body two of the samples have their body
    rate along a principal axis (column a differenced there), the rotated inertia has
    non-trivial principal axes; inside the ball (the centre among them) as on its sphere. The
    bounds of ``max |P_k|`` and ``max |Df_k|`` hold too. The columns' true error is far below
    ``e_k`` (the difference step's bound at the integrator's allowance, 1e-8 rad): measured,
    not tuned. A closed form without the scaling mode (``c = 0`` in step 3), or with the turned
    start's mode from ``u`` rather than ``u - b``, is caught."""
    if body_kind == "paper":
        axes, inertia, omega = np.eye(3), INERTIA, OMEGA
    else:
        axes, inertia = _rotated_inertia()
        omega = np.array([0.05, 0.07, -0.03])
    body = RigidBody(inertia, omega, omega_frame="world")
    rng = np.random.default_rng(3)
    directions = rng.normal(size=(6, 3))
    directions[:2] = [[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]]  # b along the principal axis 2
    xi = RHO * directions / np.linalg.norm(directions, axis=1)[:, None]
    if where == "interior":  # the same steps inside the ball (module docstring): the centre too
        xi *= np.array([0.5, 0.2, 0.0, 0.35, 0.7, 0.9])[:, None]
    times = TIMES[::10]
    P, error, (p_max, df_max), found = _tube_jacobians(body, np.eye(3), xi, times)
    if body_kind == "paper":
        # The centre's body rate is the world rate, along the principal axis 2 too.
        assert np.array_equal(found.differenced, [0, 1] if where == "boundary" else [0, 1, 2])
    truth = _reference_jacobians(body.principal_moments, axes, np.eye(3), xi, omega, times)
    gap = np.linalg.norm(truth - P, ord=2, axis=(-2, -1))
    # 1e-5: the reference's own error (central differences, h^2 times the next derivative).
    assert np.all(gap <= error + 1e-5), (gap / error).max()
    assert np.all(np.linalg.norm(truth, ord=2, axis=(-2, -1)).max(axis=0) <= p_max)
    R0 = Rotation.from_rotvec(xi).as_matrix() @ axes
    Rp, _ = propagate_attitude(
        body.principal_moments, R0, np.einsum("kji,j->ki", R0, omega), times, 1e-13, 1e-15
    )
    n = (Rp @ axes.T) @ GRASP  # R_k(t) r
    hat = np.zeros((*n.shape, 3))
    hat[..., 0, 1], hat[..., 0, 2], hat[..., 1, 2] = -n[..., 2], n[..., 1], -n[..., 0]
    hat[..., 1, 0], hat[..., 2, 0], hat[..., 2, 1] = n[..., 2], -n[..., 1], n[..., 0]
    assert np.all(np.linalg.norm(hat @ truth, ord=2, axis=(-2, -1)).max(axis=0) <= df_max)
    # Column a without the scaling mode (c = 0), or with the turned start's mode from u rather
    # than u - b (step 3): the check fails.
    for wrong in (
        dataclasses.replace(found, c=np.zeros_like(found.c)),
        dataclasses.replace(found, offset=found.offset + found.alpha[:, None] * omega),
    ):
        P_wrong, _, _, _ = _tube_jacobians(body, np.eye(3), xi, times, directions=wrong)
        assert np.any(np.linalg.norm(truth - P_wrong, ord=2, axis=(-2, -1)) > error)
    print("largest gap / bound:", float((gap / error).max()), "bound:", float(error.max()))


def test_the_boundary_route_is_the_variational_one_at_the_last_time_and_gronwall_elsewhere():
    """``sensitivities="boundary"``: at the last time the Lipschitz and Hessian terms and the
    pad are the variational route's (``sensitivities=True``, boundary case) within the
    difference quotients' bound, never below them; at every other time the tube is the global
    bounds' (``sensitivities=False``) exactly."""
    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    ball = GeodesicBall(np.eye(3), RHO)
    tubes = {
        s: lifted_tube(body, ball, TIMES, GRASP, samples=250, sensitivities=s, bound="gronwall")
        for s in (False, True, "boundary")
    }
    new, full, plain = tubes["boundary"], tubes[True], tubes[False]
    assert new.sensitivities == "boundary" and "boundary Jacobians" in new.summary()
    for name in ("lipschitz", "hessian", "boundary_miss"):
        ours, theirs = getattr(new, name)[-1], getattr(full, name)[-1]
        assert theirs <= ours <= theirs * (1 + 2e-3), (name, ours, theirs)
        assert np.array_equal(getattr(new, name)[:-1], getattr(plain, name)[:-1])
    assert np.array_equal(new.points, plain.points)
    assert new.pad[-1] < 0.8 * plain.pad[-1]


def test_beyond_the_gate_the_boundary_route_is_the_global_bounds_route():
    """Where the global bounds' pad exceeds ``GRONWALL_ENOUGH`` of ``|r|`` (100 boundary
    samples), ``"boundary"`` computes what ``False`` computes: the costlier routes' gates are
    unchanged (there the boundary curvature, 8.1 mm, beats the boundary Jacobians' 14.9)."""
    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    ball = GeodesicBall(np.eye(3), RHO)
    tubes = [
        lifted_tube(body, ball, TIMES, GRASP, samples=100, sensitivities=s, bound="gronwall",
                    orientation_term="gronwall")
        for s in (False, "boundary")
    ]  # fmt: skip
    assert tubes[1].sensitivities is False
    assert np.array_equal(tubes[0].pad, tubes[1].pad)


def test_the_boundary_jacobians_need_an_exact_nonzero_world_rate():
    body = RigidBody(INERTIA, OMEGA, omega_frame="body")
    with pytest.raises(InvalidInputError, match="world-frame rate"):
        boundary_directions(body, np.eye(3)[None], np.zeros((1, 3)), OMEGA[None], 1e-4)
    with pytest.raises(InvalidInputError, match="sensitivities"):
        lifted_tube(
            RigidBody(INERTIA, OMEGA),
            GeodesicBall(np.eye(3), RHO),
            TIMES,
            GRASP,
            sensitivities="all",
        )


def test_where_the_boundary_jacobians_fall_back_the_tube_says_so(monkeypatch):
    """A difference step refused at the last time (boundary_columns raises): the global bounds
    decide there, so the tube, its summary and its certificate must not claim the boundary
    Jacobians. With them the pad is the global bounds' at every time; a claim defaults to
    False and only the bounds that entered the pad set it."""
    import rgocp.reach.lifted as lifted

    def refused(*args, **kwargs):
        raise InvalidInputError("Expected the difference step's angles below pi / 2, got 2.")

    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    ball = GeodesicBall(np.eye(3), RHO)
    plain = lifted_tube(body, ball, TIMES, GRASP, samples=250, bound="gronwall")
    monkeypatch.setattr(lifted, "boundary_jacobians", refused)
    tube = lifted_tube(body, ball, TIMES, GRASP, samples=250, sensitivities="boundary",
                       bound="gronwall")  # fmt: skip
    assert np.array_equal(tube.pad, plain.pad)
    assert tube.sensitivities is False
    assert "boundary Jacobians" not in tube.summary()
    assert tube.certificate()["sensitivities"] is False


def test_the_sample_bound_holds_inside_the_ball_and_refuses_above_the_floor(monkeypatch):
    """:func:`sample_jacobian_bound` on samples inside the ball (the centre among them) bounds
    the largest ``|P_k|`` at the last time of central differences of our own solve_ivp motions,
    within the difference quotients' bound of it (not vacuous); where its extra batch's derived
    allowance exceeds the floor (the eps of step 4) it certifies nothing: inf."""
    import rgocp.reach.boundary_jacobians as module

    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    rng = np.random.default_rng(5)
    xi = rng.normal(size=(8, 3))
    xi *= (RHO * np.linspace(0.0, 0.95, 8) / np.linalg.norm(xi, axis=1))[:, None]
    R0 = Rotation.from_rotvec(xi).as_matrix()
    rates = body.initial_body_rates(R0)
    momentum = float(np.linalg.norm(rates @ body.inertia, axis=1).max())
    l_1, k_1 = variation_bounds(body.principal_moments, np.linalg.norm(OMEGA), TIMES, "world",
                                momentum * 1.01)  # fmt: skip
    step = difference_step(k_1[-1])
    _, q = body._turned_points(R0, rates, TIMES, GRASP, quaternions=len(xi))
    args = (body, R0, xi, q[:, -1], TIMES, float(l_1[-1]), float(k_1[-1]), step)
    bound = sample_jacobian_bound(*args, SENSITIVITY_ALLOWANCE)
    truth = _reference_jacobians(body.principal_moments, np.eye(3), np.eye(3), xi, OMEGA,
                                 TIMES[::10])  # fmt: skip
    largest = float(np.linalg.norm(truth[:, -1], ord=2, axis=(-2, -1)).max())
    assert largest <= bound <= largest + 2e-3, (largest, bound)
    # With the extra batch's derived allowance above the floor: refused.
    monkeypatch.setattr(module, "allowance_or_inf", lambda *a: np.full(len(TIMES), 2e-8))
    assert sample_jacobian_bound(*args, SENSITIVITY_ALLOWANCE) == float("inf")


def test_the_interior_samples_jacobians_enter_where_the_interior_case_decides(monkeypatch):
    """1000 boundary samples (the paper's target): with the boundary Jacobians alone the
    interior case, on ``L_1``, decides at the last time (1.86 against 1.27 mm); every sample's
    ``|P_k|`` from one more motion each brings it to the variational route's (every sample's
    computed sensitivities) within the difference quotients' bound, never below it. At 250
    boundary samples the boundary case decides and the interior samples are not differenced
    (the tube is the boundary route's, unchanged)."""
    import rgocp.reach.lifted as lifted

    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    ball = GeodesicBall(np.eye(3), RHO)
    new = lifted_tube(body, ball, TIMES, GRASP, samples=1000, sensitivities="boundary",
                      bound="gronwall")  # fmt: skip
    full = lifted_tube(body, ball, TIMES, GRASP, samples=1000, sensitivities=True,
                       bound="gronwall")  # fmt: skip
    assert new.interior_jacobians and "interior" in new.summary()
    assert new.certificate()["interior_jacobians"] is True
    assert full.interior_miss[-1] <= new.interior_miss[-1] <= full.interior_miss[-1] * 1.002
    assert full.pad[-1] <= new.pad[-1] <= full.pad[-1] * 1.002
    assert new.interior_miss[-1] < new.boundary_miss[-1]
    few = lifted_tube(body, ball, TIMES, GRASP, samples=250, sensitivities="boundary",
                      bound="gronwall")  # fmt: skip
    assert not few.interior_jacobians and few.interior_miss[-1] < few.boundary_miss[-1]
    assert few.certificate()["interior_jacobians"] is False
    # The interior samples' bound is what lowered the pad: without it (refused, inf) the pad
    # is the boundary route's own, larger.
    monkeypatch.setattr(lifted, "sample_jacobian_bound", lambda *a, **k: float("inf"))
    without = lifted_tube(body, ball, TIMES, GRASP, samples=1000, sensitivities="boundary",
                          bound="gronwall")  # fmt: skip
    assert not without.interior_jacobians
    assert without.pad[-1] > 1.3 * new.pad[-1]
    assert np.array_equal(without.pad[:-1], new.pad[:-1])


def test_without_rank_two_the_interior_samples_jacobians_enter_the_taylor_case(monkeypatch):
    """Where the interior samples' ``|P_k|`` entered (step 3 of :mod:`rgocp.reach.lifted`) but
    rank two is not certified at the last time (the paper's target over 45 s, 1000 boundary
    samples, Gronwall's orientation term: the separation gain is negative there), the interior
    case is step 6's ``H delta_B^2 / 2`` with ``H = |r| (K_q + L_P^2)`` on the new ``L_P``
    (``L_f <= |r| L_P``), and it decides the pad (2.9 against 1.0 mm at ``|r| = 0.5``, measured
    2026-12-25).
    Without the interior samples' bound (refused) ``L_P`` and that case are larger. The
    test above meets only rank-two tubes, where this term is not used."""
    import rgocp.reach.lifted as lifted

    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    ball, times, grasp = GeodesicBall(np.eye(3), RHO), np.linspace(0.0, 45.0, 4), 0.5 * GRASP
    args = dict(samples=1000, sensitivities="boundary", bound="gronwall")
    calls = []
    original = lifted.sample_jacobian_bound

    def recorded(*a, **k):
        calls.append(a)
        return original(*a, **k)

    gains = []

    def kept(*a, **k):
        gains.append(variation_bounds(*a, **k))
        return gains[-1]

    monkeypatch.setattr(lifted, "sample_jacobian_bound", recorded)
    monkeypatch.setattr(lifted, "variation_bounds", kept)
    tube = lifted_tube(body, ball, times, grasp, **args, orientation_term="gronwall")
    # The difference quotients' error takes L_1 and K_1 over the whole horizon (the last
    # time's, the largest): an earlier time's would understate it.
    ((l_1, k_1),) = gains
    assert len(calls) == 1 and calls[0][5:7] == (l_1[-1], k_1[-1])
    assert l_1[-1] > l_1[-2] and k_1[-1] > k_1[-2]
    np.testing.assert_array_equal(k_1, tube.second_variation)
    assert tube.interior_jacobians and not tube.rank_two[-1]
    assert tube.interior_miss[-1] > tube.boundary_miss[-1]
    size, l_p, delta = np.linalg.norm(grasp), tube.jacobian_bound, tube.covering_radius
    taylor = size * (tube.quadratic_variation + l_p**2) * delta**2 / 2
    np.testing.assert_allclose(tube.interior_miss[-1], taylor[-1], rtol=1e-12)
    monkeypatch.setattr(lifted, "sample_jacobian_bound", lambda *a, **k: float("inf"))
    refused = lifted_tube(body, ball, times, grasp, **args, orientation_term="gronwall")
    assert not refused.interior_jacobians
    assert refused.jacobian_bound[-1] > l_p[-1]
    assert refused.interior_miss[-1] > tube.interior_miss[-1]


def test_the_route_needs_the_joint_batchs_allowance_at_the_floor(monkeypatch):
    """The boundary samples' extra motions are integrated in one batch with the samples, whose
    step grid the extra motions' energies may change: where that joint batch's allowance is
    above the floor (here forced: the paper's is at it), the route is not taken and the tube
    is the global bounds' (the difference quotient's error assumes the floor)."""
    import rgocp.reach.lifted as lifted
    from rgocp.dynamics.integration_error import allowance_or_inf

    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    ball = GeodesicBall(np.eye(3), RHO)
    taken = lifted_tube(body, ball, TIMES, GRASP, samples=250, sensitivities="boundary",
                        bound="gronwall")  # fmt: skip
    plain = lifted_tube(body, ball, TIMES, GRASP, samples=250, bound="gronwall")
    assert taken.sensitivities == "boundary" and taken.pad[-1] < 0.8 * plain.pad[-1]
    sizes = []

    def doubled(body, rates, times):  # the joint batch's, the samples' own left as they are
        sizes.append(len(rates))
        return 2 * allowance_or_inf(body, rates, times)

    monkeypatch.setattr(lifted, "allowance_or_inf", doubled)
    refused = lifted_tube(body, ball, TIMES, GRASP, samples=250, sensitivities="boundary",
                          bound="gronwall")  # fmt: skip
    assert len(sizes) == 1 and sizes[0] >= len(plain.points) + 250  # the samples and extras
    assert refused.sensitivities != "boundary"
    assert np.array_equal(refused.pad, plain.pad)
