"""Telling a user what a long run is doing: log lines through :mod:`logging`, progress bars.

``verbose=True`` means the same on every solve path: one INFO line per iteration on a logger
under ``rgocp`` (``rgocp.ocp`` for a convex solve, ``rgocp.sequential`` for each SCP
iteration). :func:`verbose_logging` makes those lines visible for the duration of a call when
the application has not configured :mod:`logging` itself, and leaves everything as it was
afterwards.

Progress bars use tqdm, the optional extra ``progress`` (``pip install rgocp[progress]``);
without it :func:`progress_bar` returns the iterable unchanged and the caller's log lines are
the only report.
"""

from __future__ import annotations

import contextlib
import logging
import sys
from collections.abc import Iterator
from typing import Any

__all__ = ["bar_shown", "log_level", "progress_bar", "verbose_logging"]


def log_level(verbose: bool) -> int:
    """INFO when ``verbose``, else DEBUG (the lines exist, and a configured logger sees them)."""
    return logging.INFO if verbose else logging.DEBUG


@contextlib.contextmanager
def verbose_logging(verbose: bool) -> Iterator[None]:
    """Show rgocp's INFO lines on stderr inside the block, if ``verbose`` and nobody else does.

    When the application configured a handler (on ``rgocp`` or on the root logger) its
    configuration is respected and nothing is added.
    """
    root, ours = logging.getLogger(), logging.getLogger("rgocp")
    if not verbose or root.handlers or ours.handlers:
        yield
        return
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(name)s: %(message)s"))
    level = ours.level
    ours.addHandler(handler)
    ours.setLevel(logging.INFO)
    try:
        yield
    finally:
        ours.removeHandler(handler)
        ours.setLevel(level)


def bar_shown() -> bool:
    """Whether :func:`progress_bar` would draw: tqdm installed and stderr a terminal."""
    import importlib.util

    return importlib.util.find_spec("tqdm") is not None and sys.stderr.isatty()


class _Silent:
    """The part of tqdm's interface the callers use, doing nothing (no tqdm, or disabled)."""

    def update(self, n: int = 1) -> None:
        """Count ``n`` more steps."""

    def set_postfix_str(self, text: str) -> None:
        """Show ``text`` after the bar."""


@contextlib.contextmanager
def progress_bar(total: int, desc: str = "", enabled: bool = True) -> Iterator[Any]:
    """A tqdm bar of ``total`` steps on stderr (``update()``, ``set_postfix_str(text)``).

    Without tqdm, or with ``enabled=False``, an object with the same two methods that does
    nothing, so a caller never branches on it.
    """
    try:
        from tqdm.auto import tqdm
    except ImportError:
        tqdm = None
    if not enabled or tqdm is None:
        yield _Silent()
        return
    bar = tqdm(total=total, desc=desc, file=sys.stderr, leave=False)
    try:
        yield bar
    finally:
        bar.close()
