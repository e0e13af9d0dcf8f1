"""Trust region of the SCvx loop: its cvxpy form and the radius update.

The trust region bounds the step ``d = z - z_ref`` of the designated variables, in one of three
forms, each written once with Parameters for the reference and the radius so the subproblem stays
DPP:

- ``"inf"``: ``-r <= d <= r`` elementwise (linear, so a QP solver can take it);
- ``"2"``: ``||d||_2 <= r`` over the stacked variables (one second-order cone);
- ``"soft"``: ``trust_weight * ||d||_2^2 / r^2`` added to the objective, written as
  ``||s z - s z_ref||^2`` with ``s = sqrt(trust_weight) / r`` and ``s z_ref`` one Parameter, since
  a Parameter times an expression holding another Parameter is not DPP.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .settings import SCPSettings

if TYPE_CHECKING:  # cvxpy loads with the first cvxpy trust region, not with update_radius
    import cvxpy as cp

__all__ = ["RadiusUpdate", "TrustRegion", "update_radius"]


class TrustRegion:
    """The trust-region constraints or penalty on ``variables``, built once.

    Parameters
    ----------
    variables : sequence of cvxpy.Variable
        The trust-region variables.
    kind : {"inf", "2", "soft"}
        Form of the trust region.
    """

    def __init__(self, variables: Sequence[cp.Variable], kind: str) -> None:
        import cvxpy as cp

        self.variables = tuple(variables)
        self.kind = kind
        self.radius = cp.Parameter(nonneg=True, name="trust_radius")
        self.constraints: list[cp.Constraint] = []
        self.penalty: cp.Expression | float = 0.0
        self._reference = [
            cp.Parameter(v.shape, name=f"trust_ref_{v.name()}") for v in self.variables
        ]
        if kind == "inf":
            for v, ref in zip(self.variables, self._reference, strict=True):
                self.constraints += [v - ref <= self.radius, ref - v <= self.radius]
        elif kind == "2":
            steps = [
                cp.vec(v - ref, order="C")
                for v, ref in zip(self.variables, self._reference, strict=True)
            ]
            stacked = steps[0] if len(steps) == 1 else cp.hstack(steps)
            self.constraints.append(cp.norm(stacked, 2) <= self.radius)
        else:
            self._scale = cp.Parameter(nonneg=True, name="trust_scale")
            self.penalty = cp.sum(
                [
                    cp.sum_squares(self._scale * v - ref)
                    for v, ref in zip(self.variables, self._reference, strict=True)
                ]
            )

    def set(self, reference: Mapping[str, np.ndarray], radius: float, weight: float) -> None:
        """Centre the trust region on ``reference``, with radius ``radius`` and soft ``weight``."""
        self.radius.value = radius
        if self.kind == "soft":
            scale = np.sqrt(weight) / radius
            self._scale.value = scale
            for v, ref in zip(self.variables, self._reference, strict=True):
                ref.value = scale * reference[v.name()]
        else:
            for v, ref in zip(self.variables, self._reference, strict=True):
                ref.value = reference[v.name()]

    def step_norm(self, new: Mapping[str, np.ndarray], old: Mapping[str, np.ndarray]) -> float:
        """Norm of the step of the trust-region variables, in this trust region's norm."""
        steps = np.concatenate([(new[v.name()] - old[v.name()]).ravel() for v in self.variables])
        if steps.size == 0:
            return 0.0
        return float(np.max(np.abs(steps)) if self.kind == "inf" else np.linalg.norm(steps))


@dataclass(frozen=True)
class RadiusUpdate:
    """Outcome of the acceptance test: whether to take the step, and the next radius."""

    accepted: bool
    radius: float


def update_radius(ratio: float, radius: float, settings: SCPSettings) -> RadiusUpdate:
    """SCvx acceptance test on the ratio of actual to predicted improvement.

    Reject and shrink below ``rho0``; accept and shrink below ``rho1``; accept and keep below
    ``rho2``; accept and grow otherwise. The radius is clipped to ``[min_trust_radius,
    max_trust_radius]``.

    Parameters
    ----------
    ratio : float
        ``(J(z_ref) - J(z_new)) / (J(z_ref) - L(z_new))``.
    radius : float
        The radius the step was taken with.
    settings : SCPSettings
        Thresholds, factors and radius bounds.
    """
    s = settings
    if ratio < s.rho0:
        accepted, radius = False, radius / s.shrink
    elif ratio < s.rho1:
        accepted, radius = True, radius / s.shrink
    elif ratio < s.rho2:
        accepted = True
    else:
        accepted, radius = True, radius * s.grow
    return RadiusUpdate(accepted, float(np.clip(radius, s.min_trust_radius, s.max_trust_radius)))
