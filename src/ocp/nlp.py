r"""The paper's baseline: the finite-dimensional RG-OCP as one NLP, in CasADi, solved by IPOPT.

The paper (definition FiniteRG-OCP) keeps every unknown of the sampled problem as a decision
variable and hands the whole to a nonlinear solver. This module poses it the same way:

- the nominal control ``U`` (N, m), the radius ``R_delta >= 0`` and the convex coefficients
  ``Lambda`` (V, M), ``Lambda >= 0`` with rows summing to 1;
- the states of the nominal trajectory (``s_0 = 0``) and of the M sampled rollouts of
  ``u* + R_delta s_j`` at ``t_1 .. t_N`` (``x(t_0) = x0`` is fixed), tied by the exact discrete
  dynamics ``x_{k+1} = A_d x_k + B_d (u_k + R_delta s_j)`` as equality constraints (simultaneous,
  not condensed: every Jacobian stays sparse);
- for :class:`~rgocp.dynamics.QuadraticDrag` chasers, the model's own RK4 (same substeps) in
  place of the exact discrete dynamics, and the velocity limit of the SCP's sampled formulation,
  ``|v_j(t_k)| + R_delta kappa_k <= v_max`` on every sample (``kappa`` the sampling padding per
  unit radius at zero controls), so that the NLP and ``SCPRGOCP(formulation="sampled")`` pose
  the same problem;
- the paper's bilinear containment ``Y = Lambda X_delta(T_f)`` on the sampled end positions;
- ``|u_{k,i}| + R_delta <= u_max``, ``|x_nom(T_f) - y_nom|_inf <= delta_nom`` on the positions;
- the velocity limit ``|v_j(t_k)|_inf <= v_max`` on every sample (the paper's relaxation,
  simple bounds on the sample states: looser than the whole-set limit, so its optimum may be
  slightly cheaper than the convex program's), or with ``whole_set=True`` the convex programs'
  own rows for every control of the set, :func:`~rgocp.ocp.limits.limit_rows` on the nominal
  (the exact worst cases at the samples, and for HCW the certified grid between them with its
  prior allowance): the NLP and :class:`~rgocp.ocp.convex.ConvexRGOCP` then describe the same
  feasible set (substitute ``mu = R_delta Lambda``), IPOPT reaches the same optimum, and its
  answer can pass the exact re-check between samples too.

The cost is :meth:`~rgocp.ocp.RGOCP.cost`.

CasADi is the optional extra ``nlp`` (``pip install rgocp[nlp]``); it is imported on call.
"""

from __future__ import annotations

from time import perf_counter
from typing import Any

import numpy as np

from ..dynamics import LinearDynamics
from ..errors import InvalidInputError, SolverNotAvailableError
from ..status import Status, map_status
from .assemble import WITH_POINT, Certifier
from .brouwer import SampledCertifier
from .containment import CERTIFICATE_MARGIN
from .problem import RGOCP
from .registry import FAMILIES
from .resolve import Answer, Program, with_values
from .result import RGOCPResult

__all__ = ["NLPRGOCP", "solve_nlp"]

#: IPOPT's return statuses (every one of IPOPT 3.14's ``ApplicationReturnStatus``, as CasADi
#: names them) mapped onto rgocp's.
_STATUS = {
    "Solve_Succeeded": Status.OPTIMAL,
    "Solved_To_Acceptable_Level": Status.OPTIMAL_INACCURATE,
    "Feasible_Point_Found": Status.OPTIMAL_INACCURATE,
    "Infeasible_Problem_Detected": Status.INFEASIBLE,
    "Maximum_Iterations_Exceeded": Status.USER_LIMIT,
    "Maximum_CpuTime_Exceeded": Status.USER_LIMIT,
    "Maximum_WallTime_Exceeded": Status.USER_LIMIT,
    "User_Requested_Stop": Status.USER_LIMIT,
    "Search_Direction_Becomes_Too_Small": Status.SOLVER_ERROR,
    "Diverging_Iterates": Status.SOLVER_ERROR,
    "Restoration_Failed": Status.SOLVER_ERROR,
    "Error_In_Step_Computation": Status.SOLVER_ERROR,
    "Not_Enough_Degrees_Of_Freedom": Status.SOLVER_ERROR,
    "Invalid_Problem_Definition": Status.SOLVER_ERROR,
    "Invalid_Option": Status.SOLVER_ERROR,
    "Invalid_Number_Detected": Status.SOLVER_ERROR,
    "Unrecoverable_Exception": Status.SOLVER_ERROR,
    "NonIpopt_Exception_Thrown": Status.SOLVER_ERROR,
    "Insufficient_Memory": Status.SOLVER_ERROR,
    "Internal_Error": Status.SOLVER_ERROR,
}

#: IPOPT defaults of the baseline: quiet; everything else is IPOPT's own default (MUMPS).
_IPOPT_DEFAULTS = {"print_level": 0, "sb": "yes"}


def solve_nlp(
    problem: RGOCP,
    *,
    whole_set: bool = False,
    initial_radius: float | None = None,
    **ipopt_options: Any,
) -> dict[str, Any]:
    """Solve the paper's finite-dimensional RG-OCP as one NLP with IPOPT.

    Parameters
    ----------
    problem : RGOCP
        One that the ``nlp`` family takes (:data:`~rgocp.ocp.registry.FAMILIES`).
    whole_set : bool, optional
        The velocity limits on every sample (False, the paper's) or rgocp's exact limits for
        every control of the set (True), as the module docstring says.
    initial_radius : float, optional
        ``R_delta`` of the initial guess (default ``u_max / 2``); the guess has zero nominal
        controls, uniform ``Lambda`` and the states of those controls' rollouts. Avoid 0:
        every sample then ends at the same point, the containment's Jacobian loses rank and
        IPOPT ends "infeasible" on the paper's problem.
    **ipopt_options
        IPOPT options (e.g. ``tol=1e-10``), over the defaults ``print_level=0``.

    Returns
    -------
    dict
        ``status`` (a :class:`~rgocp.status.Status`, from IPOPT's return status),
        ``return_status`` (IPOPT's words), ``cost``, ``R_delta``, ``u``
        (N, m), ``Lambda`` (V, M), ``x_nominal`` (N+1, n), ``build_s`` (symbolic graph and
        ``nlpsol``, s), ``solve_s`` (IPOPT, s), ``iterations`` (IPOPT iterations) and
        ``n_variables``, ``n_constraints``.

    Raises
    ------
    SolverNotAvailableError
        When CasADi is not installed.
    InvalidInputError
        For a problem outside the baseline's scope.
    """
    try:
        import casadi as ca
    except ImportError as exc:
        raise SolverNotAvailableError(
            "The IPOPT baseline needs CasADi: install it with `pip install rgocp[nlp]`."
        ) from exc
    FAMILIES["nlp"].require(problem)
    p = problem
    start = perf_counter()
    N, n, m = p.N, p.dynamics.n_state, p.dynamics.n_control
    pos, vel = p.position_indices, p.dynamics.velocity_indices
    S = np.vstack([np.zeros(m), p.directions])  # (M+1, m): row 0 is the nominal
    V, M = len(p.target_vertices), len(p.directions)
    linear = isinstance(p.dynamics, LinearDynamics)
    if linear:
        Ad, Bd = p.dynamics.discretize(p.dt)

        def step(x: Any, u: Any) -> Any:
            return ca.DM(Ad) @ x + ca.DM(Bd) @ u

    else:
        step = _rk4_interval(ca, p)

    U = ca.SX.sym("U", m, N)
    R = ca.SX.sym("R")
    Lam = ca.SX.sym("Lambda", V, M)
    X = [ca.SX.sym(f"X{j}", n, N) for j in range(M + 1)]  # states at t_1 .. t_N
    x0 = ca.DM(p.x0)
    ones = ca.DM.ones(1, N)
    defects = []
    # Every certified row is tightened by the relative margin of the convex programs, so that
    # IPOPT's tolerance-sized misses stay on the safe side of the exact re-check (the
    # containment through the samples' radius (1 - tau) R, as the lifted sum rows).
    tight = 1.0 - CERTIFICATE_MARGIN
    for j, Xj in enumerate(X):
        previous = ca.horzcat(x0, Xj[:, : N - 1])
        controls = U + tight * R * ca.DM(S[j]) @ ones
        defects.append(ca.vec(Xj - step(previous, controls)))
    ends = ca.horzcat(*[Xj[pos.tolist(), N - 1] for Xj in X[1:]])  # (d, M)
    containment = ca.vec(ca.DM(p.target_vertices) - Lam @ ends.T)
    rows_sum = ca.sum2(Lam) - 1
    control_upper = ca.vec(U + R)  # |u| + R <= u_max as two one-sided rows
    control_lower = ca.vec(R - U)
    endpoint = X[0][pos.tolist(), N - 1] - ca.DM(p.nominal_endpoint)
    g = [ca.vertcat(*defects), containment, rows_sum, control_upper, control_lower, endpoint]
    lbg = [np.zeros(N * n * (M + 1) + V * len(pos) + V)]
    ubg = [lbg[0].copy()]
    lbg += [np.full(2 * N * m, -np.inf), np.full(len(pos), -tight * p.delta_nom)]
    ubg += [np.full(2 * N * m, tight * p.u_max), np.full(len(pos), tight * p.delta_nom)]

    # Simple bounds: R >= 0, Lambda >= 0, states free unless the per-sample velocity limit.
    # States (J, N, n) ravel in the NLP vector's order: sample-major, then vec of (n, N).
    lbx_X = np.full((M + 1, N, n), -np.inf)
    ubx_X = np.full((M + 1, N, n), np.inf)
    if p.v_max is not None and linear and not whole_set:
        lbx_X[1:, :, vel] = -p.v_max
        ubx_X[1:, :, vel] = p.v_max
    elif p.v_max is not None and linear:
        # The convex programs' rows (limits.limit_rows) on the nominal, for every control of
        # the set, at the samples and between them; vec(x) and vec(u) row-major, x_0 = x0.
        from .control_set import OffsetResponse, discrete_model
        from .limits import limit_rows

        table = limit_rows(p, OffsetResponse(*discrete_model(p)[:2], p.offsets, p.offset_start))
        states, controls = ca.vertcat(x0, ca.vec(X[0])), ca.vec(U)
        g += [ca.DM(table.X) @ states + ca.DM(table.U) @ controls + ca.DM(table.radius) * R]
        lbg += [np.full(table.bound.size, -np.inf)]
        ubg += [np.asarray(table.bound)]
    elif p.v_max is not None:
        # As the SCP's sampled formulation: |v_j(t_k)| + R kappa_k <= v_max on every sample as
        # two one-sided rows, (c, N) each, with the padding kappa per unit radius of the
        # sampled set at zero controls.
        from .scp_sampled import sampled_padding

        kappa = sampled_padding(p)[1:, vel]
        for Xj in X:
            v, margin = Xj[vel.tolist(), :], R * ca.DM(kappa.T)
            g += [ca.vec(v + margin), ca.vec(margin - v)]
            lbg += [np.full(2 * kappa.size, -np.inf)]
            ubg += [np.full(2 * kappa.size, p.v_max)]
    w = ca.vertcat(ca.vec(U), R, ca.vec(Lam), *[ca.vec(Xj) for Xj in X])
    cost = 0.5 * p.control_weight * ca.sumsqr(U) + 0.5 * p.radius_weight * N * R**2
    lbx = np.concatenate([np.full(m * N, -np.inf), [0.0], np.zeros(V * M), lbx_X.ravel()])
    ubx = np.concatenate([np.full(m * N, np.inf), [np.inf], np.full(V * M, np.inf), ubx_X.ravel()])
    options = {**_IPOPT_DEFAULTS, **ipopt_options}
    solver = ca.nlpsol(
        "rgocp_nlp",
        "ipopt",
        {"x": w, "f": cost, "g": ca.vertcat(*g)},
        {"ipopt": options, "print_time": False},
    )
    build = perf_counter() - start

    radius = 0.5 * p.u_max if initial_radius is None else float(initial_radius)
    guess_X = p.dynamics.rollout(
        np.broadcast_to(p.x0, (M + 1, n)),
        np.broadcast_to(radius * S[:, None, :], (M + 1, N, m)),
        p.dt,
    )[:, 1:]
    guess = np.concatenate([np.zeros(m * N), [radius], np.full(V * M, 1.0 / M), guess_X.ravel()])
    start = perf_counter()
    solution = solver(
        x0=guess,
        lbx=lbx,
        ubx=ubx,
        lbg=np.concatenate(lbg),
        ubg=np.concatenate(ubg),
    )
    elapsed = perf_counter() - start
    stats = solver.stats()
    values = np.asarray(solution["x"]).ravel()
    u = values[: m * N].reshape(N, m)  # column-major vec of (m, N): u_k contiguous
    Lambda = values[m * N + 1 : m * N + 1 + V * M].reshape(M, V).T
    x_nom = values[m * N + 1 + V * M :][: n * N].reshape(N, n)
    return_status = str(stats.get("return_status", "unknown"))
    return {
        "status": map_status(_STATUS, return_status, "IPOPT"),
        "return_status": return_status,
        "cost": float(solution["f"]),
        "R_delta": float(values[m * N]),
        "u": u,
        "Lambda": Lambda,
        "x_nominal": np.vstack([p.x0, x_nom]),
        "build_s": build,
        "solve_s": elapsed,
        "iterations": int(stats.get("iter_count", -1)),
        "n_variables": int(w.numel()),
        "n_constraints": int(sum(part.size for part in lbg)),
    }


def _rk4_interval(ca: Any, p: RGOCP) -> Any:
    """One control interval of the model's RK4 (its substeps), as a CasADi function on columns.

    Only :class:`~rgocp.dynamics.QuadraticDrag` has a symbolic field here; the rollouts of the
    NLP then match :meth:`~rgocp.dynamics.Dynamics.rollout` to rounding.
    """
    dyn = p.dynamics
    d, c, mass = dyn.dim, dyn.drag_coefficient, dyn.mass
    x, u = ca.SX.sym("x", 2 * d), ca.SX.sym("u", d)

    def field(state: Any) -> Any:
        v = state[d:]
        # sqrt(|v|^2 + 1e-30) differs from |v| by at most 1e-15 m/s, and its derivative at
        # v = 0 is 0 instead of the NaN of the derivative of norm_2 there.
        return ca.vertcat(v, u / mass - c * ca.sqrt(ca.sumsqr(v) + 1e-30) * v)

    h = p.dt / dyn.substeps
    state = x
    for _ in range(dyn.substeps):
        k1 = field(state)
        k2 = field(state + 0.5 * h * k1)
        k3 = field(state + 0.5 * h * k2)
        k4 = field(state + h * k3)
        state = state + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("rk4_interval", [x, u], [state]).map(p.N)


class NLPRGOCP(Program):
    """The IPOPT baseline behind the interface of the programs built once.

    CasADi builds its graph inside :func:`solve_nlp` at every solve (with rgocp's whole-set
    velocity limits, so that its optimum is the convex one and its answer can be checked like
    the others), so the baseline's build time is in its ``solve`` time, and ``solver_ms`` is
    IPOPT's own time. The options are IPOPT's and ``initial_radius`` (:func:`solve_nlp`).
    """

    family = "nlp"
    default = "nlp:ipopt"
    method = "nlp"
    own_options = ("initial_radius",)

    def _build(self, model: tuple | None, initial_radius: float | None = None) -> None:
        if model is not None:
            raise InvalidInputError("Expected no `model` for the IPOPT baseline, got one.")
        self._initial_radius = initial_radius
        # Nonlinear dynamics (drag): the paper's sampled problem, which nothing certifies
        # (the certified nonlinear RG-OCP is method='scp' with a second-order bound).
        linear = isinstance(self.problem.dynamics, LinearDynamics)
        self.certifier = Certifier(self.problem) if linear else SampledCertifier(self.problem)
        # The exact discretisation, for the gate's relaxation of an infeasible report.
        self.model = self.certifier.model if linear else None

    def _solve(self, target: object, nominal_endpoint: object, x0: object) -> RGOCPResult:
        # Values persist to the next solve, as in the programs built once.
        self.problem = problem = with_values(self.problem, target, nominal_endpoint, x0)
        self.target, self.endpoint, self.x0 = problem.target, problem.nominal_endpoint, problem.x0
        start = perf_counter()
        out = solve_nlp(
            problem, whole_set=True, initial_radius=self._initial_radius, **self.settings
        )
        self.solver_ms = 1e3 * out["solve_s"]
        self.solver_iterations = out["iterations"]
        self.answer = None
        if out["status"] in WITH_POINT:
            R = float(out["R_delta"])
            self.answer = Answer(np.asarray(out["u"]), out["x_nominal"], R, R * out["Lambda"])
        words = f"IPOPT: {out['return_status']}"
        clock = (0.0, start, out["solve_s"])
        return self._finish(out["status"], words, clock=clock, iterations=max(out["iterations"], 0))
