"""Figures of a solve: the target's reachable orientations, the interception, the RTC, the SCP.

matplotlib is an optional dependency (``pip install rgocp[plot]``) imported only when a function
here is called. Every function takes an ``ax`` (or ``axes``) to draw into, creating a figure when
none is given (a :class:`matplotlib.figure.Figure`, outside pyplot), and returns what it drew
into. :func:`save_figures` writes the standard set of PNGs of a solve.

Units are SI: positions in m, times in s, the unit sphere of directions is dimensionless.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .checks import as_finite_array, as_positive_float
from .errors import InvalidInputError
from .figure import fix_margins, fixed_figure, new_figure, save_figure, text_size
from .geometry.sets import Polytope
from .ocp import RGOCP, RGOCPResult
from .reach import LiftedTube, TargetTube, temporal_coverage

__all__ = [
    "plot_interception",
    "plot_interception_overview",
    "plot_interception_planes",
    "plot_interception_views",
    "plot_lifted_sets",
    "plot_rtc_2d",
    "plot_scp_history",
    "plot_so3_tube",
    "save_figures",
]

_AXIS_COLORS = ("tab:red", "tab:green", "tab:blue")
_AXIS_NAMES = ("x", "y", "z")
_PLANES = ((0, 1), (0, 2), (1, 2))
_TARGET_COLOR = "tab:red"
_HULL_COLOR = "tab:blue"
_NOMINAL_COLOR = "black"
_ROLLOUT_COLOR = "tab:gray"
_OBSTACLE_COLOR = "tab:brown"

#: Virtual-control norms at most this are drawn as zero by :func:`plot_scp_history`: the
#: subproblems' interior-point solvers stop at about 1e-8 relative accuracy, so a smaller slack
#: is their rounding, not a constraint the SCP had to relax.
ZERO_NORM = 1e-8

#: Style of a panel's title. The explicit ``y`` (the top of the panel, where matplotlib puts it
#: anyway) turns off its automatic placement, which lays out the panel's y tick labels once more
#: at every draw to keep the title clear of a y offset text ("1e-3", "+5.5") at the panel's top
#: left; rgocp's panels show metres, seconds and iterations near their own scale, without one
#: (the SCP cost axis turns its offset off).
_PANEL_TITLE: dict[str, Any] = {"fontsize": 9, "y": 1.0}

#: Label of the target-vertex markers drawn by :func:`plot_interception`, to find them again.
TARGET_VERTICES_LABEL = "target polytope vertices at $T_f$"


def _axes_3d(ax: Any, figsize: tuple[float, float] = (7.0, 6.0)) -> Any:
    if ax is None:
        return new_figure(figsize).add_subplot(projection="3d")
    if getattr(ax, "name", "") != "3d":
        raise InvalidInputError(
            f"Expected `ax` to be a 3-D Axes (projection='3d'), got {type(ax).__name__}."
        )
    return ax


def _axes_2d(ax: Any, figsize: tuple[float, float] = (6.0, 6.0)) -> Any:
    return new_figure(figsize).add_subplot() if ax is None else ax


def _lines(segments: Sequence[np.ndarray] | np.ndarray, **style: Any) -> Any:
    """Many polylines as one artist (a LineCollection, 2-D or 3-D by the points' width)."""
    segments = np.asarray(segments, dtype=float)
    if segments.shape[-1] == 3:
        from mpl_toolkits.mplot3d.art3d import Line3DCollection

        return Line3DCollection(segments, **style)
    from matplotlib.collections import LineCollection

    return LineCollection(segments, **style)


def _figure_legend(
    fig: Any, axes: Sequence[Any], ncols: int = 4, *, fixed: bool = False, **kwargs: Any
) -> Any:
    """One legend for the figure, below its panels (outside the data), each label once.

    ``fixed``: at the bottom edge of a :func:`~rgocp.figure.fixed_figure`, whose bottom margin
    the caller then sets to its height (:func:`~rgocp.figure.text_size`); otherwise placed by
    the constrained layout.
    """
    entries: dict[str, Any] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            entries.setdefault(label, handle)
    kwargs.setdefault("fontsize", 8)
    return fig.legend(
        list(entries.values()),
        list(entries.keys()),
        loc="lower center" if fixed else "outside lower center",
        ncols=min(ncols, max(len(entries), 1)),
        **kwargs,
    )


def _polytope_edges(polytope: Polytope, rtol: float = 1e-7) -> list[tuple[int, int]]:
    """Index pairs of the vertices joined by an edge of a 3-D polytope.

    Two vertices span an edge when they lie on two common facets: Qhull's triangulated simplices
    would also draw the diagonals of every non-triangular face.
    """
    A, b = polytope.halfspaces
    V = polytope.vertices
    scale = max(1.0, float(np.abs(V).max()))
    on = np.abs(V @ A.T - b) <= rtol * scale  # (vertices, facets)
    shared = on.astype(int) @ on.T.astype(int)
    i, j = np.nonzero(np.triu(shared >= 2, k=1))
    return list(zip(i.tolist(), j.tolist(), strict=True))


def _polygon(points: np.ndarray) -> np.ndarray:
    """Closed boundary of the 2-D convex hull of points, shape (k + 1, 2)."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(points)
    ring = points[hull.vertices]  # counter-clockwise in 2-D
    return np.vstack([ring, ring[:1]])


def _has_solution(result: RGOCPResult) -> bool:
    return bool(np.all(np.isfinite(result.x_nominal)) and np.all(np.isfinite(result.rollouts)))


def _equal_aspect_3d(ax: Any, points: np.ndarray, margin: float = 0.05) -> None:
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre, half = 0.5 * (lo + hi), 0.5 * float((hi - lo).max()) * (1 + margin)
    half = max(half, 1e-9)
    ax.set_xlim3d(centre[0] - half, centre[0] + half)
    ax.set_ylim3d(centre[1] - half, centre[1] + half)
    ax.set_zlim3d(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))


def plot_so3_tube(
    tube: TargetTube,
    axes_to_show: Sequence[int] = (0, 1, 2),
    ax: Any = None,
    *,
    cap_times: Sequence[int] | None = None,
    max_samples: int = 200,
    elev: float | None = None,
    azim: float | None = None,
) -> list[Any]:
    """Reachable orientations of the target as body-axis directions on the unit sphere.

    For each body axis ``e_a`` shown: the directions ``R_k(t) e_a`` of the propagated samples at
    every grid time (small dots, darker later), the path of the balls' centres ``C(t) e_a``, and at
    a few times the circle bounding the cap ``{R e_a : R in B(C(t), rho(t))}``, which is the cap
    of angular radius ``rho(t)`` (the padded radius ``tube.radius``) around ``C(t) e_a``. Every
    reachable direction of that axis at that time lies inside its cap.

    Parameters
    ----------
    tube : TargetTube
    axes_to_show : sequence of {0, 1, 2}
        Body axes to draw (x, y, z).
    ax : Axes3D or sequence of Axes3D, optional
        One 3-D Axes for all the body axes, or one per body axis shown. By default a new figure
        with one panel per body axis, each viewed along that axis's mean direction so that its
        whole path is on the near hemisphere.
    cap_times : sequence of int, optional
        Time indices at which the cap circles are drawn; four evenly spaced ones by default.
    max_samples : int
        At most this many samples are drawn (evenly subsampled), for legibility.
    elev, azim : float, optional
        View angles, degrees; by default along the mean direction of the axes drawn in a panel.

    Returns
    -------
    list of Axes3D
        The Axes of each body axis shown, in order (the same one repeated for a shared ``ax``).
    """
    if not isinstance(tube, TargetTube):
        raise InvalidInputError(f"Expected `tube` to be a TargetTube, got {type(tube).__name__}.")
    shown = tuple(axes_to_show)
    if not shown or any(a not in (0, 1, 2) for a in shown) or len(set(shown)) != len(shown):
        raise InvalidInputError(
            f"Expected `axes_to_show` to be distinct body axes among 0, 1, 2, got {axes_to_show!r}."
        )
    T = len(tube.times)
    if cap_times is None:
        cap_times = np.unique(np.linspace(0, T - 1, min(T, 4)).round().astype(int))
    cap_times = [int(i) for i in cap_times]
    if any(not 0 <= i < T for i in cap_times):
        raise InvalidInputError(f"Expected `cap_times` to be indices in [0, {T}), got {cap_times}.")
    if ax is None:
        fig = new_figure((3.3 * len(shown), 4.3))
        panels = [fig.add_subplot(1, len(shown), k + 1, projection="3d") for k in range(len(shown))]
        fig.suptitle(
            "Reachable orientations of the target, body axes on the unit sphere: padded ball "
            f"radius {tube.radius[0]:.3f} rad at 0 s,\n{tube.radius[-1]:.3f} rad at "
            f"{tube.times[-1]:g} s ({tube.cover_size} boundary samples)",
            fontsize=10,
        )
    elif isinstance(ax, Sequence) or isinstance(ax, np.ndarray):
        panels = [_axes_3d(a) for a in ax]
        if len(panels) != len(shown):
            raise InvalidInputError(
                f"Expected `ax` to hold one Axes per body axis shown ({len(shown)}), "
                f"got {len(panels)}."
            )
    else:
        panels = [_axes_3d(ax)] * len(shown)
    pick = np.unique(np.linspace(0, len(tube.samples) - 1, max_samples).round().astype(int))
    groups: dict[int, list[int]] = {}
    for a, panel in zip(shown, panels, strict=True):
        groups.setdefault(id(panel), []).append(a)
    handles: dict[str, Any] = {}
    for panel_axes in groups.values():
        panel = panels[shown.index(panel_axes[0])]
        drawn = _draw_sphere_panel(panel, tube, panel_axes, cap_times, pick, elev, azim)
        handles.update((h.get_label(), h) for h in drawn)
    # One legend under the panels: every panel would repeat the same caps and dots.
    listed = ", ".join(f"{tube.times[i]:g}" for i in cap_times)
    from matplotlib.lines import Line2D

    handles[f"padded cap boundary at t = {listed} s (labelled on the sphere)"] = Line2D(
        [], [], color="0.3", linestyle="--", linewidth=1.2
    )
    panels[0].figure.legend(
        list(handles.values()),
        list(handles.keys()),
        loc="outside lower center",
        ncols=2,
        fontsize=8,
        title=f"dots: {len(pick)} of {len(tube.samples)} samples at every grid time, darker later",
        title_fontsize=8,
    )
    return panels


def _draw_sphere_panel(
    ax: Any,
    tube: TargetTube,
    body_axes: list[int],
    cap_times: list[int],
    pick: np.ndarray,
    elev: float | None,
    azim: float | None,
) -> list[Any]:
    """Draw the body axes' samples, centre paths and caps; return the centre paths' lines."""
    T = len(tube.times)
    if elev is None or azim is None:
        auto_elev, auto_azim = _default_view(tube, body_axes)
        elev = auto_elev if elev is None else elev
        azim = auto_azim if azim is None else azim
    view = np.array(
        [
            np.cos(np.radians(elev)) * np.cos(np.radians(azim)),
            np.cos(np.radians(elev)) * np.sin(np.radians(azim)),
            np.sin(np.radians(elev)),
        ]
    )
    # Layers by hand (mplot3d sorts whole artists, not points): the far hemisphere faint, then
    # the sphere, then the near hemisphere, so grid lines never cross the visible samples.
    ax.computed_zorder = False
    lat, lon = np.meshgrid(np.linspace(0, np.pi, 13), np.linspace(0, 2 * np.pi, 25))
    ax.plot_wireframe(
        np.sin(lat) * np.cos(lon),
        np.sin(lat) * np.sin(lon),
        np.cos(lat),
        color="0.85",
        linewidth=0.4,
        zorder=2,
    )
    shade = np.linspace(0.15, 0.6, T)
    phi = np.linspace(0, 2 * np.pi, 90)

    def curve(points: np.ndarray, **style: Any) -> Any:
        """Near part of a curve on the sphere solid above the grid, far part faint below it."""
        near = points @ view >= 0
        front, back = points.copy(), points.copy()
        front[~near], back[near] = np.nan, np.nan
        ax.plot(*back.T, alpha=0.3, zorder=1, **style)
        return ax.plot(*front.T, zorder=4, **style)[0]

    handles = []
    for a in body_axes:
        color = _AXIS_COLORS[a]
        directions = tube.samples[pick][..., :, a].reshape(-1, 3)  # (K T, 3), sample-major
        rgba = np.zeros((len(pick), T, 4))
        rgba[..., :3] = np.array(_to_rgb(color))
        rgba[..., 3] = shade
        rgba = rgba.reshape(-1, 4)
        near = directions @ view >= 0
        for mask, fade, order in ((~near, 0.3, 1), (near, 1.0, 3)):
            colors = rgba[mask] * np.array([1.0, 1.0, 1.0, fade])
            ax.scatter(*directions[mask].T, s=1.0, c=colors, depthshade=False, zorder=order)
        centre = tube.centers[:, :, a]  # (T, 3)
        line = curve(centre, color=color, linewidth=1.5)
        line.set_label(f"body {_AXIS_NAMES[a]} axis: ball-centre path")
        handles.append(line)
        labelled: list[np.ndarray] = []
        for n, i in enumerate(cap_times):
            c, rho = centre[i], float(tube.radius[i])
            e1 = np.cross(c, np.eye(3)[int(np.argmin(np.abs(c)))])
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(c, e1)
            ring = np.cos(rho) * c + np.sin(rho) * (
                np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2
            )
            curve(ring, color=color, linewidth=1.2, linestyle="--")
            # Label a cap only where it stands apart from those labelled: nested caps (an axis
            # that barely moves) would stack their labels illegibly; the legend lists the times.
            if all(np.arccos(np.clip(c @ other, -1, 1)) > 0.25 for other in labelled):
                labelled.append(c)
                spot = ring[(n * (len(phi) - 1)) // len(cap_times)]
                ax.text(*(1.06 * spot), f"{tube.times[i]:g} s", color=color, fontsize=8, zorder=5)
    # The box and its ticks say little about directions: world axes drawn as labelled spokes.
    ax.set_axis_off()
    for k, name in enumerate(_AXIS_NAMES):
        if abs(view[k]) > 0.8:
            continue  # pointing at the viewer, it would only cover the samples
        tip = np.zeros(3)
        tip[k] = 1.35
        ax.plot(*np.stack([np.zeros(3), tip]).T, color="0.45", linewidth=0.8, zorder=2)
        ax.text(*(1.45 * tip / 1.35), f"world {name}", color="0.3", fontsize=8, zorder=5)
    _equal_aspect_3d(ax, np.array([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]), margin=0.0)
    ax.set_box_aspect((1, 1, 1), zoom=1.1)  # no box drawn: the sphere may fill the panel
    ax.view_init(elev=elev, azim=azim)
    names = ", ".join(_AXIS_NAMES[a] for a in body_axes)
    ax.set_title(f"body {names} axis (unit directions)", fontsize=9)
    return handles


def plot_lifted_sets(tube: Any, times: Sequence[int] | None = None, axes: Any = None) -> Any:
    """The certified lifted target sets on the three world planes, at a few times.

    For each time: the grasp positions of the propagated samples (dots) and the outline of the
    projection of ``hull(points) (+) B(pad)`` (the planar hull of the projected points grown by
    the pad's disk).

    Parameters
    ----------
    tube : LiftedTube
    times : sequence of int, optional
        Time indices; four evenly spaced ones by default.
    axes : sequence of three Axes, optional

    Returns
    -------
    ndarray of Axes
    """
    from matplotlib import colormaps

    T = len(tube.times)
    times = (
        list(np.unique(np.linspace(0, T - 1, 4).round().astype(int))) if times is None else times
    )
    own = axes is None
    if own:
        fig = fixed_figure((10.0, 3.9))
        axes = fig.subplots(1, 3)
        fig.suptitle(
            f"Certified lifted target sets (grasp positions): {tube.samples} samples, pad "
            f"{1e3 * tube.pad[-1]:.1f} mm at $T_f$ = {tube.times[-1]:g} s",
            fontsize=10,
        )
    cmap = colormaps["viridis"]
    angles = np.linspace(0.0, 2 * np.pi, 73)
    pads = [tube.target_set(i).pad for i in times]  # each set built once, not once per plane
    for a, b, ax in zip((0, 0, 1), (1, 2, 2), axes, strict=True):
        for n, i in enumerate(times):
            color = cmap(n / max(len(times) - 1, 1))
            points = tube.points[:, i]
            ax.scatter(points[:, a], points[:, b], s=2, color=color, alpha=0.5, linewidths=0)
            # The projection of hull(points) (+) B(pad) is the planar hull of the projected
            # points (+) the disk of radius pad.
            corners = _polygon(points[:, [a, b]])[:-1]
            disk = pads[n] * np.column_stack([np.cos(angles), np.sin(angles)])
            x, y = _polygon((corners[:, None, :] + disk[None]).reshape(-1, 2)).T
            ax.plot(x, y, "-", color=color, lw=1.2, label=f"t = {tube.times[i]:g} s")
        ax.set_xlabel("xyz"[a] + " [m]")
        ax.set_ylabel("xyz"[b] + " [m]")
        ax.set_title(f"{'xyz'[a]}{'xyz'[b]} plane", **_PANEL_TITLE)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, linewidth=0.3)
    fig = axes[0].figure
    top = 0.62  # the title's line and the panels' titles, in
    legend = fig.legend(
        *axes[0].get_legend_handles_labels(),
        loc="upper right" if own else "outside right upper",
        bbox_to_anchor=(1.0, 1.0 - top / fig.get_size_inches()[1]) if own else None,
        fontsize=8,
        title="set outline (dots:\nits samples)",
        title_fontsize=8,
    )
    if own:
        width = text_size(legend)[0]
        fix_margins(fig, left=0.85, right=width + 0.2, top=top, bottom=0.52, wgap=0.9, columns=3)
    return np.asarray(axes)


def _default_view(tube: TargetTube, body_axes: list[int]) -> tuple[float, float]:
    """Elevation and azimuth, degrees, that show the body axes' paths on the near hemisphere.

    Straight along the paths' mean direction a great-circle path would collapse to a segment, so
    the view is tilted by 25 degrees toward the normal of the paths' best-fit plane through the
    origin (toward world z when the paths barely move).
    """
    paths = np.concatenate([tube.centers[:, :, a] for a in body_axes])
    mean = paths.mean(axis=0)
    mean /= max(float(np.linalg.norm(mean)), 1e-12)
    spread = float(np.arccos(np.clip(paths @ mean, -1, 1)).max())
    if spread > 0.2:
        normal = np.linalg.svd(paths, full_matrices=False)[2][-1]
    else:
        normal = np.eye(3)[2] if abs(mean[2]) < 0.9 else np.eye(3)[0]
    normal = normal - (normal @ mean) * mean
    normal /= max(float(np.linalg.norm(normal)), 1e-12)
    if normal[2] < 0:
        normal = -normal
    tilt = np.radians(25.0)
    view = np.cos(tilt) * mean + np.sin(tilt) * normal
    elev = float(np.degrees(np.arcsin(np.clip(view[2], -1.0, 1.0))))
    azim = float(np.degrees(np.arctan2(view[1], view[0])))
    return elev, azim


def _to_rgb(color: str) -> tuple[float, float, float]:
    from matplotlib.colors import to_rgb

    return to_rgb(color)


def _ellipse_boundary(coverage: Any, sample: int, count: int = 180) -> np.ndarray:
    """Boundary of one padded RTC ellipse (interval 0), shape (count + 1, 2).

    The boundary point of ``E + B(eps)`` with outward normal ``p`` is the support point of the
    ellipse plus ``eps p``.
    """
    ellipse = coverage.ellipsoid(sample, 0)
    base = getattr(ellipse, "base", ellipse)
    angle = np.linspace(0, 2 * np.pi, count + 1)
    p = np.column_stack([np.cos(angle), np.sin(angle)])
    Qp = p @ base.shape
    width = np.sqrt(np.clip(np.sum(Qp * p, axis=1), 0.0, None))
    safe = np.where(width > 0, width, 1.0)[:, None]
    # Where the ellipse is a segment and p is normal to it, any point of it supports: take c.
    support = base.center + np.where(width[:, None] > 0, Qp / safe, 0.0)
    return support + float(coverage.pad[0]) * p


def plot_rtc_2d(
    positions_i: object,
    positions_ip1: object,
    speed: float,
    dt: float,
    pad: float,
    ax: Any = None,
    *,
    labels: tuple[str, str] = ("x [m]", "y [m]"),
    directions: int = 180,
    legend: bool = True,
) -> Any:
    """The reachable temporal coverage between two sets of samples, in 2-D (paper section V).

    Draws the samples at ``t_i`` and ``t_i + dt``, each trajectory's ellipse with those foci and
    semi-major ``speed dt / 2`` grown by ``pad``, and the boundary of the outer polytope
    :meth:`~rgocp.reach.TemporalCoverage.hull` of their union, which contains every trajectory of
    the set between the two times.

    Parameters
    ----------
    positions_i, positions_ip1 : array_like, shape (M, 2)
        Sample positions at ``t_i`` and ``t_{i+1}``, m (row j of both is trajectory j).
    speed : float
        Speed bound ``L`` between the samples, m/s.
    dt : float
        Interval, s.
    pad : float
        Sampling padding ``eps``, m.
    ax : matplotlib.axes.Axes, optional
    labels : (str, str)
        Axis labels, with units.
    directions : int
        Directions of the outer polytope.
    legend : bool
        Put a legend below the panel (outside the data).

    Returns
    -------
    matplotlib.axes.Axes
    """
    start = as_finite_array(positions_i, "positions_i", (None, 2))
    end = as_finite_array(positions_ip1, "positions_ip1", start.shape)
    pad = as_positive_float(pad, "pad", allow_zero=True)
    coverage = temporal_coverage(np.stack([start, end], axis=1), dt, speed, pad)
    ax = _axes_2d(ax)
    ellipses = np.stack([_ellipse_boundary(coverage, j) for j in range(len(start))])
    ax.add_collection(
        _lines(
            ellipses,
            color="tab:orange",
            linewidth=0.5,
            alpha=0.5,
            label=f"padded ellipse of each of the {len(start)} trajectories",
        )
    )
    ax.add_collection(_lines(np.stack([start, end], axis=1), color="0.6", linewidth=0.5))
    hull = coverage.hull(0, directions=directions)
    ax.plot(
        *_polygon(hull.vertices).T,
        color=_HULL_COLOR,
        linewidth=2.0,
        label=f"RTC outer hull ({directions} supporting lines)",
    )
    ax.plot(*start.T, "o", color="black", markersize=2.5, label="samples at $t_i$")
    ax.plot(*end.T, "s", color="tab:green", markersize=2.5, label="samples at $t_i + dt$")
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.grid(True, linewidth=0.3)
    ax.set_title(
        f"Reachable temporal coverage of {len(start)} trajectories over dt = {dt:g} s\n"
        f"speed bound L = {coverage.speed:.3g} m/s, semi-major {coverage.semi_major:.3g} m, "
        f"pad {pad:.2g} m",
        **_PANEL_TITLE,
    )
    if legend:
        ax.figure.legend(
            *ax.get_legend_handles_labels(), loc="outside lower center", ncols=2, fontsize=8
        )
    return ax


def _interception_data(
    tube: TargetTube | LiftedTube | None, problem: RGOCP, result: RGOCPResult
) -> dict[str, np.ndarray | None]:
    if tube is not None and not isinstance(tube, (TargetTube, LiftedTube)):
        raise InvalidInputError(
            f"Expected `tube` to be a TargetTube, a LiftedTube or None, got {type(tube).__name__}."
        )
    if not isinstance(problem, RGOCP):
        raise InvalidInputError(f"Expected `problem` to be an RGOCP, got {type(problem).__name__}.")
    if not isinstance(result, RGOCPResult):
        raise InvalidInputError(
            f"Expected `result` to be an RGOCPResult, got {type(result).__name__}."
        )
    idx = problem.position_indices
    if len(idx) != 3:
        raise InvalidInputError(
            f"Expected a problem in 3-D positions for the interception plots, got {len(idx)}-D."
        )
    data: dict[str, np.ndarray | None] = {
        "vertices": problem.target_vertices,
        "target_path": None if tube is None else tube.nominal_grasp,
        "nominal": None,
        "rollouts": None,
    }
    if _has_solution(result):
        data["nominal"] = result.x_nominal[:, idx]
        data["rollouts"] = result.rollouts[:, :, idx]
    return data


def plot_interception(
    tube: TargetTube | LiftedTube | None,
    problem: RGOCP,
    result: RGOCPResult,
    ax: Any = None,
    *,
    zoom: bool = False,
    legend: bool = True,
) -> Any:
    """The interception in 3-D: trajectories of the control set and the target at ``T_f``.

    Draws the nominal trajectory, the rollouts of the sampled controls ``u* + R_delta s_j`` (one
    :class:`~mpl_toolkits.mplot3d.art3d.Line3DCollection`), the grasp point's nominal path, the
    target polytope at ``T_f`` (vertices and edges) and the hull of the rolled-out endpoints,
    which encloses it when the solve succeeded. Without a solution only the target is drawn.

    Parameters
    ----------
    tube : TargetTube or None
        The target's tube, for the grasp point's nominal path (not drawn without one: a
        problem with a target set of its own).
    problem : RGOCP
        A problem in 3-D positions.
    result : RGOCPResult
    ax : mpl_toolkits.mplot3d.Axes3D, optional
    zoom : bool
        Limit the view to a cube around the target and the rolled-out endpoints, at equal
        scale (where the containment is seen); the curves are cut at its faces. Otherwise the
        whole approach, each axis tight to the data (scales differ between axes, so that a long
        flat approach does not leave the sets a dot in an empty cube).
    legend : bool
        Put a legend of what is drawn below the figure's panels.

    Returns
    -------
    mpl_toolkits.mplot3d.Axes3D
        The target vertices are the line labelled :data:`TARGET_VERTICES_LABEL`.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    data = _interception_data(tube, problem, result)
    ax = _axes_3d(ax)
    vertices = data["vertices"]
    rollouts = data["rollouts"]
    if zoom:
        near = [vertices] if rollouts is None else [vertices, rollouts[:, -1]]
        region = np.concatenate(near)
        centre = 0.5 * (region.min(axis=0) + region.max(axis=0))
        half = 0.55 * float(np.ptp(region, axis=0).max()) + 1e-6
        low, high = centre - half, centre + half
    else:
        parts = [vertices] + [
            p.reshape(-1, 3) for p in (data["target_path"], rollouts) if p is not None
        ]
        region = np.concatenate(parts)
        margin = 0.04 * float(np.ptp(region, axis=0).max()) + 1e-6
        low, high = region.min(axis=0) - margin, region.max(axis=0) + margin

    def inside(points: np.ndarray) -> np.ndarray:
        """The points outside the view replaced by NaN (mplot3d does not clip to its box)."""
        out = np.any((points < low) | (points > high), axis=-1)
        return np.where(out[..., None], np.nan, points)

    if rollouts is not None:
        ax.add_collection3d(
            _lines(
                inside(rollouts),
                color=_ROLLOUT_COLOR,
                linewidth=0.4,
                alpha=0.5,
                label=f"{len(rollouts)} sampled rollouts",
            )
        )
        ax.plot(*inside(data["nominal"]).T, color=_NOMINAL_COLOR, linewidth=1.8, label="nominal")
        if not zoom:
            ax.plot(*data["nominal"][0], "k^", markersize=6, label="chaser start")
        from scipy.spatial import ConvexHull

        ends = rollouts[:, -1]
        endpoints = Polytope.from_vertices(ends)
        ax.add_collection3d(
            Poly3DCollection(
                ends[ConvexHull(ends).simplices], facecolor=_HULL_COLOR, edgecolor="none", alpha=0.1
            )
        )
        edges = np.array(_polytope_edges(endpoints))
        ax.add_collection3d(
            _lines(
                endpoints.vertices[edges],
                color=_HULL_COLOR,
                linewidth=0.5,
                alpha=0.5,
                label="hull of rolled-out endpoints",
            )
        )
    if data["target_path"] is not None:
        ax.plot(
            *inside(data["target_path"]).T,
            color=_TARGET_COLOR,
            linestyle=":",
            linewidth=1.2,
            label="target grasp point, nominal path",
        )
    target = Polytope.from_vertices(vertices)
    ax.add_collection3d(
        _lines(
            target.vertices[np.array(_polytope_edges(target))],
            color=_TARGET_COLOR,
            linewidth=1.3,
            label="target polytope at $T_f$",
        )
    )
    ax.plot(
        *vertices.T,
        "o",
        color=_TARGET_COLOR,
        markersize=2.5,
        linestyle="none",
        label=TARGET_VERTICES_LABEL,
    )
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_xlim3d(low[0], high[0])
    ax.set_ylim3d(low[1], high[1])
    ax.set_zlim3d(low[2], high[2])
    span = high - low
    ax.set_box_aspect(tuple(np.maximum(span, 0.4 * span.max())))
    # Short, foreshortened axes get fewer ticks, whose labels would otherwise run together.
    for axis, width in zip((ax.xaxis, ax.yaxis, ax.zaxis), span, strict=True):
        axis.get_major_locator().set_params(nbins=5 if width > 0.5 * span.max() else 3)
    _obstacle_planes_3d(ax, problem)
    ax.view_init(elev=18, azim=-65)
    ax.set_title("near $T_f$, equal scale" if zoom else "whole approach", **_PANEL_TITLE)
    if legend:
        _figure_legend(ax.figure, [ax])
    return ax


def _obstacle_planes_3d(ax: Any, problem: RGOCP) -> None:
    """Each obstacle's boundary plane ``p.x + h = 0`` as a translucent patch inside the limits."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    limits = np.array([ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d()])
    for n, obstacle in enumerate(problem.obstacles):
        p, h = obstacle.normal, obstacle.offset
        k = int(np.argmax(np.abs(p)))
        others = [i for i in range(3) if i != k]
        corners = np.array([[0, 0], [1, 0], [1, 1], [0, 1]])
        quad = np.zeros((4, 3))
        for c, i in enumerate(others):
            quad[:, i] = limits[i][corners[:, c]]
        quad[:, k] = -(h + quad[:, others] @ p[others]) / p[k]
        if np.any(quad[:, k] < limits[k, 0]) or np.any(quad[:, k] > limits[k, 1]):
            continue  # the plane leaves the box: mplot3d would draw it outside the axes
        ax.add_collection3d(
            Poly3DCollection([quad], facecolor=_OBSTACLE_COLOR, alpha=0.15, edgecolor="none")
        )
        ax.plot(
            *np.vstack([quad, quad[:1]]).T,
            color=_OBSTACLE_COLOR,
            linewidth=0.8,
            label="obstacle plane (every trajectory stays on its free side)" if n == 0 else None,
        )


def _obstacle_lines(ax: Any, problem: RGOCP, a: int, b: int) -> None:
    """Obstacle boundaries whose normal lies in the (a, b) plane, as lines across the panel."""
    dropped = 3 - a - b
    for n, obstacle in enumerate(problem.obstacles):
        p, h = obstacle.normal, obstacle.offset
        if abs(p[dropped]) > 1e-9:
            continue  # oblique to the panel: its trace depends on the dropped coordinate
        q = np.array([p[a], p[b]])
        point = -h * q / float(q @ q)
        ax.axline(
            tuple(point),
            tuple(point + np.array([-q[1], q[0]])),
            color=_OBSTACLE_COLOR,
            linestyle="-.",
            linewidth=1.2,
            label="obstacle boundary" if n == 0 else None,
        )


def _near_faces(problem: RGOCP, a: int, b: int, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Points (k, 2) a view of the (a, b) plane spanning ``low``-``high`` grows to include, so
    that an obstacle face passing within one view-width shows, with a tenth of the view's span
    across the face beyond it."""
    centre, reach = 0.5 * (low + high), float(np.max(high - low))
    points = [low, high]
    for obstacle in problem.obstacles:
        q = np.array([obstacle.normal[a], obstacle.normal[b]])
        if abs(obstacle.normal[3 - a - b]) > 1e-9 or not np.any(q):
            continue  # oblique to the panel: no line to show
        q = q / np.linalg.norm(q)
        gap = float(centre @ q + obstacle.offset)
        if abs(gap) < reach:
            foot, beyond = centre - gap * q, 0.1 * float(np.abs(high - low) @ np.abs(q)) + 1e-6
            points += [foot - beyond * q, foot + beyond * q]
    return np.array(points)


def _show_obstacles(ax: Any, problem: RGOCP, a: int, b: int) -> None:
    """Obstacle faces on an autoscaled panel, which grows to show a face that passes nearby."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    _obstacle_lines(ax, problem, a, b)
    # The face lines would stretch the data limits to their anchor points: reset them.
    ax.ignore_existing_data_limits = True
    ax.update_datalim(_near_faces(problem, a, b, np.array([x0, y0]), np.array([x1, y1])))
    ax.autoscale_view()


def _interception_title(problem: RGOCP, result: RGOCPResult) -> str:
    T_f = problem.N * problem.dt
    if _has_solution(result):
        return (
            f"Interception at $T_f$ = {T_f:g} s: {result.status}, "
            f"$R_\\delta$ = {result.R_delta:.4f}, cost {result.cost:.4f}"
        )
    return f"Target at $T_f$ = {T_f:g} s: {result.status}, no trajectory"


def plot_interception_planes(
    tube: TargetTube | LiftedTube | None,
    problem: RGOCP,
    result: RGOCPResult,
    axes: Sequence[Any] | None = None,
    *,
    zoom: bool = False,
    legend: bool = True,
) -> np.ndarray:
    """The interception projected on the xy, xz and yz planes.

    Each panel shows the projected rollouts, the nominal trajectory, the projection of the
    target polytope at ``T_f`` (the hull of its projected vertices) and of the hull of the
    rolled-out endpoints; projection keeps inclusion, so the second encloses the first.

    Parameters
    ----------
    tube, problem, result
        As :func:`plot_interception`.
    axes : sequence of 3 matplotlib Axes, optional
        A new 1 x 3 figure when omitted.
    zoom : bool
        Limit each panel to the neighbourhood of ``T_f`` (the target and the endpoints).
    legend : bool
        Draw a legend in the first panel.

    Returns
    -------
    numpy.ndarray of matplotlib.axes.Axes, shape (3,)
    """
    data = _interception_data(tube, problem, result)
    if axes is None:
        axes = new_figure((10.0, 4.2)).subplots(1, 3)
    axes = np.asarray(axes, dtype=object).reshape(-1)
    if len(axes) != 3:
        raise InvalidInputError(f"Expected `axes` to hold 3 Axes, got {len(axes)}.")
    vertices, rollouts = data["vertices"], data["rollouts"]
    for ax, (a, b) in zip(axes, _PLANES, strict=True):
        focus = [vertices[:, [a, b]]]
        if rollouts is not None:
            ax.add_collection(
                _lines(
                    rollouts[:, :, [a, b]],
                    color=_ROLLOUT_COLOR,
                    linewidth=0.4,
                    alpha=0.5,
                    label=f"{len(rollouts)} sampled rollouts",
                )
            )
            nominal = data["nominal"]
            ax.plot(
                nominal[:, a], nominal[:, b], color=_NOMINAL_COLOR, linewidth=1.6, label="nominal"
            )
            ends = rollouts[:, -1][:, [a, b]]
            ax.plot(
                *_polygon(ends).T,
                color=_HULL_COLOR,
                linewidth=1.4,
                label="hull of rolled-out endpoints",
            )
            ax.plot(*ends.T, ".", color=_HULL_COLOR, markersize=3, label="rolled-out endpoints")
            focus.append(ends)
            if not zoom:
                focus.append(rollouts[:, :, [a, b]].reshape(-1, 2))
        if not zoom and data["target_path"] is not None:
            path = data["target_path"]
            focus.append(path[:, [a, b]])
            ax.plot(
                path[:, a],
                path[:, b],
                color=_TARGET_COLOR,
                linestyle=":",
                linewidth=1.2,
                label="target grasp point, nominal path",
            )
        projected = vertices[:, [a, b]]
        ax.fill(*_polygon(projected).T, color=_TARGET_COLOR, alpha=0.25, linewidth=0)
        ax.plot(*_polygon(projected).T, color=_TARGET_COLOR, linewidth=1.4, label="target at $T_f$")
        ax.plot(*projected.T, "o", color=_TARGET_COLOR, markersize=2.5, label=TARGET_VERTICES_LABEL)
        ax.set_xlabel(f"{_AXIS_NAMES[a]} [m]")
        ax.set_ylabel(f"{_AXIS_NAMES[b]} [m]")
        ax.set_title(
            f"{_AXIS_NAMES[a]}{_AXIS_NAMES[b]} plane"
            + (", near $T_f$ (equal scale)" if zoom else ", whole approach"),
            **_PANEL_TITLE,
        )
        region = np.concatenate(focus)
        if not zoom:
            region = _near_faces(problem, a, b, region.min(axis=0), region.max(axis=0))
        low, high = region.min(axis=0), region.max(axis=0)
        if zoom:
            # Equal spans and a square box: equal aspect without matplotlib moving the limits.
            centre = 0.5 * (low + high)
            half = 0.5 * float(np.ptp(region, axis=0).max()) * 1.15 + 1e-6
            ax.set_xlim(centre[0] - half, centre[0] + half)
            ax.set_ylim(centre[1] - half, centre[1] + half)
            ax.set_aspect("equal", adjustable="box")
        else:
            # Tight to the data on each axis, scales free: a long flat approach at equal scale
            # would be a sliver of a panel with its ticks run together.
            pad = 0.05 * np.maximum(high - low, 0.05 * float(np.max(high - low)) + 1e-6)
            ax.set_xlim(low[0] - pad[0], high[0] + pad[0])
            ax.set_ylim(low[1] - pad[1], high[1] + pad[1])
        _obstacle_lines(ax, problem, a, b)
        ax.grid(True, linewidth=0.3)
    if legend:
        # One legend for the three panels, below them: an obstacle may show in some only.
        _figure_legend(axes[0].figure, axes)
    return axes


def plot_scp_history(history: Sequence[Any], axes: Sequence[Any] | None = None) -> np.ndarray:
    """Convergence of an SCP run: cost, step, trust radius and virtual control per iteration.

    Parameters
    ----------
    history : sequence of SCPIteration
        ``SCPResult.history`` or ``RGOCPResult.history``; rejected iterations are marked.
    axes : sequence of 4 matplotlib Axes, optional
        A new 2 x 2 figure when omitted.

    Returns
    -------
    numpy.ndarray of matplotlib.axes.Axes, shape (4,)

    Notes
    -----
    The step, trust radius and virtual-control norm are on log scales; a virtual-control norm at
    most :data:`ZERO_NORM` (zero, or rounding noise) is drawn as a triangle at that level.
    """
    records = list(history)
    if not records:
        raise InvalidInputError("Expected `history` to hold at least one SCP iteration, got none.")
    fields = ("iteration", "cost", "penalized_cost", "step_norm", "trust_radius")
    for record in records:
        if not all(hasattr(record, name) for name in (*fields, "virtual_control_norm")):
            raise InvalidInputError(
                f"Expected `history` to hold SCPIteration records, got {type(record).__name__}."
            )
    own = axes is None
    if own:
        fig = fixed_figure((8.0, 5.6))
        axes = fig.subplots(2, 2, sharex=True)
        fig.suptitle(f"SCP convergence, {len(records)} iteration(s)", fontsize=10)
    axes = np.asarray(axes, dtype=object).reshape(-1)
    if len(axes) != 4:
        raise InvalidInputError(f"Expected `axes` to hold 4 Axes, got {len(axes)}.")
    k = np.array([r.iteration for r in records])
    accepted = np.array([bool(getattr(r, "accepted", True)) for r in records])

    def column(name: str) -> np.ndarray:
        return np.array([float(getattr(r, name)) for r in records])

    def mark_rejected(ax: Any, values: np.ndarray) -> None:
        if np.any(~accepted):
            ax.plot(k[~accepted], values[~accepted], "x", color="tab:red", label="rejected step")

    cost_ax, step_ax, trust_ax, vc_ax = axes
    cost, penalized = column("cost"), column("penalized_cost")
    cost_ax.plot(k, cost, "o-", label="true cost")
    cost_ax.plot(k, penalized, "s--", markerfacecolor="none", label="penalised cost")
    mark_rejected(cost_ax, penalized)
    # Whole values on the ticks: an offset label ("1e-6+1.4849") makes a reader do sums.
    cost_ax.ticklabel_format(axis="y", useOffset=False, style="plain")
    cost_ax.set_ylabel("cost (problem units)")
    cost_ax.set_title("cost at the candidate", **_PANEL_TITLE)

    step = column("step_norm")
    positive = step > 0
    step_ax.semilogy(k[positive], step[positive], "o-")
    mark_rejected(step_ax, np.where(positive, step, np.nan))
    step_ax.set_ylabel("step $\\|\\Delta z\\|_\\infty$ (variable units)")
    step_ax.set_title("step size", **_PANEL_TITLE)

    trust = column("trust_radius")
    trust_ax.plot(k, trust, "o-", drawstyle="steps-post", color="tab:purple")
    if trust.min() > 0 and trust.max() / trust.min() > 10:  # a log axis only across decades
        trust_ax.set_yscale("log")
    trust_ax.set_ylim(bottom=0.0 if trust_ax.get_yscale() == "linear" else None)
    trust_ax.set_ylabel("trust radius (variable units)")
    trust_ax.set_title("trust radius the subproblem was solved with", **_PANEL_TITLE)

    vc = column("virtual_control_norm")
    # Below ZERO_NORM a virtual control is rounding noise: on a log axis it would look like a
    # trend, so it is drawn as zero, on a linear axis when nothing rises above it.
    noise = vc <= ZERO_NORM
    if np.any(~noise):
        vc_ax.semilogy(k[~noise], vc[~noise], "o-", color="tab:green", label="$\\|\\nu\\|_1$")
        floor = float(vc[~noise].min()) / 10
        vc_ax.set_ylim(bottom=floor / 3)
    else:
        floor = 0.0
        vc_ax.set_ylim(-0.05, 1.0)
    if np.any(noise):
        vc_ax.plot(
            k[noise],
            np.full(int(np.sum(noise)), floor),
            "v",
            color="tab:green",
            label=f"$\\|\\nu\\|_1 \\leq$ {ZERO_NORM:g}: zero to solver accuracy",
        )
    vc_ax.set_ylabel("$\\|\\nu\\|_1$ (constraint units)")
    vc_ax.set_title(
        "virtual control (slack): zero at every iteration"
        if np.all(noise)
        else "virtual control (linearised-constraint slack)",
        **_PANEL_TITLE,
    )

    for ax in axes:
        ax.grid(True, which="major", linewidth=0.3)
        ax.xaxis.get_major_locator().set_params(integer=True)
    for ax in axes[2:]:
        ax.set_xlabel("iteration")
    legend = _figure_legend(axes[0].figure, axes, ncols=5, fixed=own)
    if own:  # the shared x axis labels the bottom row only: the rows need room for titles only
        fix_margins(
            fig, left=1.0, right=0.15, top=0.55, bottom=text_size(legend)[1] + 0.62, wgap=1.1,
            hgap=0.4, columns=2, rows=2,
        )  # fmt: skip
    return axes


def plot_interception_overview(
    tube: TargetTube | LiftedTube | None, problem: RGOCP, result: RGOCPResult
) -> Any:
    """The three planes twice: the whole approach above, the neighbourhood of ``T_f`` below.

    The top row is tight to the data on each axis (scales free, so that a long flat approach
    fills its panel); the bottom row is at equal scale, where the containment of the target in
    the endpoints' hull is seen. One legend below; the figure's title gives the status,
    ``R_delta`` and the cost.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = fixed_figure((10.0, 7.4))
    full, near = fig.subplots(2, 3)
    plot_interception_planes(tube, problem, result, full, legend=False)
    plot_interception_planes(tube, problem, result, near, zoom=True, legend=False)
    legend = _figure_legend(fig, [*full, *near], fixed=True)
    fig.suptitle(_interception_title(problem, result), fontsize=10)
    fix_margins(
        fig, left=0.85, right=0.15, top=0.55, bottom=text_size(legend)[1] + 0.62, wgap=0.9,
        hgap=0.85, columns=3, rows=2,
    )  # fmt: skip
    return fig


def plot_interception_views(
    tube: TargetTube | LiftedTube | None, problem: RGOCP, result: RGOCPResult
) -> Any:
    """The interception in 3-D twice: the whole approach, and the neighbourhood of ``T_f``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = fixed_figure((10.0, 5.2))
    cells = fig.add_gridspec(1, 2, width_ratios=[1.25, 1.0])
    full = fig.add_subplot(cells[0], projection="3d")
    near = fig.add_subplot(cells[1], projection="3d")
    plot_interception(tube, problem, result, full, legend=False)
    plot_interception(tube, problem, result, near, zoom=True, legend=False)
    legend = _figure_legend(fig, [full, near], fixed=True)
    fig.suptitle(_interception_title(problem, result), fontsize=10)
    # A 3-D panel draws its ticks and labels inside its own box: margins for the titles and
    # the legend only, and room on the right for the zoomed panel's z label.
    fix_margins(
        fig, left=0.05, right=0.45, top=0.42, bottom=text_size(legend)[1] + 0.1, wgap=0.3,
        columns=2,
    )  # fmt: skip
    return fig


def _rtc_view(problem: RGOCP, result: RGOCPResult) -> tuple[int, tuple[int, int]]:
    """Interval and plane of the RTC figure: where the rollouts come closest to an obstacle.

    Without obstacles the middle interval on the xy plane; with them the interval whose samples
    come closest to an obstacle face, on the plane of the motion's longest axis and the face
    normal's largest component, so that the face is a line in the panel.
    """
    if not problem.obstacles:
        return problem.N // 2, (0, 1)
    positions = result.rollouts[:, :, problem.position_indices]
    clearance = np.stack([-(positions @ o.normal + o.offset) for o in problem.obstacles])
    closest = clearance.min(axis=1)  # (obstacles, N + 1)
    face, step = np.unravel_index(int(np.argmin(closest)), closest.shape)
    i = int(min(step, problem.N - 1))
    normal_axis = int(np.argmax(np.abs(problem.obstacles[face].normal)))
    spans = np.ptp(positions.reshape(-1, 3), axis=0)
    spans[normal_axis] = -1.0
    a, b = sorted((int(np.argmax(spans)), normal_axis))
    return i, (a, b)


def save_figures(
    directory: str | Path, tube: TargetTube | LiftedTube | None, problem: RGOCP, result: RGOCPResult
) -> list[Path]:
    """Write the figures of a solve as PNGs into ``directory`` (created if needed).

    ``so3_tube.png`` (a :class:`~rgocp.reach.TargetTube`; ``target_sets.png`` for a
    :class:`~rgocp.reach.LiftedTube`; neither for ``tube=None``, a problem with a target set
    of its own), ``interception.png`` (3-D, the whole approach and near ``T_f``),
    ``interception_planes.png`` (the three planes: the whole approach above, the neighbourhood of
    ``T_f`` at equal scale below, titled with the status and ``R_delta``), ``rtc.png`` (the RTC
    of the rollouts over one interval: the middle one on the xy plane, or with obstacles the one
    closest to an obstacle, on a plane where its face is a line; when the problem has a speed
    bound and a solution) and ``scp_history.png`` (when the result has an SCP history).

    Every figure is a :class:`matplotlib.figure.Figure` of its own (pyplot's state and backend
    are untouched), written at :data:`rgocp.figure.DPI`.

    Returns
    -------
    list of pathlib.Path
        The files written, in that order.
    """
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def save(fig: Any, name: str) -> None:
        written.append(save_figure(fig, out / name))

    if isinstance(tube, TargetTube):
        save(plot_so3_tube(tube)[0].figure, "so3_tube.png")
    elif tube is not None:
        save(plot_lifted_sets(tube)[0].figure, "target_sets.png")
    save(plot_interception_views(tube, problem, result), "interception.png")
    save(plot_interception_overview(tube, problem, result), "interception_planes.png")
    speed = problem.speed_bound()
    # The sampling pad is computed here only for 3-D controls (their covering angle is exact).
    if speed is not None and _has_solution(result) and result.directions.shape[1] == 3:
        from .reach import rollouts as sampled_rollouts

        i, (a, b) = _rtc_view(problem, result)
        plane = [problem.position_indices[a], problem.position_indices[b]]
        pad = sampled_rollouts(
            problem.dynamics,
            problem.x0,
            result.u_nominal,
            result.R_delta,
            result.directions,
            problem.dt,
            lipschitz=problem.lipschitz,
        ).pad
        ax = plot_rtc_2d(
            result.rollouts[:, i, plane],
            result.rollouts[:, i + 1, plane],
            speed,
            problem.dt,
            float(max(pad[i], pad[i + 1])),
            fixed_figure((6.0, 6.0)).add_subplot(),
            labels=(f"{_AXIS_NAMES[a]} [m]", f"{_AXIS_NAMES[b]} [m]"),
            legend=False,
        )
        _show_obstacles(ax, problem, a, b)
        legend = ax.figure.legend(
            *ax.get_legend_handles_labels(), loc="lower center", ncols=2, fontsize=8
        )
        fix_margins(ax.figure, left=0.85, right=0.15, top=0.5, bottom=text_size(legend)[1] + 0.6)
        ax.set_title(
            f"RTC of the rollouts, {_AXIS_NAMES[a]}{_AXIS_NAMES[b]} projection, "
            f"t = {problem.times[i]:g} to {problem.times[i + 1]:g} s"
            + (" (closest to an obstacle)" if problem.obstacles else "")
            + "\n"
            + ax.get_title().split("\n")[1],
            **_PANEL_TITLE,
        )
        save(ax.figure, "rtc.png")
    if result.history:
        save(plot_scp_history(result.history)[0].figure, "scp_history.png")
    return written
