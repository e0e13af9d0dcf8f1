r"""A certified bound of the distance between the quadratic-drag ODE and its RK4 model.

The Brouwer certificate (:mod:`rgocp.ocp.brouwer`) is computed on the *discrete* model (RK4
under zero-order hold, ``n`` substeps of ``h = dt / n`` per interval) of
``p' = v``, ``v' = g(v) = b - c |v| v`` (``b = u_k / m`` on interval ``k``). To make it a
certificate of the ODE itself, every row needs, for the *nominal* control sequence only,

- ``e_k >= |x_k^ode - x_k^rk|`` (positions and velocities, 2-norm, at each sample time), and
- ``j_k >= ||G_k^ode - G_k^rk||_2`` for the constant-offset Jacobians ``G_k = d x_k / d w``,

because each row is a second-order Taylor statement about the ODE's own endpoint map: its
value, Jacobian and remainder at ``u*``. The remainder is covered by the RK4 model's own
constants ``K_k``: for the ODE the first variation obeys ``|y|' <= g`` (step 1 below: ``a'(v)``
is negative semidefinite), and two first variations at offsets ``w_1``, ``w_2`` differ at a rate
``|y_1 - y_2|' <= H |v_1 - v_2| |y_2| <= H g^2 t^2 |w_1 - w_2|`` (``a'`` Lipschitz with
constant ``H``; no second variation is needed, which exists only almost everywhere where
``|v| v`` is merely C^{1,1}), so ``K_k^ode = H g^2 t^3 / 3`` (velocity) and
``H g^2 t^4 / 12`` (position), which are :func:`~rgocp.reach.nonlinear_bounds.mechanical_bound`
with ``L = 0`` (RK4 integrates these polynomials exactly) and so at most its constants for any
``L >= 0``. This module computes ``e_k`` and ``j_k`` a posteriori along one control sequence.

Derivation (``a(v) = -c |v| v``, ``a'(v) = -c (|v| I + v v^T / |v|)``):

1. **Dissipativity.** ``|v| v`` is the gradient of the convex ``|v|^3 / 3``, so
   ``(a(x) - a(y)) . (x - y) <= 0`` and ``a'(v)`` is symmetric negative semidefinite. For any
   piecewise-C^1 curve ``q`` and the solution ``v`` from the same start,
   ``d/dt |q - v| <= |d|`` with the defect ``d = q' - g(q)``: so ``|q(t) - v(t)| <=
   |q(0) - v(0)| + int_0^t |d|``, with no exponential (the same ``b`` drives both).
2. **Positions.** ``p^ode(t) = p_0 + int v``; the model's ``p^rk`` adds ``h/6 sum b_i xi_i``
   per substep. So ``|p^rk - p^ode| <= |p^rk - p_0 - int q| + int |q - v|``, both computable.
3. **Sensitivities.** ``W = dv/dw`` solves ``W' = a'(v) W + I/m``, the RK4 Jacobian is RK4 on
   ``(v, W)`` (differentiating RK4 gives RK4 of the variational system). For a curve ``Q``
   with defect ``D = Q' - a'(q) Q - I/m``, ``E = Q - W`` has
   ``E' = a'(v) E + (a'(q) - a'(v)) Q + D``; ``a'(v)`` is negative semidefinite, so in the
   Frobenius norm ``|E|' <= 2c |q - v| |Q| + |D|`` (``a'`` is Lipschitz with constant ``2c``,
   :mod:`rgocp.dynamics.drag`, step 2). Position Jacobians as in step 2. The Frobenius norm
   bounds the operator 2-norm.
4. **Curves.** On each substep ``q`` (and ``Q``) is the quintic Hermite interpolant of the RK4
   values at both ends with derivatives ``g`` and ``a'(v) g`` (for ``W``: ``a'(v) W + I/m`` and
   ``a''(v)[v'] W + a'(v) W'``, taken as ``a'(v) W'`` at ``v = 0``). Any node derivatives give a
   valid bound (steps 1-3 hold for every curve); these make the defect small where ``g`` is
   smooth. The polynomial coefficients' norms bound ``sup |q^(i)|`` on the substep.
5. **Integral of a sampled defect.** On a cell of width ``delta`` between samples, with
   ``d_lin`` the linear interpolant of the samples, ``|d - d_lin| <= S (theta - theta_i)
   (theta_{i+1} - theta) / 2`` when ``|d''| <= S`` a.e., so
   ``int |d| <= delta (|d_i| + |d_{i+1}|) / 2 + S delta^3 / 12``. For ``v``:
   ``d'' = q''' - a''(q)[q', q'] - a'(q) q''`` with ``|a''| <= 2c`` (Lipschitz ``a'``), so
   ``S = |q'''| + 2c |q'|^2 + 2c |q| |q''|`` holds through ``v = 0``. For ``W``, ``D''``
   involves ``a'''``, of norm at most ``12 c / |v|`` (the triangle inequality on its 12 terms
   for unit arguments), unbounded at 0: where ``|q| >= r > 0`` on the substep
   ``S = |Q'''| + (12 c |q'|^2 / r + 2c |q''|) |Q| + 4c |q'| |Q'| + 2c |q| |Q''|``; otherwise the
   first-order form ``int |D| <= delta (|D_i| + |D_{i+1}|) / 2 + Lambda delta^2 / 3`` with the
   Lipschitz constant ``Lambda = |Q''| + 2c |q'| |Q| + 2c |q| |Q'|``. ``r = min |q_i| -
   delta sup |q'| / 2``. Each sampled norm gets ``64 eps`` of its terms for rounding, and the
   position (Jacobian) sums ``8 j eps`` of their largest entry after ``j`` substeps.
6. **Grid.** A substep starts with ``samples`` cells and is resampled four times finer (up to
   ``max_samples``) while its remainder exceeds its sampled part: the bound holds at any grid,
   the refinement only tightens it.
7. **Sample times.** ``|q - v|`` is bounded by a nondecreasing accumulation; the bound at each
   interval end is ``e_k``. Its own RK4 arithmetic may differ from the model's rollout by
   rounding: given the model's states and Jacobians, their distance to the ones computed here
   is added.

Where it fails: a non-finite value anywhere makes the bound infinite, and a certificate that
uses it then fails (a claim defaults to False). It bounds the gap along the *given* controls
only (the nominal); the rest of the control set is covered through ``j_k`` and ``K_k``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..checks import as_positive_int
from ..errors import InvalidInputError

__all__ = ["FlowGap", "drag_flow_gap"]

_EPS = float(np.finfo(float).eps)


@dataclass(frozen=True)
class FlowGap:
    """Bounds of the ODE-to-RK4 distance along one control sequence, at the sample times.

    Attributes
    ----------
    position, velocity : ndarray, shape (N+1,)
        ``|p^ode - p^rk|`` (m), ``|v^ode - v^rk|`` (m/s).
    jacobian_position, jacobian_velocity : ndarray, shape (N+1,)
        ``||G^ode - G^rk||_2`` of the position (m/N) and velocity ((m/s)/N) rows.
    """

    position: np.ndarray
    velocity: np.ndarray
    jacobian_position: np.ndarray
    jacobian_velocity: np.ndarray


def _hermite_matrix(h: float) -> np.ndarray:
    """Rows mapping quintic coefficients to ``(q, q', q'')`` at 0 and at ``h``."""
    j = np.arange(6)
    powers = np.where(j >= 0, h ** np.maximum(j, 0), 0.0)
    d1 = np.where(j >= 1, j * h ** np.maximum(j - 1, 0), 0.0)
    d2 = np.where(j >= 2, j * (j - 1) * h ** np.maximum(j - 2, 0), 0.0)
    return np.array([[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 2, 0, 0, 0], powers, d1, d2])


def _sups(norms: np.ndarray, h: float) -> np.ndarray:
    """Bounds of ``sup |q^(i)|`` on ``[0, h]``, i = 0..3, from coefficient norms (S, 6): (4, S)."""
    out = np.zeros((4, norms.shape[0]))
    for i in range(4):
        j = np.arange(i, 6)
        falling = np.prod([j - k for k in range(i)], axis=0) if i else np.ones(len(j))
        out[i] = norms[:, i:] @ (falling * h ** (j - i))
    return out


class _Drag:
    """The field and its derivatives for one drag coefficient, batched over a leading axis."""

    def __init__(self, c: float) -> None:
        self.c = c

    def accel(self, v: np.ndarray) -> np.ndarray:
        """``a(v) = -c |v| v``, (B, d)."""
        return -self.c * np.linalg.norm(v, axis=-1, keepdims=True) * v

    def jac(self, v: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``a'(v) w`` for w (B, d) or (B, d, m); 0 at v = 0."""
        s = np.linalg.norm(v, axis=-1)
        safe = np.where(s > 0, s, 1.0)
        vw = np.einsum("bi,bi...->b...", v, w)
        outer = np.einsum("bi,b...->bi...", v, vw)
        shape = (-1,) + (1,) * (w.ndim - 1)
        return -self.c * (s.reshape(shape) * w + outer / safe.reshape(shape))

    def hess(self, v: np.ndarray, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``(d/dv a'(v) w)[x]`` for x (B, d), w (B, d, m); 0 at v = 0 (step 4)."""
        s = np.linalg.norm(v, axis=-1)
        safe = np.where(s > 0, s, 1.0)[:, None, None]
        vx = np.einsum("bi,bi->b", v, x)[:, None, None]
        vw = np.einsum("bi,bij->bj", v, w)[:, None, :]
        xw = np.einsum("bi,bij->bj", x, w)[:, None, :]
        out = (vx * w + x[:, :, None] * vw + v[:, :, None] * xw) / safe
        out -= v[:, :, None] * vw * vx / safe**3
        return np.where((s > 0)[:, None, None], -self.c * out, 0.0)


def _substep(
    field: _Drag, V: np.ndarray, W: np.ndarray, b: np.ndarray, h: float, gain: float
) -> tuple[np.ndarray, ...]:
    """One RK4 substep of ``(p, v, P_W, W)``: new v, W and the position increments."""
    d = len(V)
    eye = gain * np.eye(d)
    g = lambda x: b + field.accel(x[None])[0]  # noqa: E731
    gw = lambda x, y: field.jac(x[None], y[None])[0] + eye  # noqa: E731
    k1, K1 = g(V), gw(V, W)
    X2, W2 = V + h / 2 * k1, W + h / 2 * K1
    k2, K2 = g(X2), gw(X2, W2)
    X3, W3 = V + h / 2 * k2, W + h / 2 * K2
    k3, K3 = g(X3), gw(X3, W3)
    X4, W4 = V + h * k3, W + h * K3
    k4, K4 = g(X4), gw(X4, W4)
    V1 = V + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    W1 = W + h / 6 * (K1 + 2 * K2 + 2 * K3 + K4)
    dp = h / 6 * (V + 2 * X2 + 2 * X3 + X4)
    dP = h / 6 * (W + 2 * W2 + 2 * W3 + W4)
    return V1, W1, dp, dP


def _node_data(
    field: _Drag, V: np.ndarray, W: np.ndarray, b: np.ndarray, gain: float
) -> tuple[np.ndarray, np.ndarray]:
    """Hermite data at S nodes (V (S, d), W (S, d, d), b (S, d)): ``(v, v', v'')`` (S, 3, d)
    and ``(W, W', W'')`` (S, 3, d, d) (step 4)."""
    d = V.shape[1]
    g = b + field.accel(V)
    dv2 = field.jac(V, g)
    dW = field.jac(V, W) + gain * np.eye(d)
    dW2 = field.hess(V, g, W) + field.jac(V, dW)
    return np.stack([V, g, dv2], axis=1), np.stack([W, dW, dW2], axis=1)


def _cell_sums(
    field: _Drag, cq: np.ndarray, cQ: np.ndarray, b: np.ndarray, h: float, gain: float, M: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-cell bounds of ``int |d|`` and ``int |D|`` (step 5) on ``M`` cells of each of S
    substeps (coefficients cq (S, 6, d), cQ (S, 6, d, d), b (S, d)): (S, M) each, the ratio of
    remainder to sampled part per substep (step 6) and ``sup |Q|`` (S,)."""
    c, S, d = field.c, cq.shape[0], cq.shape[2]
    theta = np.linspace(0.0, h, M + 1)
    delta = h / M
    T = theta[:, None] ** np.arange(6)
    dT = np.zeros_like(T)
    dT[:, 1:] = theta[:, None] ** np.arange(5) * np.arange(1, 6)
    q = np.einsum("ti,sid->std", T, cq).reshape(-1, d)
    dq = np.einsum("ti,sid->std", dT, cq).reshape(-1, d)
    Q = np.einsum("ti,sijk->stjk", T, cQ).reshape(-1, d, d)
    dQ = np.einsum("ti,sijk->stjk", dT, cQ).reshape(-1, d, d)
    gq = np.repeat(b, M + 1, axis=0) + field.accel(q)
    aQ = field.jac(q, Q) + gain * np.eye(d)
    dv = np.linalg.norm(dq - gq, axis=1)
    dv += 64 * _EPS * (np.linalg.norm(dq, axis=1) + np.linalg.norm(gq, axis=1))
    dW = np.linalg.norm(dQ - aQ, axis=(1, 2))
    dW += 64 * _EPS * (np.linalg.norm(dQ, axis=(1, 2)) + np.linalg.norm(aQ, axis=(1, 2)))
    dv, dW = dv.reshape(S, M + 1), dW.reshape(S, M + 1)
    s0, s1, s2, s3 = _sups(np.linalg.norm(cq, axis=2), h)
    S0, S1, S2, S3 = _sups(np.linalg.norm(cQ, axis=(2, 3)), h)
    rem_v = (s3 + 2 * c * s1**2 + 2 * c * s0 * s2) * delta**3 / 12
    r = np.min(np.linalg.norm(q, axis=1).reshape(S, M + 1), axis=1) - delta * s1 / 2
    safe = np.where(r > 0, r, 1.0)
    smooth = S3 + (12 * c * s1**2 / safe + 2 * c * s2) * S0 + 4 * c * s1 * S1 + 2 * c * s0 * S2
    lipschitz = S2 + 2 * c * s1 * S0 + 2 * c * s0 * S1
    rem_W = np.where(r > 0, smooth * delta**3 / 12, lipschitz * delta**2 / 3)
    trap_v = delta * (dv[:, :-1] + dv[:, 1:]) / 2
    trap_W = delta * (dW[:, :-1] + dW[:, 1:]) / 2
    ratio = np.maximum(
        rem_v * M / np.maximum(trap_v.sum(axis=1), 1e-300),
        rem_W * M / np.maximum(trap_W.sum(axis=1), 1e-300),
    )
    return trap_v + rem_v[:, None], trap_W + rem_W[:, None], ratio, S0


def drag_flow_gap(
    dynamics: object,
    x0: np.ndarray,
    controls: np.ndarray,
    dt: float,
    *,
    states: np.ndarray | None = None,
    jacobians: np.ndarray | None = None,
    samples: int = 64,
    max_samples: int = 1024,
) -> FlowGap:
    """Bounds of the quadratic-drag ODE's distance to its RK4 model along ``controls``.

    Parameters
    ----------
    dynamics : QuadraticDrag
    x0 : array_like, shape (2d,)
        Initial state ``[p, v]``, m and m/s.
    controls : array_like, shape (N, d)
        Forces held over each interval, N.
    dt : float
        Control interval, s.
    states, jacobians : array_like, optional
        The model's rollout (N+1, 2d) and constant-offset Jacobians (N+1, 2d, d) of the same
        controls; their distance to the ones computed here is added (step 7).
    samples, max_samples : int, optional
        Cells per substep at first and at most (step 6).

    Returns
    -------
    FlowGap
        Infinite where a non-finite value arose (not certified).
    """
    from ..dynamics.drag import QuadraticDrag

    if not isinstance(dynamics, QuadraticDrag):
        raise InvalidInputError(
            f"Expected `dynamics` to be QuadraticDrag, got {type(dynamics).__name__}."
        )
    samples = as_positive_int(samples, "samples")
    max_samples = max(as_positive_int(max_samples, "max_samples"), samples)
    d, n = dynamics.dim, dynamics.substeps
    x0 = np.asarray(x0, dtype=float)
    u = np.asarray(controls, dtype=float)
    if x0.shape != (2 * d,) or u.ndim != 2 or u.shape[1] != d:
        raise InvalidInputError(
            f"Expected `x0` of shape ({2 * d},) and `controls` of shape (N, {d}), got "
            f"{x0.shape} and {u.shape}."
        )
    field, gain, h = _Drag(dynamics.drag_coefficient), dynamics.control_gain, dt / n
    N = len(u)
    # The RK4 substeps of (p, v, P_W, W) in order; then every substep's curve and defect at once.
    V, W = x0[d:].copy(), np.zeros((d, d))
    nodes_v, nodes_W, forces = [V], [W], np.repeat(gain * u, n, axis=0)
    steps_p, steps_P = [], []
    for b in forces:
        V, W, dp, dP = _substep(field, V, W, b, h, gain)
        nodes_v.append(V)
        nodes_W.append(W)
        steps_p.append(dp)
        steps_P.append(dP)
    Vn, Wn = np.array(nodes_v), np.array(nodes_W)  # (S+1, d), (S+1, d, d)
    data_v, data_W = [], []
    for ends in (slice(0, -1), slice(1, None)):  # node data at each substep's two ends
        a_v, a_W = _node_data(field, Vn[ends], Wn[ends], forces, gain)
        data_v.append(a_v)
        data_W.append(a_W)
    H = np.linalg.inv(_hermite_matrix(h))
    cq = np.einsum("ij,sjd->sid", H, np.concatenate(data_v, axis=1))
    cQ = np.einsum("ij,sjkl->sikl", H, np.concatenate(data_W, axis=1))
    total = len(forces)
    cells_v, cells_W = [None] * total, [None] * total
    Qsup, deltas = np.zeros(total), np.zeros(total)
    todo, M = np.arange(total), samples
    while todo.size:  # step 6: refine the substeps whose remainder dominates
        cv, cW, ratio, sq = _cell_sums(field, cq[todo], cQ[todo], forces[todo], h, gain, M)
        final = (ratio <= 1.0) | (4 * M > max_samples)
        for i, s_ in enumerate(todo):
            cells_v[s_], cells_W[s_], Qsup[s_], deltas[s_] = cv[i], cW[i], sq[i], h / M
        todo, M = todo[~final], 4 * M
    end = h ** np.arange(6)
    miss_v = np.linalg.norm(np.einsum("i,sid->sd", end, cq) - Vn[1:], axis=1)
    miss_W = np.linalg.norm(np.einsum("i,sijk->sjk", end, cQ) - Wn[1:], axis=(1, 2))
    weights = h ** np.arange(1, 7) / np.arange(1, 7)
    int_q = np.einsum("i,sid->sd", weights, cq)  # int q and int Q per substep (step 2)
    int_Q = np.einsum("i,sijk->sjk", weights, cQ)
    out = np.zeros((4, N + 1))
    X = np.zeros((N + 1, 2 * d))
    G = np.zeros((N + 1, 2 * d, d))
    X[0] = x0
    p, P, Ip, IP = x0[:d].copy(), np.zeros((d, d)), x0[:d].copy(), np.zeros((d, d))
    ev = eW = iv = iW = 0.0  # |q - v|, |Q - W| so far and their integrals (steps 1, 3)
    for s_ in range(total):
        delta = deltas[s_]
        cum_v = ev + np.cumsum(cells_v[s_])  # step 7: nondecreasing, each cell's end bounds it
        cum_W = eW + np.cumsum(cells_W[s_] + 2 * field.c * cum_v * Qsup[s_] * delta)
        iv += delta * float(cum_v.sum())
        iW += delta * float(cum_W.sum())
        ev = float(cum_v[-1]) + float(miss_v[s_])  # the floating curve's node mismatch
        eW = float(cum_W[-1]) + float(miss_W[s_])
        p, P, Ip, IP = p + steps_p[s_], P + steps_P[s_], Ip + int_q[s_], IP + int_Q[s_]
        if (s_ + 1) % n == 0:
            k = (s_ + 1) // n
            # the sums of p and of int q, each of s_ + 1 terms, rounded at every addition
            rounding = 8 * (s_ + 1) * _EPS
            out[:, k] = (
                float(np.linalg.norm(p - Ip)) + iv + rounding * (1.0 + float(np.abs(p).max())),
                ev,
                float(np.linalg.norm(P - IP)) + iW + rounding * (1.0 + float(np.abs(P).max())),
                eW,
            )
            X[k] = np.concatenate([p, Vn[s_ + 1]])
            G[k] = np.concatenate([P, Wn[s_ + 1]])
    if states is not None:
        dx = np.asarray(states, dtype=float) - X
        out[0] += np.linalg.norm(dx[:, :d], axis=1)
        out[1] += np.linalg.norm(dx[:, d:], axis=1)
    if jacobians is not None:
        dG = np.asarray(jacobians, dtype=float) - G
        out[2] += np.linalg.norm(dG[:, :d], axis=(1, 2))
        out[3] += np.linalg.norm(dG[:, d:], axis=(1, 2))
    out[~np.isfinite(out)] = np.inf
    return FlowGap(*(row.copy() for row in out))
