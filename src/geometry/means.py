"""Means and enclosing geodesic balls of finite sets of rotations.

- :func:`karcher_mean`: the geodesic L2 mean (Karcher, Riemannian centre of mass).
- :func:`enclosing_ball`: a geodesic ball that encloses the samples, centred at the Karcher mean
  or at the minimax centre (the minimum enclosing geodesic ball, MEGB, of the samples).
- :func:`enclosing_ball_gain`: how much the minimax centre saves on the radius.

The metric is the rotation angle ``d(R1, R2) = |log(R1^T R2)|`` of :mod:`rgocp.geometry.so3`. Its
sectional curvature is at most 1/4 and its injectivity radius pi, so its convexity radius is
``min(pi, pi / sqrt(1/4)) / 2 = pi/2``. Inside a ball of radius ``< pi/2`` the squared distance to
each sample is strictly geodesically convex, which makes the Karcher mean unique (Afsari 2011) and
the minimax problem convex with a unique solution; outside, neither need be unique, so both
functions refuse sample sets that they cannot place in such a ball.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from ..checks import as_choice, as_finite_array, as_positive_float, as_positive_int
from ..errors import InvalidInputError, SolverError
from . import so3
from .geodesic_ball import CONVEXITY_RADIUS, GeodesicBall

__all__ = [
    "enclosing_ball",
    "enclosing_ball_gain",
    "karcher_mean",
    "karcher_means",
]


def karcher_mean(
    Rs: object,
    *,
    weights: object = None,
    tol: float = 1e-12,
    max_iter: int = 100,
    initial: object = None,
) -> np.ndarray:
    """Geodesic L2 mean of rotations: the minimiser of ``sum_k w_k d(R, R_k)^2``.

    Iterates the Riemannian gradient step with unit step length,

    .. math:: R \\leftarrow R \\exp\\Big(\\sum_k w_k \\log(R^T R_k)\\Big),

    from the chordal mean (``scipy.spatial.transform.Rotation.mean``), until the step is shorter
    than ``tol``. At a fixed point the weighted mean of the logarithms, which is minus half the
    gradient, vanishes. Near a mean of spread ``r`` the step contracts the error by about
    ``1 - (r/2) cot(r/2) <= 0.22`` per iteration, so few iterations are needed.

    The mean is invariant: ``karcher_mean(Q Rs) = Q karcher_mean(Rs)`` and
    ``karcher_mean(Rs Q) = karcher_mean(Rs) Q``, since the metric is bi-invariant.

    Parameters
    ----------
    Rs : array_like, shape (m, 3, 3), or scipy.spatial.transform.Rotation
        Sample rotations, world-from-body, ``m >= 1``.
    weights : array_like, shape (m,), optional
        Non-negative weights, not all zero; normalised to sum 1. Default: equal weights.
    tol : float, optional
        Stop once the step ``|sum_k w_k log(R^T R_k)|`` is at most this, radians.
    max_iter : int, optional
        Largest number of iterations.
    initial : array_like, shape (3, 3), or Rotation, optional
        Starting rotation instead of the chordal mean.

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        The mean rotation.

    Raises
    ------
    InvalidInputError
        On malformed ``Rs``, ``weights``, ``tol``, ``max_iter`` or ``initial``, or when the samples
        cannot be placed in a geodesic ball of radius ``< pi/2``: their diameter is at least pi,
        or they are that far from both the final iterate and the minimax centre (see
        :func:`enclosing_ball`). There the mean need not be unique.
    SolverError
        When the iteration has not converged after ``max_iter`` steps; the message gives the last
        step length.
    """
    Rs = _as_rotation_stack(Rs, "Rs")
    w = _as_weights(weights, len(Rs))
    tol = as_positive_float(tol, "tol")
    max_iter = as_positive_int(max_iter, "max_iter")
    if initial is None:
        R = Rotation.from_matrix(Rs).mean(weights=w).as_matrix()
    else:
        R = so3.as_rotation_matrix(initial, "initial")
        if R.shape != (3, 3):
            raise InvalidInputError(f"Expected `initial` to have shape (3, 3), got {R.shape}.")
    if _max_distance(R, Rs) >= CONVEXITY_RADIUS:
        _check_diameter(Rs)
    R = _karcher_iterate(R[None], Rs[None], w, tol, max_iter)[0]
    spread = _max_distance(R, Rs)
    if spread >= CONVEXITY_RADIUS:
        # The samples may still fit in a smaller ball around another centre: the minimax centre
        # certifies it when its ball has radius < pi/2 and holds the mean (Afsari: there the
        # gradient has a single zero, so the fixed point found is the mean).
        C = _minimax_center(Rs, R, spread)
        radius = _max_distance(C, Rs)
        if not (radius < CONVEXITY_RADIUS and _max_distance(C, R[None]) <= radius):
            raise InvalidInputError(
                "Expected `Rs` to fit in a geodesic ball of radius < pi/2 (where the mean is "
                f"unique), got samples {min(spread, radius):.4g} rad from the best centre found."
            )
    return R


def karcher_means(Rs: object, *, tol: float = 1e-12, max_iter: int = 100) -> np.ndarray:
    """Karcher means of many sets of rotations at once, e.g. of a tube at every time.

    The iteration of :func:`karcher_mean`, vectorised over the leading axes and started from the
    chordal (Frobenius) mean, the polar factor of the arithmetic mean of the matrices. Meant for
    sets that each fit well inside a ball of radius ``pi/2``; a set that does not is refused.

    Parameters
    ----------
    Rs : array_like, shape (..., m, 3, 3), or scipy.spatial.transform.Rotation
        Sets of ``m`` rotations, world-from-body.
    tol, max_iter
        As in :func:`karcher_mean`.

    Returns
    -------
    numpy.ndarray, shape (..., 3, 3)
    """
    Rs = so3.as_rotation_matrix(Rs, "Rs")
    if Rs.ndim < 3 or Rs.shape[-3] == 0:
        raise InvalidInputError(
            f"Expected `Rs` to have shape (..., m, 3, 3) with m >= 1, got {Rs.shape}."
        )
    tol = as_positive_float(tol, "tol")
    max_iter = as_positive_int(max_iter, "max_iter")
    w = np.full(Rs.shape[-3], 1.0 / Rs.shape[-3])
    R = _reorthonormalise(Rs.mean(axis=-3))
    R = _karcher_iterate(R, Rs, w, tol, max_iter)
    spread = so3._angle(np.swapaxes(R, -1, -2)[..., None, :, :] @ Rs).max(axis=-1)
    if np.any(spread >= CONVEXITY_RADIUS):
        raise InvalidInputError(
            "Expected every set of `Rs` to lie within pi/2 of its Karcher mean, got a sample "
            f"{float(spread.max()):.4g} rad away."
        )
    return R


def _karcher_iterate(
    R: np.ndarray, Rs: np.ndarray, w: np.ndarray, tol: float, max_iter: int
) -> np.ndarray:
    """Gradient steps ``R <- R exp(sum_k w_k log(R^T R_k))`` for (..., 3, 3) means at once."""
    step = np.inf
    for _ in range(max_iter):
        v = np.einsum("k,...ki->...i", w, so3._log(np.swapaxes(R, -1, -2)[..., None, :, :] @ Rs))
        R = _reorthonormalise(R @ so3._exp(v))
        step = float(np.max(np.linalg.norm(v, axis=-1)))
        if step <= tol:
            return R
    raise SolverError(
        f"Karcher mean iteration did not converge in {max_iter} iterations: the last step "
        f"was {step:.3g} rad against `tol` = {tol:.3g}. Raise `max_iter` or `tol`."
    )


def enclosing_ball(
    Rs: object,
    center: Literal["karcher", "minimax"] = "karcher",
    *,
    weights: object = None,
) -> GeodesicBall:
    """A geodesic ball enclosing every sample, radius the largest distance from its centre.

    ``center="karcher"`` centres it at :func:`karcher_mean` (with ``weights``). ``"minimax"``
    centres it where the largest distance is smallest, giving the minimum enclosing geodesic ball
    of the samples. That problem, ``min_C max_k d(C, R_k)``, is solved in epigraph form in local
    coordinates ``C = C0 exp(hat(v))`` around the current centre ``C0``:

    .. math:: \\min_{v, t}\\; t \\quad \\text{s.t.} \\quad d(C_0 \\exp(\\hat v), R_k)^2 \\le t,

    by SLSQP with exact gradients ``d/dv d^2 = -2 J_r(v)^T log(exp(-hat v) C0^T R_k)`` (``J_r``
    the right Jacobian of exp), started at the Karcher mean and re-centred until the step is
    negligible. Squared distances are smooth where the distance is below pi, and strictly
    convex in any ball of radius ``< pi/2``, so the problem is convex there and its local solution
    is the global one. The radius never exceeds the Karcher one: if the solver does not improve
    on it, the Karcher ball is returned.

    Parameters
    ----------
    Rs : array_like, shape (m, 3, 3), or scipy.spatial.transform.Rotation
        Sample rotations, world-from-body.
    center : {"karcher", "minimax"}, optional
        Which centre.
    weights : array_like, shape (m,), optional
        Weights of the Karcher mean (also the start of the minimax search).

    Returns
    -------
    GeodesicBall
        Its ``contains`` holds for every sample (the radius is computed with the same distance).
        It encloses the samples, not the continuous set they were drawn from: pad it for that.

    Raises
    ------
    InvalidInputError
        On malformed input, an unknown ``center``, or samples that do not fit in a ball of
        radius ``< pi/2`` (see :func:`karcher_mean`).
    """
    as_choice(center, "center", ("karcher", "minimax"))
    Rs = _as_rotation_stack(Rs, "Rs")
    C = karcher_mean(Rs, weights=weights)
    radius = _max_distance(C, Rs)
    if center == "minimax":
        C_minimax = _minimax_center(Rs, C, radius)
        radius_minimax = _max_distance(C_minimax, Rs)
        if radius_minimax < radius:
            C, radius = C_minimax, radius_minimax
    elif radius >= CONVEXITY_RADIUS:
        raise InvalidInputError(
            "Expected `Rs` to lie within pi/2 of their Karcher mean for a Karcher-centred ball, "
            f"got a sample {radius:.4g} rad away; use center='minimax'."
        )
    return GeodesicBall(C, radius)


def enclosing_ball_gain(Rs: object, *, weights: object = None) -> float:
    """Radius saved by the minimax centre: Karcher radius minus minimax radius, radians, >= 0."""
    karcher = enclosing_ball(Rs, "karcher", weights=weights)
    minimax = enclosing_ball(Rs, "minimax", weights=weights)
    return karcher.radius - minimax.radius


def _minimax_center(Rs: np.ndarray, C: np.ndarray, radius: float, rounds: int = 6) -> np.ndarray:
    if radius == 0.0:
        return C
    # Unknowns scaled by the Karcher radius so that SLSQP's absolute tolerances are relative.
    scale = radius
    for _ in range(rounds):
        A = C.T @ Rs

        def constraints(z: np.ndarray, A: np.ndarray = A) -> np.ndarray:
            logs = so3._log(so3._exp(-scale * z[:3]) @ A)
            return z[3] - np.einsum("ij,ij->i", logs, logs) / scale**2

        def jacobian(z: np.ndarray, A: np.ndarray = A) -> np.ndarray:
            v = scale * z[:3]
            logs = so3._log(so3._exp(-v) @ A)
            grad_v = -2.0 * logs @ so3.right_jacobian(v)  # rows: (J_r^T log_k)^T
            return np.hstack([-grad_v / scale, np.ones((len(A), 1))])

        z0 = np.array([0.0, 0.0, 0.0, float(np.max(so3._angle(A))) ** 2 / scale**2])
        result = minimize(
            lambda z: z[3],
            z0,
            jac=lambda z: np.array([0.0, 0.0, 0.0, 1.0]),
            constraints=[{"type": "ineq", "fun": constraints, "jac": jacobian}],
            method="SLSQP",
            options={"ftol": 1e-16, "maxiter": 200},
        )
        v = scale * result.x[:3]
        if not np.all(np.isfinite(v)) or np.linalg.norm(v) >= CONVEXITY_RADIUS:
            break
        C_new = _reorthonormalise(C @ so3._exp(v))
        if _max_distance(C_new, Rs) > _max_distance(C, Rs):
            break
        C = C_new
        if np.linalg.norm(v) <= 1e-15 * max(1.0, radius):
            break
    return C


def _reorthonormalise(R: np.ndarray) -> np.ndarray:
    # Repeated products drift off SO(3) by rounding; the polar factor is the nearest rotation.
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt


def _max_distance(C: np.ndarray, Rs: np.ndarray) -> float:
    return float(np.max(so3.distance(C, Rs)))


def _check_diameter(Rs: np.ndarray) -> None:
    # Two samples pi apart fit in no ball of radius < pi/2 (triangle inequality).
    if len(Rs) < 2:
        return
    q = Rotation.from_matrix(Rs).as_quat()
    largest = 2.0 * float(np.arccos(np.clip(np.min(np.abs(q @ q.T)), 0.0, 1.0)))
    if largest >= np.pi - 1e-12:
        raise InvalidInputError(
            "Expected `Rs` to fit in a geodesic ball of radius < pi/2 (where the mean is unique), "
            f"got two samples {largest:.4g} rad apart."
        )


def _as_rotation_stack(Rs: object, name: str) -> np.ndarray:
    R = so3.as_rotation_matrix(Rs, name)
    if R.ndim != 3 or len(R) == 0:
        raise InvalidInputError(
            f"Expected `{name}` to have shape (m, 3, 3) with m >= 1, got {R.shape}."
        )
    return R


def _as_weights(weights: object, m: int) -> np.ndarray:
    if weights is None:
        return np.full(m, 1.0 / m)
    w = as_finite_array(weights, "weights", (m,))
    if np.any(w < 0) or not np.sum(w) > 0:
        raise InvalidInputError(
            f"Expected `weights` to be non-negative and not all zero, got {w.tolist()}."
        )
    return w / np.sum(w)
