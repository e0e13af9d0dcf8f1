"""Lifted target sets hull{c + R_k r} (+) B(eps) contain every true grasp position.

The Gronwall path (lifted.py, steps 1 to 8) is asked for by name where a test is about it; the
default for a triaxial body is the local bound (tests/test_local_bounds.py).

Reference motions come from scipy's solve_ivp (tests/reference.py), independent of rgocp's
integrator. Containment is checked through the support function: a realisation q lies in the
convex set Y iff a.q <= h_Y(a) for every unit a; the directions are a dense sphere cover plus the
facet normals of the sample hull (where the bare hull is flattest), at every time.
"""

import numpy as np
import pytest
from reference import (
    grasp_realisations,
    padded_hull_contains,
    propagate_attitude,
    random_tangent_ball,
    support_miss,
)
from scipy.spatial.transform import Rotation

from rgocp import InvalidInputError
from rgocp.dynamics import RigidBody
from rgocp.geometry.geodesic_ball import GeodesicBall
from rgocp.reach.attitude_bounds import (
    cap_curvature,
    quadratic_variation_bound,
    variation_bounds,
)
from rgocp.reach.lifted import SENSITIVITY_ALLOWANCE, lifted_tube

INERTIA = np.array([29.2, 30.0, 38.4])
OMEGA = np.array([0.0, 0.0698, 0.0])
TIMES = np.arange(31.0)
GRASP = np.array([1.0, 0.0, 0.0])
CENTER = np.array([5.5, 0.0, 0.0])


def realisations(inertia, omega, frame, ball, n, seed, times, omega_radius=0.0):
    """Grasp positions (n, T, 3) of random realisations, half on the ball's boundary."""
    rng = np.random.default_rng(seed)
    xi = random_tangent_ball(n, ball.radius, rng)
    R0 = ball.center @ Rotation.from_rotvec(xi).as_matrix()
    rates = np.broadcast_to(omega, (n, 3)).copy()
    if omega_radius > 0:
        d = random_tangent_ball(n, omega_radius, rng)
        rates += d
    w0 = np.einsum("kji,kj->ki", R0, rates) if frame == "world" else rates
    R, _ = propagate_attitude(inertia, R0, w0, times)
    return R


@pytest.mark.parametrize(
    ("frame", "omega_radius", "samples"),
    [
        pytest.param("world", 0.0, 100, marks=pytest.mark.slow),
        ("body", 0.0, 60),
        pytest.param("world", 0.003, 60, marks=pytest.mark.slow),
        ("body", 0.003, 40),
    ],
)
def test_every_realisation_inside(frame, omega_radius, samples):
    body = RigidBody(INERTIA, OMEGA, omega_frame=frame, omega_radius=omega_radius)
    ball = GeodesicBall(Rotation.from_rotvec([0.1, -0.2, 0.05]).as_matrix(), 0.17)
    tube = lifted_tube(
        body,
        ball,
        TIMES,
        GRASP,
        center=CENTER,
        samples=samples,
        omega_cover=(1, 8),
        sensitivities=True,
        bound="gronwall",
    )
    R = realisations(INERTIA, OMEGA, frame, ball, 10_000, 1, TIMES, omega_radius)
    truth = CENTER + R @ GRASP
    miss = support_miss(tube, truth)
    assert np.all(miss <= tube.pad), np.max(miss - tube.pad)
    # The same containment through the TargetSet handed to the OCP (exact distance test where
    # the nearest sample is farther than the pad).
    assert np.all(padded_hull_contains(tube.target_set(-1), truth[:, -1], 1e-12))
    # Not vacuous: the bare hull of the samples misses true positions, so the pad is needed.
    assert miss[-1] > 1e-4
    expected = "exact" if frame == "body" and omega_radius == 0 else "second"
    assert tube.pad_order[-1] == expected
    print(f"{frame} d_omega={omega_radius}: pad/miss at T = {tube.pad[-1] / miss[-1]:.2f}")


def test_second_order_pad_shrinks_like_delta_squared():
    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    ball = GeodesicBall(np.eye(3), 0.17)
    chords, pads = [], []
    for m in (100, 300, 1000):
        # Gronwall's own pad (the boundary case of boundary_curvature, taken where smaller
        # under orientation_term="auto", leaves the interior case deciding: it shrinks with
        # the interior shells' covering radius, not with the chord).
        tube = lifted_tube(
            body, ball, TIMES[::10], GRASP, samples=m, bound="gronwall", orientation_term="gronwall"
        )
        chords.append(tube.boundary_chord)
        pads.append(tube.pad_second[-1])
        # The first-order pad is certified too, and larger where the second order pays off.
        assert tube.pad_first[-1] > tube.pad_second[-1]
    slope = np.polyfit(np.log(chords), np.log(pads), 1)[0]
    assert 1.7 < slope < 2.3, slope


def test_first_order_pad_contains_too():
    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    ball = GeodesicBall(np.eye(3), 0.17)
    times = TIMES[::3]
    tube = lifted_tube(body, ball, times, GRASP, samples=30, order="first", bound="gronwall")
    assert set(tube.pad_order) == {"first"}
    truth = realisations(INERTIA, OMEGA, "world", ball, 10_000, 2, times) @ GRASP
    assert np.all(support_miss(tube, truth) <= tube.pad)


def test_centre_radius_adds_to_the_pad():
    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    ball = GeodesicBall(np.eye(3), 0.17)
    a = lifted_tube(body, ball, TIMES[::10], GRASP, samples=50, bound="gronwall")
    b = lifted_tube(
        body, ball, TIMES[::10], GRASP, samples=50, center_radius=0.02, bound="gronwall"
    )
    np.testing.assert_allclose(b.pad - a.pad, 0.02)
    np.testing.assert_allclose(
        a.support(np.array([1.0, 0, 0]), -1), a.points[:, -1, 0].max() + a.pad[-1]
    )


def test_sensitivities_match_independent_finite_differences():
    # The pad trusts the computed sensitivities to SENSITIVITY_ALLOWANCE: check it.
    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    rng = np.random.default_rng(5)
    R0 = Rotation.from_rotvec(random_tangent_ball(4, 0.17, rng)).as_matrix()
    w0 = body.initial_body_rates(R0)
    _, _, S, _ = body.propagate_with_sensitivity(R0, w0, TIMES)
    h = 1e-5
    for a in range(3):
        e = np.zeros(3)
        e[a] = h
        Rp, Rm = (R0 @ Rotation.from_rotvec(s * e).as_matrix() for s in (1, -1))
        wp, wm = (np.einsum("kji,j->ki", X, OMEGA) for X in (Rp, Rm))
        Xp, _ = propagate_attitude(INERTIA, Rp, wp, TIMES, rtol=1e-13, atol=1e-15)
        Xm, _ = propagate_attitude(INERTIA, Rm, wm, TIMES, rtol=1e-13, atol=1e-15)
        rel = Rotation.from_matrix((np.swapaxes(Xm, -1, -2) @ Xp).reshape(-1, 3, 3))
        fd = rel.as_rotvec().reshape(4, len(TIMES), 3) / (2 * h)
        assert np.abs(fd - S[..., a]).max() < SENSITIVITY_ALLOWANCE


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"samples": 3}, "samples"),
        ({"order": "third"}, "order"),
        ({"interior_shells": 0}, "interior_shells"),
        ({"center": np.zeros((2, 3))}, "center"),
        ({"center_radius": -1.0}, "center_radius"),
    ],
)
def test_bad_input(kwargs, word):
    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    ball = GeodesicBall(np.eye(3), 0.17)
    with pytest.raises(InvalidInputError, match=word):
        lifted_tube(body, ball, TIMES, GRASP, **kwargs)


def test_a_vacuous_pad_is_an_error():
    body = RigidBody(INERTIA, 10 * OMEGA, omega_frame="world")
    ball = GeodesicBall(np.eye(3), 0.5)
    with pytest.raises(InvalidInputError, match="grasp radius"):
        lifted_tube(body, ball, TIMES, GRASP, samples=10)


def _paper_holes(samples: int) -> np.ndarray:
    """Grasp positions, shape (H, T, 3), m, relative to the centre, of the paper's motions from
    the deepest holes between ``samples`` boundary samples: the circumcentres of their
    spherical Delaunay triangles, on the 0.17 rad sphere."""
    from scipy.spatial import ConvexHull

    from rgocp.geometry.covers import sphere_cover

    cover = sphere_cover(samples)[0]
    corners = cover[ConvexHull(cover).simplices]
    holes = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    holes *= np.sign(np.sum(holes * corners[:, 0], axis=1))[:, None]
    R0 = Rotation.from_rotvec(0.17 * holes / np.linalg.norm(holes, axis=1)[:, None]).as_matrix()
    R, _ = propagate_attitude(INERTIA, R0, np.einsum("kji,j->ki", R0, OMEGA), TIMES)
    return R @ GRASP


@pytest.mark.slow
@pytest.mark.parametrize("samples", [250, 210])
def test_the_paper_default_tube_holds_dense_realisations_at_every_time(samples):
    """The paper's default target set (``scenario.build``'s tube: 250 boundary samples, the
    global bounds with ``K_q`` and, at the last time, the boundary samples' Jacobians from one
    more motion each, ``sensitivities="boundary"``) and the bench row "paper, 210 samples"
    against 1e4 realisations of our own solve_ivp motions (half on the ball's sphere) and the
    deepest holes between the boundary samples (the circumcentres of their spherical Delaunay
    triangles, on the sphere: 496 for 250), at every output time: inside hull + pad. A pad 30 %
    too small is caught at ``t = 0`` (miss 0.74 of the pad there at 250, 0.72 at 210); at 30 s,
    where the boundary Jacobians set the pad (5.45 mm against 8.04 with the global bounds at
    250; 6.58 mm at 210), the miss is 0.33 (0.37) of it (1.8 mm: the bound's slack, measured,
    not tuned), so a pad 70 % too small is caught there. The variational equations along every
    sample (``sensitivities=True``, the bench row "paper, sensitivities") give the same pad at
    30 s within the difference quotients' bound (5.452 against 5.454 mm), never above it, and
    hold the same truths at every time (miss 0.74 of its pad at ``t = 0``, 0.33 at 30 s)."""

    from rgocp import scenario

    tube, _ = scenario.build(scenario.resolve({"target": {"samples": samples}}))
    ball = GeodesicBall(np.eye(3), 0.17)
    assert np.array_equal(tube.times, TIMES) and tube.boundary_samples == samples
    assert tube.sensitivities == "boundary" and tube.orientation_bound == "gronwall"
    truth = realisations(INERTIA, OMEGA, "world", ball, 10_000, 3, TIMES) @ GRASP
    truth = np.concatenate([truth, _paper_holes(samples)]) + CENTER
    miss = support_miss(tube, truth)
    assert np.all(miss <= tube.pad), (miss / tube.pad).max()
    assert miss[0] > 0.7 * tube.pad[0]  # a pad 30 % too small is caught
    assert miss[-1] > 0.3 * tube.pad[-1]  # and one 70 % too small at the last time
    print("miss / pad:", np.round(miss / tube.pad, 2)[::5])
    if samples != 250:
        return
    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    full = lifted_tube(body, ball, TIMES, GRASP, center=CENTER, samples=250, sensitivities=True)
    plain = lifted_tube(body, ball, TIMES, GRASP, center=CENTER, samples=250)
    assert full.sensitivities is True and full.pad[-1] < 0.75 * plain.pad[-1]
    assert full.pad[-1] <= tube.pad[-1] <= 1.001 * full.pad[-1]
    miss = support_miss(full, truth)
    assert np.all(miss <= full.pad), (miss / full.pad).max()
    assert miss[0] > 0.7 * full.pad[0] and miss[-1] > 0.3 * full.pad[-1]  # as above


@pytest.mark.slow
def test_the_paper_tube_at_1000_samples_holds_dense_realisations_at_every_time():
    """The paper's target at 1000 boundary samples (``sensitivities="boundary"``), where the
    interior case decides on ``L_1`` and every sample's ``|P_k|`` from one more motion each
    (boundary_jacobians, interior samples too) lowers the pad at 30 s from 1.86 to 1.27 mm:
    against 1e4 realisations of our own solve_ivp motions (half on the ball's sphere) and the
    deepest holes between the boundary samples (the circumcentres of their spherical Delaunay
    triangles), at every output time, inside hull + pad. At 30 s the miss is 0.37 of the pad
    (the bound's slack, measured, not tuned): a pad 65 % too small is caught there."""

    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    ball = GeodesicBall(np.eye(3), 0.17)
    tube = lifted_tube(body, ball, TIMES, GRASP, center=CENTER, samples=1000,
                       sensitivities="boundary", bound="gronwall")  # fmt: skip
    assert tube.interior_jacobians and tube.pad[-1] < 1.3e-3
    truth = realisations(INERTIA, OMEGA, "world", ball, 10_000, 4, TIMES) @ GRASP
    truth = np.concatenate([truth, _paper_holes(1000)]) + CENTER
    miss = support_miss(tube, truth)
    assert np.all(miss <= tube.pad), (miss / tube.pad).max()
    assert miss[-1] > 0.35 * tube.pad[-1]  # a pad 65 % too small is caught at 30 s
    print("miss / pad:", np.round(miss / tube.pad, 2)[::5])


@pytest.mark.slow
def test_the_fast_body_rate_row_holds_dense_realisations_over_100_s():
    """The bench row "fast body rate 1 rad/s, 100 s" (an exact body-frame rate, Gronwall's
    pad, the scenario's own tube on its 101 output times): 1e4 solve_ivp realisations (half on
    the ball's sphere) inside hull + pad at every output time. Measured (seed 31): miss / pad
    0.57 to 0.79 over the times (0.72 at 100 s: pad 1.4x the miss, the table's 1.37), so a
    halved pad is caught at every time. 20 s of CPU, most of it the truths' 100 s of motion."""
    from rgocp import scenario
    from rgocp.bench.hard_tumbles import CASES

    target, chaser = CASES["fast body rate 1 rad/s, 100 s"]
    config = scenario.resolve({"target": target, "chaser": chaser})
    tube, _ = scenario.build(config)
    body, ball = scenario.target_body(config)
    assert body.omega_frame == "body" and body.omega_radius == 0 and tube.times[-1] == 100
    assert len(tube.times) == 101
    truth = grasp_realisations(body, ball, tube.grasp_point, 10_000, 31, tube.times)
    miss = support_miss(tube, truth + tube.center[None])
    assert np.all(miss <= tube.pad), (miss / tube.pad).max()
    assert np.all(miss > tube.pad / 2), (miss / tube.pad).min()  # a halved pad, at every time
    print("miss / pad:", np.round(miss / tube.pad, 2)[::10])


@pytest.mark.parametrize(
    ("inertia", "omega", "frame"),
    [
        (INERTIA, OMEGA, "world"),
        (np.array([30.0, 30.0, 50.0]), np.array([0.15, 0.2, 0.0]), "world"),
        (INERTIA, np.array([0.05, 0.0698, -0.02]), "body"),
    ],
)
def test_variation_bounds_hold_on_independent_finite_differences(inertia, omega, frame):
    # |P| <= L_1 and |d_u (P v)| <= K_1, P the spatial Jacobian of xi -> R(t; xi), from nested
    # central differences of solve_ivp motions at random points of the ball.
    body = RigidBody(inertia, omega, omega_frame=frame)
    times = TIMES[::5]
    L1, K1 = variation_bounds(inertia, np.linalg.norm(omega), times, frame)
    rng = np.random.default_rng(7)
    h = 1e-3
    worst_p, worst_x = np.zeros(len(times)), np.zeros(len(times))
    for xi in random_tangent_ball(6, 0.17, rng):
        u, v = (w / np.linalg.norm(w) for w in rng.normal(size=(2, 3)))
        # P v at xi + s h u for s = -1, 1, from a central difference in v of the world rotation.
        points = [xi + s * h * u + t * h * v for s in (-1, 1) for t in (-1, 1)]
        R0 = Rotation.from_rotvec(points).as_matrix()
        R, _ = propagate_attitude(inertia, R0, body.initial_body_rates(R0), times, 1e-13, 1e-15)
        pv = [
            Rotation.from_matrix(R[i + 1] @ np.swapaxes(R[i], -1, -2)).as_rotvec() / (2 * h)
            for i in (0, 2)
        ]
        worst_p = np.maximum(worst_p, np.linalg.norm(pv[0], axis=-1))
        worst_x = np.maximum(worst_x, np.linalg.norm(pv[1] - pv[0], axis=-1) / (2 * h))
    # 1e-5: the differences' own error (h^2 times the next derivative, rounding / h^2).
    assert np.all(worst_p <= L1 + 1e-5) and np.all(worst_x <= K1 + 1e-5)
    print("true/bound |P|:", np.round(worst_p / L1, 2), "|dP|:", np.round(worst_x / K1, 2))


def test_the_quadratic_variation_bound_holds_on_independent_differences_and_is_not_k_1():
    """``|d_v (P v)| <= K_q`` (attitude_bounds, step 11) on the paper's target, from central
    differences of our own solve_ivp motions along ``v`` at points of the ball (half on its
    boundary sphere, the direction ``v`` tangent or random); the bilinear ``K_1`` in its place
    would be 20 % larger at 30 s, and a bound 40 % below ``K_q`` is caught at ``t = 0``,
    where the cap's form ``c_q`` is nearly reached (measured 0.95 of it; later 5 to 8 % of
    ``K_q``: the Gronwall comparison's slack, which the samples' computed variations avoid)."""
    rho, h = 0.17, 1e-3
    times = TIMES[::5]
    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    # The points xi +- 2 h v lie within rho + 2 h: the bound of that ball.
    k_q = quadratic_variation_bound(INERTIA, np.linalg.norm(OMEGA), times, rho + 2 * h)
    _, k_1 = variation_bounds(INERTIA, np.linalg.norm(OMEGA), times, "world")
    rng = np.random.default_rng(11)
    xis = random_tangent_ball(12, rho, rng)
    worst = np.zeros(len(times))
    for i, xi in enumerate(xis):
        v = rng.normal(size=3)
        if i % 2 == 0:  # tangent to the sphere through xi
            v -= xi * (v @ xi) / (xi @ xi)
        v /= np.linalg.norm(v)
        R0 = Rotation.from_rotvec([xi + s * h * v for s in (-2, 0, 2)]).as_matrix()
        R, _ = propagate_attitude(INERTIA, R0, body.initial_body_rates(R0), times, 1e-13, 1e-15)
        # P v at xi - h v and xi + h v (spatial, central differences), then their difference.
        pv = [
            Rotation.from_matrix(R[j + 1] @ np.swapaxes(R[j], -1, -2)).as_rotvec() / (2 * h)
            for j in (0, 1)
        ]
        worst = np.maximum(worst, np.linalg.norm(pv[1] - pv[0], axis=-1) / (2 * h))
    assert np.all(worst <= k_q + 1e-5)  # 1e-5: the differences' own error, as above
    assert k_q[-1] < 0.85 * k_1[-1]
    assert not np.all(worst <= 0.6 * k_q + 1e-5)
    print("measured / K_q:", np.round(worst / k_q, 2))
    with pytest.raises(InvalidInputError, match="`rho` in"):  # c_q holds for rho < pi/2
        quadratic_variation_bound(INERTIA, 0.07, times, 2.0)


@pytest.mark.parametrize("rho", [0.17, 0.35, 1.0])
def test_cap_curvature_bounds_the_quadratic_form_and_is_nearly_reached(rho):
    # |d_v (J_l(xi) v)| over the ball and unit v by central differences, J_l(xi) v itself from
    # scipy's rotations: exp(hat(xi + e v)) exp(hat(xi - e v))^T ~ exp(hat(2 e J_l(xi) v)).
    rng = np.random.default_rng(2)
    xi = random_tangent_ball(4000, rho, rng)
    v = rng.normal(size=(4000, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)

    def left_jacobian_times_v(x):
        e = 1e-5
        plus, minus = Rotation.from_rotvec(x + e * v), Rotation.from_rotvec(x - e * v)
        return (plus * minus.inv()).as_rotvec() / (2 * e)

    h = 1e-4
    second = (left_jacobian_times_v(xi + h * v) - left_jacobian_times_v(xi - h * v)) / (2 * h)
    worst = float(np.linalg.norm(second, axis=1).max())
    assert worst <= cap_curvature(rho) + 1e-5
    # Nearly reached (its leading term rho / 6 is the form at |xi| = rho, xi perpendicular to
    # v), and far below the bilinear bound 1/2 used before.
    assert worst >= 0.75 * cap_curvature(rho) and cap_curvature(rho) < 0.5


@pytest.mark.slow
def test_axisymmetric_body_is_accepted_and_contained():
    # J = diag(30, 30, 50), |omega| = 0.25 rad/s in the world frame off the symmetry axis, 30 s:
    # the pad of target.py's chain reaches 9.7 rad; the lifted pad stays a fraction of |r|.
    inertia, omega = np.array([30.0, 30.0, 50.0]), np.array([0.15, 0.2, 0.0])
    grasp = np.array([1.0, 1.0, 0.0])
    body = RigidBody(inertia, omega, omega_frame="world")
    ball = GeodesicBall(np.eye(3), 0.17)
    times = np.arange(0.0, 31.0, 3.0)
    tube = lifted_tube(
        body, ball, times, grasp, samples=1000, interior_shells=5, sensitivities=False
    )
    assert tube.pad[-1] < 0.25 * np.linalg.norm(grasp)
    truth = realisations(inertia, omega, "world", ball, 10_000, 4, times) @ grasp
    miss = support_miss(tube, truth)
    assert np.all(miss <= tube.pad) and miss[-1] > 1e-3
    print(f"axisymmetric, 30 s: pad {tube.pad[-1]:.3f} m, bare-hull miss {miss[-1]:.4f} m")


def test_non_principal_inertia_with_rate_uncertainty():
    # A body frame that is not principal: the reference integrates in the principal frame
    # (R A, A^T w, A^T r), so the frames are checked too.
    inertia = np.array([[30.0, 1.0, 0.5], [1.0, 29.0, 0.0], [0.5, 0.0, 38.0]])
    omega, grasp = np.array([0.0, 0.07, 0.01]), np.array([1.0, 0.5, 0.0])
    body = RigidBody(inertia, omega, omega_frame="world", omega_radius=0.002)
    ball = GeodesicBall(Rotation.from_rotvec([0.0, 0.1, 0.0]).as_matrix(), 0.15)
    times = np.arange(0.0, 21.0, 2.0)
    tube = lifted_tube(body, ball, times, grasp, samples=60, omega_cover=(1, 6))
    moments, axes = body.principal_moments, body.principal_axes
    rng = np.random.default_rng(6)
    n = 5000
    R0 = ball.center @ Rotation.from_rotvec(random_tangent_ball(n, 0.15, rng)).as_matrix()
    w0 = np.einsum("kji,kj->ki", R0, omega + random_tangent_ball(n, 0.002, rng))
    R, _ = propagate_attitude(moments, R0 @ axes, w0 @ axes, times)
    miss = support_miss(tube, R @ (axes.T @ grasp))
    assert np.all(miss <= tube.pad) and miss[-1] > 1e-4


def test_refusals_name_the_failing_bound_and_the_scenario_keys():
    from rgocp import scenario

    # The orientation pad fails: the keys to change are the sample count and the radius.
    data = scenario.resolve(
        {"target": {"omega": [0.0, 0.3, 0.0], "samples": 30}, "chaser": {"N": 70}}
    )
    with pytest.raises(InvalidInputError) as info:
        scenario.build(data)
    message = str(info.value)
    assert "orientation pad" in message and "K_1" in message and "K_q" in message
    assert "`target.samples`" in message and "`target.orientation_radius`" in message
    # The first-order rate term fails: the key is the rate radius (0.15 rad/s: at 0.05 the
    # finer rate cover of rgocp.reach.refined_rates certifies 61.7 mm, at 0.1 769 mm).
    data = scenario.resolve(
        {"target": {"omega_frame": "body", "omega_radius": 0.15, "samples": 300}}
    )
    with pytest.raises(InvalidInputError, match="rate term") as info:
        scenario.build(data)
    assert "`target.omega_radius`" in str(info.value)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("frame", "omega_radius", "caught"), [("world", 0.0, 8), ("body", 0.003, 12)]
)
def test_inertia_box_contains_every_realisation(frame, omega_radius, caught):
    # Principal moments +-5 %: half of the realisations at random corners of the box (where the
    # drift is largest), the rest uniform; half of the orientations on the ball's boundary, and
    # with a body-frame rate ball half of the rates on its sphere.
    tolerance = 0.05
    body = RigidBody(INERTIA, OMEGA, omega_frame=frame, omega_radius=omega_radius)
    ball = GeodesicBall(np.eye(3), 0.17)
    times = TIMES[::5]
    tube = lifted_tube(
        body,
        ball,
        times,
        GRASP,
        samples=60,
        inertia_tolerance=tolerance,
        inertia_grid=2,
        omega_cover=(1, 8),
    )
    assert tube.inertia_grid == 8 and np.all(tube.inertia_pad <= tube.pad)
    rng = np.random.default_rng(7)
    n = 10_000
    scale = rng.uniform(-1.0, 1.0, (n, 3))
    scale[: n // 2] = np.sign(scale[: n // 2])
    inertias = INERTIA * (1 + tolerance * scale)
    R0 = Rotation.from_rotvec(random_tangent_ball(n, 0.17, rng)).as_matrix()
    if frame == "world":
        w0 = np.einsum("kji,j->ki", R0, OMEGA)
    else:
        w0 = OMEGA + random_tangent_ball(n, omega_radius, rng)[rng.permutation(n)]
    R, _ = propagate_attitude(inertias, R0, w0, times)
    truth = R @ GRASP
    miss = support_miss(tube, truth)
    assert np.all(miss <= tube.pad), np.max(miss - tube.pad)
    assert miss[-1] > 0.01  # inertia spreads the set well beyond the nominal samples
    # The test can fail: the same pad `caught` times too small is caught (measured pad / miss
    # 5.3, and 8.5 with the Gronwall bound's first-order rate term; the cell drift alone is
    # checked for tightness in test_inertia_bounds).
    assert miss[-1] > tube.pad[-1] / caught, (miss[-1], tube.pad[-1])
    print(f"inertia +-5 %: pad {tube.pad[-1]:.3f} m, bare-hull miss {miss[-1]:.4f} m")


@pytest.mark.slow
@pytest.mark.parametrize("samples", [250, 300])
def test_default_inertia_box_contains_every_realisation(samples):
    """The bench rows "inertia +-5 %" and "inertia +-5 %, 300 samples" (grid 3, 31 times; the
    same pads as ``scenario.build``'s): the cells' full-density interior and the cell drift
    with the computed kernel (inertia_bounds, step 4b) against 1e4 solve_ivp realisations,
    half of the inertias at random corners of the box, half of the orientations on the ball's
    sphere; inside at every time. The test can fail: a third of the pad is exceeded at 30 s
    (measured pad / miss 2.7 at 250 samples, 2.5 at 300) and miss / pad is 0.74 (0.69) at
    ``t = 0``, so a halved pad is caught there; the drift alone is checked against the
    measured move and remainder in test_inertia_bounds."""
    tolerance = 0.05
    body = RigidBody(INERTIA, OMEGA)
    tube = lifted_tube(
        body,
        GeodesicBall(np.eye(3), 0.17),
        TIMES,
        GRASP,
        samples=samples,
        inertia_tolerance=tolerance,
    )
    assert tube.inertia_grid == 27 and np.all(tube.inertia_pad <= tube.pad)
    rng = np.random.default_rng(8)
    n = 10_000
    scale = rng.uniform(-1.0, 1.0, (n, 3))
    scale[: n // 2] = np.sign(scale[: n // 2])
    R0 = Rotation.from_rotvec(random_tangent_ball(n, 0.17, rng)).as_matrix()
    w0 = np.einsum("kji,j->ki", R0, OMEGA)
    R, _ = propagate_attitude(INERTIA * (1 + tolerance * scale), R0, w0, TIMES)
    miss = support_miss(tube, R @ GRASP)
    assert np.all(miss <= tube.pad), np.max(miss - tube.pad)
    assert miss[-1] > tube.pad[-1] / 3, (miss[-1], tube.pad[-1])
    assert miss[0] > tube.pad[0] / 2, (miss[0], tube.pad[0])
    # The box is needed: the nominal inertia's tube misses the same truths (3.1x its pad at 30
    # s). Not caught here: the drift term dropped alone (miss 8.9 mm, pad 23.9 - 12.3 at 30 s).
    nominal = lifted_tube(body, GeodesicBall(np.eye(3), 0.17), TIMES, GRASP, samples=samples)
    assert np.any(support_miss(nominal, R @ GRASP) > nominal.pad)
    print(f"inertia +-5 %, default: pad {tube.pad[-1]:.4f} m, bare-hull miss {miss[-1]:.4f} m")


def test_non_physical_inertia_box_is_an_error():
    body = RigidBody([10.0, 10.0, 19.0], OMEGA)
    ball = GeodesicBall(np.eye(3), 0.17)
    with pytest.raises(InvalidInputError, match=r"`inertia_tolerance`.*physical"):
        lifted_tube(body, ball, [0.0, 1.0], GRASP, inertia_tolerance=0.05)
    with pytest.raises(InvalidInputError, match="`inertia_tolerance`"):
        lifted_tube(body, ball, [0.0, 1.0], GRASP, inertia_tolerance=1.5)


@pytest.mark.slow
def test_inertia_tolerance_scenario_key():
    from rgocp import scenario

    tube, _ = scenario.build(scenario.resolve({"target": {"inertia_tolerance": 0.02}}))
    assert tube.inertia_grid == 27 and tube.inertia_pad[-1] > 0
    with pytest.raises(InvalidInputError, match=r"`target\.inertia_tolerance`.*physical"):
        scenario.build(scenario.resolve({"target": {"inertia_tolerance": 0.4}}))
    with pytest.raises(InvalidInputError, match="lifted"):
        scenario.build(
            scenario.resolve({"target": {"inertia_tolerance": 0.02, "enclosure": "prism"}})
        )


def test_the_second_order_pad_covers_the_interior_case():
    """Step 6 of the derivation: where the support's maximiser lies inside the tangent ball,
    the nearest sample may be a whole covering radius away, and the miss is up to
    ``|r| (L_P delta_B)^2 / 2``. With one interior shell (radius rho / 2) a tangent vector of
    norm 3 rho / 4 is rho / 4 from every sample, so delta_B >= rho / 4, and with body-frame
    rates ``L_P >= |P(0)| = 1``: the pad is at least ``|r| (rho / 4)^2 / 2``, more than twice
    the boundary case's here. (Realisations cannot show the need: every fibre of the exact cap map
    reaches the boundary sphere, so the boundary samples alone happen to enclose the truth.)"""
    rho = 0.4
    body = RigidBody(INERTIA, OMEGA, omega_frame="body")
    ball = GeodesicBall(np.eye(3), rho)
    tube = lifted_tube(body, ball, [0.0, 10.0], GRASP, samples=1000, interior_shells=1)
    interior = np.linalg.norm(GRASP) * (rho / 4) ** 2 / 2
    assert tube.boundary_miss.max() < 0.5 * interior  # the interior case decides here
    assert np.all(tube.pad >= interior)
    assert tube.pad_order == ("exact", "exact")
    # And the pad still encloses the truth: at t = 0 the cap of angle rho about r.
    R = realisations(INERTIA, OMEGA, "body", ball, 2000, 3, np.array([0.0, 10.0]))
    assert np.all(support_miss(tube, R @ GRASP) <= tube.pad)


def test_the_gronwall_gain_takes_the_fastest_rate_of_the_ball():
    """``K_1`` bounds the second variation of every motion of the set, so it is at least the
    bound at the fastest rate of the rate ball, ``|omega| + omega_radius``, and the nominal
    motion's momentum (both below what the tube must cover)."""
    radius = 0.003
    body = RigidBody(INERTIA, OMEGA, omega_frame="world", omega_radius=radius)
    ball = GeodesicBall(np.eye(3), 0.17)
    times = TIMES[::10]
    tube = lifted_tube(body, ball, times, GRASP, samples=60, omega_cover=(1, 8))
    nominal_momentum = float(np.linalg.norm(INERTIA * OMEGA))  # R0 = I: body rate = omega
    fastest = float(np.linalg.norm(OMEGA)) + radius
    _, k_1 = variation_bounds(INERTIA, fastest, times, "world", nominal_momentum)
    assert np.all(tube.second_variation >= k_1 * (1 - 1e-12))


def test_a_body_frame_rate_ball_keeps_the_first_order_rate_term():
    """Step 2 with a body-frame rate ball on the Gronwall route: the rate term is ``|r|
    L_omega delta_omega``. The second-order rate pad of world_rates is derived for a world-frame
    ball (its grid covers the body rates ``R0(xi)^T (w0 + d)``, not ``w + d``) and must not be
    taken here, though its pad exceeds GRONWALL_ENOUGH (mutant 835 in docs/mutation.md took it:
    rate term 49 mm for 155 at 30 s on this input). And the tube holds our own solve_ivp
    realisations of that ball."""
    from rgocp.reach.attitude_bounds import drift_gains
    from rgocp.reach.lifted import GRONWALL_ENOUGH

    radius, times = 0.003, TIMES[::10]
    body = RigidBody(INERTIA, OMEGA, omega_frame="body", omega_radius=radius)
    ball = GeodesicBall(Rotation.from_rotvec([0.3, -0.2, 0.1]).as_matrix(), 0.17)
    tube = lifted_tube(body, ball, times, GRASP, samples=40, omega_cover=(1, 8), bound="gronwall")
    size = np.linalg.norm(GRASP)
    assert not np.all(tube.pad <= GRONWALL_ENOUGH * size)  # where world_rates would be tried
    _, gain = drift_gains(INERTIA, np.linalg.norm(OMEGA) + radius, times, "body")
    np.testing.assert_allclose(tube.rate_pad, size * gain * tube.omega_cover_radius, rtol=1e-12)
    assert tube.rate_bound == "gronwall"
    R = realisations(INERTIA, OMEGA, "body", ball, 300, 5, times, omega_radius=radius)
    assert np.all(support_miss(tube, R @ GRASP) <= tube.pad)


def test_the_gronwall_pad_is_assembled_as_derived():
    """Steps 2, 3 and 5 to 8 of the derivation written out from the tube's own constants.

    No realisation test can tell a pad a few per cent too small from the derived one (the
    first session's mutant 468 in docs/mutation.md: 3 % smaller, against a pad 6 times the
    measured miss), so this pins the formulas: with ``sensitivities=False`` the derivative
    bounds are the global ones (``L_P = L_1``, ``L_f = |r| L_1``, ``H = |r| K_q + L_P L_f``),
    the misses and pads follow from them, and the total adds the rate term
    ``|r| L_omega delta_omega`` (``L_omega`` at the fastest rate of the ball), ``|r| eps_num``
    and the centre ball."""
    from rgocp.reach.attitude_bounds import drift_gains
    from rgocp.reach.target import INTEGRATION_ALLOWANCE

    radius, rho, centre = 0.003, 0.17, 0.01
    grasp = np.array([1.0, 0.5, 0.0])  # |r| != 1, so every |r| factor counts
    body = RigidBody(INERTIA, OMEGA, omega_frame="world", omega_radius=radius)
    times = TIMES[::10]
    tube = lifted_tube(
        body, GeodesicBall(np.eye(3), rho), times, grasp, center_radius=centre, samples=40,
        omega_cover=(1, 8), bound="gronwall", rate_term="gronwall",
    )  # fmt: skip
    size = np.linalg.norm(grasp)
    k_1, l_p, delta, chord = (
        tube.second_variation, tube.jacobian_bound, tube.covering_radius, tube.boundary_chord,
    )  # fmt: skip
    # Step 3's K_1 and L_1 take |h| <= the samples' largest momentum + (J_max - J_min)
    # omega_max delta_B + J_max delta_omega. The samples' momenta |J R0^T (omega + d)|: at
    # least the nominal sample's |J omega| (R0 = I, d = 0); at most |omega| sqrt(J_y^2 cos^2 rho
    # + J_max^2 sin^2 rho) + J_max |d| (omega is along y, and R0^T e_y is within rho of e_y).
    # Both K_1 and L_1 grow with |h|, and the upper end stays below variation_bounds' own cap
    # J_max omega_max, so a momentum bound dropped or inflated is seen.
    fastest = np.linalg.norm(OMEGA) + radius
    terms = (INERTIA.max() - INERTIA.min()) * fastest * delta
    terms += INERTIA.max() * tube.omega_cover_radius
    tilted = np.hypot(INERTIA[1] * np.cos(rho), INERTIA.max() * np.sin(rho))
    least = np.linalg.norm(INERTIA * OMEGA) + terms
    most = np.linalg.norm(OMEGA) * tilted + INERTIA.max() * radius + terms
    assert most < INERTIA.max() * fastest
    (l_lo, k_lo), (l_hi, k_hi) = (variation_bounds(INERTIA, fastest, times, "world", h)
                                  for h in (least, most))  # fmt: skip
    assert np.all(l_lo[1:] < l_hi[1:])
    assert np.all((l_lo * (1 - 1e-12) <= l_p) & (l_p <= l_hi * (1 + 1e-12)))
    assert np.all((k_lo * (1 - 1e-12) <= k_1) & (k_1 <= k_hi * (1 + 1e-12)))
    np.testing.assert_allclose(tube.lipschitz, size * l_p, rtol=1e-12)
    # H = |r| K_q + L_P L_f with K_q the quadratic form's bound (attitude_bounds, step 11),
    # at the same momentum bound as K_1: below K_1 from the second sample time on.
    k_q = (tube.hessian - l_p * size * l_p) / size
    q_lo, q_hi = (quadratic_variation_bound(INERTIA, fastest, times, rho, h) for h in (least, most))
    assert np.all((q_lo * (1 - 1e-12) <= k_q) & (k_q <= q_hi * (1 + 1e-12)))
    assert np.all(k_q[1:] < k_1[1:])
    boundary = (size * l_p / rho + tube.hessian) * chord**2 / 2
    np.testing.assert_allclose(tube.boundary_miss, boundary, rtol=1e-12)
    interior = np.where(
        tube.rank_two, size * (l_p * delta) ** 2 / 2, size * (k_q + l_p**2) * delta**2 / 2
    )
    np.testing.assert_allclose(tube.interior_miss, interior, rtol=1e-12)
    np.testing.assert_allclose(tube.pad_second, np.maximum(boundary, interior), rtol=1e-12)
    np.testing.assert_allclose(tube.pad_first, size * l_p * delta, rtol=1e-12)
    _, gain = drift_gains(INERTIA, np.linalg.norm(OMEGA) + radius, times, "world")
    np.testing.assert_allclose(tube.rate_pad, size * gain * tube.omega_cover_radius, rtol=1e-12)
    assert np.all(tube.rate_pad[1:] > 0)
    orientation = np.minimum(tube.pad_first, tube.pad_second)
    total = orientation + tube.rate_pad + size * INTEGRATION_ALLOWANCE + centre
    np.testing.assert_allclose(tube.pad, total, rtol=1e-12)
    second = tube.pad_second <= tube.pad_first
    assert tube.pad_order == tuple("second" if s else "first" for s in second)
    assert np.all(tube.pad_first != tube.pad_second)  # the minimum above picks one


def _boundary_jacobians(xi, times):
    """``P_k`` (samples, T, 3, 3) at the initial rotation vectors ``xi`` (samples, 3) under the
    world rate ``OMEGA``, by central differences of our own solve_ivp motions (spatial: the
    columns are ``P e_a``)."""
    h, jacobians = 1e-5, []
    for a in range(3):
        moved = [Rotation.from_rotvec(xi + s * h * np.eye(3)[a]).as_matrix() for s in (1, -1)]
        Rp, Rm = (propagate_attitude(INERTIA, X, np.einsum("kji,j->ki", X, OMEGA), times,
                                     rtol=1e-13, atol=1e-15)[0] for X in moved)  # fmt: skip
        turn = Rotation.from_matrix((Rp @ np.swapaxes(Rm, -1, -2)).reshape(-1, 3, 3))
        jacobians.append(turn.as_rotvec().reshape(len(xi), len(times), 3) / (2 * h))
    return np.stack(jacobians, -1)


def test_the_interior_case_claims_rank_two_only_where_certified():
    """Step 6's case split with the global bounds alone (no sample's ``sigma_min``): rank two
    only where the separation gain of attitude_bounds (step 5) is positive, and elsewhere the
    interior miss ``|r| (K_q + L_P^2) delta_B^2 / 2``. The horizon runs past the gain's sign
    change (world frame), so both cases are seen; a rank two claimed where the gain is not
    positive is a miss of ``|r| (L_P delta_B)^2 / 2`` in place of the larger bound."""
    from rgocp.reach.attitude_bounds import separation_gain

    radius, rho = 0.003, 0.17
    grasp = np.array([1.0, 0.5, 0.0])
    body = RigidBody(INERTIA, OMEGA, omega_frame="world", omega_radius=radius)
    times = np.arange(0.0, 61.0, 10.0)
    tube = lifted_tube(
        body, GeodesicBall(np.eye(3), rho), times, grasp, samples=40, omega_cover=(1, 8),
        bound="gronwall", rate_term="gronwall",
    )  # fmt: skip
    gain = separation_gain(INERTIA, np.linalg.norm(OMEGA) + radius, times, "world")
    np.testing.assert_array_equal(tube.rank_two, gain > 0)
    assert tube.rank_two.any() and not tube.rank_two.all()
    size, l_p, k_1, delta = (
        np.linalg.norm(grasp), tube.jacobian_bound, tube.second_variation, tube.covering_radius,
    )  # fmt: skip
    # K_q: the quadratic form's bound (attitude_bounds, step 11), below the bilinear K_1.
    k_q = tube.quadratic_variation
    assert np.all(k_q[1:] < k_1[1:])
    without = size * (k_q + l_p**2) * delta**2 / 2
    np.testing.assert_allclose(tube.interior_miss[~tube.rank_two], without[~tube.rank_two])
    assert np.all(without[~tube.rank_two] > size * (l_p * delta)[~tube.rank_two] ** 2 / 2)
    # With the computed Jacobians rank two may also come from the samples: sigma_min(P_k) -
    # K_1 delta_B > 0 (Weyl). The boundary samples are among the ball's, so where their least
    # sigma_min (our own differences) is not above K_1 delta_B and the gain is not positive,
    # rank two must not be claimed (t = 50 and 60 s: 0.68 and 0.56 against 0.97 and 1.35).
    from rgocp.geometry.covers import sphere_cover

    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    tube = lifted_tube(
        body, GeodesicBall(np.eye(3), rho), times, GRASP, samples=60, sensitivities=True,
        bound="gronwall", orientation_term="gronwall",
    )  # fmt: skip
    P = _boundary_jacobians(rho * sphere_cover(60)[0], times)
    least = np.linalg.svd(P, compute_uv=False)[..., -1].min(axis=0)
    gain = separation_gain(INERTIA, np.linalg.norm(OMEGA), times, "world")
    refused = (least + 1e-6 <= tube.second_variation * tube.covering_radius) & (gain <= 0)
    assert refused.sum() >= 2
    assert not np.any(tube.rank_two & refused)


def test_the_boundary_jacobian_bound_covers_the_boundary_segments():
    """Step 3 with the computed Jacobians, on the boundary segments: ``L_P`` there is at least
    ``max_k |P_k| + K_1 c_b`` over the boundary samples (``|P|`` may grow by ``K_1`` per unit
    length along a segment of length ``c_b``). ``|P_k|`` from central differences of our own
    solve_ivp motions at the boundary samples (``rho`` times the sphere cover's points); the
    tube's ``L_P`` on the boundary is read back from ``H = |r| K_q + L_P L_f`` (world frame)."""
    from rgocp.geometry.covers import sphere_cover

    rho, samples = 0.17, 60
    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    times = TIMES[::10]
    tube = lifted_tube(
        body, GeodesicBall(np.eye(3), rho), times, GRASP, samples=samples, sensitivities=True,
        bound="gronwall", orientation_term="gronwall",
    )  # fmt: skip
    xi = rho * sphere_cover(samples)[0]
    P = _boundary_jacobians(xi, times)
    p_max = np.linalg.norm(P, 2, axis=(-2, -1)).max(axis=0)
    size = np.linalg.norm(GRASP)
    boundary_lp = (tube.hessian - size * tube.quadratic_variation) / tube.lipschitz
    wanted = p_max + tube.second_variation * tube.boundary_chord
    # L_P on the boundary is at most the whole ball's L_P (tube.jacobian_bound), and at least
    # the samples' bound wherever that is the smaller (t = 10, 20 and 30 s here, by 0.05 to
    # 0.14; there a K_1 c_b term subtracted, 0.17 to 0.34 of L_P, is seen; measured L_P -
    # wanted <= 2.6e-6, the allowance and the differences' error).
    assert np.any(wanted[1:] < tube.jacobian_bound[1:])
    assert np.all(boundary_lp >= np.minimum(wanted, tube.jacobian_bound) - 1e-6)
    # The whole ball's L_P (segments of length <= delta_B) is at least min(L_1, max_k |P_k| +
    # K_1 delta_B) over these samples (a subset of the ball's), L_1 at its least: at the
    # nominal sample's momentum |J omega| (L_1 grows with |h|). Measured: at most 1.2e-3 over
    # it; a K_1 delta_B term subtracted instead of added (0.04 to 0.45 here) is seen at every time.
    least_l1 = variation_bounds(INERTIA, np.linalg.norm(OMEGA), times, "world",
                                np.linalg.norm(INERTIA * OMEGA))[0]  # fmt: skip
    ball = np.minimum(least_l1, p_max + tube.second_variation * tube.covering_radius)
    assert np.all(tube.jacobian_bound >= ball - 1e-6)
    # L_f from L_f <= max_k |Df_k| + c_b (|r| K_1 + L_P L_f), Df_k v = (P_k v) x (R_k r).
    R = propagate_attitude(INERTIA, Rotation.from_rotvec(xi).as_matrix(),
                           np.einsum("kji,j->ki", Rotation.from_rotvec(xi).as_matrix(), OMEGA),
                           times, rtol=1e-13, atol=1e-15)[0]  # fmt: skip
    grasp = R @ GRASP  # (samples, T, 3)
    hat = np.cross(grasp[..., None, :], np.eye(3), axis=-1)  # rows e_i x p: hat(p)^T
    df_max = np.linalg.norm(hat @ P, 2, axis=(-2, -1)).max(axis=0)
    chord = tube.boundary_chord
    solved = (df_max + size * tube.second_variation * chord) / (1 - boundary_lp * chord)
    lf = np.where(
        boundary_lp * chord < 1, np.minimum(size * boundary_lp, solved), size * boundary_lp
    )
    assert np.any(solved[1:] < size * boundary_lp[1:])  # the solved bound is the one taken
    assert np.all(tube.lipschitz >= lf - 1e-6)


@pytest.mark.parametrize("lp_chord", [0.3, 0.9, 0.999, 1.0, 1.2, 1.9, 3.0])
def test_the_segment_lipschitz_bound_is_the_largest_df_its_inequality_allows(lp_chord):
    """Step 3's ``L_f`` against the inequality it solves, on both sides of ``L_P c = 1``.

    On the segments of length ``c`` from the samples, the largest ``|Df|``, ``M``, is known
    only to satisfy ``M <= |r| L_P`` and ``M <= A + c (|r| K_1 + L_P M)`` (``A = max_k
    |Df_k|``). A certified ``L_f`` must be at least the largest such ``M``, found here on a
    dense grid of ``[0, |r| L_P]``; and it is that largest ``M`` (to the grid's step), so a
    bound 1 % smaller fails. Where ``L_P c >= 1`` the inequality allows every ``M``: ``L_f``
    must be ``|r| L_P``. No tube built here reaches ``L_P c >= 1`` without being refused as
    vacuous (docs/mutation.md, mutants 724 and 730), so the constants are synthetic."""
    from rgocp.reach.lifted import _segment_lipschitz

    size, chord = 1.3, 0.2
    l_p = np.full(4, lp_chord / chord)  # L_P = 1.5 to 15: above 1, as every L_1
    k_1 = np.array([0.0, 0.5, 2.0, 8.0])
    df_max = np.array([0.2, 1.0, size * 0.5 * l_p[0], size * l_p[0]])  # at most |r| L_P
    lf = _segment_lipschitz(df_max, size, k_1, l_p, chord)
    for a, k, lp, got in zip(df_max, k_1, l_p, lf, strict=True):
        m = np.linspace(0.0, size * lp, 200_001)
        allowed = m[m <= a + chord * (size * k + lp * m)]
        assert got >= allowed.max()
        assert got <= allowed.max() + m[1]
    if lp_chord >= 1:
        np.testing.assert_array_equal(lf, size * l_p)
    elif lp_chord <= 0.9:
        assert lf[0] < size * l_p[0]  # the solved bound is the one taken there
    unknown = _segment_lipschitz(np.full(4, np.inf), size, k_1, l_p, chord)
    np.testing.assert_array_equal(unknown, size * l_p)  # no computed Jacobians: |r| L_P


def test_the_inertia_box_pad_adds_the_cell_drift():
    """Move b of the inertia box (lifted_tube's docstring) written out on one cell: the pad is
    the Gronwall pad at the cell's extreme moments (step 2's ``L_omega`` from the smallest
    lower and the largest upper moment) plus the cell drift. The realisation test of the box
    is slow; here the drift's sign and its place in the total are pinned."""
    from rgocp.reach.attitude_bounds import drift_gains
    from rgocp.reach.target import INTEGRATION_ALLOWANCE

    radius, tolerance, centre = 0.003, 0.02, 0.01
    body = RigidBody(INERTIA, OMEGA, omega_frame="world", omega_radius=radius)
    times = TIMES[::10]
    tube = lifted_tube(
        body, GeodesicBall(np.eye(3), 0.17), times, GRASP, center_radius=centre, samples=30,
        omega_cover=(1, 8), inertia_tolerance=tolerance, inertia_grid=1,
    )  # fmt: skip
    assert tube.inertia_grid == 1 and np.all(tube.inertia_pad[1:] > 0)
    extremes = np.array([INERTIA.min() * (1 - tolerance), INERTIA.max() * (1 + tolerance)])
    _, gain = drift_gains(extremes, np.linalg.norm(OMEGA) + radius, times, "world")
    np.testing.assert_allclose(tube.rate_pad, gain * tube.omega_cover_radius, rtol=1e-12)
    orientation = np.minimum(tube.pad_first, tube.pad_second)
    total = orientation + tube.rate_pad + tube.inertia_pad + INTEGRATION_ALLOWANCE + centre
    np.testing.assert_allclose(tube.pad, total, rtol=1e-12)


def test_an_inertia_cell_with_an_exact_world_rate_keeps_the_cell_constants():
    """Move a of the inertia box (lifted_tube's docstring) on one cell with a world-frame rate
    known exactly and a Gronwall pad beyond ``GRONWALL_ENOUGH |r|``, written out from the
    cell's own extreme constants, not from the tube's fields: steps 1 to 8 must hold at every
    inertia of the cell, so no computed Jacobians and none of the exact-inertia refinements
    (the cap grid of world_orientation, the boundary curvature), whose motions are the
    centre inertia's only. ``L_P = L_1``, ``L_f = |r| L_1``, ``H = |r| K_q + L_P L_f`` at the
    smallest lower and the largest upper moment, with ``|h|`` between the nominal sample's
    ``|J_upper w|`` and the largest over the ball (``w`` along y, tilted by at most rho),
    plus ``(J_max - J_min) |w| delta_B``; the tube's pad is that plus the cell drift (mutant
    902 of docs/mutation.md took the cap grid on the cell: 13 % smaller at 30 s)."""
    from rgocp.reach.attitude_bounds import separation_gain
    from rgocp.reach.lifted import GRONWALL_ENOUGH
    from rgocp.reach.target import INTEGRATION_ALLOWANCE

    tolerance, rho, centre = 0.03, 0.17, 0.01
    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    times = TIMES[::10]
    ball = GeodesicBall(np.eye(3), rho)
    tube = lifted_tube(
        body, ball, times, GRASP, center_radius=centre, samples=20,
        inertia_tolerance=tolerance, inertia_grid=1,
    )  # fmt: skip
    assert tube.inertia_grid == 1 and tube.omega_cover_radius == 0.0
    assert np.all(tube.inertia_pad[1:] > 0)
    lower, upper = INERTIA * (1 - tolerance), INERTIA * (1 + tolerance)
    extremes = np.array([lower.min(), upper.max()])
    delta, chord, speed = tube.covering_radius, tube.boundary_chord, np.linalg.norm(OMEGA)
    spread = (extremes[1] - extremes[0]) * speed * delta
    least = np.linalg.norm(upper * OMEGA) + spread
    most = speed * np.hypot(upper[1] * np.cos(rho), upper.max() * np.sin(rho)) + spread
    rank_two = separation_gain(extremes, speed, times, "world") > 0

    def orientation_pad(momentum):
        l_1, k_1 = variation_bounds(extremes, speed, times, "world", momentum)
        k_q = np.minimum(k_1, quadratic_variation_bound(extremes, speed, times, rho, momentum))
        hessian = k_q + l_1 * l_1  # per |r| = 1 (GRASP)
        boundary = (l_1 / rho + hessian) * chord**2 / 2
        interior = np.where(rank_two, (l_1 * delta) ** 2 / 2, hessian * delta**2 / 2)
        return np.minimum(np.maximum(boundary, interior), l_1 * delta)

    low, high = orientation_pad(least), orientation_pad(most)
    assert np.all(low[1:] < high[1:])  # the momentum counts, so a dropped one is seen
    assert not np.all(high <= GRONWALL_ENOUGH)  # where the cap grid would be tried
    orientation = tube.pad - tube.inertia_pad - INTEGRATION_ALLOWANCE - centre
    assert np.all(orientation >= low * (1 - 1e-12))
    assert np.all(orientation <= high * (1 + 1e-12))
    assert tube.orientation_bound == "gronwall"
    # The box's corners, sampled by our own solve_ivp motions, inside the certified tube.
    for inertia in (lower, upper, np.array([upper[0], lower[1], upper[2]])):
        R = realisations(inertia, OMEGA, "world", ball, 40, 11, times)
        assert np.all(support_miss(tube, R @ GRASP) <= tube.pad)


def test_the_inertia_term_is_the_drift_from_the_cell_centre_the_samples_follow():
    """Move b of the inertia box on one cell: the samples follow the cell's centre inertia
    ``J_c``, so the inertia term bounds ``|R(t; J) r - R(t; J_c) r|`` over the cell along them
    (inertia_bounds.cell_drift with ``J_g = J_c``; the energy bound ``W_E`` of its step 3 takes
    ``J_c``'s moments). With a body-frame rate known exactly every sample has the same body
    motion (``R0`` only turns it), so the bound is the same along each (measured 9e-16 relative
    over 13 orientations) and the term is the bound along the centre's motion. Mutant 1195 of
    docs/mutation.md (``J_g = (lower - upper) / 2``, its ``W_E`` sqrt(J_min / J_max) of the
    true one) gives 0.73 of it at 30 s. The drift bound is tested against solve_ivp in
    test_inertia_bounds.py; here the corners' own solve_ivp motions from the centre move by
    less than the term."""
    import itertools

    from rgocp.reach.inertia_bounds import cell_drift

    tolerance, rate = 0.05, np.array([0.005, 0.0698, 0.0])  # off the principal axis: it moves
    body = RigidBody(INERTIA, rate, omega_frame="body")
    times = TIMES[::3]
    ball = GeodesicBall(np.eye(3), 1e-4)
    tube = lifted_tube(
        body, ball, times, GRASP, samples=20, inertia_tolerance=tolerance, inertia_grid=1
    )
    lower, upper = INERTIA * (1 - tolerance), INERTIA * (1 + tolerance)
    R0 = Rotation.from_rotvec(random_tangent_ball(12, 1e-4, np.random.default_rng(4))).as_matrix()
    R0 = np.concatenate([np.eye(3)[None], R0])
    w0 = np.broadcast_to(rate, (len(R0), 3))
    along = cell_drift(INERTIA, (lower, upper), np.eye(3), R0, w0, times, GRASP)
    assert np.all(np.abs(along[1:, 1:] / along[0, 1:] - 1) < 1e-12)  # the same along each
    np.testing.assert_allclose(tube.inertia_pad[1:], along[0, 1:], rtol=1e-9)  # 4e-13 measured
    # the move itself, at every corner of the cell, from the centre's motion (solve_ivp)
    centre, _ = propagate_attitude(INERTIA, R0[:1], w0[:1], times)
    move = np.zeros(len(times))
    for corner in itertools.product((0, 1), repeat=3):
        R, _ = propagate_attitude(np.where(corner, upper, lower), R0[:1], w0[:1], times)
        move = np.maximum(move, np.linalg.norm((R - centre)[0] @ GRASP, axis=-1))
    # the bound holds; the cell does move (0.26 of the term at 30 s, measured)
    assert np.all(move <= tube.inertia_pad) and move[-1] > 0.2 * tube.inertia_pad[-1]


@pytest.mark.parametrize("frame", ["body", "world"])
def test_sample_grasps_are_the_pairs_motions(frame):
    # The body-frame product cover composes R0 (Phi r) over all pairs at once; every pair's
    # grasp position, in the orientation-major order, against its own solve_ivp motion.
    from rgocp.geometry import so3
    from rgocp.reach import lifted

    body = RigidBody(np.diag(INERTIA), OMEGA, omega_frame=frame, omega_radius=0.01)
    rng = np.random.default_rng(2)
    R0 = so3._exp(np.concatenate([np.zeros((1, 3)), 0.17 * rng.normal(size=(4, 3))]))
    offsets = 0.01 * rng.normal(size=(3, 3)) / np.sqrt(3) / 2
    pairs_R0 = np.concatenate([R0[:1], np.repeat(R0[1:], 3, 0)])
    rates = lifted._pair_rates(body, R0, pairs_R0, offsets)
    times = np.array([0.0, 7.0, 30.0])
    grasp = lifted._sample_grasps(body, pairs_R0, rates, R0, offsets, times, GRASP)
    d = np.concatenate([np.zeros((1, 3)), np.tile(offsets, (4, 1))])
    w = OMEGA + d
    w0 = np.einsum("kji,kj->ki", pairs_R0, w) if frame == "world" else w
    R, _ = propagate_attitude(INERTIA, pairs_R0, w0, times)
    np.testing.assert_allclose(rates, w0, atol=1e-15)
    np.testing.assert_allclose(grasp, R @ GRASP, atol=1e-9)
