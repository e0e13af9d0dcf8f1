"""System models: torque-free rigid-body attitude, linear systems with exact ZOH, user callables.

Every controlled model is a :class:`Dynamics` with ``rollout`` and ``linearize_rollout``;
:class:`LinearDynamics` and its subclasses compute both exactly and set ``is_linear``.
"""

from .derivative_bounds import DerivativeBounds
from .drag import QuadraticDrag
from .linear import HCW, DoubleIntegrator, LinearDynamics, offset_response, step_responses
from .nonlinear import FD_STEP, Dynamics
from .rigid_body import RigidBody

__all__ = [
    "FD_STEP",
    "HCW",
    "DerivativeBounds",
    "DoubleIntegrator",
    "Dynamics",
    "LinearDynamics",
    "QuadraticDrag",
    "RigidBody",
    "offset_response",
    "step_responses",
]
