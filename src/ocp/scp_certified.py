r"""The certified (Brouwer) SCP for nonlinear chasers with a second-order bound, for Clarabel.

For nonlinear dynamics with known second-derivative bounds (:class:`~rgocp.dynamics.QuadraticDrag`,
or any :class:`~rgocp.dynamics.Dynamics` given ``derivative_bounds``): the containment and limit
rows of the Brouwer certificate (derived in :mod:`~rgocp.ocp.brouwer`, steps 1 and 2), for
offsets held constant over the horizon.

One SCvx iteration freezes ``G`` (its pseudo-inverse, norm and spreads) at the reference, where
the rows are convex in ``(x, R)``, and ties the nominal states by the linearised one-step maps
with a free virtual control; the containment and limit rows carry virtual controls ``nu >= 0``.
With ``rho >= R^2`` (one second-order cone) the subproblem is an SOCP: one cone of dimension
``m + 1`` per target point, the limits linear. It is assembled once in Clarabel's standard form
and only its numbers change per iteration (cvxpy's compilation of the same subproblem took
about 0.16 s, five times the solves of a whole run on ``drag``). The final answer is certified
only after both are re-checked with the exact ``E(0)``, ``G`` at the final ``u*``
(:class:`~rgocp.ocp.brouwer.BrouwerCertifier`, behind the gate of :mod:`~rgocp.ocp.assemble`)
and Newton witnesses are found for every target point.

For the quadratic-drag chaser the re-check holds the rows for the ODE itself (brouwer.py,
step 4: the flow's distance to the RK4 model in every row). Each iteration reserves that
distance in the subproblem's rows: twice a coarse bound (8 cells per substep) along the
reference's controls, in the limits, the containment (with the reference's ``R`` for the
Jacobian part) and the endpoint (``delta_nom`` shrunk, not below 0). The reserve only steers
the optimiser; the certificate is the re-check's. With ``delta_nom = 0`` no reserve fits, and an
answer is certified only where the flow's distance is within the endpoint allowance.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..dynamics import offset_response
from ..errors import InvalidInputError
from ..reach.nonlinear_bounds import SecondOrderBound
from ..sequential.direct import Evaluation
from .brouwer import BrouwerCertifier
from .clarabel_form import Pattern
from .containment import _filled
from .problem import RGOCP
from .scp_direct import DirectFormulation, affine_offset, check_capacity

__all__ = ["CertifiedFormulation"]

#: Safety margin of the certified rows (relative to u_max for the containment, to the bound
#: for the limits), larger than ``feas_tol`` so that a converged answer meets them exactly.
_MARGIN = 1e-6


class CertifiedFormulation(DirectFormulation):
    """Nonlinear dynamics with a second-order bound: the Brouwer certificate, for Clarabel.

    Variables ``u`` (N, m), ``x`` (N+1, n) and ``R_delta`` (); nonconvex groups ``dynamics``
    (equalities ``x_{k+1} - F(x_k, u_k)``), ``containment`` and ``limits`` (inequalities, with
    ``G`` at the point itself). Follows :class:`~rgocp.sequential.direct.Subproblem`.

    Parameters
    ----------
    problem : RGOCP
        No obstacles (:class:`~rgocp.ocp.scp_direct.DirectFormulation`).
    bound : SecondOrderBound
        ``K_k`` for the position and velocity rows (:mod:`rgocp.reach.nonlinear_bounds`),
        and for every state when it is a full-state bound; its validity region, if any, is
        imposed for the whole set like a state limit (and re-checked by the Brouwer certifier).
    **settings
        Clarabel settings; unknown ones are an error.

    Raises
    ------
    InvalidInputError
        When ``x0`` lies outside the bound's validity region, or a state limit sits on a
        state that the bound does not cover.
    """

    name = "certified"
    names = ("dynamics", "containment", "limits")
    kinds = ("eq", "ineq", "ineq")
    weights = (1.0, 1.0, 1.0)
    trust_variables = ("u", "R_delta")
    virtual = "up"
    passes = 1  # a second pass cost more than the SCvx iteration it saved (drag, measured)
    margin = _MARGIN  # the certifier checks the control and endpoint rows exactly

    def __init__(self, problem: RGOCP, bound: SecondOrderBound, **settings: Any) -> None:
        p = problem
        self.bound = bound
        N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
        pos = np.asarray(p.position_indices)
        if len(bound.position) != N + 1 or len(bound.velocity) != N + 1:
            raise InvalidInputError(
                f"Expected `bound` to hold N+1 = {N + 1} constants per row kind, got "
                f"{len(bound.position)}."
            )
        super().__init__(p)
        self._check_region(bound, p.x0)
        self.shapes = {"u": (N, m), "x": (N + 1, n), "R_delta": ()}
        self.points, self.pad = np.asarray(p.target.vertices, dtype=float), p.target.pad
        V = self._capacity = len(self.points)
        self._margin_c = _MARGIN * p.u_max
        self._kc = 0.5 * float(bound.position[N])
        # The re-check's rows, and the ODE's distance to the RK4 model (brouwer.py, step 4),
        # reserved in every row: a coarse bound at the reference, doubled, so that the final
        # re-check's finer one fits.
        self._recheck = BrouwerCertifier(p, bound)
        self._limits = comps, signs, bounds, khalf = self._recheck.rows
        self._tight = bounds - _MARGIN * np.maximum(np.abs(bounds), 1e-3)  # (C,)
        self._kinds = self._recheck.kinds[comps]
        self._reserve = np.zeros((2, 3, N + 1))
        C = len(comps)

        # Variables: u | x | R | rho >= R^2 | nu+ | nu- (dynamics) | nu containment | nu limits.
        sizes = dict(u=N * m, x=(N + 1) * n, R_delta=1, rho=1, up=N * n, dn=N * n, nc=V)
        self._columns({**sizes, "nl": (N + 1) * C})
        at = self._at
        u_col, x_col, R_col, rho_col = self._cols("u"), self._cols("x"), at["R_delta"], at["rho"]
        up_col, dn_col = self._cols("up", N, n), self._cols("dn", N, n)
        nc_col, nl_col = self._cols("nc", V), self._cols("nl", N + 1, C)

        pattern = self._pattern = Pattern()
        add = pattern.add
        # Zero cone: x_0 = x0; x_{k+1} - A_k x_k - B_k u_k - nu+ + nu- = c_k.
        add(np.arange(n), x_col[0], 1.0)
        r_dyn = n + np.arange(N * n).reshape(N, n)
        add(r_dyn, x_col[1:], 1.0)
        self._e_A = add(r_dyn[:, :, None], x_col[:-1, None, :])
        self._e_B = add(r_dyn[:, :, None], u_col[:, None, :])
        add(r_dyn, up_col, -1.0)
        add(r_dyn, dn_col, 1.0)
        n_eq = n + N * n
        # Non-negative cone: limits, endpoint, box controls, nu >= 0, R, rho >= 0, trust.
        row = n_eq
        r_lim = row + np.arange((N + 1) * C).reshape(N + 1, C)
        add(r_lim, x_col[:, comps], np.broadcast_to(signs, (N + 1, C)))
        self._e_spread = add(r_lim, np.full(r_lim.shape, R_col))
        add(r_lim, np.full(r_lim.shape, rho_col), khalf)
        add(r_lim, nl_col, -1.0)
        row += (N + 1) * C
        row = pattern.two_sided(row, x_col[N, pos])
        if self._box:
            row = pattern.box_rows(row, u_col, R_col)
        nonneg = np.concatenate([np.arange(at["up"], self.size), [R_col, rho_col]])
        add(row + np.arange(len(nonneg)), nonneg, -1.0)
        row += len(nonneg)
        row = self._trust_rows(pattern, row)
        n_in = row - n_eq
        # Second-order cones: rho >= R^2, one per target point, one per step for ball controls.
        add(row + np.arange(3), [rho_col, rho_col, R_col], [-1.0, -1.0, -2.0])
        row += 3
        self._rows = {"dyn": slice(n, n_eq), "point": row}
        base = row + (m + 1) * np.arange(V)
        add(base, np.full(V, R_col), -1.0)
        self._e_gain = add(base, np.full(V, rho_col))
        add(base, nc_col, -1.0)
        w_rows = base[:, None, None] + 1 + np.arange(m)[None, :, None]
        self._e_P = add(w_rows, x_col[N, pos][None, None, :])  # +G^+ x_N in w = Yc - G^+ x_N
        row += (m + 1) * V
        from clarabel import SecondOrderConeT

        cones = [SecondOrderConeT(3), *[SecondOrderConeT(m + 1)] * V]
        self._finish(pattern, row, n_eq, n_in, cones, **settings)
        self._b[n_eq + n_in : n_eq + n_in + 2] = [1.0, -1.0]  # rho >= R^2

    # -- the true problem (G at the point itself) --------------------------------------------

    def evaluate(self, values: dict[str, np.ndarray]) -> Evaluation:
        """True cost, dynamics defects, containment and limit values at ``values``."""
        p = self.problem
        u, x, R = values["u"], values["x"], float(values["R_delta"])
        after = self._linearised(values)[0]
        endpoint = np.abs(x[p.N, p.position_indices] - p.nominal_endpoint) - p.delta_nom
        convex = self._convex_violation(
            u, R, float(np.max(np.abs(x[0] - p.x0))), float(np.max(endpoint, initial=0.0))
        )
        return Evaluation(
            cost=p.cost(u, R),
            g=[
                (x[1:] - after).ravel(),
                self._containment_values(values),
                self._limit_values(values).ravel(),
            ],
            convex_violation=convex,
        )

    # -- the subproblem: G frozen at the reference -------------------------------------------

    def linearize(self, values: dict[str, np.ndarray]) -> None:
        """One-step maps, ``G^+``, ``|G^+|`` and the spreads of the reference into ``A``, ``b``."""
        p = self.problem
        m = p.dynamics.n_control
        after, A, B, _, P, gain, spread = self._linearised(values)
        flow, jac, _ = self._recheck.flow_gap(values["u"], None, None, p.x0, samples=8)
        self._reserve = 2.0 * np.stack([flow, jac])
        flow, jac = self._reserve[0], self._reserve[1]
        spread = spread + jac[self._kinds].T
        v = self._pattern.values
        v[self._e_A] = -A.ravel()
        v[self._e_B] = -B.ravel()
        v[self._e_spread] = spread.ravel()
        V = self._capacity
        v[self._e_gain] = gain * self._kc
        v[self._e_P] = np.broadcast_to(P[None], (V, m, len(p.position_indices))).ravel()
        self._pattern.refresh()
        x, u = values["x"], values["u"]
        b = self._b
        b[: p.dynamics.n_state] = p.x0
        b[self._rows["dyn"]] = affine_offset(after, A, B, x[:-1], u).ravel()
        cone = np.zeros((V, m + 1))
        R = float(values["R_delta"])
        cone[:, 0] = -(gain * (self.pad + flow[0, p.N] + R * jac[0, p.N]) + self._margin_c)
        cone[:, 1:] = _filled(self.points, V) @ P.T
        start = self._rows["point"]
        b[start : start + V * (m + 1)] = cone.ravel()

    def _inequality_rhs(self, reference: dict[str, np.ndarray], radius: float) -> np.ndarray:
        p = self.problem
        flow = self._reserve[0][self._kinds].T  # (N+1, C)
        parts = [(np.broadcast_to(self._tight, flow.shape) - flow).ravel()]
        parts += self._endpoint_rhs(reserve=self._reserve[0, 0, p.N])
        parts += self._control_rhs()
        parts.append(np.zeros(self.size - self._at["up"] + 2))
        return np.concatenate(parts + self._trust_rhs(reference, radius))

    @staticmethod
    def _check_region(bound: SecondOrderBound, x0: np.ndarray) -> None:
        """The initial state must lie in the bound's validity region (the induction's base)."""
        if bound.region is None:
            return
        lower, upper = (np.asarray(side, dtype=float) for side in bound.region)
        if lower.shape != x0.shape or upper.shape != x0.shape:
            raise InvalidInputError(
                f"Expected `bound.region` to be two arrays of shape {x0.shape} (the state's), got "
                f"{lower.shape} and {upper.shape}."
            )
        outside = np.flatnonzero((x0 < lower) | (x0 > upper))
        if outside.size:
            a = int(outside[0])
            raise InvalidInputError(
                f"Expected `x0` inside the validity region of the second-order bound (its box "
                f"shrunk by dt F, where the RK4 stage points stay in the box), got x0[{a}] = "
                f"{x0[a]:.6g} outside [{lower[a]:.6g}, {upper[a]:.6g}]: enlarge the box of the "
                "derivative bounds or shorten `dt`."
            )

    # The true constraint values, with G at the point itself.

    def _linearised(self, values: dict[str, np.ndarray]) -> tuple:
        """One-step maps, offset Jacobians and the containment data at ``values`` (cached)."""
        u, x = values["u"], values["x"]
        key = u.tobytes() + x.tobytes()
        if key in self._cache:
            return self._cache[key]
        p = self.problem
        after, A, B = p.dynamics.step(x[:-1], u, p.dt)
        G = offset_response(A, B)
        P = np.linalg.pinv(G[p.N][p.position_indices])  # (m, d)
        comps = self._limits[0]
        spread = np.linalg.norm(G[:, comps, :], axis=2)  # (N+1, C)
        entry = (after, A, B, G, P, float(np.linalg.norm(P, 2)), spread)
        return self._remember(key, entry, keep=8)

    def _containment_values(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """The containment rows with ``G`` at the point itself, one per (filled) target point."""
        _, _, _, _, P, gain, _ = self._linearised(values)
        R = float(values["R_delta"])
        points = _filled(self.points, self._capacity)
        offsets = (points - values["x"][self.problem.N, self.problem.position_indices]) @ P.T
        return (
            np.linalg.norm(offsets, axis=1)
            + gain * (self._kc * R**2 + self.pad)
            - R
            + self._margin_c
        )

    def _limit_values(self, values: dict[str, np.ndarray]) -> np.ndarray:
        comps, signs, _, khalf = self._limits
        spread = self._linearised(values)[6]
        R = float(values["R_delta"])
        return values["x"][:, comps] * signs + R * spread + R**2 * khalf - self._tight

    def set_values(self, problem: RGOCP) -> None:
        points = np.asarray(problem.target.vertices, dtype=float)
        check_capacity(self._capacity, len(points), "hull vertices")
        self._check_region(self.bound, problem.x0)
        super().set_values(problem)
        self.points, self.pad = points, problem.target.pad

    def certifier(self) -> BrouwerCertifier:
        """The Brouwer certificate at the final ``u*``, with this formulation's bound."""
        return BrouwerCertifier(self.problem, self.bound)
