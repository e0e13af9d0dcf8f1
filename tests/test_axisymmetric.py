"""The closed-form pad of axisymmetric bodies (rgocp.reach.axisymmetric) against solve_ivp.

Reference motions come from scipy's solve_ivp (tests/reference.py), independent of rgocp. Many
realisations lie on the boundaries of both uncertainty balls, where the maximisers are.
"""

import numpy as np
import pytest
from reference import grasp_realisations, padded_hull_contains, propagate_attitude, support_miss
from scipy.spatial.transform import Rotation

from rgocp import InvalidInputError
from rgocp.dynamics import RigidBody
from rgocp.geometry.covers import sphere_cover
from rgocp.geometry.geodesic_ball import GeodesicBall
from rgocp.reach.axisymmetric import closed_form_rotations, symmetry
from rgocp.reach.axisymmetric_taylor import axisymmetric_pad
from rgocp.reach.lifted import lifted_tube

INERTIA = np.array([30.0, 30.0, 50.0])
_U = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
OMEGA = 0.25 * _U  # a generic world rate: the case the Gronwall bounds refuse
GRASP = np.array([1.0, 1.0, 0.0])


def truth(body, ball, n, seed, times):
    """:func:`reference.grasp_realisations` of this file's grasp point."""
    return grasp_realisations(body, ball, GRASP, n, seed, times)


def test_closed_form_is_the_motion():
    rng = np.random.default_rng(0)
    times = np.linspace(0.0, 60.0, 7)
    R0 = Rotation.random(20, random_state=1).as_matrix()
    # The symmetry axis along z, then along y (a prolate body).
    for inertia in (np.diag(INERTIA), np.diag([40.0, 25.0, 40.0])):
        for frame in ("world", "body"):
            body = RigidBody(inertia, OMEGA, omega_frame=frame)
            assert symmetry(body) is not None
            rates = OMEGA + 0.05 * rng.normal(size=(20, 3))
            w0 = np.einsum("kji,kj->ki", R0, rates) if frame == "world" else rates
            axes = body.principal_axes
            R_ref, _ = propagate_attitude(body.principal_moments, R0 @ axes, w0 @ axes, times)
            R = closed_form_rotations(body, R0, rates, times)
            assert np.abs(R @ axes - R_ref).max() < 1e-9


def test_symmetry_needs_two_equal_moments():
    assert symmetry(RigidBody([29.2, 30.0, 38.4], OMEGA)) is None
    # A rotated axisymmetric matrix has moments equal only to rounding: not exact, so the
    # closed form is not claimed (the Gronwall bounds apply).
    A = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()
    rotated = RigidBody(A @ np.diag(INERTIA) @ A.T, OMEGA)
    if len(set(rotated.principal_moments.tolist())) == 3:
        assert symmetry(rotated) is None
    a, c, n = symmetry(RigidBody([30.0, 50.0, 30.0], OMEGA))
    assert (a, c) == (30.0, 50.0) and np.allclose(np.abs(n), [0, 1, 0])


@pytest.mark.slow
@pytest.mark.parametrize(
    ("frame", "omega", "omega_radius", "samples", "omega_cover"),
    [
        # The exact world rate (the Taylor pad) is tests/test_axisymmetric_taylor.py's.
        ("world", OMEGA, 0.002, 60, (1, 12)),
        ("body", np.array([0.05, 0.1, 0.2]), 0.005, 60, (1, 12)),
    ],
)
def test_every_realisation_inside(frame, omega, omega_radius, samples, omega_cover):
    body = RigidBody(INERTIA, omega, omega_frame=frame, omega_radius=omega_radius)
    ball = GeodesicBall(Rotation.from_rotvec([0.1, -0.2, 0.05]).as_matrix(), 0.17)
    times = np.linspace(0.0, 30.0, 11)
    tube = lifted_tube(
        body, ball, times, GRASP, samples=samples, omega_cover=omega_cover, bound="closed_form"
    )
    assert tube.bound == "closed_form" and np.all(tube.rate_pad == 0)
    points = truth(body, ball, 10_000, 1, times)
    miss = support_miss(tube, points)
    assert np.all(miss <= tube.pad), np.max(miss - tube.pad)
    assert miss[-1] > 1e-3  # the samples alone miss: the pad is doing work
    assert np.all(padded_hull_contains(tube.target_set(-1), points[:, -1], 1e-12))
    # The same bound, deliberately too small, is caught by the same realisations.
    assert np.any(miss > 0.1 * (tube.pad - tube.center_radius))
    print(f"{frame} d_omega={omega_radius}: pad {tube.pad[-1]:.4f} m, miss {miss[-1]:.4f} m")


def test_remainder_bounds_the_measured_one_and_shrinks_like_the_square():
    # Second-order Taylor remainder of xi -> f(xi) = R(T; xi) r at a boundary sample, measured
    # with solve_ivp (Jacobian by central differences of the reference motion, error ~1e-9),
    # against the certified |r| (K + q^2) l^2 / 2 of the closed-form bound (ClosedFormPad.hessian
    # holds for every boundary segment of length <= the chord).
    body = RigidBody(INERTIA, OMEGA, omega_frame="world")
    rho, m = 0.17, 100
    u, theta = sphere_cover(m)
    chord = 2 * rho * np.sin(theta / 2)
    times = np.array([0.0, 30.0])
    out = axisymmetric_pad(
        body,
        np.eye(3),
        rho * u,
        np.zeros((1, 3)),
        times,
        GRASP,
        radii=(rho, 0.0),
        chords=(chord, 0.0),
        covering=(1e-9, 0.0),
        boundary=(np.ones(m, bool), np.zeros(1, bool)),
    )
    H = out.hessian[-1]
    xi0 = rho * u[0]

    def f(xi):
        R0 = Rotation.from_rotvec(np.atleast_2d(xi)).as_matrix()
        R, _ = propagate_attitude(INERTIA, R0, np.einsum("kji,j->ki", R0, OMEGA), times)
        return R[:, -1] @ GRASP

    h = 1e-4
    E = np.eye(3)
    columns = f(np.concatenate([xi0 + h * E, xi0 - h * E]))
    D = ((columns[:3] - columns[3:]) / (2 * h)).T
    rng = np.random.default_rng(3)
    directions = rng.normal(size=(40, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    f0 = f(xi0)[0]
    measured = []
    for length in (chord, chord / 2, chord / 4):
        steps = length * directions
        remainder = np.linalg.norm(f(xi0 + steps) - f0 - steps @ D.T, axis=1)
        assert np.all(remainder <= H * length**2 / 2), (remainder.max(), H * length**2 / 2)
        measured.append(remainder.max())
    ratios = np.array(measured[:-1]) / np.array(measured[1:])
    assert np.all((3.0 < ratios) & (ratios < 5.0)), ratios
    # The certified pad itself shrinks like the square of the covering chord.
    pads, chords = [], []
    for count in (100, 300, 1000):
        tube = lifted_tube(body, GeodesicBall(np.eye(3), rho), times, GRASP, samples=count)
        pads.append(tube.pad_second[-1])
        chords.append(tube.boundary_chord)
    # (The Taylor pad of rgocp.reach.axisymmetric_taylor: its terms of order 3 to 5 make the
    # coarse covers fall faster than the square, 2.5 from 100 to 300 samples; the finest pair
    # is within 0.1 of it, pad / chord^2 tending to the constant of the square term.)
    slopes = np.diff(np.log(pads)) / np.diff(np.log(chords))
    assert np.all(slopes > 1.8) and 1.8 < slopes[-1] < 2.3, slopes
    print(f"remainder {measured[0]:.2e} m against the bound {H * chord**2 / 2:.2e} m")


def test_closed_form_is_refused_for_a_triaxial_body():
    body = RigidBody([29.2, 30.0, 38.4], OMEGA)
    with pytest.raises(InvalidInputError, match="`bound='closed_form'`"):
        lifted_tube(body, GeodesicBall(np.eye(3), 0.17), [0.0, 1.0], GRASP, bound="closed_form")
    with pytest.raises(InvalidInputError, match="`bound`"):
        lifted_tube(body, GeodesicBall(np.eye(3), 0.17), [0.0, 1.0], GRASP, bound="tight")
