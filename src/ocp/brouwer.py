r"""The Brouwer certificate of a nonlinear chaser's answer, re-checked at the final ``u*``.

For nonlinear dynamics with a certified second-order bound ``K`` of the endpoint map
(:mod:`rgocp.reach.nonlinear_bounds`), DESIGN.md's section "Certified reachability for nonlinear
chasers" gives, for offsets ``s`` held constant over the horizon (``|s| <= 1``, controls
``u* + R s``):

1. **Containment.** With ``E(s)`` the end position, ``G = dE/ds (0)`` and ``G^+`` its
   pseudo-inverse (``G`` of full row rank), every target point ``y`` with

   .. math:: |G^+ (y - E(0))| + |G^+|_2 (K R^2 / 2 + pad) \le R

   is reached by some ``|s| <= 1`` (Brouwer's fixed-point theorem on the Newton map of
   ``E(s) = y``; the pad grows each target point to the ball the target set is padded by).
2. **Limits.** Every row ``c.x_k <= b`` holds for the whole set when
   ``c.x_k(u*) + R |G_k^T c| + |c| K_k R^2 / 2 <= b`` (Taylor to second order with the
   certified remainder); the bound's validity region is such a row too, so certified means
   the whole set stays where ``K`` holds.
3. **Controls and the nominal endpoint** are exact: ``|u*_k| + R <= u_max`` in the control
   set's norm, and ``|E(0) - y_nom|_inf <= delta_nom`` (with the linear re-check's absolute
   allowance, :data:`~rgocp.ocp.certificate.ENDPOINT_ALLOWANCE`, as ``delta_nom`` may be 0).
4. **The ODE, not only its RK4 model** (quadratic drag with the mechanical bound). Each row
   above is a Taylor statement at ``u*``: value, Jacobian, remainder. For the ODE's own endpoint
   map the remainder constant is at most the model's ``K`` (:mod:`rgocp.reach.flow_gap`), and
   value and Jacobian differ from the model's by at most ``e_k`` and ``j_k``
   (:func:`~rgocp.reach.flow_gap.drag_flow_gap`, a posteriori along ``u*``). So the rows hold
   for the ODE with ``e_N + R j_N`` added to the containment's remainder, ``e_k + R j_k`` to
   each limit (by the row's kind, position or velocity) and ``e_N`` to the endpoint distance.
   For other models (user derivative bounds) nothing bounds the flow's distance: the
   certificate is the RK4 model's, and the result's note says so.

:class:`BrouwerCertifier` evaluates 1 to 3 from ``(u*, R)`` alone: its own rollout and offset
Jacobians of the discrete model (not the SCP's states, which carry the virtual controls' last
defects), without the SCP's safety margin. Where it fails (``G`` rank deficient, a row over its
limit) the answer is not certified; :func:`~rgocp.ocp.assemble.assemble` then reports it
``inaccurate`` with the worst row. It also finds the witnesses the certificate promises
(:func:`newton_witnesses`) and convex weights for the result (:func:`convex_weights`).
The limits hold at the sample times; nothing here bounds a nonlinear chaser between samples.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..dynamics import offset_response
from ..errors import InvalidInputError
from ..reach.flow_gap import drag_flow_gap
from ..reach.nonlinear_bounds import SecondOrderBound
from .certificate import ENDPOINT_ALLOWANCE, Recheck
from .problem import RGOCP
from .result import normalise_rows

__all__ = [
    "BrouwerCertifier",
    "SampledCertifier",
    "box_rows",
    "convex_weights",
    "limit_rows",
    "newton_witnesses",
    "offset_jacobians",
]


def offset_jacobians(
    dynamics: Any, x0: np.ndarray, controls: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """States ``X`` (B, N+1, n) and constant-offset Jacobians ``G`` (B, N+1, n, m) of the
    rollouts of ``controls`` (B, N, m) from ``x0``, one vectorised pass.

    ``G_k = d x_k / d w`` for an offset ``w`` added to every control: ``G_{k+1} = A_k G_k +
    B_k`` from the one-step Jacobians (exact for the discrete model when the model's Jacobian
    is).
    """
    batch, N, m = controls.shape
    n = dynamics.n_state
    X = dynamics.rollout(np.broadcast_to(x0, (batch, n)), controls, dt)
    # The Jacobians of every step from the states, in one batched call (not step by step).
    _, A, B = dynamics.step(X[:, :-1].reshape(-1, n), controls.reshape(-1, m), dt)
    G = offset_response(A.reshape(batch, N, n, n), B.reshape(batch, N, n, m))
    return X, G


def limit_rows(
    problem: RGOCP, bound: SecondOrderBound
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Limited state components, signs, bounds and ``K_k / 2`` per row (N+1, C).

    The rows are the problem's state limits and the bound's validity region (the box that the
    sample-time states of the whole set must stay in for ``K`` to hold), the tighter of the two
    per side: ``sign x_a <= bound``. Positions and velocities take the bound's position and
    velocity ``K``; other states need a full-state ``K`` (:attr:`SecondOrderBound.full_state`).

    Raises
    ------
    InvalidInputError
        A limit on a state the bound does not cover.
    """
    p, b = problem, bound
    kind = np.full(p.dynamics.n_state, 2)  # index into K below: position, velocity, full state
    kind[p.position_indices] = 0
    if p.dynamics.velocity_indices is not None:
        kind[p.dynamics.velocity_indices] = 1
    lower, upper = p.state_box()
    if b.region is not None:
        lower = np.maximum(lower, b.region[0])
        upper = np.minimum(upper, b.region[1])
    comps, signs, bounds = box_rows(lower, upper)
    uncovered = comps[kind[comps] == 2]
    if uncovered.size and b.full_state is None:
        raise InvalidInputError(
            f"Expected state limits only on positions and velocities for the certified "
            f"formulation with a bound for those rows only ({b.description}), got one on "
            f"state {uncovered[0]}: give a full-state bound (general_bound)."
        )
    full = b.full_state if b.full_state is not None else np.full(p.N + 1, np.nan)
    K = np.stack([b.position, b.velocity, full])  # (3, N+1)
    return comps, signs, bounds, 0.5 * K[kind[comps]].T  # khalf (N+1, C)


def box_rows(lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rows ``sign x_a <= bound`` of the finite sides of a state box (n,): components,
    signs and bounds (``sign`` times the side), shape (C,) each, by component, upper first."""
    sides = np.stack([upper, lower], axis=1)  # (n, 2)
    comps, side = np.nonzero(np.isfinite(sides))
    signs = np.array([1.0, -1.0])[side]
    return comps, signs, signs * sides[comps, side]


class BrouwerCertifier:
    """Steps 1 to 3 of the module docstring for one problem structure and bound.

    Parameters
    ----------
    problem : RGOCP
        Nonlinear dynamics; its target, nominal endpoint and initial state are the defaults of
        :meth:`check`.
    bound : SecondOrderBound
        The certified constants ``K_k`` the answer was solved with.
    """

    guarantees = True
    containment = "exact"
    offsets = "constant"

    def __init__(self, problem: RGOCP, bound: SecondOrderBound) -> None:
        self.problem = problem
        self.bound = bound
        self.rows = limit_rows(problem, bound)
        #: Each state's row kind in :meth:`flow_gap`'s bounds: 0 position, 1 velocity, 2 other.
        self.kinds = np.full(problem.dynamics.n_state, 2)
        self.kinds[problem.position_indices] = 0
        if problem.dynamics.velocity_indices is not None:
            self.kinds[problem.dynamics.velocity_indices] = 1

    def flow_gap(
        self,
        u: np.ndarray,
        X: np.ndarray | None,
        G: np.ndarray | None,
        x0: np.ndarray,
        samples: int = 64,
    ) -> tuple[np.ndarray, np.ndarray, str]:
        """Bounds of the ODE's distance to the RK4 model along ``u`` (step 4): states (3, N+1)
        and Jacobians (3, N+1), rows by kind (position, velocity, other), and what they cover.

        For the quadratic-drag chaser with its mechanical bound, :func:`drag_flow_gap`; the rows
        then certify the ODE. Otherwise zeros, and the note says the certificate is the RK4
        model's (no bound of the flow's distance is derived for user derivative bounds).
        ``samples`` (cells per substep, at most 16 times more) trades tightness for time.
        """
        from ..dynamics.drag import QuadraticDrag

        p = self.problem
        if isinstance(p.dynamics, QuadraticDrag) and self.bound.full_state is None:
            gap = drag_flow_gap(
                p.dynamics,
                x0,
                u,
                p.dt,
                states=X,
                jacobians=G,
                samples=samples,
                max_samples=16 * samples,
            )
            other = np.full(p.N + 1, np.inf)  # no other states in this model (kind 2)
            flow = np.stack([gap.position, gap.velocity, other])
            jac = np.stack([gap.jacobian_position, gap.jacobian_velocity, other])
            note = (
                f"for the ODE itself: its distance to the RK4 model, {gap.position[p.N]:.1e} m at "
                f"T_f and {gap.jacobian_position[p.N]:.1e} m/N in G, is in every row"
            )
            return flow, jac, note
        zero = np.zeros((3, p.N + 1))
        return zero, zero, "for the RK4 model (its distance to the flow is not bounded here)"

    def check(
        self, u: np.ndarray, R: float, target: Any, endpoint: np.ndarray, x0: np.ndarray
    ) -> Recheck:
        """The certificate of ``(u, R)`` for ``target`` from ``x0``, and its witnesses.

        ``worst`` is relative: the containment to ``u_max``, each limit to ``max(1, |b|)``,
        the controls to ``u_max``, the endpoint to ``max(delta_nom, 1e-3)`` (m).
        """
        p = self.problem
        pos = p.position_indices
        points, pad = np.asarray(target.vertices, dtype=float), float(target.pad)
        X, G = offset_jacobians(p.dynamics, x0, u[None], p.dt)
        X, G = X[0], G[0]
        flow, j_flow, ode_note = self.flow_gap(u, X, G, x0)
        GN = G[p.N][pos]
        sigma = np.linalg.svd(GN, compute_uv=False)
        rank_ok = len(sigma) == len(pos) and sigma[-1] > 1e-9 * max(sigma[0], 1e-300)
        P = np.linalg.pinv(GN)
        gain = float(np.linalg.norm(P, 2))
        kc = 0.5 * float(self.bound.position[p.N])
        offsets = (points - X[p.N, pos]) @ P.T
        e_end, j_end = flow[0][p.N], j_flow[0][p.N]  # the ODE's distance to the model, m, m/N
        reach = np.linalg.norm(offsets, axis=1) + gain * (kc * R**2 + pad + e_end + R * j_end) - R
        comps, signs, bounds, khalf = self.rows
        kind = self.kinds[comps]  # 0 position, 1 velocity (the flow gap's rows)
        spread = np.linalg.norm(G[:, comps, :], axis=2) + j_flow[kind].T
        limits = (
            X[:, comps] * signs + R * spread + R**2 * khalf + flow[kind].T - bounds
        ) / np.maximum(1.0, np.abs(bounds))
        norm = np.abs(u).max(axis=1) if p.control_set == "box" else np.linalg.norm(u, axis=1)
        end = np.abs(X[p.N, pos] - endpoint) + e_end - p.delta_nom - ENDPOINT_ALLOWANCE
        rows = {
            "containment": float(np.max(reach)) / p.u_max,
            "state limits": float(np.max(limits, initial=-np.inf)),
            "control limits": (float(np.max(norm)) + R) / p.u_max - 1.0,
            "nominal endpoint": float(np.max(end)) / max(p.delta_nom, 1e-3),
        }
        where = max(rows, key=rows.__getitem__)
        worst = rows[where]
        if not rank_ok:
            worst, where = max(worst, 0.0) + 1.0, f"a rank-deficient G (sigma_min {sigma[-1]:.3g})"
        holds = rank_ok and worst <= 0.0
        s0 = offsets / max(R, 1e-300)
        s, residual = newton_witnesses(p, u, R, points, s0, jacobian=GN, x0=x0)
        note = ""
        if holds:
            K = float(self.bound.position[p.N])
            note = (
                f"; certified (Brouwer, re-checked at the final u* with the exact E(0), G): "
                f"K = {K:.4g} m/N^2 at T_f from {self.bound.description}; guarantee for "
                f"offsets s held constant over the horizon, at the sample times; {ode_note}; "
                f"Newton witnesses (of the RK4 model) |s| <= "
                f"{np.max(np.linalg.norm(s, axis=1)):.4f}, endpoint residual {residual:.1e} m"
            )
        return Recheck(
            holds=holds,
            worst=worst,
            where=where,
            x=X,
            witnesses=s,
            Lambda=convex_weights(p.directions, s),
            note=note,
        )

    def rollouts(self, check: Recheck, u: np.ndarray, R: float, x0: np.ndarray) -> np.ndarray:
        """The rollouts of ``u + R s_j`` for the problem's directions, shape (M, N+1, n)."""
        S = self.problem.directions
        controls = u[None] + R * S[:, None, :]
        return self.problem.dynamics.rollout(
            np.broadcast_to(x0, (len(S), len(x0))), controls, self.problem.dt
        )


class SampledCertifier:
    """The paper's sampled problem for nonlinear dynamics without a second-order bound.

    Nothing is certified: the hull of the sampled endpoints is only approximately reachable and
    the limits' padding is estimated (:mod:`~rgocp.ocp.scp_sampled`). :meth:`check` says so.
    """

    guarantees = False
    containment = "sampled"
    offsets = "constant"

    def __init__(self, problem: RGOCP) -> None:
        self.problem = problem

    def check(
        self, u: np.ndarray, R: float, target: Any, endpoint: np.ndarray, x0: np.ndarray
    ) -> Recheck:
        """No certificate: the nominal rolled out, and why it is not certified."""
        p = self.problem
        x = p.dynamics.rollout(np.asarray(x0, dtype=float), u, p.dt)
        return Recheck(
            holds=False,
            worst=float("nan"),
            where="the sampled formulation (no certificate)",
            x=x,
            witnesses=None,
            note=(
                "; sampled formulation: the hull of the sampled endpoints is only approximately "
                "reachable and the limits' padding is estimated, so not certified (no "
                "second-derivative bound is known for these dynamics; check with rgocp.verify)"
            ),
        )

    rollouts = BrouwerCertifier.rollouts


def newton_witnesses(
    p: RGOCP,
    u: np.ndarray,
    R: float,
    points: np.ndarray,
    s0: np.ndarray,
    iterations: int = 8,
    jacobian: np.ndarray | None = None,
    x0: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """Offsets ``s_i`` with ``E(s_i) = y_i`` on the model's endpoint map from ``x0`` (default
    ``p.x0``), from ``s0``.

    Chord steps (a fixed Jacobian of ``E``, rollouts only for the residual), with the
    Jacobian taken again at the current offsets whenever a step fails to cut the residual
    tenfold: the Jacobians cost most of a step, and near the solution the remainder ``K R^2``
    makes the chord contract fast. ``jacobian`` (d, m), e.g. the end positions' offset
    Jacobian ``G_N`` at ``u*``, is the first chord for every point; by default each point's
    own. Stops at a residual of 1e-10 m (far below any use of a witness) or after
    ``iterations`` steps. Returns the offsets (V, m) and the largest endpoint residual, m.
    """
    pos = p.position_indices
    s = np.array(s0, dtype=float)
    start = p.x0 if x0 is None else np.asarray(x0, dtype=float)
    many = np.broadcast_to(start, (len(s), len(start)))

    def miss_at(offsets: np.ndarray) -> np.ndarray:
        ends = p.dynamics.rollout(many, u[None] + R * offsets[:, None, :], p.dt)[:, p.N, pos]
        return ends - points

    miss = miss_at(s)
    residual = float(np.max(np.linalg.norm(miss, axis=1)))
    inverse = None
    if jacobian is not None and R > 0:
        inverse = np.broadcast_to(
            np.linalg.pinv(R * np.asarray(jacobian)), (len(s), *s.shape[1:], len(pos))
        )
    for _ in range(iterations):
        if residual <= 1e-10 or R <= 0:
            break
        if inverse is None:
            _, G = offset_jacobians(p.dynamics, start, u[None] + R * s[:, None, :], p.dt)
            inverse = np.linalg.pinv(R * G[:, p.N][:, pos])  # (V, m, d)
        s = s - np.einsum("vmd,vd->vm", inverse, miss)
        miss = miss_at(s)
        previous, residual = residual, float(np.max(np.linalg.norm(miss, axis=1)))
        if residual > 0.1 * previous:
            inverse = None  # slow contraction: a Newton step next
    return s, residual


def convex_weights(directions: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Weights ``Lambda >= 0`` with rows summing to 1 and ``Lambda @ directions ~ offsets``.

    Exact when an offset lies in the hull of the directions (``|s| <= cos theta`` suffices);
    otherwise the nearest point of the hull (non-negative least squares).
    """
    from scipy.optimize import nnls

    M = len(directions)
    weight = 1e3  # enforces the sum to one far more strongly than the fit
    A = np.vstack([directions.T, weight * np.ones((1, M))])
    rows = [nnls(A, np.append(s, weight))[0] for s in offsets]
    return normalise_rows(np.array(rows))
