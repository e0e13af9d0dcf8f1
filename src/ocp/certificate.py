r"""Re-check a linear RG-OCP answer exactly, from its controls alone, before calling it certified.

A solver meets its rows only to its tolerance (Clarabel about 1e-9, SCS 1e-4 or worse), and the
program's rows are tightened by :data:`~rgocp.ocp.containment.CERTIFICATE_MARGIN` so that a
tolerance-sized miss stays on the safe side. This module closes the loop: from ``(u*, R)`` it
rolls the nominal trajectory out again with the program's own discrete model (not the solver's
states), evaluates every limit at its exact worst case over the control set
(:class:`~rgocp.ocp.control_set.OffsetResponse`) and the containment with its least-norm witnesses
(:meth:`~rgocp.ocp.containment.Containment.check`), all without margin. Only an answer that passes
is certified; the worst slack is reported either way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .between_samples import interval_grid
from .containment import Containment
from .control_set import OffsetResponse, memo

__all__ = ["Excess", "Recheck", "limit_excess", "recheck", "roll_out"]

#: Entries of the stacked roll-out map (:func:`_stacked_responses`) up to which a
#: time-invariant model is rolled out in one product (HCW: horizons up to 60 steps, 0.5 MB).
STACKED_ENTRIES = 65536

#: Absolute allowance, m, for the nominal-endpoint box ``delta_nom`` (which may be 0, so it
#: cannot be tightened by a relative margin): what is certified is ``|gap| <= delta_nom +
#: ENDPOINT_ALLOWANCE``. It absorbs the solver's own error on the endpoint rows, not only the
#: rollout's rounding: with ``delta_nom = 0``, rt-gate33 measured certified gaps of 4.6e-10 m
#: (ProxQP) and 5.3e-11 m (SCS).
ENDPOINT_ALLOWANCE = 1e-9


@dataclass(frozen=True)
class Recheck:
    """The exact re-check of an answer.

    Attributes
    ----------
    holds : bool
        Every limit and the containment hold exactly.
    worst : float
        Largest violation, relative to the limit it breaks (<= 0 when ``holds``).
    where : str
        Which row is the worst, in words.
    x : ndarray, shape (N+1, n)
        The nominal trajectory rolled out from ``u*``.
    witnesses : ndarray, shape (V, m), or None
        Constant offsets reaching the target points of the containment rows (least-norm for
        linear dynamics, Newton's for the Brouwer certificate); None where none are found.
    Lambda : ndarray, shape (V, M), or None
        Convex weights of the directions for the witnesses, where the check finds them (the
        Brouwer certificate; the linear programs solve for their own).
    note : str
        What the certificate rests on, appended to the result's reason.
    """

    holds: bool
    worst: float
    where: str
    x: np.ndarray
    witnesses: np.ndarray | None
    Lambda: np.ndarray | None = None
    note: str = ""


def roll_out(
    A: np.ndarray, B: np.ndarray, c: np.ndarray | None, x0: np.ndarray, u: np.ndarray
) -> np.ndarray:
    """``x_{k+1} = A_k x_k + B_k u_k + c_k`` from ``x0``, shape (N+1, n).

    A time-invariant model without drift, one step's matrices broadcast over the horizon
    (:func:`~rgocp.ocp.control_set.discrete_model`'s, zero strides), is rolled out in one
    product with its stacked responses (:func:`_stacked_responses`): ``x_k = A^k x0 + sum_{j <
    k} A^(k-1-j) B u_j``, the same sums as the recursion, to rounding (7.6e-16 relative on
    HCW over 30 steps), while its map stays small (:data:`STACKED_ENTRIES`: the online
    loop's horizons); any other model step by step.
    """
    N = len(A)
    small = (N + 1) * A.shape[-1] * N * B.shape[-1] <= STACKED_ENTRIES
    if c is None and small and A.ndim == 3 and N and A.strides[0] == 0 and B.strides[0] == 0:
        powers, responses = _stacked_responses(A[0], B[0], len(A))
        return (powers @ x0 + responses @ u.ravel()).reshape(len(A) + 1, len(x0))
    x = np.empty((len(A) + 1, len(x0)))
    x[0] = x0
    for k in range(len(A)):
        x[k + 1] = A[k] @ x[k] + B[k] @ u[k] + (0.0 if c is None else c[k])
    return x


def _stacked_responses(A: np.ndarray, B: np.ndarray, N: int) -> tuple[np.ndarray, np.ndarray]:
    """``(A^k)`` stacked, shape ((N+1) n, n), and the block lower-triangular map of the stacked
    controls, ((N+1) n, N m), block ``(k, j)`` = ``A^(k-1-j) B`` for ``j < k``: the roll-out of
    a time-invariant model as one product; kept per model and horizon (:func:`memo`)."""

    def make() -> tuple[np.ndarray, np.ndarray]:
        n, m = B.shape
        powers = np.empty((N + 1, n, n))
        powers[0] = np.eye(n)
        for k in range(N):
            powers[k + 1] = A @ powers[k]
        steps = powers[:-1] @ B  # A^i B, i = 0 .. N-1
        responses = np.zeros((N + 1, n, N, m))
        for k in range(1, N + 1):
            responses[k, :, :k] = np.moveaxis(steps[k - 1 :: -1], 0, 1)
        out = (powers.reshape(-1, n), responses.reshape((N + 1) * n, N * m))
        for array in out:
            array.setflags(write=False)
        return out

    key = ("stacked roll-out", N, A.shape, B.shape, A.tobytes(), B.tobytes())
    return memo(key, make)


@dataclass(frozen=True)
class Excess:
    """How far the worst case of one limit family exceeds its limit (<= 0 when it holds).

    Attributes
    ----------
    family : str
        ``control``, ``velocity``, ``state``, ``endpoint`` or ``obstacles``.
    absolute : float
        Largest excess over the family's rows, in the limit's units (N, m/s, m).
    relative : float
        Largest excess relative to the limit it breaks (the certificate's measure).
    where : str
        The worst row, in words.
    """

    family: str
    absolute: float
    relative: float
    where: str


def limit_excess(
    problem: object,
    u: np.ndarray,
    x: np.ndarray,
    R: float,
    response: OffsetResponse,
    endpoint: np.ndarray,
) -> list[Excess]:
    """Every limit of ``problem`` at its exact worst case over the control set, without margin.

    The nominal trajectory ``x`` (N+1, n) of the controls ``u`` (N, m) plus ``R`` times the
    response's spread (the sum over steps of the step responses' dual norms, or the constant
    offset's) bounds each state component at the samples, exactly; between samples the
    certified sub-grid bound of :mod:`~rgocp.ocp.between_samples` bounds the components that
    bend within an interval (HCW's velocities); the obstacles take the RTC ellipsoids'
    support over the set (semi-major axis ``a = speed_bound dt / 2``, a speed bound that rests
    on the velocity rows checked here too). One evaluator for the certificate
    (:func:`recheck`) and the residuals (:func:`~rgocp.ocp.residuals.residuals`).
    """
    p = problem
    spread = response.spread()
    out: list[Excess] = []
    if p.control_set == "box":
        worst_u = float(np.max(np.abs(u)) + R)
    else:
        worst_u = float(np.max(np.linalg.norm(u, axis=1)) + R)
    excess = worst_u - p.u_max
    out.append(Excess("control", excess, excess / p.u_max, f"u_max: worst control {worst_u:.9g}"))
    upper, lower, when = _state_worst(p, u, x, R, response, spread)
    if p.v_max is not None:
        vel = np.asarray(p.dynamics.velocity_indices)
        both = np.maximum(upper[vel], lower[vel])
        c = int(np.argmax(both))
        speed = float(both[c])
        excess = speed - p.v_max
        where = f"v_max: worst velocity {speed:.9g} m/s (component {vel[c]}, {when[vel[c]]})"
        out.append(Excess("velocity", excess, excess / p.v_max, where))
    for bound, worst, name in (
        (p.state_upper, upper, "state_upper"),
        (p.state_lower, lower, "state_lower"),
    ):
        finite = np.array([], int) if bound is None else np.flatnonzero(np.isfinite(bound))
        if finite.size:
            sign = 1.0 if name == "state_upper" else -1.0
            excess = worst[finite] - sign * bound[finite]
            scale = np.maximum(1.0, np.abs(bound[finite]))
            c = finite[int(np.argmax(excess / scale))]
            where = f"{name}: worst excess {excess.max():.3g} (component {c}, {when[c]})"
            out.append(Excess("state", float(excess.max()), float((excess / scale).max()), where))
    pos = p.position_indices
    off = float(np.abs(x[p.N, pos] - endpoint).max() - p.delta_nom)
    where = f"delta_nom: nominal endpoint off by {off:.3g} m"
    out.append(Excess("endpoint", off, (off - ENDPOINT_ALLOWANCE) / max(p.delta_nom, 1e-3), where))
    if p.obstacles:
        # The RTC ellipsoid of interval k (foci x_k, x_{k+1}, semi-major a = L dt / 2) has
        # support c.n + sqrt(a^2 - |d_perp|^2) in the unit normal n, c the centre and d the
        # half chord. With offsets s_j, c = c_nom + R sum_j C_kj s_j and d = d_nom + R sum_j
        # D_kj s_j (C, D the mean and half difference of the position rows of the responses at
        # the interval's ends). Over |s_j| <= 1, c.n <= c_nom.n + R rho_k, rho_k = sum_j
        # |C_kj^T n| (interval_spread), and |d_perp| >= |d_nom,perp| - R sigma_k, sigma_k =
        # sum_j ||(I - n n^T) D_kj||_2 (interval_chord_spread; triangle inequality), and the
        # root falls as |d_perp| grows: the worst support is at most the sum of the two worst
        # parts. The convex program's rows (root <= a) and the SCP's (this form, linearised
        # from above) both imply it.
        semi_major = 0.5 * p.speed_bound() * p.dt
        X = x[:, pos]
        centre = 0.5 * (X[:-1] + X[1:])
        half = 0.5 * (X[1:] - X[:-1])
        for j, obstacle in enumerate(p.obstacles):
            normal = obstacle.normal
            perp = np.linalg.norm(half - np.outer(half @ normal, normal), axis=1)
            sigma = response.interval_chord_spread(normal, pos)
            t = np.clip(perp - R * sigma, 0.0, semi_major)
            worst = centre @ normal + R * response.interval_spread(normal, pos)
            worst = worst + np.sqrt(semi_major**2 - t**2)
            excess = float((worst + obstacle.offset).max())
            where = f"obstacle {j}: RTC beyond it by {excess:.3g} m"
            out.append(Excess("obstacles", excess, excess / max(1.0, semi_major), where))
    return out


def _state_worst(
    p: object, u: np.ndarray, x: np.ndarray, R: float, response: OffsetResponse, spread: np.ndarray
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The worst of ``x_c`` and of ``-x_c`` over the set and the horizon, per component (n), as
    :func:`limit_excess` bounds them, and where each lies (a sample or between samples)."""
    sample_up = x + R * spread  # (N+1, n)
    sample_down = -x + R * spread
    upper, lower = sample_up.max(axis=0), sample_down.max(axis=0)
    when = [f"at t = {p.dt * k:g} s" for k in np.argmax(np.maximum(sample_up, sample_down), 0)]
    grid = interval_grid(p, response)
    if grid is not None:
        c = grid.components
        up, down = grid.worst(x, u, R, sample_up[:, c], sample_down[:, c])  # (N, C) each
        for i, comp in enumerate(c):
            k = int(np.argmax(np.maximum(up[:, i], down[:, i])))
            if max(up[k, i], down[k, i]) > max(upper[comp], lower[comp]):
                when[comp] = f"between samples in [{p.dt * k:g}, {p.dt * (k + 1):g}] s"
        upper[c] = np.maximum(upper[c], up.max(axis=0))
        lower[c] = np.maximum(lower[c], down.max(axis=0))
    return upper, lower, when


def recheck(
    problem: object,
    model: tuple[np.ndarray, np.ndarray, np.ndarray | None],
    response: OffsetResponse,
    containment: Containment,
    target: object,
    endpoint: np.ndarray,
    x0: np.ndarray,
    u: np.ndarray,
    R: float,
) -> Recheck:
    """Re-check ``(u, R)`` against every certified row of ``problem``, exactly.

    ``model`` (A, B, c), ``response`` and ``containment`` are the structure the program was
    posed with (:class:`~rgocp.ocp.assemble.Certifier`); ``target``, ``endpoint`` (m) and
    ``x0`` the values in force (after a re-solve they may differ from the problem's); ``u``
    (N, m) and ``R`` the answer.
    """
    p = problem
    x = roll_out(*model, x0, u)
    checks = [(e.relative, e.where) for e in limit_excess(p, u, x, R, response, endpoint)]
    final = x[p.N, p.position_indices]
    violation, where = containment.check(target, final, R)
    checks.append((violation, f"containment: {where}"))
    # A NaN row is the worst (max alone would skip it unless it came first): fail closed.
    worst_value, worst_where = max(
        checks, key=lambda item: np.inf if np.isnan(item[0]) else item[0]
    )
    return Recheck(
        holds=bool(worst_value <= 0.0),
        worst=float(worst_value),
        where=worst_where,
        x=x,
        witnesses=containment.witnesses(target, final, R),
    )
