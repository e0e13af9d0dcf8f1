"""Input validation shared by every layer.

Each function takes the argument's name so that the message says which argument was wrong, what
was expected and what came, in the style of scipy's "Expected `quat` to have shape (..., 4), got
(3,)."
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .errors import InvalidInputError

__all__ = [
    "as_choice",
    "as_finite_array",
    "as_index",
    "as_positive_float",
    "as_positive_int",
    "as_vector",
    "checked_replace",
]


def as_finite_array(
    value: object, name: str, shape: Sequence[int | None] | None = None, *, batched: bool = False
) -> np.ndarray:
    """Convert ``value`` to a finite float array and check its shape.

    Parameters
    ----------
    value : array_like
        The argument as given.
    name : str
        Its name, used in the error message.
    shape : sequence of int or None, optional
        Expected trailing shape; ``None`` entries match any size.
    batched : bool, optional
        Whether any number of leading axes may precede ``shape``.

    Returns
    -------
    numpy.ndarray
        A float64 array (a copy only where conversion needs one).

    Raises
    ------
    InvalidInputError
        When the value is not numeric, has the wrong shape, or holds NaN or infinity.
    """
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(
            f"Expected `{name}` to be a numeric array, got {type(value).__name__}."
        ) from exc
    if shape is not None:
        expected = tuple(shape)
        rank_ok = array.ndim >= len(expected) if batched else array.ndim == len(expected)
        trailing = array.shape[array.ndim - len(expected) :] if rank_ok else ()
        sizes_ok = rank_ok and all(
            e is None or e == t for e, t in zip(expected, trailing, strict=True)
        )
        if not (rank_ok and sizes_ok):
            text = ", ".join("n" if e is None else str(e) for e in expected)
            if len(expected) == 1:
                text += ","
            lead = "..., " if batched else ""
            raise InvalidInputError(
                f"Expected `{name}` to have shape ({lead}{text}), got {array.shape}."
            )
    if not np.isfinite(array).all():  # the method: half the cost of np.all on small arrays
        raise InvalidInputError(f"Expected `{name}` to be finite, got NaN or infinity.")
    return array


def as_vector(value: object, name: str, size: int | None = None) -> np.ndarray:
    """Convert ``value`` to a finite 1-D float array, of length ``size`` if given."""
    return as_finite_array(value, name, (size,))


def as_positive_float(value: object, name: str, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a finite float that is positive (or non-negative with ``allow_zero``)."""
    if isinstance(value, bool) or np.ndim(value) != 0:
        raise InvalidInputError(f"Expected `{name}` to be a number, got {value!r}.")
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"Expected `{name}` to be a number, got {value!r}.") from exc
    bad = not np.isfinite(number) or number < 0 or (number == 0 and not allow_zero)
    if bad:
        expected = "a finite number >= 0" if allow_zero else "a finite number > 0"
        raise InvalidInputError(f"Expected `{name}` to be {expected}, got {value!r}.")
    return number


def as_positive_int(value: object, name: str, minimum: int = 1) -> int:
    """Return ``value`` as an int that is at least ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InvalidInputError(f"Expected `{name}` to be an integer >= {minimum}, got {value!r}.")
    if value < minimum:
        raise InvalidInputError(f"Expected `{name}` to be an integer >= {minimum}, got {value!r}.")
    return int(value)


def as_index(value: object, name: str, length: int) -> int:
    """Return ``value`` as an index into a sequence of ``length`` items (negative from the end).

    Raises :class:`~rgocp.errors.InvalidInputError` naming ``name`` for a non-integer or an index
    outside ``[-length, length)``, instead of numpy's bare ``IndexError``.
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InvalidInputError(f"Expected `{name}` to be an integer index, got {value!r}.")
    if not -length <= value < length:
        raise InvalidInputError(
            f"Expected `{name}` to be an index in [{-length}, {length}), got {value}."
        )
    return int(value)


def as_choice(value: object, name: str, choices: Sequence[str]) -> str:
    """Return ``value`` if it is one of ``choices``; the message lists them all."""
    if value not in choices:
        quoted = [repr(c) for c in choices]
        listed = ", ".join(quoted[:-1]) + " or " + quoted[-1]
        raise InvalidInputError(f"Expected `{name}` to be {listed}, got {value!r}.")
    return value


def checked_replace(
    instance: Any, changes: Mapping[str, Any], what: str, extra: tuple = (), note: str = ""
) -> Any:
    """``dataclasses.replace(instance, **changes)``; a name that is not a field (nor in
    ``extra``) raises :class:`~rgocp.errors.InvalidInputError` naming ``what``, the closest
    field, all of them and ``note``."""
    names = [f.name for f in dataclasses.fields(instance)] + list(extra)
    for key in changes:
        if key not in names:
            close = difflib.get_close_matches(str(key), names, n=1)
            hint = f"; did you mean `{close[0]}`?" if close else ""
            raise InvalidInputError(
                f"Unknown {what} `{key}`{hint} Valid: {', '.join(names)}{note}."
            )
    return dataclasses.replace(instance, **changes)
