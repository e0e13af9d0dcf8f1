r"""A point mass with quadratic drag: ``p' = v``, ``v' = u / m - c |v| v``.

The chaser of the nonlinear scenario ``drag``. The model is a :class:`~rgocp.dynamics.Dynamics`
(RK4 under zero-order-hold controls) with the vector field and its Jacobian in closed form,
vectorised over a batch, so the rollouts of every sampled control and their Jacobians are one
numpy pass. It also states the closed-form derivative bounds that
:mod:`rgocp.reach.nonlinear_bounds` needs to certify reachability:

1. ``d(|v| v)/dv = M(v) = |v| I + v v^T / |v|`` (``M(0) = 0``). Its eigenvalues are ``|v|``
   (twice) and ``2 |v|``, so ``||M(v)||_2 = 2 |v|``: on speeds ``|v| <= V`` the field's velocity
   Jacobian ``-c M(v)`` has norm at most ``2 c V`` (:meth:`QuadraticDrag.jacobian_bound`).
2. ``M`` is Lipschitz with constant 2 in the operator norm. Where ``v != 0``, the derivative of
   ``M`` along a unit ``a`` with ``t = a . v / |v|`` is, on ``span{v, a}``, the symmetric matrix
   ``[[2t, s], [s, t]]`` (``s = sqrt(1 - t^2)``) and ``t I`` on its complement; its eigenvalues
   are ``(3t +- sqrt(4 - 3t^2)) / 2`` and ``t``, of modulus at most 2 (the maximum, at
   ``t = +-1``). ``M`` is continuous at 0, so along any segment it is absolutely continuous
   with derivative bounded by 2: ``||M(v) - M(w)|| <= 2 |v - w|``. Hence the velocity Jacobian
   of the field is Lipschitz with constant ``2 c`` (:meth:`QuadraticDrag.hessian_bound`),
   whatever the speed: the second derivative exists almost everywhere and is bounded by it.
3. The control enters linearly: ``df/du = [0; I / m]`` with norm ``1 / m``
   (:attr:`QuadraticDrag.control_gain`), and no second derivative involves the control.
"""

from __future__ import annotations

import numpy as np

from ..checks import as_positive_float, as_positive_int
from .nonlinear import Dynamics

__all__ = ["QuadraticDrag"]


class QuadraticDrag(Dynamics):
    """3-D (or ``dim``-D) point mass with quadratic drag, state ``[p, v]``, control a force.

    Parameters
    ----------
    mass : float
        Mass ``m``, kg.
    drag_coefficient : float
        ``c`` in ``v' = u / m - c |v| v``, 1/m.
    dim : int, optional
        Spatial dimension (3 by default).
    substeps : int, optional
        RK4 steps per control interval.
    """

    def __init__(
        self, mass: float, drag_coefficient: float, dim: int = 3, *, substeps: int = 4
    ) -> None:
        self._mass = as_positive_float(mass, "mass")
        self._drag = as_positive_float(drag_coefficient, "drag_coefficient", allow_zero=True)
        self._dim = as_positive_int(dim, "dim")
        d = self._dim
        super().__init__(
            self._field,
            2 * d,
            d,
            self._field_jacobian,
            substeps=substeps,
            vectorized=True,
            position_indices=list(range(d)),
            velocity_indices=list(range(d, 2 * d)),
        )

    @property
    def mass(self) -> float:
        """Mass, kg."""
        return self._mass

    @property
    def drag_coefficient(self) -> float:
        """``c``, 1/m."""
        return self._drag

    @property
    def dim(self) -> int:
        """Spatial dimension."""
        return self._dim

    @property
    def control_gain(self) -> float:
        """``||df/du||_2 = 1 / m``, (m/s^2)/N."""
        return 1.0 / self._mass

    def jacobian_bound(self, speed: float) -> float:
        """``||d v'/d v||_2 <= 2 c V`` on speeds ``|v| <= speed`` (step 1 above), 1/s."""
        return 2.0 * self._drag * float(speed)

    def hessian_bound(self) -> float:
        """Lipschitz constant ``2 c`` of ``d v'/d v`` in the operator norm (step 2), 1/m."""
        return 2.0 * self._drag

    def _field(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        d = self._dim
        v = x[:, d:]
        speed = np.linalg.norm(v, axis=1, keepdims=True)
        return np.concatenate([v, u / self._mass - self._drag * speed * v], axis=1)

    def _field_jacobian(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = self._dim
        batch = x.shape[0]
        v = x[:, d:]
        speed = np.linalg.norm(v, axis=1)
        safe = np.where(speed > 0, speed, 1.0)[:, None, None]
        outer = np.einsum("bi,bj->bij", v, v) / safe  # v v^T / |v|, 0 at v = 0
        Fx = np.zeros((batch, 2 * d, 2 * d))
        Fx[:, :d, d:] = np.eye(d)
        Fx[:, d:, d:] = -self._drag * (speed[:, None, None] * np.eye(d) + outer)
        Fu = np.zeros((batch, 2 * d, d))
        Fu[:, d:, :] = np.eye(d) / self._mass
        return Fx, Fu
