r"""Constraint violations of an answer of the convex RG-OCP, recomputed from ``(u, R, mu)`` alone.

The benchmark grades every backend's raw point with :func:`residuals` (what decides
``certified`` is the gate, :mod:`~rgocp.ocp.assemble`, which takes ``(u, R)`` alone; this also
grades what else the solver returned, ``mu`` and its states). It trusts no solver: the nominal
trajectory is rolled out again from ``x0`` by the exact discretisation, and each limit's worst
case over the whole control set is the dual-norm bound (the same evaluator as the
certificate's, :func:`~rgocp.ocp.certificate.limit_excess`, reported here in each limit's
units), so a solver that reports success with a wrong answer is caught here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dynamics import LinearDynamics
from ..errors import InvalidInputError
from .assemble import Certifier
from .certificate import limit_excess, roll_out
from .problem import RGOCP

__all__ = ["RESIDUAL_TOL", "Residuals", "residuals"]

#: Largest violation, in each constraint's units (N, m/s, m), of an answer reported as solved.
#: The interior-point backends and OSQP at the registry's settings stay below 1e-7 on the paper
#: problem; SCS at 1e-3 misses a target vertex of `paper_prism` by about 7e-4 m (3e-5 m at 1e-4).
RESIDUAL_TOL = 1e-6


@dataclass(frozen=True)
class Residuals:
    """Constraint violations of an answer, recomputed from ``(u, R, mu)``.

    Attributes
    ----------
    items : dict of str to float
        Largest violation (>= 0) per constraint family, in the constraint's units (N for
        controls, m/s for velocities, m for positions): ``control``, ``velocity``, ``state``,
        ``endpoint``, ``containment`` (``|y_i - P x_N - sum_j mu_ij P G_N s_j|``), ``sum``
        (``|sum_j mu_ij - R|``), ``sign`` (negative ``mu`` or ``R``), ``obstacles``, and
        ``trajectory`` (the returned states against the rollout of ``u``) when states are given.
    """

    items: dict[str, float]

    @property
    def max(self) -> float:
        """The largest violation."""
        return max(self.items.values())

    @property
    def worst(self) -> str:
        """The family of the largest violation."""
        return max(self.items, key=self.items.__getitem__)


def residuals(
    problem: RGOCP,
    u: object,
    R: float,
    mu: object,
    x: object = None,
) -> Residuals:
    """Violations of every constraint of the convex RG-OCP (linear dynamics) at ``(u, R, mu)``.

    Independent of any solver's status and of the formulation it solved (see the module
    docstring). The containment is checked in its lifted form for the sampled form, whose
    ``mu`` (V, M) is ``R Lambda``, and by its exact re-check
    (:meth:`~rgocp.ocp.containment.Containment.check`, in units of ``R``) for the others,
    whose answers carry no ``mu`` (None). ``u`` is (N, m); ``x`` (N+1, n), optional, the
    solver's states, compared with the rollout (``trajectory``).
    """
    if not isinstance(problem, RGOCP) or not isinstance(problem.dynamics, LinearDynamics):
        raise InvalidInputError("Expected `problem` to be an RGOCP with LinearDynamics.")
    p = problem
    N, m = p.N, p.dynamics.n_control
    V, M = len(p.target_vertices), len(p.directions)
    u = np.asarray(u, dtype=float)
    sampled = p.containment == "sampled"
    mu = np.asarray(mu, dtype=float) if sampled else np.zeros((V, M))
    if u.shape != (N, m) or mu.shape != (V, M):
        raise InvalidInputError(
            f"Expected `u` of shape {(N, m)} and `mu` of shape {(V, M)}, got {u.shape} and "
            f"{mu.shape}."
        )
    R = float(R)
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(mu)) and np.isfinite(R)):
        return Residuals({"finite": float("inf")})
    structure = Certifier(p)
    traj = roll_out(*structure.model, p.x0, u)
    Rp = max(R, 0.0)
    out = dict.fromkeys(("control", "velocity", "state", "endpoint", "obstacles"), 0.0)
    for excess in limit_excess(p, u, traj, Rp, structure.response, p.nominal_endpoint):
        out[excess.family] = max(out[excess.family], excess.absolute, 0.0)
    pos = np.asarray(p.position_indices)
    if sampled:
        reach = p.directions @ structure.response.constant[N][pos].T
        out["containment"] = float(
            np.max(np.abs(p.target_vertices - traj[N, pos] - mu @ reach), initial=0.0)
        )
        out["sum"] = float(np.max(np.abs(mu.sum(axis=1) - R), initial=0.0))
    else:
        violation, _ = structure.target_rows.check(p.target, traj[N, pos], Rp)
        out["containment"] = max(violation, 0.0) * max(Rp, 1.0)
    out["sign"] = max(float(np.max(-mu, initial=0.0)), max(-R, 0.0))
    if x is not None:
        xs = np.asarray(x, dtype=float)
        out["trajectory"] = (
            float(np.max(np.abs(xs - traj))) if xs.shape == traj.shape else float("inf")
        )
    return Residuals(out)
