r"""The RG-OCP's necessary conditions as one convex program: the proof behind ``INFEASIBLE``.

A convex program of the RG-OCP (:mod:`~rgocp.ocp.convex`, the sparse QPs, the conic program) is
a *restriction* of it wherever a row is stricter than "every control of the set keeps every
limit at every time and the endpoints reach the target": the facet containment is inner to the
reach (``hull{G s_j}`` inside the ellipsoid), the constant-offset containment stands for the
per-step set's larger reach, the obstacle rows between samples keep a ball of radius
``L dt / 2`` free about each midpoint, the state rows between samples carry the prior
allowance, and every row is tightened by the certificate margin. A solver's proof of
infeasibility of such a program proves nothing about the RG-OCP. :class:`NecessaryProgram` poses
a *relaxation* instead: rows that every answer of the RG-OCP meets (necessary conditions only),
so that its infeasibility, proved by a solver's own "infeasible" (never "inaccurate"), proves
the RG-OCP's (:meth:`~rgocp.ocp.resolve.Program._finish`).

Derivation (linear dynamics ``x_{k+1} = A_k x_k + B_k u_k + c_k``; the control set's
trajectories ``x_k = x_nom,k + R sum_j H[k, j] s_j``, offsets ``|s_j|_2 <= 1`` from ``start`` on,
one per step or one for all, :mod:`~rgocp.ocp.control_set`):

1. **Controls.** Every control ``u*_k + R s`` of the set lies in the control set, so (``s``
   along ``u*_k``, or along a box's axis) ``|u*_k| + R <= u_max`` for ``k >= start`` (the
   ball's norm, or each component for a box), and ``|u*_k| <= u_max`` before it (the nominal
   alone is applied). Exact: the same rows are sufficient too.
2. **Nominal endpoint.** ``|x_N - x_nom(T)|_inf <= delta_nom``: a row of the RG-OCP itself.
3. **State and velocity limits at fixed times.** At a time ``t`` of the samples (and of the
   sub-grid of :mod:`~rgocp.ocp.between_samples`, step 1 there) the worst case of a limit row
   over the set is exact, ``sign x_nom,c(t) + R w(t) <= b`` (Cauchy-Schwarz, attained): every
   answer of the RG-OCP meets it, since its set keeps the limit at every time. These are the
   rows of :func:`~rgocp.ocp.limits.limit_rows` with ``allowance=False``, loosened by
   ``2 tau max(1, |b'|)`` (``b'`` the row's tightened bound, ``tau`` the certificate margin),
   no less than the margin they were tightened by: a looser necessary row is still necessary.
4. **Obstacles at the samples.** Every trajectory of the set is on the free side
   ``n.p + c <= 0`` at every time, so at each sample ``k = 0..N``:
   ``n.p_nom,k + R w_k(n) + c <= 0``, ``w_k(n) = sum_j |H[k, j]_p^T n|`` (per step) or
   ``|G_k,p^T n|`` (constant), the exact worst case. No row between samples: what the
   trajectories do there is the program's restriction (the crude RTC ball, or the SCP's
   ellipsoid), not needed here.
5. **Containment, support.** The endpoints of the set, ``x_N + R sum_k Gamma_k s_k``
   (``Gamma_k = H[N, k]_p`` per step, ``k >= start``; one ``Gamma = G`` for constant offsets),
   form a convex set with the exact support ``R h(a)``, ``h(a) = sum_k |Gamma_k^T a|`` (per
   step) or ``|G^T a|`` (constant). The target ``Y = hull{v_i} + B(eps)`` in it implies, for
   every direction ``a``, ``h_Y(a) <= a.x_N + R h(a)``: a linear row per direction (``+-e_i``
   and a 256-point sphere cover in 3-D), the pad included exactly.
6. **Containment, vertices.** Each hull vertex ``v_i`` is a point of the target, so some
   control of the set ends on it: ``v_i - x_N = sum_k Gamma_k z_ik``, ``|z_ik|_2 <= R`` (``z_ik
   = R s_ik``). For constant offsets ``|G^+ (v_i - x_N)| <= R`` follows (``G^+ G`` is a
   projection), one cone per vertex, posed with step 5. For per-step offsets it is the exact
   form's SOCP posed per vertex with its own offsets, ``V (N - start) m`` variables and as many
   cones: posed only when steps 1 to 5 solve and the program's rows less the allowance do not
   (:meth:`NecessaryProgram.with_vertex_offsets`), the one case where it decides, and within
   :data:`VERTEX_OFFSET_BUDGET` (beyond it: no claim).
7. **No margin, no allowance, no prior bound.** Nothing else is posed. So every answer of the
   RG-OCP meets steps 1 to 6, and the infeasibility of any part of them is the RG-OCP's.

The stages of :meth:`~rgocp.ocp.resolve.Program._relax`, one object, one solver call each:

a. Steps 1 to 5 (and 6 for constant offsets), a few hundred rows: infeasible gives the claim.
b. Solved: the program's own rows less the allowance (:meth:`NecessaryProgram.with_program_rows`,
   a restriction again, whose infeasibility claims nothing), for an answer that the program's
   re-check can certify; solved, its answer goes to the re-check.
c. Otherwise, for per-step offsets, steps 1 to 6: infeasible gives the claim; solved, its answer
   goes to the re-check (which it fails, in general: the program's rows are stricter); neither,
   stage a's answer does.

Where it fails: only linear models have the response of step 5 (the IPOPT baseline's drag
chaser has none; no relaxation is posed there and no claim made). A relaxation that solves
proves nothing either way: its answer goes to the exact re-check of the program's own rows
(certified if it passes; else ``inaccurate``, with the re-check's worst row).

Posed without Parameters (it is built once per infeasible report), so cvxpy compiles no
parameter tensor.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np

from .containment import CERTIFICATE_MARGIN
from .limits import limit_rows
from .rows import CvxpyProgram, dynamics_constraints

__all__ = ["VERTEX_OFFSET_BUDGET", "NecessaryProgram"]

#: Most offset variables ``V (N - start) m`` of step 6 per step: the paper's 321 vertices over
#: 30 steps take 28,890 (4.3 s of process CPU at load 10, cvxpy with Clarabel). Beyond it the
#: vertex rows are not posed: no claim, the necessary conditions' answer goes to the re-check.
VERTEX_OFFSET_BUDGET = 100_000


class NecessaryProgram(CvxpyProgram):
    """Steps 1 to 5 (and 6 for constant offsets) of the module docstring, posed in cvxpy.

    The constructor is :class:`~rgocp.ocp.rows.CvxpyProgram`'s with ``allowance=False``
    (:meth:`run` and :meth:`point` are its own); the cost is the program's,
    ``w_u |u|^2 / 2 + w_R N R^2 / 2``. :meth:`with_program_rows` and
    :meth:`with_vertex_offsets` pose the next stages of :meth:`~rgocp.ocp.resolve.Program._relax`
    (b and c of the module docstring) in its place, for :meth:`run` and :meth:`point`.
    """

    def __init__(self, problem, model, response) -> None:
        super().__init__(problem, model, response, allowance=False)

    def pose(self, capacity: int, x0: np.ndarray, endpoint: np.ndarray) -> None:
        p, response = self.problem, self.response
        N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
        pos, start = np.asarray(p.position_indices), p.offset_start
        self.refusal, self.capacity = "", capacity
        self.u = u = cp.Variable((N, m), name="u")
        self.x = x = cp.Variable((N + 1, n), name="x")
        self.radius = R = cp.Variable(nonneg=True, name="R_delta")
        rows = [x[0] == x0, *dynamics_constraints(x, u, *self.model)]
        # 1. Controls: the offsets' radius from `start` on, the nominal alone before it.
        norm = cp.abs(u) if p.control_set == "box" else cp.norm(u, 2, axis=1)
        carries = (np.arange(N) >= start).astype(float)
        carries = carries[:, None] if p.control_set == "box" else carries
        rows.append(norm + R * carries <= p.u_max)
        # 2. The nominal endpoint in its box.
        rows.append(cp.abs(x[N, pos] - endpoint) <= p.delta_nom)
        # 3. The limits at the samples and grid points, exact worst cases, the margin given back.
        table = limit_rows(p, response, allowance=False)
        if table.bound.size:
            looser = table.bound + 2.0 * CERTIFICATE_MARGIN * np.maximum(1.0, np.abs(table.bound))
            states, controls = cp.vec(x, order="C"), cp.vec(u, order="C")
            rows.append(table.X @ states + table.U @ controls + table.radius * R <= looser)
        # 4. Obstacles at the samples.
        for obstacle in p.obstacles:
            normal = np.asarray(obstacle.normal, dtype=float)
            spread = _sample_spread(response, pos, normal)
            rows.append(x[:, pos] @ normal + R * spread <= -obstacle.offset)
        # 5. The target's support within the endpoints' (6. its vertices, constant offsets).
        self.gammas = gammas = _endpoint_responses(response, pos, N)  # (K, d, m)
        rows += _support_rows(self.target, x[N, pos], R, gammas)
        if response.offsets == "constant":
            moved = self.target.vertices - np.ones((len(self.target.vertices), 1)) @ cp.reshape(
                x[N, pos], (1, len(pos)), order="C"
            )
            rows.append(cp.norm(moved @ np.linalg.pinv(gammas[0]).T, 2, axis=1) <= R)
        cost = 0.5 * p.control_weight * cp.sum_squares(u) + 0.5 * p.radius_weight * N * cp.square(R)
        self.necessary = cp.Problem(cp.Minimize(cost), rows)
        self.cvxpy_problem, self._variables = self.necessary, (u, x, R)

    def with_program_rows(self) -> None:
        """Pose the program's own rows less the prior allowance (its containment form, the
        crude obstacle rows, the certificate margin; :class:`~rgocp.ocp.rows.CvxpyProgram`'s
        program) for :meth:`run`: a restriction again, whose answer the program's re-check can
        certify, where the necessary conditions' answer may miss the program's rows."""
        super().pose(self.capacity, self.problem.x0, self.problem.nominal_endpoint)

    def with_vertex_offsets(self) -> bool:
        """Pose steps 1 to 6 for :meth:`run`: the necessary conditions with every hull vertex
        reached by offsets of its own, step by step. False (nothing posed) for constant
        offsets, whose vertex rows are in the first stage, and beyond
        :data:`VERTEX_OFFSET_BUDGET`."""
        K, _, m = self.gammas.shape
        if self.response.offsets == "constant" or len(self.target.vertices) * K * m > (
            VERTEX_OFFSET_BUDGET
        ):
            return False
        # The program's rows (with_program_rows) are posed on variables of their own, and may
        # have been refused for the memory of their Parameters (these rows have none).
        self.u, self.x, self.radius = self._variables
        self.refusal = ""
        final = self.x[self.problem.N, self.problem.position_indices]
        rows = _vertex_rows(self.target.vertices, final, self.radius, self.gammas)
        necessary = self.necessary
        self.cvxpy_problem = cp.Problem(necessary.objective, [*necessary.constraints, *rows])
        return True

    def update(self, target, endpoint, x0) -> bool:  # pragma: no cover - posed per report
        raise NotImplementedError("a NecessaryProgram is posed for one report, never re-solved")


def _sample_spread(response, pos: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """``w_k(n)`` of step 4, the exact worst case of ``n.(p_k - p_nom,k)`` per unit R, (N+1,)."""
    if response.offsets == "constant":
        return np.linalg.norm(np.einsum("kdm,d->km", response.constant[:, pos], normal), axis=1)
    return response.per_step_sum(
        lambda H: np.linalg.norm(np.einsum("...dm,d->...m", H[..., pos, :], normal), axis=-1)
    )


def _endpoint_responses(response, pos: np.ndarray, N: int) -> np.ndarray:
    """``Gamma_k`` of step 5: the endpoint's response to each offset, shape (K, d, m)."""
    if response.offsets == "constant":
        return response.endpoint(pos)[None]
    return response.steps[N, response.start :][:, pos, :]


def _support_rows(target, final, R, gammas: np.ndarray) -> list:
    """Step 5: ``h_Y(a) <= a.x_N + R sum_k |Gamma_k^T a|`` for the directions ``+-e_i`` (and a
    256-point sphere cover in 3-D), for the endpoint ``final`` (d,), ``gammas`` (K, d, m)."""
    d = gammas.shape[1]
    normals = np.vstack([np.eye(d), -np.eye(d)])
    if d == 3:
        from ..geometry.covers import sphere_cover

        normals = np.vstack([normals, sphere_cover(256)[0]])
    reach = np.linalg.norm(np.einsum("kdm,fd->fkm", gammas, normals), axis=2).sum(axis=1)
    return [target.support(normals) <= normals @ final + R * reach]


def _vertex_rows(vertices: np.ndarray, final, R, gammas: np.ndarray) -> list:
    """Step 6 per step: ``v_i - x_N = sum_k Gamma_k z_ik``, ``|z_ik|_2 <= R``, for the vertices
    ``v_i`` (V, d), ``gammas`` (K, d, m)."""
    K, d, m = gammas.shape
    V = len(vertices)
    z = cp.Variable((V, K * m), name="vertex_offsets")  # z[i, k m : (k+1) m] = R s_ik
    reach = gammas.transpose(1, 0, 2).reshape(d, K * m)  # sum_k Gamma_k z_ik = reach @ z_i
    moved = vertices - np.ones((V, 1)) @ cp.reshape(final, (1, d), order="C")
    return [z @ reach.T == moved, cp.norm(cp.reshape(z, (V * K, m), order="C"), 2, axis=1) <= R]
