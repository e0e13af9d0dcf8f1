"""Exceptions of rgocp.

Every error the library raises on purpose derives from :class:`RGOCPError`, so a caller can catch
them all at once; each subclass also derives from the built-in exception it refines, so code that
already catches ``ValueError`` keeps working.

Malformed input raises. An infeasible or unconverged problem does not: it comes back as a result
whose status and reason say what happened.
"""

from __future__ import annotations

__all__ = ["InvalidInputError", "RGOCPError", "SolverError", "SolverNotAvailableError"]


class RGOCPError(Exception):
    """Base class of every error raised by rgocp."""


class InvalidInputError(RGOCPError, ValueError):
    """An argument has the wrong shape, type, value or range."""


class SolverNotAvailableError(RGOCPError, ImportError):
    """A requested solver or optional dependency is not installed."""


class SolverError(RGOCPError, RuntimeError):
    """A backend failed in a way that cannot be reported as a status."""
