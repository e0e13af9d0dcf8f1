"""Linear time-invariant systems ``x' = A x + B u`` with exact zero-order-hold discretisation.

Under a control held constant over each interval of length ``dt``,

.. math:: x_{k+1} = A_d x_k + B_d u_k, \\qquad
          \\begin{bmatrix} A_d & B_d \\\\ 0 & I \\end{bmatrix}
          = \\exp\\Big( \\begin{bmatrix} A & B \\\\ 0 & 0 \\end{bmatrix} dt \\Big),

so ``x_k = A_d^k x_0 + sum_{i<k} A_d^{k-1-i} B_d u_i``. A constant control offset ``s`` held over
the whole horizon moves ``x_k`` by ``G_k s`` with ``G_k = sum_{i<k} A_d^i B_d``
(:meth:`LinearDynamics.input_to_state`), which the problem layer uses for the dual-norm bounds
``max_{|s| <= 1} c.(x_nom + R_d G s) = c.x_nom + R_d |G^T c|``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.linalg import expm

from ..checks import as_finite_array, as_positive_float, as_positive_int
from ..errors import InvalidInputError
from .nonlinear import Dynamics

__all__ = ["HCW", "DoubleIntegrator", "LinearDynamics", "offset_response", "step_responses"]


class LinearDynamics(Dynamics):
    """A linear system ``x' = A x + B u``, discretised exactly under zero-order hold.

    It is a :class:`~rgocp.dynamics.Dynamics` whose :meth:`rollout` and
    :meth:`linearize_rollout` use the exact discrete matrices instead of RK4.

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix, 1/s.
    B : array_like, shape (n, m)
        Input matrix.
    position_indices, velocity_indices : sequence of int, optional
        Which states are positions and which are velocities.
    """

    is_linear = True

    def __init__(
        self,
        A: object,
        B: object,
        *,
        position_indices: object = None,
        velocity_indices: object = None,
    ) -> None:
        A = as_finite_array(A, "A", (None, None))
        if A.shape[0] != A.shape[1] or A.shape[0] == 0:
            raise InvalidInputError(f"Expected `A` to be a non-empty square matrix, got {A.shape}.")
        B = as_finite_array(B, "B", (A.shape[0], None))
        if B.shape[1] == 0:
            raise InvalidInputError(f"Expected `B` to have at least one column, got {B.shape}.")
        self._A = A.copy()
        self._B = B.copy()
        self._cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        super().__init__(
            self._linear_field,
            A.shape[0],
            B.shape[1],
            self._linear_jacobian,
            vectorized=True,
            position_indices=position_indices,
            velocity_indices=velocity_indices,
        )

    @property
    def A(self) -> np.ndarray:
        """Continuous-time state matrix, shape (n, n)."""
        return self._A.copy()

    @property
    def B(self) -> np.ndarray:
        """Continuous-time input matrix, shape (n, m)."""
        return self._B.copy()

    def discretize(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact zero-order-hold matrices ``(A_d (n, n), B_d (n, m))`` for an interval ``dt``, s."""
        dt = as_positive_float(dt, "dt")
        if dt not in self._cache:
            Ad, Bd = self._discretize(dt)
            Ad.setflags(write=False)
            Bd.setflags(write=False)
            self._cache[dt] = (Ad, Bd)
        Ad, Bd = self._cache[dt]
        return Ad.copy(), Bd.copy()

    def _discretize(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        n, m = self.n_state, self.n_control
        block = np.zeros((n + m, n + m))
        block[:n, :n] = self._A
        block[:n, n:] = self._B
        E = expm(block * dt)
        return E[:n, :n], E[:n, n:]

    def input_to_state(self, N: int, dt: float) -> np.ndarray:
        """Response matrices of a constant control offset held over the horizon.

        Parameters
        ----------
        N : int
            Number of control intervals, >= 1.
        dt : float
            Control interval, seconds.

        Returns
        -------
        numpy.ndarray, shape (N+1, n, m)
            ``G[k] = sum_{i<k} A_d^i B_d``, so that adding ``s`` to every control moves ``x_k``
            by ``G[k] s``; ``G[0] = 0``.
        """
        N = as_positive_int(N, "N")
        Ad, Bd = self.discretize(dt)
        return offset_response(
            np.broadcast_to(Ad, (N, *Ad.shape)), np.broadcast_to(Bd, (N, *Bd.shape))
        )

    def _rollout(self, x0: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        Ad, Bd = self.discretize(dt)
        M, N = u.shape[:2]
        X = np.empty((M, N + 1, self.n_state))
        X[:, 0] = x0
        drive = u @ Bd.T  # (M, N, n)
        for k in range(N):
            X[:, k + 1] = X[:, k] @ Ad.T + drive[:, k]
        return X

    def _linearize(self, x0: np.ndarray, u: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        Ad, Bd = self.discretize(dt)
        M, N = u.shape[:2]
        n, m = self.n_state, self.n_control
        impulse = np.empty((N, n, m))  # A_d^i B_d
        impulse[0] = Bd
        for i in range(1, N):
            impulse[i] = Ad @ impulse[i - 1]
        D = np.zeros((N + 1, N, n, m))
        k, j = np.tril_indices(N + 1, -1)
        D[k, j] = impulse[k - 1 - j]
        D = np.broadcast_to(D.transpose(0, 2, 1, 3), (M, N + 1, n, N, m)).copy()
        return self._rollout(x0, u, dt), D

    def _step(self, x: np.ndarray, u: np.ndarray, dt: float) -> tuple[np.ndarray, ...]:
        Ad, Bd = self.discretize(dt)
        count = x.shape[0]
        return (
            x @ Ad.T + u @ Bd.T,
            np.broadcast_to(Ad, (count, *Ad.shape)).copy(),
            np.broadcast_to(Bd, (count, *Bd.shape)).copy(),
        )

    def _linear_field(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return x @ self._A.T + u @ self._B.T

    def held_field(self, u: object) -> Callable[[float, np.ndarray], np.ndarray]:
        """:meth:`Dynamics.held_field` with ``B u`` formed once: ``x A^T + (u B^T)``.

        The same operations in the same order as :meth:`field` (``x @ A.T + u @ B.T``), so the
        same values to the last bit, with the held term computed once per interval instead of
        at every evaluation. No finiteness check per call: ``A``, ``B`` (checked at
        construction) and ``u`` (checked here) are finite, so ``f`` is finite at every finite
        state; a state that overflows makes ``solve_ivp`` fail, which its caller sees in its
        status.
        """
        u = as_finite_array(u, "u", (None, self._m))
        drive, A_T = u @ self._B.T, self._A.T
        shape = drive.shape

        def fun(_: float, y: np.ndarray) -> np.ndarray:
            return (y.reshape(shape) @ A_T + drive).reshape(-1)

        return fun

    def _linear_jacobian(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        B = x.shape[0]
        return (
            np.broadcast_to(self._A, (B, *self._A.shape)),
            np.broadcast_to(self._B, (B, *self._B.shape)),
        )


class DoubleIntegrator(LinearDynamics):
    """A point mass pushed by a force: ``p'' = u / mass``.

    State ``[position (dim), velocity (dim)]`` in m and m/s; control the force, N.

    Parameters
    ----------
    mass : float
        Mass, kg, > 0.
    dim : int, optional
        Number of spatial dimensions.
    """

    def __init__(self, mass: float, dim: int = 3) -> None:
        self._mass = as_positive_float(mass, "mass")
        dim = self._dim = as_positive_int(dim, "dim")
        eye, zero = np.eye(dim), np.zeros((dim, dim))
        super().__init__(
            np.block([[zero, eye], [zero, zero]]),
            np.vstack([zero, eye / self._mass]),
            position_indices=np.arange(dim),
            velocity_indices=np.arange(dim, 2 * dim),
        )

    @property
    def mass(self) -> float:
        """Mass, kg."""
        return self._mass

    @property
    def dim(self) -> int:
        """Number of spatial dimensions."""
        return self._dim

    def _discretize(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        eye, zero = np.eye(self._dim), np.zeros((self._dim, self._dim))
        Ad = np.block([[eye, dt * eye], [zero, eye]])
        Bd = np.vstack([dt**2 / (2 * self._mass) * eye, dt / self._mass * eye])
        return Ad, Bd


class HCW(LinearDynamics):
    """Hill-Clohessy-Wiltshire relative motion about a circular orbit.

    Local frame: x radial (outward), y along-track, z cross-track. State
    ``[x, y, z, x', y', z']`` in m and m/s, control the force, N:

    .. math:: \\ddot x = 3 n^2 x + 2 n \\dot y + u_x / m, \\quad
              \\ddot y = -2 n \\dot x + u_y / m, \\quad
              \\ddot z = -n^2 z + u_z / m.

    Parameters
    ----------
    mean_motion : float
        Mean motion ``n`` of the reference orbit, rad/s, > 0.
    mass : float, optional
        Mass of the controlled spacecraft, kg, > 0.
    """

    def __init__(self, mean_motion: float, mass: float = 1.0) -> None:
        n = self._mean_motion = as_positive_float(mean_motion, "mean_motion")
        self._mass = as_positive_float(mass, "mass")
        A = np.zeros((6, 6))
        A[:3, 3:] = np.eye(3)
        A[3, 0] = 3 * n**2
        A[3, 4] = 2 * n
        A[4, 3] = -2 * n
        A[5, 2] = -(n**2)
        B = np.vstack([np.zeros((3, 3)), np.eye(3) / self._mass])
        super().__init__(A, B, position_indices=np.arange(3), velocity_indices=np.arange(3, 6))

    @property
    def mean_motion(self) -> float:
        """Mean motion of the reference orbit, rad/s."""
        return self._mean_motion

    @property
    def mass(self) -> float:
        """Mass, kg."""
        return self._mass


def offset_response(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``G_{k+1} = A_k G_k + B_k``, ``G_0 = 0``: states moved by a control offset held throughout.

    Parameters
    ----------
    A : ndarray, shape (..., N, n, n)
    B : ndarray, shape (..., N, n, m)
        One model, or a batch of them (leading axes).

    Returns
    -------
    ndarray, shape (..., N+1, n, m)
    """
    *batch, N, n, m = B.shape
    G = np.zeros((*batch, N + 1, n, m))
    for k in range(N):
        G[..., k + 1, :, :] = A[..., k, :, :] @ G[..., k, :, :] + B[..., k, :, :]
    return G


def step_powers(A: np.ndarray, B: np.ndarray) -> np.ndarray | None:
    """``A^i B`` for ``i < N``, shape (N, n, m), when every step has the same model; else None."""
    if not (np.all(A == A[0]) and np.all(B == B[0])):
        return None
    P = np.empty(B.shape)
    P[0] = B[0]
    for i in range(1, len(P)):
        P[i] = A[0] @ P[i - 1]
    return P


def step_responses(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``H[k, j] = A_{k-1} ... A_{j+1} B_j`` for ``j < k`` (zero otherwise).

    The state at step ``k`` moves by ``sum_j H[k, j] s_j`` when the control at step ``j`` is
    offset by ``s_j``; :func:`offset_response` is ``H.sum(axis=1)`` (one offset for all steps).

    Parameters
    ----------
    A : ndarray, shape (N, n, n)
    B : ndarray, shape (N, n, m)

    Returns
    -------
    ndarray, shape (N+1, N, n, m)
    """
    N, n, m = B.shape
    P = step_powers(A, B) if N > 0 else None
    if P is not None:
        # Time-invariant: H[k, j] = A^(k-j-1) B depends on k - j only, so N products suffice.
        powers = np.concatenate([np.zeros((1, n, m)), P])  # powers[0] = 0 pads j >= k
        lag = np.arange(N + 1)[:, None] - np.arange(N)[None, :]
        return powers[np.clip(lag, 0, None)]
    H = np.zeros((N + 1, N, n, m))
    for k in range(N):
        H[k + 1, :k] = A[k] @ H[k, :k]
        H[k + 1, k] = B[k]
    return H
