"""User-given bounds of a model's vector field and its derivatives on a state box.

The data of :func:`rgocp.reach.nonlinear_bounds.general_bound`, which turns them into the
certified second-order constants of the SCP's Brouwer certificate. They belong to the model
(:class:`~rgocp.dynamics.Dynamics` takes them as ``derivative_bounds``), hence this module.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..checks import as_positive_float
from ..errors import InvalidInputError

__all__ = ["DerivativeBounds"]


def _box_side(value: object, name: str, impossible: float) -> np.ndarray:
    """A side of the state box: a 1-D float array without NaN or the value no state can meet."""
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(
            f"Expected `{name}` to be a 1-D array of numbers (state units), got {value!r}."
        ) from exc
    if array.ndim != 1 or array.size == 0 or np.any(np.isnan(array)):
        raise InvalidInputError(
            f"Expected `{name}` to be a non-empty 1-D array without NaN (shape (n,)), got "
            f"shape {array.shape}{' with NaN' if np.any(np.isnan(array)) else ''}."
        )
    if np.any(array == impossible):
        raise InvalidInputError(
            f"Expected `{name}` to hold no {impossible} (no state could meet it), got "
            f"{array.tolist()}."
        )
    array.setflags(write=False)
    return array


@dataclass(frozen=True, kw_only=True)
class DerivativeBounds:
    r"""User-given bounds of ``f`` and its derivatives on a state box, for :func:`general_bound`.

    Every constant must hold at every state ``lower <= x <= upper`` and every control ``u`` of
    the problem's admissible set (``|u_i| <= u_max`` for a box control set, ``|u|_2 <= u_max``
    for a ball); norms are 2-norms and the induced operator norms. The certificate built on
    them is only as good as they are: too small a constant gives a wrong certificate.

    Parameters
    ----------
    lower, upper : array_like, shape (n,)
        The state box, state units; ``-inf`` / ``inf`` entries leave a side open.
    field : float
        ``F >= |f(x, u)|_2`` (state units per second). It may be infinite only when the box is
        the whole space (every side open): it sizes the margin that keeps the RK4 stage points
        inside a bounded box (:func:`general_bound`, step 6).
    state_jacobian : float
        ``L_x >= ||df/dx (x, u)||_2``, 1/s.
    control_jacobian : float
        ``L_u >= ||df/du (x, u)||_2`` (state units per second per control unit).
    state_hessian, mixed_hessian, control_hessian : float
        ``H_xx``, ``H_xu``, ``H_uu``: bounds of the second derivatives as bilinear forms,

        .. math:: |f_{xx}[a, b]| \le H_{xx} |a| |b|, \quad |f_{xu}[a, e]| \le H_{xu} |a| |e|,
                  \quad |f_{uu}[e, e']| \le H_{uu} |e| |e'|.

        Where ``f`` is only C^{1,1}, Lipschitz constants of the first derivatives instead:
        ``||f_x(x, u) - f_x(x', u')|| <= H_xx |x - x'| + H_xu |u - u'|`` and
        ``||f_u(x, u) - f_u(x', u')|| <= H_xu |x - x'| + H_uu |u - u'|``.

    Raises
    ------
    InvalidInputError
        When a side of the box is not a 1-D array of matching length without NaN, holds the
        value no state meets (``lower = +inf``, ``upper = -inf``), or ``lower >= upper``
        somewhere; when a constant is negative, NaN or infinite (``field`` excepted as above).
    """

    lower: np.ndarray
    upper: np.ndarray
    field: float
    state_jacobian: float
    control_jacobian: float
    state_hessian: float
    mixed_hessian: float
    control_hessian: float

    def __post_init__(self) -> None:
        put = object.__setattr__
        lower = _box_side(self.lower, "lower", np.inf)
        upper = _box_side(self.upper, "upper", -np.inf)
        if lower.shape != upper.shape:
            raise InvalidInputError(
                f"Expected `lower` and `upper` of the same shape (n,), got {lower.shape} and "
                f"{upper.shape}."
            )
        if np.any(lower >= upper):
            bad = int(np.flatnonzero(lower >= upper)[0])
            raise InvalidInputError(
                f"Expected `lower` < `upper` componentwise, got {lower[bad]} >= {upper[bad]} "
                f"at state {bad}."
            )
        put(self, "lower", lower)
        put(self, "upper", upper)
        bounded = bool(np.any(np.isfinite(lower)) or np.any(np.isfinite(upper)))
        put(self, "field", _field_bound(self.field, bounded))
        for name in (
            "state_jacobian",
            "control_jacobian",
            "state_hessian",
            "mixed_hessian",
            "control_hessian",
        ):
            put(self, name, as_positive_float(getattr(self, name), name, allow_zero=True))

    @property
    def n_state(self) -> int:
        """Size ``n`` of the state box."""
        return int(self.lower.size)


def _field_bound(value: object, bounded: bool) -> float:
    """``F``: a number >= 0, infinite only when no side of the box is finite."""
    if not bounded and not isinstance(value, bool) and np.ndim(value) == 0:
        try:
            if float(value) == np.inf:  # type: ignore[arg-type]
                return np.inf
        except (TypeError, ValueError):
            pass
    try:
        return as_positive_float(value, "field", allow_zero=True)
    except InvalidInputError as exc:
        raise InvalidInputError(
            f"Expected `field` to be a finite number >= 0 (a bound of |f|_2 on the box, "
            f"infinite only when every side of the box is open), got {value!r}."
        ) from exc
