r"""The guaranteed control set of a linear RG-OCP and the exact reach of its trajectories.

The control set is a nominal control plus a ball of radius ``R`` at every step, from step
``start`` on (before it, the nominal alone is applied: an online plan commits its first steps):

- ``offsets="per_step"`` (the paper's ``U(t) = u*(t) + B(0, R)``): ``u_k = u*_k + R s_k`` with
  each ``|s_k| <= 1`` chosen freely, step by step;
- ``offsets="constant"``: one ``s`` for every step, ``u_k = u*_k + R s``.

For linear dynamics ``x_{k+1} = A_k x_k + B_k u_k`` every trajectory of the set is
``x_k = x_nom,k + R sum_j H[k, j] s_j`` with the step responses
``H[k, j] = A_{k-1} ... A_{j+1} B_j`` (:func:`~rgocp.dynamics.step_responses`). So for any row
``c`` of a limit, exactly (each ``s_j`` is free in its ball; Cauchy-Schwarz, attained):

.. math:: \max_{U} c.(x_k - x_{nom,k}) = R \sum_j |H[k, j]^T c|_2 \ \text{(per step)}, \qquad
          R \,\big|\textstyle\sum_j H[k, j]^T c\big|_2 \ \text{(constant)}.

The per-step worst case is never smaller (triangle inequality); the two coincide when the
``H[k, j]^T c`` are non-negative multiples of one vector, as for the double integrator, whose
responses are positive multiples of the identity. With HCW they differ, and a constant-offset
bound would not hold for per-step controls.

The containment of the target in the endpoints' set is :mod:`~rgocp.ocp.containment`'s.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from ..dynamics.linear import step_powers, step_responses
from ..errors import InvalidInputError

__all__ = [
    "OFFSETS",
    "OffsetResponse",
    "check_model",
    "discrete_model",
    "endpoint_facets",
    "least_norm_map",
    "memo",
]

#: How the control offset may vary over the horizon.
OFFSETS = ("per_step", "constant")

#: Relative singular-value threshold under which the endpoint map counts as rank deficient.
_RANK_TOLERANCE = 1e-9


class OffsetResponse:
    """Reach of the control set's trajectories around the nominal, for unit ``R``.

    Parameters
    ----------
    A : ndarray, shape (N, n, n)
    B : ndarray, shape (N, n, m)
        The discrete model ``x_{k+1} = A_k x_k + B_k u_k + c_k``.
    offsets : {"per_step", "constant"}
    start : int
        First step whose control carries the offset, ``0 <= start < N``.

    Attributes
    ----------
    constant : ndarray, shape (N+1, n, m)
        ``G_k = sum_j H[k, j]``: the response to one offset held from ``start`` on.
    """

    def __init__(self, A: np.ndarray, B: np.ndarray, offsets: str, start: int) -> None:
        self.offsets = offsets
        self.start = start
        self._model = (A, B)
        self._spread: np.ndarray | None = None
        # Kept by the numbers (read-only): the programs of one model share them.
        self._powers, self.constant = memo(("response", *self.key), self._constant)

    def _constant(self) -> tuple[np.ndarray | None, np.ndarray]:
        """``A^i B`` (time-invariant models; else None) and :attr:`constant`."""
        powers = step_powers(*self._model)
        if powers is None:
            constant = self.steps.sum(axis=1)
        else:
            # Time-invariant: H[k, j] = A^(k-j-1) B, so the sums over j are cumulative sums of
            # the N powers, read at lag k - start: O(N) work where the tensor is O(N^2).
            powers.setflags(write=False)
            constant = self._by_lag(np.cumsum(powers, axis=0))
        constant.setflags(write=False)
        return powers, constant

    def _by_lag(self, cumulative: np.ndarray) -> np.ndarray:
        """``out[k] = cumulative[k - start - 1]`` (zero for ``k <= start``), shape (N+1, ...)."""
        padded = np.concatenate([np.zeros_like(cumulative[:1]), cumulative])
        return padded[np.clip(np.arange(len(cumulative) + 1) - self.start, 0, None)]

    @functools.cached_property
    def key(self) -> tuple:
        """The numbers the response is made of (the model, ``offsets``, ``start``), hashable: the
        key of what is built from it alone, shared by the programs of the same model."""
        A, B = (np.ascontiguousarray(M) for M in self._model)
        return (A.shape, B.shape, A.tobytes(), B.tobytes(), self.offsets, self.start)

    @functools.cached_property
    def steps(self) -> np.ndarray:
        """``H[k, j]``, zero for ``j < start``, shape (N+1, N, n, m); built on first use."""
        H = step_responses(*self._model)
        H[:, : self.start] = 0.0
        return H

    def spread(self) -> np.ndarray:
        """Largest deviation of each state component from the nominal, per unit ``R``.

        Returns
        -------
        ndarray, shape (N+1, n)
            ``sum_j |H[k, j]^T e_c|`` (per step) or ``|G_k^T e_c|`` (constant).
        """
        if self._spread is None:
            # The program and the re-check both ask; at N = 300 one evaluation is 10 ms.
            if self.offsets == "constant":
                spread = np.linalg.norm(self.constant, axis=2)
            else:  # einsum sums the squares without a temporary of the tensor's size
                spread = self.per_step_sum(lambda H: np.sqrt(np.einsum("...nm,...nm->...n", H, H)))
            spread.flags.writeable = False
            self._spread = spread
        return self._spread

    def per_step_sum(self, norms: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """``sum_j norms(H[k, j])`` for ``k = 0..N``, shape (N+1, ...).

        ``norms`` maps a stack of responses (..., n, m) to a non-negative value each (a dual
        norm of some rows of it, say), zero for a zero response. Time-invariant models sum by
        lag (:meth:`spread`'s way, ``O(N)``); others over the tensor :attr:`steps`.
        """
        if self._powers is not None:
            return self._by_lag(np.cumsum(norms(self._powers), axis=0))
        return norms(self.steps).sum(axis=1)

    def interval_spread(self, normal: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """Largest deviation of ``normal . (x_k + x_{k+1}) / 2`` (the positions ``positions``,
        ``normal`` (d,)), per unit ``R``, shape (N,)."""
        mid = np.einsum("...dm,d->...m", self._interval(positions, 1.0), normal)
        return self._over_offsets(np.linalg.norm(mid, axis=-1))

    def interval_chord_spread(self, normal: np.ndarray, positions: np.ndarray) -> np.ndarray:
        """Largest change of the half chord ``(x_{k+1} - x_k) / 2`` across ``normal``, per unit R.

        The part of the half chord orthogonal to the unit ``normal`` (d,) moves, for offsets of
        norm at most one, by at most ``sum_j ||(I - n n^T) (H[k+1, j] - H[k, j]) / 2||_2`` (per
        step, one offset per step) or ``||(I - n n^T) (G_{k+1} - G_k) / 2||_2`` (constant),
        shape (N,).
        """
        across = np.eye(len(normal)) - np.outer(normal, normal)
        moved = np.einsum("ed,...dm->...em", across, self._interval(positions, -1.0))
        return self._over_offsets(np.linalg.norm(moved, ord=2, axis=(-2, -1)))

    def _interval(self, positions: np.ndarray, sign: float) -> np.ndarray:
        """The positions' rows of the response of ``(x_{k+1} + sign x_k) / 2``: to the one
        offset (N, d, m) or to each ``s_j`` (N, N, d, m, per step)."""
        H = self.constant if self.offsets == "constant" else self.steps
        return 0.5 * (H[1:] + sign * H[:-1])[..., positions, :]

    def _over_offsets(self, norms: np.ndarray) -> np.ndarray:
        """Per-step norms (N, N) summed over the offsets ``s_j``; the one offset's (N,) as are."""
        return norms if self.offsets == "constant" else norms.sum(axis=1)

    def endpoint(self, positions: np.ndarray) -> np.ndarray:
        """``G``: the position rows of the constant-offset response at ``T``, shape (d, m)."""
        return self.constant[-1][positions]


def discrete_model(problem: object) -> tuple[np.ndarray, np.ndarray, None]:
    """The exact discretisation of a linear RG-OCP's dynamics over its horizon.

    Returns ``(A, B, None)`` with shapes (N, n, n) and (N, n, m) (views of one step's matrices).
    """
    p = problem
    N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
    Ad, Bd = p.dynamics.discretize(p.dt)
    return np.broadcast_to(Ad, (N, n, n)), np.broadcast_to(Bd, (N, n, m)), None


def least_norm_map(G: np.ndarray) -> tuple[np.ndarray, float]:
    """``G^+`` and ``|G^+|_2`` for the endpoint map ``G`` (d, m) of full row rank.

    Raises
    ------
    InvalidInputError
        When ``G`` has rank < d: some direction of the endpoint cannot be moved by the control
        offset, the reachable ellipsoid is flat, and no full-dimensional target fits in it.
    """
    key = (G.shape, np.ascontiguousarray(G, float).tobytes())
    return memo(("pinv", *key), lambda: _pinv(G))


def _pinv(G: np.ndarray) -> tuple[np.ndarray, float]:
    singular, d = np.linalg.svd(G, compute_uv=False), G.shape[0]
    rank = int(np.sum(singular > _RANK_TOLERANCE * max(singular[0], 1e-300)))
    if rank < d:
        raise InvalidInputError(
            f"The control offset moves the final position in only {rank} of {d} directions "
            f"(singular values {np.array2string(singular, precision=3)}): the set it reaches is "
            "flat and cannot contain a full-dimensional target; start the offset earlier "
            "(`offset_start`) or lengthen the horizon."
        )
    pinv = np.linalg.pinv(G)
    pinv.setflags(write=False)
    return pinv, float(1.0 / singular[-1])


def endpoint_facets(G: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Facets ``a_f.z <= b_f`` (unit ``a_f``) of ``hull{G s_j}``, the paper's sampled endpoints.

    ``Y ⊂ x_nom(T) + R hull{G s_j}`` iff ``h_Y(a_f) <= a_f.x_nom(T) + R b_f`` for every facet:
    the linear twin of the paper's convex-combination containment (same optimum, one row per
    facet whatever the size of ``Y``). Kept by the bytes of ``G`` and ``directions`` (read-only
    arrays): every program of the same model and directions has the same hull.

    Parameters
    ----------
    G : ndarray, shape (d, m)
    directions : ndarray, shape (M, m)
        Unit offsets ``s_j``.

    Returns
    -------
    normals : ndarray, shape (F, d)
    offsets : ndarray, shape (F,)
    """
    key = (G.shape, *(np.ascontiguousarray(M, dtype=float).tobytes() for M in (G, directions)))
    return memo(("facets", *key), lambda: _facets(G, directions))


def _facets(G: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    points = directions @ G.T
    try:
        hull = ConvexHull(points)
    except QhullError as exc:
        raise InvalidInputError(
            "Expected the sampled endpoint offsets `directions @ G.T` to span the position "
            f"space (a full-dimensional hull); Qhull failed: {exc}"
        ) from exc
    equations = _distinct_rows(np.round(hull.equations, 12))
    norms = np.linalg.norm(equations[:, :-1], axis=1)
    normals, offsets = equations[:, :-1] / norms[:, None], -equations[:, -1] / norms
    normals.setflags(write=False)
    offsets.setflags(write=False)
    return normals, offsets


def _distinct_rows(rows: np.ndarray) -> np.ndarray:
    """The distinct rows of ``rows`` (K, c) in ``np.unique(rows, axis=0)``'s order, in a third
    of its time (Qhull splits a flat facet into triangles of one equation)."""
    ordered = rows[np.lexsort(rows.T[::-1])]
    keep = np.ones(len(ordered), dtype=bool)
    keep[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    return ordered[keep]


def memo(key: tuple, make: Callable[[], object]) -> object:
    """``make()``, kept by ``key`` (a tag naming what it is, then the numbers it is made of, as
    bytes): for pure functions of numbers, which programs rebuilt for the same model, limits and
    target (an online loop's, a benchmark's) would compute again; their arrays are read-only
    where shared. At most :data:`_KEEP` entries, all dropped when full."""
    value = _KEPT.get(key)
    if value is None:  # the value made here is returned: another thread may clear the cache
        if len(_KEPT) >= _KEEP:
            _KEPT.clear()
        value = _KEPT[key] = make()
    return value


#: What :func:`memo` keeps, and how many entries at most.
_KEPT: dict[tuple, object] = {}
_KEEP = 256


def check_model(
    model: object, N: int, n: int, m: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """``model`` as arrays (A (N, n, n), B (N, n, m), c (N, n) or None), or an error naming it."""
    from ..checks import as_finite_array

    try:
        A, B, c = model  # type: ignore[misc]
    except (TypeError, ValueError) as exc:
        raise InvalidInputError("Expected `model` to be a tuple (A, B, c).") from exc
    A = as_finite_array(A, "model A", (N, n, n))
    B = as_finite_array(B, "model B", (N, n, m))
    if c is not None:
        c = as_finite_array(c, "model c", (N, n))
    return A, B, c
