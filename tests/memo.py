"""A test-only memo of a pure function of rgocp: the tests of a module that build the same
costly intermediate (the body-rate grid's cells of one body, cap and time grid; the refined
cover of one tube) compute it once.

Only exact repeats are served from the memo: the key is every argument's full value (an array's
dtype, shape and bytes; a RigidBody's inertia, rate, frame and rate radius; a GeodesicBall's
centre and radius), and a call with any
argument of another kind is not memoised at all (computed as if there were no memo). A break
that changes an argument (another time grid, another split) is a new key, computed afresh by
the code under test. Each call gets its own deep copy of the stored result, so a caller that
writes into it changes nothing for the next.
"""

from __future__ import annotations

import copy
import functools

import numpy as np

from rgocp.dynamics import RigidBody
from rgocp.geometry.geodesic_ball import GeodesicBall


class _Unkeyable(Exception):
    """An argument whose value the memo does not know how to compare: no memo for that call."""


def _key(value):
    if isinstance(value, np.ndarray):
        return ("array", value.dtype.str, value.shape, value.tobytes())
    if value is None or isinstance(value, (bool, int, float, str, np.generic)):
        return (type(value).__name__, value)
    if isinstance(value, (tuple, list)):
        return (type(value).__name__, *(_key(v) for v in value))
    if type(value) is RigidBody:  # everything else of a RigidBody is derived from these four
        return (
            "RigidBody",
            _key(value.inertia),
            _key(value.omega),
            value.omega_frame,
            _key(float(value.omega_radius)),
        )
    if type(value) is GeodesicBall:  # a frozen dataclass of its two fields
        return ("GeodesicBall", _key(value.center), _key(float(value.radius)))
    raise _Unkeyable(type(value).__name__)


def memoised(function, counts=None):
    """``function`` with a memo of its results on exact repeats of its arguments.

    ``counts``, a dict, receives ``"computed"`` and ``"served"`` tallies (for the tests that
    check the memo is used as meant).
    """
    store = {}
    counts = {} if counts is None else counts

    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        try:
            key = (_key(args), _key(sorted(kwargs.items())))
        except _Unkeyable:
            return function(*args, **kwargs)
        if key not in store:
            counts["computed"] = counts.get("computed", 0) + 1
            store[key] = function(*args, **kwargs)
        else:
            counts["served"] = counts.get("served", 0) + 1
        return copy.deepcopy(store[key])

    return wrapper
