r"""Aggregate metrics of a solver benchmark, with qpbenchmark's definitions.

qpbenchmark (the qpsolvers project's benchmark) summarises a solver over a test set by its
*success rate*, the percentage of problems it solved (a success status and a solution within
the tolerances), and by *shifted geometric means* of its runtime, residuals and duality gap,

.. math:: \mathrm{shm}_s(v) = \Big(\prod_{i=1}^n (v_i + s)\Big)^{1/n} - s,

each divided by the best solver's so that 1.0 is the best. Its conventions, kept here: the
runtime's shift is ``s = 10`` with runtimes in seconds, and a problem a solver failed counts at
the time limit; a residual's shift is also 10, and a failure counts at the tolerance.

A shift large against the values makes the mean their arithmetic mean (``log(s + v)`` is
linear in ``v`` there): qpbenchmark's 10 s, on runs of milliseconds, lets the slowest cells
decide. rgocp's reports add the same mean with a shift of 1 ms, which weighs every cell's ratio
as a geometric mean does.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..errors import InvalidInputError

__all__ = ["normalized", "shifted_geometric_mean", "success_rate"]


def shifted_geometric_mean(values: object, shift: float) -> float:
    """The shifted geometric mean ``exp(mean(log(v + s))) - s``.

    Parameters
    ----------
    values : array_like, shape (n,)
        Non-negative values (n >= 1), in the unit of ``shift``.
    shift : float
        ``s > 0``.

    Raises
    ------
    InvalidInputError
        For no value, a negative or non-finite value, or a shift that is not positive.
    """
    v = np.asarray(values, dtype=float).ravel()
    if v.size == 0 or not np.all(np.isfinite(v)) or np.any(v < 0):
        raise InvalidInputError(
            f"Expected `values` to be one or more finite non-negative numbers, got {v!r}."
        )
    if not shift > 0:
        raise InvalidInputError(f"Expected `shift` to be positive, got {shift!r}.")
    return float(np.exp(np.mean(np.log(v + shift))) - shift)


def normalized(means: Mapping[str, float]) -> dict[str, float]:
    """Each mean over the smallest (1.0 is the best), as qpbenchmark reports them.

    A best mean of 0 (every value 0) gives 1.0 for every other 0 and inf otherwise.
    """
    best = min(means.values())
    if best > 0:
        return {k: v / best for k, v in means.items()}
    return {k: 1.0 if v == 0 else float("inf") for k, v in means.items()}


def success_rate(successes: object) -> float:
    """Percentage of true values in ``successes`` (shape (n,), n >= 1)."""
    s = np.asarray(successes, dtype=bool).ravel()
    if s.size == 0:
        raise InvalidInputError("Expected at least one attempt for a success rate, got none.")
    return float(100.0 * s.mean())
