"""Pure geometry on numpy and scipy: SO(3) maps, covers, means, convex sets, enclosures."""

from . import so3

__all__ = ["so3"]
