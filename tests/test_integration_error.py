"""The attitude integrator's derived error allowance (rgocp.dynamics.integration_error) against an
independent reference: a Taylor integrator of its own in numpy.longdouble (64-bit mantissa,
fixed order 44 on steps of 0.8 / W, its truncation checked), nothing of rgocp's
kernel. Where the motion amplifies rounding (spins near the intermediate axis) the kernel's
error exceeds the old constant 1e-8 rad; the derived allowance must hold it at every time."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rgocp import InvalidInputError
from rgocp.dynamics import RigidBody
from rgocp.dynamics.integration_error import (
    ALLOWANCE_FLOOR,
    ALLOWANCE_LIMIT,
    allowance_or_inf,
    certified_allowance,
    integration_allowance,
)
from rgocp.reach.target import INTEGRATION_ALLOWANCE

LD = np.longdouble


def _quadratic_rows(c):
    """``z' = M (w outer z)`` for ``z = (w, q)`` (7,), as M (7, 3 * 7) in longdouble."""
    M = np.zeros((7, 3, 7), LD)
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        M[i, j, k] = c[i]  # Euler: w_i' = c_i w_j w_k
        # q' = q (0, w) / 2: s' = -v.w / 2, v_i' = (s w_i + v_j w_k - v_k w_j) / 2.
        M[3, i, 4 + i] = -0.5
        M[4 + i, i, 3] = 0.5
        M[4 + i, k, 4 + j] = 0.5
        M[4 + i, j, 4 + k] = -0.5
    return M.reshape(7, 21)


def longdouble_quaternions(moments, w0, times, angle=0.8, order=44):
    """Unit quaternions (scalar first) of the body-frame motion from the identity, (T, 4).

    Each step's last two terms, relative to the state's size, are checked below 1e-21 (the
    longdouble unit roundoff is 5.4e-20): a reference whose series is cut short fails here."""
    J = np.array([LD(v) for v in moments])
    M = _quadratic_rows([(J[1] - J[2]) / J[0], (J[2] - J[0]) / J[1], (J[0] - J[1]) / J[2]])
    z = np.array([LD(v) for v in w0] + [LD(1), LD(0), LD(0), LD(0)])
    size = float(np.sqrt(float((J * z[:3] ** 2).sum() / J.min())))  # |w| <= size (energy)
    step = angle / size
    out, t = [z[3:].copy()], 0.0
    Z = np.zeros((order + 1, 7), LD)
    inverse = np.array([LD(1) / (n + 1) for n in range(order)])
    for t_next in times[1:]:
        while t < t_next:
            h = min(step, t_next - t)
            Z[0] = z
            for n in range(order):  # Cauchy products sum_m w_{n-m} outer z_m
                products = np.einsum("mi,mj->ij", Z[n::-1, :3], Z[: n + 1]).ravel()
                Z[n + 1] = (M @ products) * inverse[n]
            terms = Z * (LD(h) ** np.arange(order + 1))[:, None]
            tail = np.abs(terms[-2:]) / np.array([LD(size)] * 3 + [LD(1)] * 4)
            assert float(tail.max()) < 1e-21, float(tail.max())
            z = terms.sum(0)
            z[3:] /= np.sqrt((z[3:] ** 2).sum())
            t += h
        out.append(z[3:].copy())
    return np.array(out)


def kernel_error(moments, w0, times, ref=None):
    """The kernel's orientation error (T,), rad, and its derived allowance (T,), rad, against
    the reference ``ref`` (T, 4) (computed here when None)."""
    body = RigidBody(np.array(moments, dtype=float), w0, omega_frame="body")
    R, _ = body.propagate(np.eye(3)[None], np.asarray(w0)[None], times)
    q = Rotation.from_matrix(R[0]).as_quat(scalar_first=True)
    if ref is None:
        ref = longdouble_quaternions(moments, w0, times)
    chord = np.minimum(np.sqrt(((q - ref) ** 2).sum(-1)), np.sqrt(((q + ref) ** 2).sum(-1)))
    error = 4.0 * np.arcsin(chord.astype(float) / 2.0)  # the angle of the relative rotation
    return error, integration_allowance(body, np.asarray(w0)[None], times)


def test_allowance_holds_the_error_near_the_intermediate_axis_where_the_constant_fails():
    # rv34's case: J = (1, 2, 2.5), 3 rad/s about the intermediate axis (1e-6 off), 30 s.
    w0 = 3.0 * np.array([1e-6, 1.0, 1e-6]) / np.linalg.norm([1e-6, 1.0, 1e-6])
    times = np.linspace(0.0, 30.0, 7)
    error, allowance = kernel_error([1.0, 2.0, 2.5], w0, times)
    # The old constant alone is beaten (3.7e-7 rad at 30 s): the case tests something.
    assert error[-1] > 10 * INTEGRATION_ALLOWANCE
    assert np.all(error <= allowance)
    # A bound 1e5 times smaller (the derived one is about 1.4e4 times the error there) misses.
    assert np.any(error > allowance * 1e-5)
    assert np.all(allowance >= ALLOWANCE_FLOOR) and np.all(allowance <= ALLOWANCE_LIMIT)


@pytest.mark.slow
def test_allowance_holds_the_error_near_the_separatrix(monkeypatch):
    # rv34's case: J = (sqrt 2 - 1, 1, sqrt 2), w0 = (1e-3, 1, 1e-3) rad/s; 1.3e-8 rad at 240 s,
    # and 2.9e-8 on the short step's grid (the kernel's fallback, forced here).
    import rgocp.dynamics.rigid_body as rigid_body

    moments, w0 = [np.sqrt(2) - 1, 1.0, np.sqrt(2)], [1e-3, 1.0, 1e-3]
    times = np.linspace(0.0, 300.0, 11)
    ref = longdouble_quaternions(moments, w0, times)
    error, allowance = kernel_error(moments, w0, times, ref)
    assert error.max() > INTEGRATION_ALLOWANCE
    assert np.all(error <= allowance)
    assert np.any(error > allowance * 1e-5)
    monkeypatch.setattr(rigid_body, "_LONG_STEP_ANGLE", rigid_body._STEP_ANGLE)
    error, allowance = kernel_error(moments, w0, times, ref)
    assert error.max() > 2 * INTEGRATION_ALLOWANCE
    assert np.all(error <= allowance)


def test_allowance_is_the_floor_on_the_paper_target():
    # The paper's body and rate (0.07 rad/s world frame, 29 s), every sample's motion: the
    # derived bound is below the floor, so the pads add exactly the old constant (bit for bit).
    from rgocp import scenario

    data = scenario.resolve({"target": {}, "chaser": {}})
    target = data["target"]
    body = RigidBody(target["inertia"], target["omega"], omega_frame=target["omega_frame"])
    times = np.linspace(0.0, 29.0, 30)
    R0 = Rotation.random(60, random_state=1).as_matrix()
    allowance = integration_allowance(body, body.initial_body_rates(R0), times)
    assert allowance.dtype == float and np.array_equal(allowance, np.full(30, 1e-8))
    assert INTEGRATION_ALLOWANCE == ALLOWANCE_FLOOR == 1e-8
    # The certified route itself is far below the floor there (not the floor by accident).
    assert certified_allowance(body, 0.1, times, floor=0.0).max() < 1e-3 * ALLOWANCE_FLOOR


def test_allowance_refuses_where_the_motion_amplifies_rounding_too_far():
    from rgocp.geometry import GeodesicBall
    from rgocp.reach import target_tube

    w0 = 3.0 * np.array([1e-6, 1.0, 1e-6]) / np.linalg.norm([1e-6, 1.0, 1e-6])
    body = RigidBody(np.array([1.0, 2.0, 2.5]), w0, omega_frame="body")
    times = np.linspace(0.0, 40.0, 5)
    # A tube over that motion is refused with the integrator named, not padded by 1e-8.
    with pytest.raises(InvalidInputError, match=r"integrator's error allowance"):
        target_tube(body, GeodesicBall(np.eye(3), 0.01), times, [1.0, 0.0, 0.0], samples=30)
    # 30 s is certified (5.3e-3 rad at the last time, 1.4e4 times the error; see above).
    tube = target_tube(
        body, GeodesicBall(np.eye(3), 0.01), np.linspace(0.0, 30.0, 7), [1.0, 0.0, 0.0], samples=30
    )
    assert tube.pad[-1] > 1e-3 and tube.pad[0] == ALLOWANCE_FLOOR
    with pytest.raises(
        InvalidInputError, match=r"integrator's error allowance.*Shorten the horizon"
    ):
        integration_allowance(body, w0[None], times)
    # A batch that only adds to a certificate (extra motions, a finer cover) certifies nothing
    # there instead: inf at every time, where the refusal would have stopped the tube.
    assert np.array_equal(allowance_or_inf(body, w0[None], times), np.full(len(times), np.inf))
    shorter = times[:4]  # 30 s: certified, the same allowance both ways
    np.testing.assert_array_equal(
        allowance_or_inf(body, w0[None], shorter), integration_allowance(body, w0[None], shorter)
    )
