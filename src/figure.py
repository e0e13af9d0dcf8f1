"""The one way rgocp makes and writes a matplotlib figure.

Figures are :class:`matplotlib.figure.Figure` objects drawn without pyplot: the library never
switches the user's backend (no ``matplotlib.use``) nor registers figures with pyplot's state,
and writing a PNG needs only the Agg canvas that ``savefig`` picks for the file type.

Two layouts. :func:`new_figure` uses the constrained layout, which gives titles, labels and
outside legends their room by measuring every text at every draw. The figures that
:func:`rgocp.plot.save_figures` writes after every solve use :func:`fixed_figure` instead: their
panels sit at margins given in inches (:func:`fix_margins`), sized for their tick labels, titles
and legends once, so a draw lays out each text once. The constrained layout measures every tick
label three times per figure (two layout passes and the draw): on the demo's four figures it
took 2.9 s of the 6.9 s their ``savefig`` calls took (cProfile, 2026-12-24).

matplotlib is optional (``pip install rgocp[plot]``): :func:`new_figure` raises
:class:`~rgocp.errors.SolverNotAvailableError` without it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .errors import InvalidInputError, SolverNotAvailableError

__all__ = ["DPI", "fix_margins", "fixed_figure", "new_figure", "save_figure", "text_size"]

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
        Passed on to :class:`~matplotlib.figure.Figure` (``layout`` among them).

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


def fixed_figure(figsize: tuple[float, float]) -> Any:
    """A figure without a layout engine, on the Agg canvas, for :func:`fix_margins`.

    ``layout="none"`` and not ``None``: ``None`` would take the user's rcParams, which may ask
    for the constrained layout. The Agg canvas (no GUI import) measures texts before the draw
    (:func:`text_size`) and writes the PNG.
    """
    fig = new_figure(figsize, layout="none")
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    return fig


def fix_margins(
    fig: Any,
    *,
    left: float,
    right: float,
    top: float,
    bottom: float,
    wgap: float = 0.0,
    hgap: float = 0.0,
    columns: int = 1,
    rows: int = 1,
) -> None:
    """Place the figure's grid of panels at margins and gaps given in inches.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        Its panels made by ``fig.subplots`` or ``fig.add_gridspec`` without their own margins.
    left, right, top, bottom : float
        Space between the grid and each edge of the figure, in.
    wgap, hgap : float
        Space between neighbouring columns and rows of panels, in.
    columns, rows : int
        The grid's shape (the gaps are fractions of the mean panel size for matplotlib).
    """
    width, height = fig.get_size_inches()
    panel_width = (width - left - right - (columns - 1) * wgap) / columns
    panel_height = (height - top - bottom - (rows - 1) * hgap) / rows
    if panel_width <= 0 or panel_height <= 0:
        raise InvalidInputError(
            f"Expected margins and gaps that leave room for the panels of a {width:g} x "
            f"{height:g} in figure, got left {left:g}, right {right:g}, top {top:g}, bottom "
            f"{bottom:g}, gaps {wgap:g} x {hgap:g} in for {rows} x {columns} panels."
        )
    fig.subplots_adjust(
        left=left / width,
        right=1.0 - right / width,
        bottom=bottom / height,
        top=1.0 - top / height,
        wspace=wgap / panel_width,
        hspace=hgap / panel_height,
    )


def text_size(artist: Any) -> tuple[float, float]:
    """Width and height of a drawn legend or text, in, measured before the figure is drawn.

    Lays out only that artist's texts (a legend's few labels, not the panels' ticks).
    """
    fig = artist.get_figure(root=True)
    box = artist.get_window_extent(fig.canvas.get_renderer())
    return box.width / fig.dpi, box.height / fig.dpi


def save_figure(fig: Any, path: str | Path, dpi: int = DPI) -> Path:
    """Write ``fig`` as a PNG at ``path`` (``dpi`` dots per inch) and return the path.

    zlib level 3 instead of 6: half the encoding time for a file no larger (measured on the
    planes figure: 0.19 s and 770 kB against 0.35 s and 833 kB).
    """
    path = Path(path)
    fig.savefig(path, dpi=dpi, pil_kwargs={"compress_level": 3})
    return path
