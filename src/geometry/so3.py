"""The rotation group SO(3): hat and vee, exponential and logarithm, geodesic distance.

Every function is batched over leading axes: rotation vectors have shape ``(..., 3)`` and rotation
matrices ``(..., 3, 3)``. Matrices are world-from-body. Wherever a rotation is taken, a
``scipy.spatial.transform.Rotation`` is accepted too.

The distance is the rotation angle of ``R1^T R2``, in radians, in ``[0, pi]``; it equals the
paper's ``||log(R1^T R2)||_F / sqrt(2)``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..checks import as_finite_array
from ..errors import InvalidInputError

__all__ = [
    "as_rotation_matrix",
    "distance",
    "exp",
    "hat",
    "log",
    "right_jacobian",
    "rotation_angle",
    "vee",
]

#: Largest deviation from orthonormality, ``max |R^T R - I|``, accepted for a rotation matrix.
ORTHONORMALITY_TOLERANCE = 1e-6

#: Beyond this angle the logarithm takes its axis from the symmetric part of R, because the
#: antisymmetric part, of size ``sin(angle)``, no longer determines it accurately.
_NEAR_PI = np.pi - 1e-2


def as_rotation_matrix(value: object, name: str = "R") -> np.ndarray:
    """Validate rotation matrices, or convert a scipy ``Rotation``.

    Parameters
    ----------
    value : array_like, shape (..., 3, 3), or scipy.spatial.transform.Rotation
        Rotation matrices.
    name : str, optional
        The argument's name for error messages.

    Returns
    -------
    numpy.ndarray, shape (..., 3, 3)

    Raises
    ------
    InvalidInputError
        On a wrong shape, a non-finite entry, a matrix that is not orthonormal to within
        :data:`ORTHONORMALITY_TOLERANCE`, or a reflection (determinant -1).
    """
    if isinstance(value, Rotation):
        return value.as_matrix()
    matrix = as_finite_array(value, name, (3, 3), batched=True)
    gram = np.swapaxes(matrix, -1, -2) @ matrix
    error = np.abs(gram - np.eye(3)).max(axis=(-2, -1), initial=0.0)
    worst = float(np.max(error, initial=0.0))
    if worst > ORTHONORMALITY_TOLERANCE:
        raise InvalidInputError(
            f"Expected `{name}` to be orthonormal (max |R^T R - I| <= "
            f"{ORTHONORMALITY_TOLERANCE:g}), got a deviation of {worst:.3g}."
        )
    if np.any(np.linalg.det(matrix) < 0):
        raise InvalidInputError(
            f"Expected `{name}` to be a rotation (determinant +1), got a reflection."
        )
    return matrix


def hat(w: object) -> np.ndarray:
    """Skew-symmetric matrix of a vector: ``hat(w) @ v == cross(w, v)``.

    Parameters
    ----------
    w : array_like, shape (..., 3)

    Returns
    -------
    numpy.ndarray, shape (..., 3, 3)
    """
    w = as_finite_array(w, "w", (3,), batched=True)
    return _hat(w)


def vee(W: object) -> np.ndarray:
    """Vector of a skew-symmetric matrix, the inverse of :func:`hat`.

    Only the antisymmetric part of ``W`` is used, so ``vee(W) == vee((W - W^T) / 2)``.

    Parameters
    ----------
    W : array_like, shape (..., 3, 3)

    Returns
    -------
    numpy.ndarray, shape (..., 3)
    """
    W = as_finite_array(W, "W", (3, 3), batched=True)
    return _vee(W)


def exp(w: object) -> np.ndarray:
    """Exponential map: the rotation by angle ``|w|`` (radians) about ``w / |w|``.

    Rodrigues' formula ``I + a hat(w) + b hat(w)^2`` with ``a = sin(t)/t`` and
    ``b = (1 - cos t)/t^2 = sinc(t/2)^2 / 2``, written with ``numpy.sinc`` so that it is accurate
    at every angle, zero included.

    Parameters
    ----------
    w : array_like, shape (..., 3)
        Rotation vectors, radians.

    Returns
    -------
    numpy.ndarray, shape (..., 3, 3)
    """
    w = as_finite_array(w, "w", (3,), batched=True)
    return _exp(w)


def right_jacobian(w: object) -> np.ndarray:
    """Right Jacobian ``J_r(w) = int_0^1 exp(-s hat(w)) ds`` of the exponential map.

    ``exp(hat(w + e)) = exp(hat w) exp(hat(J_r(w) e)) + O(|e|^2)``; the left Jacobian is
    ``J_l(w) = J_r(-w) = J_r(w)^T``. ``I - b hat(w) + c hat(w)^2`` with ``b = (1 - cos t)/t^2``
    and ``c = (t - sin t)/t^3``, their series below 1e-4 rad, where the closed forms cancel.

    Parameters
    ----------
    w : array_like, shape (..., 3)
        Rotation vectors, radians.

    Returns
    -------
    numpy.ndarray, shape (..., 3, 3)
    """
    w = as_finite_array(w, "w", (3,), batched=True)
    t = np.linalg.norm(w, axis=-1)[..., None, None]
    small = t < 1e-4
    ts = np.where(small, 1.0, t)
    b = np.where(small, 0.5 - t**2 / 24.0, (1.0 - np.cos(ts)) / ts**2)
    c = np.where(small, 1.0 / 6.0 - t**2 / 120.0, (ts - np.sin(ts)) / ts**3)
    W = _hat(w)
    return np.eye(3) - b * W + c * (W @ W)


def log(R: object) -> np.ndarray:
    """Logarithm map: the rotation vector of angle in ``[0, pi]`` whose exponential is ``R``.

    Accurate to about 1e-15 near the identity and near angle pi: the angle comes from ``atan2``
    of the antisymmetric part and the trace, and close to pi the axis comes from the symmetric
    part, whose column of largest diagonal entry is parallel to it. At angle exactly pi both
    ``w`` and ``-w`` are logarithms; the one returned is deterministic.

    Parameters
    ----------
    R : array_like, shape (..., 3, 3), or scipy.spatial.transform.Rotation

    Returns
    -------
    numpy.ndarray, shape (..., 3)
        Rotation vectors, radians.
    """
    return _log(as_rotation_matrix(R, "R"))


def rotation_angle(R: object) -> np.ndarray:
    """Rotation angle of ``R`` in ``[0, pi]``, radians; shape ``(...)``."""
    return _angle(as_rotation_matrix(R, "R"))


def distance(R1: object, R2: object) -> np.ndarray:
    """Geodesic distance on SO(3): the rotation angle of ``R1^T R2``, radians.

    Parameters
    ----------
    R1, R2 : array_like, shape (..., 3, 3), or scipy.spatial.transform.Rotation
        Broadcast against each other over the leading axes.

    Returns
    -------
    numpy.ndarray, shape (...)
        Values in ``[0, pi]``.
    """
    A = as_rotation_matrix(R1, "R1")
    B = as_rotation_matrix(R2, "R2")
    return _angle(np.swapaxes(A, -1, -2) @ B)


# Unchecked kernels, for callers inside rgocp that have already validated their input.


def _hat(w: np.ndarray) -> np.ndarray:
    W = np.zeros((*w.shape[:-1], 3, 3))
    W[..., 0, 1] = -w[..., 2]
    W[..., 0, 2] = w[..., 1]
    W[..., 1, 0] = w[..., 2]
    W[..., 1, 2] = -w[..., 0]
    W[..., 2, 0] = -w[..., 1]
    W[..., 2, 1] = w[..., 0]
    return W


def _vee(W: np.ndarray) -> np.ndarray:
    return 0.5 * np.stack(
        [W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]],
        axis=-1,
    )


def _exp(w: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(w, axis=-1)
    a = np.sinc(angle / np.pi)[..., None, None]
    b = 0.5 * np.sinc(angle / (2 * np.pi))[..., None, None] ** 2
    W = _hat(w)
    return np.eye(3) + a * W + b * (W @ W)


def _angle(R: np.ndarray) -> np.ndarray:
    sin_axis = _vee(R)  # sin(angle) * axis
    cos_angle = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(np.linalg.norm(sin_axis, axis=-1), cos_angle)


def _log(R: np.ndarray) -> np.ndarray:
    sin_axis = _vee(R)
    sin_angle = np.linalg.norm(sin_axis, axis=-1)
    cos_angle = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    angle = np.arctan2(sin_angle, cos_angle)
    # Away from pi: w = angle / sin(angle) * sin_axis, with 1/sinc accurate down to angle 0.
    with np.errstate(divide="ignore", invalid="ignore"):  # angle pi is replaced below
        w = sin_axis / np.sinc(angle / np.pi)[..., None]
    near_pi = angle > _NEAR_PI
    if np.any(near_pi):
        w[near_pi] = _log_near_pi(R[near_pi], sin_axis[near_pi], angle[near_pi])
    return w


def _log_near_pi(R: np.ndarray, sin_axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    # (R + R^T)/2 - cos(angle) I = (1 - cos(angle)) axis axis^T: its column with the largest
    # diagonal entry is the best-conditioned multiple of the axis.
    cos_angle = np.cos(angle)
    S = 0.5 * (R + np.swapaxes(R, -1, -2)) - cos_angle[:, None, None] * np.eye(3)
    column = np.argmax(np.diagonal(S, axis1=-2, axis2=-1), axis=-1)
    axis = S[np.arange(len(R)), :, column]
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    # The antisymmetric part fixes the sign while sin(angle) is resolvable.
    flip = np.einsum("ij,ij->i", axis, sin_axis) < 0
    axis[flip] *= -1
    return angle[:, None] * axis
