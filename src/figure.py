"""The one way rgocp makes and writes a matplotlib figure.

Figures are :class:`matplotlib.figure.Figure` objects drawn without pyplot: the library never
switches the user's backend (no ``matplotlib.use``) nor registers figures with pyplot's state,
and writing a PNG needs only the Agg canvas that ``savefig`` picks for the file type. Every
figure uses the constrained layout, so that titles, labels and outside legends get room.

matplotlib is optional (``pip install rgocp[plot]``): :func:`new_figure` raises
:class:`~rgocp.errors.SolverNotAvailableError` without it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .errors import SolverNotAvailableError

__all__ = ["DPI", "new_figure", "save_figure"]

#: Resolution of the written PNGs, dots per inch. The figures are sized in inches for a page
#: (about 7 to 10 in wide), so 150 dpi prints sharply without megapixel files.
DPI = 150


def new_figure(figsize: tuple[float, float], **kwargs: Any) -> Any:
    """A :class:`matplotlib.figure.Figure` of ``figsize`` inches with the constrained layout.

    Parameters
    ----------
    figsize : (float, float)
        Width and height, in.
    **kwargs
        Passed on to :class:`~matplotlib.figure.Figure`.

    Returns
    -------
    matplotlib.figure.Figure
    """
    try:
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise SolverNotAvailableError(
            "Figures need matplotlib, which is not installed: pip install rgocp[plot]."
        ) from exc
    kwargs.setdefault("layout", "constrained")
    return Figure(figsize=figsize, **kwargs)


def save_figure(fig: Any, path: str | Path, dpi: int = DPI) -> Path:
    """Write ``fig`` as a PNG at ``path`` (``dpi`` dots per inch) and return the path.

    zlib level 3 instead of 6: half the encoding time for a file no larger (measured on the
    planes figure: 0.19 s and 770 kB against 0.35 s and 833 kB).
    """
    path = Path(path)
    fig.savefig(path, dpi=dpi, pil_kwargs={"compress_level": 3})
    return path
