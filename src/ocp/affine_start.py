"""The convex start of the nonlinear SCP: programs of the dynamics linearised about a nominal."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .problem import RGOCP
from .qp import QPRGOCP
from .registry import FAMILIES
from .result import RGOCPResult

if TYPE_CHECKING:
    from .convex import ConvexRGOCP

__all__ = ["affine_start", "linearize_dynamics"]


def linearize_dynamics(p: RGOCP, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discrete affine model ``x_{k+1} ~ A_k x_k + B_k u_k + c_k`` about the rollout of ``u``."""
    X = p.dynamics.rollout(p.x0, u, p.dt)
    after, A, B = p.dynamics.step(X[:-1], u, p.dt)
    c = after - np.einsum("kab,kb->ka", A, X[:-1]) - np.einsum("kab,kb->ka", B, u)
    return A, B, c


def affine_start(p: RGOCP, solver: str, passes: int = 2) -> tuple[RGOCPResult, tuple | None]:
    """Successive convex programs of nonlinear dynamics linearised about the nominal.

    The start of the SCP's nonlinear formulations: each pass solves the convex program with the
    affine model about the rollout of the previous pass's nominal control (zero controls
    first). The model is exact up to second order in the radius, so a few passes land near the
    optimum. Each pass builds a program; how many pay off depends on how fast the
    formulation's own iterations are. Returns the last successful solve (or the failed first
    one) and its model.

    The program is the sparse QP (:class:`~rgocp.ocp.qp.QPRGOCP`, with Clarabel when
    ``solver`` is "CLARABEL", else PIQP) where the problem is one (box controls, no obstacles,
    a sampled or facet containment): a few ms to build, and no cvxpy import (0.5 s or more) on
    the nonlinear path; :class:`~rgocp.ocp.convex.ConvexRGOCP` in ``solver`` otherwise.
    """
    u = np.zeros((p.N, p.dynamics.n_control))
    first, model, attempt = None, None, None
    for _ in range(passes):
        trial = linearize_dynamics(p, u)
        program = _program(p, solver, trial)
        program.diagnose = False  # the SCP diagnoses an infeasible start itself, on this model
        attempt = program.solve()
        if not attempt.success:
            if first is None:
                model = trial
            break
        first, model = attempt, trial
        step = float(np.max(np.abs(attempt.u_nominal - u)))
        u = attempt.u_nominal
        if step <= 1e-6 * p.u_max:
            break
    return (first if first is not None else attempt), model


def _program(p: RGOCP, solver: str, model: tuple) -> QPRGOCP | ConvexRGOCP:
    """The convex program of ``p`` on the affine ``model``: the QP where it is one."""
    if FAMILIES["qp"].supports(p, affine_model=True) is None:
        return QPRGOCP(p, "qp:clarabel" if solver == "CLARABEL" else "qp:piqp", model=model)
    from .convex import ConvexRGOCP  # cvxpy, on use

    return ConvexRGOCP(p, solver, model=model)
