r"""The paper's sampled RG-OCP for nonlinear dynamics, its SCvx subproblem assembled for Clarabel.

The problem is the paper's FiniteRG-OCP as :func:`~rgocp.ocp.nlp.solve_nlp` poses it for
IPOPT (its module docstring), on the rollouts ``x_j = F(x0, u + R s_j)`` (``s_0 = 0`` the
nominal, J = M + 1 trajectories), with every limit on every rollout tightened by the sampling
padding, ``sign x_{j,k,a} + R kappa_{k,a} <= sign b_a`` (:func:`sampled_padding`), and box or
ball controls.

One SCvx iteration about the reference ``(u, R, Lambda)`` with rollouts ``X``:

- **rollouts, exact to first order.** The states of all J rollouts at steps 1..N are variables
  tied by the linearised one-step maps ``x_{j,k+1} = A_{jk} x_{j,k} + B_{jk} (u_k + R s_j) +
  c_{jk}``, with ``A, B`` the Jacobians of the model's step at the reference and ``c`` making the
  map exact there. This is single shooting (the true rollouts are what the ratio test measures,
  so the dynamics carry no virtual control) posed sparsely: eliminating the states would give
  the condensed rows ``x_{jk} = X_{jk} + sum_l Phi_{j,k,l} du_l + psi_{jk} dR``, dense in the
  controls: on ``drag`` (N = 30) three times the non-zeros and three times Clarabel's time
  (780 ms against 264 ms per solve, measured side by side);
- **limits** on those states: linear with fixed coefficients, each with a virtual control
  ``nu >= 0`` in the l1 penalty;
- **containment**, ``Y - Lambda X_N`` linearised in both factors, with a free virtual control
  written ``nu+ - nu-``;
- the control limits, ``Lambda``'s simplex rows and an infinity-norm trust region on
  ``(u, R, Lambda)`` as they are.

That is a QP (box controls) or an SOCP (ball controls), assembled once in Clarabel's standard
form; each iteration writes the new Jacobian entries and right-hand side in place
(:mod:`~rgocp.ocp.clarabel_form`). The rollouts step through time in one batch; the Jacobians
of all their steps are then one batched call.

The answer is never certified: the hull of the sampled endpoints is only approximately
reachable and the padding is estimated (``rgocp.verify`` checks it by simulation). The start and
the rows shared with :mod:`~rgocp.ocp.scp_certified` are :mod:`~rgocp.ocp.scp_direct`'s.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import InvalidInputError
from ..reach.rollouts import rollouts as sampled_rollouts
from ..sequential.direct import Evaluation
from .brouwer import SampledCertifier, box_rows
from .clarabel_form import Pattern
from .problem import RGOCP
from .scp_direct import DirectFormulation, check_capacity

__all__ = ["SampledFormulation", "sampled_padding"]


class SampledFormulation(DirectFormulation):
    """The sampled RG-OCP of a nonlinear chaser in :class:`~rgocp.ocp.scp.SCPRGOCP`: its start,
    and its subproblem for :class:`~rgocp.sequential.DirectSCPSolver`.

    Variables ``u`` (N, m), ``R_delta`` () and ``lam`` (V, M); nonconvex groups ``limits``
    (inequalities: every limit on every rollout, then the nominal endpoint) and ``containment``
    (equalities ``Y - Lambda X_N``).

    Parameters
    ----------
    problem : RGOCP
        Any dynamics with a batched ``step``; no obstacles
        (:class:`~rgocp.ocp.scp_direct.DirectFormulation`).
    **settings
        Clarabel settings (``tol_gap_rel``, ``max_iter``, ...); unknown ones are an error.
    """

    name = "sampled"
    names = ("limits", "containment")
    kinds = ("ineq", "eq")
    weights = (1.0, 1.0)
    trust_variables = ("u", "R_delta", "lam")
    virtual = "nu"

    def __init__(self, problem: RGOCP, **settings: Any) -> None:
        super().__init__(problem)
        p = problem
        N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
        S = np.asarray(p.directions, dtype=float)
        M, V = len(S), len(p.target_vertices)
        self.offsets = np.vstack([np.zeros(m), S])  # (J, m), row 0 the nominal
        J = self.J = M + 1
        self.shapes = {"u": (N, m), "R_delta": (), "lam": (V, M)}
        self.pos = np.asarray(p.position_indices)
        d = len(self.pos)
        if m != 3:
            raise InvalidInputError(
                "The SCP's padding needs 3-D controls to certify its directions."
            )
        self.kappa = sampled_padding(p)  # (N+1, n) per unit radius
        self.limits = list(zip(*box_rows(*p.state_box()), strict=True))  # (a, sign, sign b)
        L = len(self.limits) * J * (N + 1) + 2 * d  # limit rows, then the endpoint rows

        # Variables: u | R | lam | x (J, N, n) at steps 1..N | nu limits | nu+ | nu-.
        self._columns(dict(u=N * m, R_delta=1, lam=V * M, x=J * N * n, nu=L, up=V * d, dn=V * d))
        u_col, R_col, lam_col = self._cols("u"), self._at["R_delta"], self._cols("lam")
        x_col, nu_col = self._cols("x", J, N, n), self._cols("nu", L)
        up_col, dn_col = self._cols("up", V, d), self._cols("dn", V, d)

        # Zero cone: rollouts (j, k, a), simplex rows, containment (i, a).
        rows = self._pattern = Pattern()
        r_roll = np.arange(J * N * n).reshape(J, N, n)
        rows.add(r_roll, x_col, 1.0)  # +x_{j,k+1}: x_col[j, k] holds step k + 1
        self._e_A = rows.add(r_roll[:, 1:, :, None], x_col[:, :-1, None, :])  # -A x_{j,k}
        self._e_B = rows.add(r_roll[..., None], u_col[None, :, None, :])  # -B u_k
        self._e_BR = rows.add(r_roll, R_col)  # -B s_j R
        r_simplex = J * N * n + np.arange(V)
        rows.add(r_simplex[:, None], lam_col, 1.0)
        r_cont = (J * N * n + V + np.arange(V * d)).reshape(V, d)
        ends = x_col[1:, N - 1][:, self.pos]  # (M, d): x_{j,N} of the samples
        self._e_cx = rows.add(r_cont[:, :, None], ends.T[None])  # -lam_ref x_{j,N}
        self._e_cl = rows.add(r_cont[:, :, None], lam_col[:, None, :])  # -X_N lam
        rows.add(r_cont, up_col, -1.0)
        rows.add(r_cont, dn_col, 1.0)
        n_eq = J * N * n + V + V * d

        # Non-negative cone: limits, endpoint, nu >= 0, lam >= 0, R >= 0, box controls, trust.
        row = n_eq
        for a, sign, _ in self.limits:
            r = row + np.arange(J * (N + 1)).reshape(J, N + 1)
            rows.add(r[:, 1:], x_col[:, :, a], sign)
            rows.add(r, R_col, self.kappa[:, a])
            row += J * (N + 1)
        row = rows.two_sided(row, x_col[0, N - 1, self.pos])
        rows.add(n_eq + np.arange(L), nu_col, -1.0)  # -nu on its own limit row
        nonneg = np.concatenate([nu_col, up_col.ravel(), dn_col.ravel(), lam_col.ravel(), [R_col]])
        rows.add(row + np.arange(len(nonneg)), nonneg, -1.0)
        row += len(nonneg)
        self._n_nonneg = len(nonneg)
        if self._box:
            row = rows.box_rows(row, u_col, R_col)
        row = self._trust_rows(rows, row)
        self._L = L
        # Iterative refinement of the KKT solves was 40 % of the solve time on `drag` and did not
        # change the iterates (PersistentClarabel repeats a failed solve with it).
        self._finish(rows, row, n_eq, row - n_eq, [], retry_with_refinement=True, **settings)

    def set_values(self, problem: RGOCP) -> None:
        """:meth:`DirectFormulation.set_values`; the padding ``kappa`` stays the one estimated
        at construction."""
        needed = len(problem.target_vertices)
        check_capacity(self.shapes["lam"][0], needed, "(outer) vertices", exact=True)
        super().set_values(problem)

    def certifier(self) -> SampledCertifier:
        """No certificate: :class:`~rgocp.ocp.brouwer.SampledCertifier` says why."""
        return SampledCertifier(self.problem)

    # -- the true problem ---------------------------------------------------------------------

    def rollouts(self, values: dict[str, np.ndarray], jacobians: bool = True) -> tuple:
        """States (J, N+1, n) of all rollouts, and with ``jacobians`` their step Jacobians
        (J, N, n, n) and (J, N, n, m): the rollout steps through time, the Jacobians of all
        ``J N`` steps are then one batched call (cached for the last few points)."""
        u, R = values["u"], float(values["R_delta"])
        key = u.tobytes() + np.float64(R).tobytes()
        cached = self._cache.get(key)
        if cached is not None and (len(cached) == 3 or not jacobians):
            return cached
        p = self.problem
        N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
        W = u[None] + R * self.offsets[:, None, :]
        if cached is not None:  # the candidate's states, evaluated before it was accepted
            X = cached[0]
        else:
            X = p.dynamics.rollout(np.broadcast_to(p.x0, (self.J, n)), W, p.dt)
        entry: tuple = (X,)
        if jacobians:  # every step's Jacobians in one batched call, from the states
            _, A, B = p.dynamics.step(X[:, :-1].reshape(-1, n), W.reshape(-1, m), p.dt)
            entry = (X, A.reshape(self.J, N, n, n), B.reshape(self.J, N, n, m))
        return self._remember(key, entry, keep=4)

    def evaluate(self, values: dict[str, np.ndarray]) -> Evaluation:
        """True cost, limit values (every rollout, then the endpoint) and containment values."""
        p = self.problem
        u, R, lam = values["u"], float(values["R_delta"]), values["lam"]
        X = self.rollouts(values, jacobians=False)[0]
        limits = [sign * X[:, :, a] + R * self.kappa[:, a] - b for a, sign, b in self.limits]
        final = X[0, p.N, self.pos] - p.nominal_endpoint
        delta = np.broadcast_to(p.delta_nom, final.shape)
        limits.append(np.concatenate([final - delta, -final - delta]))
        containment = np.asarray(p.target_vertices) - lam @ X[1:, p.N][:, self.pos]
        simplex = np.abs(np.sum(lam, axis=1) - 1.0)
        convex = self._convex_violation(
            u, R, float(-np.min(lam, initial=0.0)), float(np.max(simplex, initial=0.0))
        )
        return Evaluation(
            cost=p.cost(u, R),
            g=[np.concatenate([r.ravel() for r in limits]), containment.ravel()],
            convex_violation=convex,
        )

    # -- the subproblem -------------------------------------------------------------------------

    def linearize(self, values: dict[str, np.ndarray]) -> None:
        """Write the reference's step Jacobians and containment factors into ``A`` and ``b``."""
        p = self.problem
        N, n = p.N, p.dynamics.n_state
        X, A, B = self.rollouts(values)
        lam = values["lam"]
        v = self._pattern.values
        v[self._e_A] = -A[:, 1:].ravel()
        v[self._e_B] = -B.ravel()
        v[self._e_BR] = -np.einsum("jkam,jm->jka", B, self.offsets).ravel()
        ends = X[1:, N][:, self.pos]  # (M, d)
        V, d = lam.shape[0], len(self.pos)
        v[self._e_cx] = -np.broadcast_to(lam[:, None, :], (V, d, lam.shape[1])).ravel()
        v[self._e_cl] = -np.broadcast_to(ends.T[None], (V, d, len(ends))).ravel()
        # b of the rollout rows: x_{j,k+1} - A x_{j,k} - B w = X_{k+1} - A X_k - B W, with the
        # fixed x_{j,0} = x0 moved to the right (its A-term cancels).
        W = values["u"][None] + float(values["R_delta"]) * self.offsets[:, None, :]
        rhs = X[:, 1:] - np.einsum("jkab,jkb->jka", B, W)
        rhs[:, 1:] -= np.einsum("jkab,jkb->jka", A[:, 1:], X[:, 1:-1])
        self._b[: self.J * N * n] = rhs.ravel()
        self._b[self.J * N * n : self.J * N * n + V] = 1.0
        self._b[self.J * N * n + V : self._n_eq] = (
            -np.asarray(p.target_vertices) - lam @ ends
        ).ravel()
        self._pattern.refresh()

    def linear_model(self, values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The assembled subproblem's model at ``values`` (after :meth:`linearize`).

        Solves the linearised rollout rows for the states given ``u`` and ``R_delta``, and
        evaluates the linearised limit and containment rows there (virtual controls zero): what
        the subproblem takes the true :meth:`evaluate` to be near the reference, for tests and
        for teaching.

        Returns
        -------
        dict
            ``states`` (J, N+1, n), ``limits`` and ``containment`` (the model of ``g``, ordered
            as :meth:`evaluate` orders them).
        """
        from scipy.sparse.linalg import spsolve

        p, at = self.problem, self._at
        N, n = p.N, p.dynamics.n_state
        z = np.zeros(self.size)
        z[at["u"] : at["R_delta"]] = np.ravel(values["u"])
        z[at["R_delta"]] = float(values["R_delta"])
        z[at["lam"] : at["x"]] = np.ravel(values["lam"])
        A = self._A.tocsr()
        rollout = slice(0, self.J * N * n)
        columns = slice(at["x"], at["nu"])
        rhs = self._b[rollout] - A[rollout] @ z
        z[columns] = spsolve(A[rollout, columns].tocsc(), rhs)
        states = np.empty((self.J, N + 1, n))
        states[:, 0] = p.x0
        states[:, 1:] = z[columns].reshape(self.J, N, n)
        rows = A @ z
        bounds = self._inequality_rhs(values, 0.0)[: self._L]
        limits = rows[self._n_eq : self._n_eq + self._L] - bounds
        cont = slice(self.J * N * n + len(values["lam"]), self._n_eq)
        return {"states": states, "limits": limits, "containment": rows[cont] - self._b[cont]}

    def _inequality_rhs(self, reference: dict[str, np.ndarray], radius: float) -> np.ndarray:
        p = self.problem
        N, J = p.N, self.J
        parts = []
        for a, sign, bound in self.limits:
            r = np.full((J, N + 1), bound)
            r[:, 0] -= sign * p.x0[a]  # the fixed initial state
            parts.append(r.ravel())
        parts += self._endpoint_rhs()
        parts.append(np.zeros(self._n_nonneg))
        parts += self._control_rhs()
        return np.concatenate(parts + self._trust_rhs(reference, radius))


def sampled_padding(p: RGOCP) -> np.ndarray:
    """``kappa``: the per-component padding of the sampled limits per unit radius, (N+1, n),
    from :func:`~rgocp.reach.rollouts.rollouts` at zero controls (an estimate, not a bound,
    without Lipschitz constants)."""
    from ..geometry.covers import covering_angle

    return sampled_rollouts(
        p.dynamics,
        p.x0,
        np.zeros((p.N, p.dynamics.n_control)),
        1.0,
        p.directions,
        p.dt,
        covering_angle=covering_angle(p.directions),
        lipschitz=p.lipschitz,
    ).component_pad
