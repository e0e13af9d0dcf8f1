"""Convex-combination coefficients."""

from __future__ import annotations

import numpy as np

__all__ = ["normalise_rows"]


def normalise_rows(coefficients: np.ndarray) -> np.ndarray:
    """Rows scaled to sum 1 (``Lambda`` from ``mu`` or from a solver's rounding); uniform if 0."""
    c = np.clip(coefficients, 0.0, None)
    sums = c.sum(axis=1, keepdims=True)
    return np.where(sums > 0, c / np.where(sums > 0, sums, 1.0), 1.0 / c.shape[1])
