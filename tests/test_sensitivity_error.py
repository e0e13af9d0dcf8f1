"""The derived allowance of the computed orientation sensitivities ``S``
(rgocp.dynamics.sensitivity_error) against an independent reference: the variational equations
integrated by a Taylor integrator of its own in numpy.longdouble (64-bit mantissa, fixed order
44 on steps of 0.8 / W, its truncation checked), nothing of rgocp's kernel. Near the separatrix
of the polhodes the kernel's error exceeds the old constant 1e-6 rad/rad."""

import numpy as np
import pytest
from reference import hat

import rgocp.dynamics.sensitivity_error as se
from rgocp import InvalidInputError
from rgocp.dynamics import RigidBody
from rgocp.dynamics.sensitivity_error import SENSITIVITY_FLOOR, sensitivity_allowance

LD = np.longdouble


def longdouble_sensitivities(moments, w0, times, angle=0.8, order=44):
    """``S`` (T, 3, 3) of a diagonal inertia's motion from the world-frame rate ``w0``:
    ``w' = c o pi(w)``, ``S' = -hat(w) S + D``, ``D' = diag(c) Dpi(w) D``, ``S(0) = I``,
    ``D(0) = hat(w0)``. Each step's last two terms are checked below 1e-20 of the state."""
    J = np.array([LD(v) for v in moments])
    c = np.array([(J[1] - J[2]) / J[0], (J[2] - J[0]) / J[1], (J[0] - J[1]) / J[2]])
    w = np.array([LD(v) for v in w0])
    S, D = np.eye(3, dtype=LD), hat(w[None])[0]
    W = float(np.sqrt(float((J * w**2).sum() / J.min())))
    inverse = np.array([LD(1) / (n + 1) for n in range(order)])
    out, t = [S.astype(float)], 0.0
    for t_next in times[1:]:
        while t < t_next - 1e-12:
            h = min(angle / W, t_next - t)
            Wc = np.zeros((order + 1, 3), LD)
            Sc = np.zeros((order + 1, 3, 3), LD)
            Dc = np.zeros((order + 1, 3, 3), LD)
            Wc[0], Sc[0], Dc[0] = w, S, D
            for n in range(order):  # Cauchy products: a reversed, b forward
                a, b, d = Wc[n::-1], Wc[: n + 1], Dc[: n + 1]
                pi = [(a[:, i] * b[:, j]).sum() for i, j in ((1, 2), (2, 0), (0, 1))]
                Wc[n + 1] = c * np.stack(pi) * inverse[n]
                Sc[n + 1] = (Dc[n] - np.einsum("mij,mjk->ik", hat(a), Sc[: n + 1])) * inverse[n]
                rows = [
                    (a[:, 2, None] * d[:, 1] + a[:, 1, None] * d[:, 2]).sum(0),
                    (a[:, 2, None] * d[:, 0] + a[:, 0, None] * d[:, 2]).sum(0),
                    (a[:, 1, None] * d[:, 0] + a[:, 0, None] * d[:, 1]).sum(0),
                ]
                Dc[n + 1] = c[:, None] * np.stack(rows) * inverse[n]
            p = LD(h) ** np.arange(order + 1)
            size = max(1.0, float(np.abs(S).max()), float(np.abs(D).max()) / W)
            tail = max(
                float(np.abs(Wc[-2:] * p[-2:, None]).max()) / W,
                float(np.abs(Sc[-2:] * p[-2:, None, None]).max()) / size,
                float(np.abs(Dc[-2:] * p[-2:, None, None]).max()) / (W * size),
            )
            assert tail < 1e-20, tail
            w = (Wc * p[:, None]).sum(0)
            S = (Sc * p[:, None, None]).sum(0)
            D = (Dc * p[:, None, None]).sum(0)
            t += float(h)
        out.append(S.astype(float))
    return np.array(out)


def kernel_error(moments, w0, times):
    """The kernel's ``|S - S_ref|`` (T,) and the body (world-frame rate ``w0``, R0 = I)."""
    body = RigidBody(np.diag(moments), w0, omega_frame="world")
    _, _, S, _ = body.propagate_with_sensitivity(np.eye(3)[None], np.asarray(w0)[None], times)
    ref = longdouble_sensitivities(moments, w0, times)
    return np.linalg.norm(S[0] - ref, 2, axis=(1, 2)), body


_INTERMEDIATE = (3.0 * np.array([1e-6, 1.0, 1e-6]) / np.linalg.norm([1e-6, 1.0, 1e-6])).tolist()

#: Hard motions where the derived bound exceeds the floor (it is compared without the floor).
HARD = {
    "fast 1 rad/s, 100 s": ([29.2, 30.0, 38.4], [0.2, 1.0, 0.1], np.linspace(0, 100, 51)),
    "intermediate axis, 3 rad/s, 5 s": ([1.0, 2.0, 2.5], _INTERMEDIATE, np.linspace(0, 5, 51)),
    "paper body near its intermediate axis, 100 s": (
        [29.2, 30.0, 38.4],
        [1e-4, 0.3, 1e-4],
        np.linspace(0, 100, 51),
    ),
}


@pytest.mark.parametrize("name", HARD)
def test_allowance_holds_the_error_at_every_time(name):
    moments, w0, times = HARD[name]
    error, body = kernel_error(moments, w0, times)
    bound = sensitivity_allowance(body, np.asarray(w0)[None], times, floor=0.0)
    assert np.all(bound >= error), (bound / np.maximum(error, 1e-300)).min()
    # The kernel's error is measurable here (not only the reference's rounding).
    assert error.max() > 1e-14


def test_a_too_small_allowance_is_caught(monkeypatch):
    """Step 2's rounding and the state's local errors cut to nothing: the bound falls below the
    kernel's measured error, which the comparison of the test above catches."""
    moments, w0, times = HARD["intermediate axis, 3 rad/s, 5 s"]
    error, body = kernel_error(moments, w0, times)
    monkeypatch.setattr(se._ie, "_relative_error", lambda order, angle: 1e-30)
    monkeypatch.setattr(se._ie, "_local_errors", lambda order, angle, W: (1e-30, 1e-30))
    bound = sensitivity_allowance(body, np.asarray(w0)[None], times, floor=0.0)
    assert np.any(bound < error)


def test_the_old_constant_fails_near_the_separatrix_and_the_allowance_refuses():
    """J = (sqrt 2 - 1, 1, sqrt 2), w0 = (1e-3, 1, 1e-3) rad/s over 100 s: the kernel's ``S`` is
    off by more than 1e-6 rad/rad; the derived allowance does not certify it (it refuses,
    naming the sensitivities and what to change), where the constant would have been added."""
    moments, w0 = [np.sqrt(2.0) - 1.0, 1.0, np.sqrt(2.0)], [1e-3, 1.0, 1e-3]
    times = np.linspace(0, 100, 21)
    error, body = kernel_error(moments, w0, times)
    assert error.max() > SENSITIVITY_FLOOR
    with pytest.raises(InvalidInputError, match=r"sensitivities.*`target\.sensitivities`"):
        sensitivity_allowance(body, np.asarray(w0)[None], times)


def test_allowance_is_the_floor_on_the_paper_target_without_integrating(monkeypatch):
    """The paper's motions (0.0698 rad/s, 30 s): step 6 alone, the floor, bit for bit."""
    body = RigidBody(np.diag([29.2, 30.0, 38.4]), [0.0, 0.0698, 0.0], omega_frame="world")
    rng = np.random.default_rng(0)
    w0 = rng.normal(size=(40, 3))
    w0 *= 0.0698 / np.linalg.norm(w0, axis=1, keepdims=True)  # body rates of the world rate
    times = np.arange(31.0)

    def no_integration(*args, **kwargs):
        raise AssertionError("step 4 ran")

    monkeypatch.setattr(se, "_computed_on", no_integration)
    assert np.array_equal(sensitivity_allowance(body, w0, times), np.full(31, SENSITIVITY_FLOOR))
    # The a-priori bound itself is far inside the floor there (it is not the floor by fiat).
    _, W = se._ie._kernel_grid(body, w0)
    assert se._a_priori_last(body, W, 30.0, 0.0698) < 1e-3 * SENSITIVITY_FLOOR


def test_the_lifted_tube_adds_the_derived_allowance(monkeypatch):
    """The tube's sensitivity terms take the allowance of these motions: a larger one (stubbed
    here) raises the pad at 30 s (on the paper's target the computed Jacobians lower it by
    about 2 micrometres against the global bounds, so the change is that small)."""
    import rgocp.reach.lifted as lifted
    from rgocp.geometry.geodesic_ball import GeodesicBall

    body = RigidBody(np.diag([29.2, 30.0, 38.4]), [0.0, 0.0698, 0.0], omega_frame="world")
    ball = GeodesicBall(np.eye(3), 0.17)
    times, grasp = np.arange(31.0), np.array([1.0, 0.0, 0.0])

    def tube():
        return lifted.lifted_tube(
            body, ball, times, grasp, samples=300, sensitivities=True, bound="gronwall"
        )

    base = tube().pad
    calls = []

    def stub(body, rates, times, floor):
        calls.append(len(rates))
        return np.full(len(times), 0.05)

    monkeypatch.setattr(lifted, "sensitivity_allowance", stub)
    stubbed = tube().pad
    assert calls and np.all(stubbed >= base) and stubbed[-1] > base[-1]


def test_the_lifted_tube_refuses_near_the_separatrix_with_sensitivities():
    """Sensitivities along motions near the separatrix over 100 s, where the kernel's ``S`` is
    off by 5.4e-5 rad/rad (test above), 54 times the constant the tube added: the derived
    allowance exceeds its limit and the tube refuses, naming the sensitivities (it refused
    before too, for its 4.6e35 m pad, after trusting the constant)."""
    from rgocp.geometry.geodesic_ball import GeodesicBall
    from rgocp.reach.lifted import lifted_tube

    body = RigidBody(
        np.diag([np.sqrt(2.0) - 1.0, 1.0, np.sqrt(2.0)]), [1e-3, 1.0, 1e-3], omega_frame="world"
    )
    with pytest.raises(InvalidInputError, match="sensitivities"):
        lifted_tube(
            body,
            GeodesicBall(np.eye(3), 0.01),
            np.linspace(0.0, 100.0, 21),
            np.array([1.0, 0.0, 0.0]),
            samples=20,
            sensitivities=True,
            bound="gronwall",
        )
