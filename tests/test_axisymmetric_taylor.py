"""The Taylor pad of an axisymmetric body with an exact world rate (rgocp.reach
.axisymmetric_taylor) against dense independent realisations.

The realisations come from this file's own closed form (scipy's Rotation, the textbook
precession of a symmetric top: rotation about the fixed momentum by ``t |h| / a``, spin about
the symmetry axis at ``(a - c) / a`` times the axial rate), itself checked against solve_ivp
(rtol 1e-10) below; nothing of rgocp's motion or covers. Half of them on the ball's boundary
sphere, where the maximisers with a gradient term are.
"""

import math

import numpy as np
import pytest
from reference import grasp_realisations, padded_hull_contains, propagate_attitude, support_miss
from scipy.spatial.transform import Rotation

from rgocp.dynamics import RigidBody
from rgocp.geometry.covers import sphere_cover
from rgocp.geometry.geodesic_ball import GeodesicBall
from rgocp.reach.axisymmetric_taylor import remainder_bound, taylor_coefficients
from rgocp.reach.jets import monomials
from rgocp.reach.lifted import lifted_tube

MOMENTS = np.array([30.0, 30.0, 50.0])
OMEGA = 0.25 * np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
GRASP = np.array([1.0, 1.0, 0.0])
CENTER = Rotation.from_rotvec([0.1, -0.2, 0.05]).as_matrix()
RHO = 0.17
TIMES = np.linspace(0.0, 30.0, 11)


def precession(R0, times, moments=MOMENTS, axis=2):
    """Orientations (n, T, 3, 3) of the symmetric top from ``R0`` (n, 3, 3) with the world rate
    ``OMEGA``, principal ``moments`` with the symmetry axis ``axis`` (the body's ``e_axis``):
    ``R(t) = Rot(t h / a) R0 Rot(t (a - c) / a (n . w0) n)``."""
    c = moments[axis]
    a = moments[(axis + 1) % 3]
    n = np.eye(3)[axis]
    w0 = np.einsum("kji,j->ki", R0, OMEGA)  # body rate
    h = np.einsum("kij,kj->ki", R0, moments * w0)  # world momentum
    out = np.empty((len(R0), len(times), 3, 3))
    for i, t in enumerate(times):
        spin = Rotation.from_rotvec(np.outer(t * (a - c) / a * w0[:, axis], n))
        out[:, i] = Rotation.from_rotvec(t * h / a).as_matrix() @ R0 @ spin.as_matrix()
    return out


def initial(tangents):
    return CENTER @ Rotation.from_rotvec(tangents).as_matrix()


def ball_points(n, seed):
    """``n`` tangents of the ball, half on its boundary sphere, half uniform inside."""
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    radius = RHO * rng.random(n) ** (1 / 3)
    radius[: n // 2] = RHO
    return v * radius[:, None]


def test_own_closed_form_is_the_motion():
    xi = ball_points(4, 5)
    R0 = initial(xi)
    R_ref, _ = propagate_attitude(
        MOMENTS, R0, np.einsum("kji,j->ki", R0, OMEGA), TIMES[::5], rtol=1e-10, atol=1e-12
    )
    assert np.abs(precession(R0, TIMES[::5]) - R_ref).max() < 1e-8


@pytest.mark.parametrize(
    ("moments", "axis"),
    [(MOMENTS, 2), (np.array([40.0, 25.0, 40.0]), 1)],
    ids=["oblate", "prolate"],
)
def test_jets_are_the_derivatives_and_the_remainder_bounds_what_is_left(moments, axis):
    body = RigidBody(np.diag(moments), OMEGA, omega_frame="world")
    xi0 = ball_points(3, 7)
    t = np.array([30.0])
    K = 4
    coefficients = taylor_coefficients(body, CENTER, xi0, t, GRASP, K)  # (M, 3, 3, 1)
    mono = monomials(K)
    a, c = moments[(axis + 1) % 3], moments[axis]

    def f(xi):
        return precession(initial(xi), t, moments, axis)[:, 0] @ GRASP

    assert np.abs(coefficients[0, :, :, 0].T - f(xi0)).max() < 1e-12
    # Degree one: the Jacobian by central differences of the independent motion.
    h = 1e-5
    for i in range(3):
        step = np.zeros(3)
        step[i] = h
        fd = (f(xi0 + step) - f(xi0 - step)) / (2 * h)
        assert np.abs(coefficients[1 + i, :, :, 0].T - fd).max() < 1e-7
    # Every order at once: at random offsets |u| = l the Taylor polynomial is within the
    # certified remainder B l^5 / 5! of the independent motion, and the remainder is of order
    # 5 (a wrong coefficient of degree j <= 4 would leave an error of order j).
    B = remainder_bound(K + 1, 30.0 * abs(a - c) / a * np.linalg.norm(OMEGA), np.linalg.norm(GRASP))
    rng = np.random.default_rng(2)
    directions = rng.normal(size=(200, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    errors = []
    for length in (0.03, 0.015):
        u = length * directions
        powers = np.stack([np.prod(u ** np.array(m), axis=1) for m in mono])  # (M, 200)
        for k in range(len(xi0)):
            taylor = np.einsum("mi,mu->ui", coefficients[:, :, k, 0], powers)
            error = np.linalg.norm(f(xi0[k] + u) - taylor, axis=1).max()
            assert error <= B * length ** (K + 1) / math.factorial(K + 1)
            errors.append(error)
    ratio = max(errors[:3]) / max(errors[3:])
    assert 20 < ratio < 45, ratio  # 2^5 = 32
    # The certificate's remainder is far above what is left, but it is a polynomial in t.
    print(f"Taylor error {max(errors):.2e} m against {B * 0.03**5 / 120:.2e} m")


@pytest.mark.slow  # about 5 s on a quiet machine (it replaces test_axisymmetric's world case)
def test_pad_bounds_the_miss_at_every_time_and_is_caught_when_too_small():
    body = RigidBody(np.diag(MOMENTS), OMEGA, omega_frame="world")
    ball = GeodesicBall(CENTER, RHO)
    tube = lifted_tube(body, ball, TIMES, GRASP, samples=300)
    assert tube.bound == "closed_form"
    R = precession(initial(ball_points(10_000, 11)), TIMES)
    truth = R @ GRASP  # (n, T, 3)
    miss = support_miss(tube, truth)
    assert np.all(miss <= tube.pad), np.max(miss - tube.pad)
    # The points themselves in the padded hull (the boundary half: the sphere's image).
    assert np.all(padded_hull_contains(tube.target_set(-1), truth[:2000, -1], 1e-12))
    # Caught when too small: 40 % of the pad is below the measured miss.
    assert np.any(miss > 0.4 * tube.pad)
    print(f"pad {1e3 * tube.pad[-1]:.2f} mm, miss {1e3 * miss[-1]:.2f} mm")


@pytest.mark.slow
@pytest.mark.parametrize(
    "case",
    ["axisymmetric, world rate 0.25 (1 N)", "axisymmetric, world rate 0.25, 1000 samples (1 N)"],
)
def test_the_bench_rows_hold_dense_solve_ivp_realisations_at_every_time(case):
    """The bench rows of the symmetric top's exact world rate (300 and 1000 samples, the
    scenario's own tube, 31 times) against 1e4 solve_ivp realisations (tests/reference.py, not
    the closed form above; half on the ball's sphere), inside at every time. Measured (seed
    13): miss / pad 0.74 (0.69) at 0 s, so a halved pad is caught there, and 0.29 (0.33) at
    30 s, pad 3.4x (3.0x) the miss there (the table's 2.63x and 2.94x), so a pad a quarter of
    the certified one is caught at 30 s too."""
    from rgocp import scenario
    from rgocp.bench.hard_tumbles import CASES

    target, chaser = CASES[case]
    config = scenario.resolve({"target": target, "chaser": chaser})
    tube, _ = scenario.build(config)
    assert tube.bound == "closed_form" and len(tube.times) == 31
    body, ball = scenario.target_body(config)
    truth = grasp_realisations(body, ball, tube.grasp_point, 10_000, 13, tube.times)
    miss = support_miss(tube, truth + tube.center[None])
    assert np.all(miss <= tube.pad), (miss / tube.pad).max()
    assert miss[0] > tube.pad[0] / 2, (miss[0], tube.pad[0])
    assert miss[-1] > tube.pad[-1] / 4, (miss[-1], tube.pad[-1])


# That the pad shrinks like the square of the covering chord (on this default path) is
# tests/test_axisymmetric.py::test_remainder_bounds_the_measured_one_and_shrinks_like_the_square.


def test_cell_chords_cover_the_sphere():
    # Every point of the sphere is within its nearest boundary sample's cell chord (step 6),
    # and a cell chord too small is caught by the same points.
    from rgocp.reach.axisymmetric_taylor import _cell_chords

    unit, angle = sphere_cover(300)
    chord = 2 * RHO * np.sin(angle / 2)
    cells = _cell_chords(RHO * unit, RHO, chord)
    assert np.all(cells <= chord) and cells.min() < 0.95 * chord
    rng = np.random.default_rng(4)
    points = rng.normal(size=(30_000, 3))
    points /= np.linalg.norm(points, axis=1, keepdims=True)
    nearest = np.argmax(points @ unit.T, axis=1)
    distance = RHO * np.linalg.norm(points - unit[nearest], axis=1)
    assert np.all(distance <= cells[nearest])
    assert np.any(distance > 0.9 * cells[nearest])
