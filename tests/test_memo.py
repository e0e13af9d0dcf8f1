"""The tests' memo (tests/memo.py) serves exact repeats only: any changed argument is computed."""

import numpy as np
from memo import memoised

from rgocp.dynamics import RigidBody
from rgocp.geometry.geodesic_ball import GeodesicBall


def test_only_exact_repeats_are_served_and_each_gets_its_own_copy():
    calls = []

    def costly(body, ball, times, *, split=False):
        calls.append(1)
        return {"sum": np.array([times.sum(), body.omega[1], ball.radius, float(split is True)])}

    counts = {}
    f = memoised(costly, counts)
    body, ball, times = (
        RigidBody(np.diag([1.0, 2.0, 2.5]), [0.0, 0.3, 0.0]),
        GeodesicBall(np.eye(3), 0.17),
        np.arange(4.0),
    )
    first = f(body, ball, times)
    first["sum"][0] = -1.0  # a caller writing into its result changes nothing for the next
    again = f(
        RigidBody(np.diag([1.0, 2.0, 2.5]), [0.0, 0.3, 0.0]),
        GeodesicBall(np.eye(3), 0.17),
        np.arange(4.0),
    )
    assert counts == {"computed": 1, "served": 1} and again["sum"][0] == 6.0
    # Every argument counts: a time, its dtype, the body's rate or frame, the ball, a keyword.
    changed = times.copy()
    changed[-1] = np.nextafter(3.0, 4.0)
    f(body, ball, changed)
    f(body, ball, times.astype(np.float32))
    f(RigidBody(np.diag([1.0, 2.0, 2.5]), [0.0, 0.3 + 1e-15, 0.0]), ball, times)
    f(RigidBody(np.diag([1.0, 2.0, 2.5]), [0.0, 0.3, 0.0], omega_frame="body"), ball, times)
    f(body, GeodesicBall(np.eye(3), 0.18), times)
    f(body, ball, times, split=True)
    assert counts == {"computed": 7, "served": 1} and len(calls) == 7
    # An argument the memo cannot compare is not memoised: computed every time.
    f(body, ball, times, split=object())
    f(body, ball, times, split=object())
    assert len(calls) == 9 and counts == {"computed": 7, "served": 1}
