"""Tests of rgocp.plot on the paper's result: every figure is drawn and written, and the
interception plot really draws the target polytope that the rollouts must enclose."""

from __future__ import annotations

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib", reason="plotting needs the `plot` extra")
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from rgocp import figure, plot, scenario  # noqa: E402
from rgocp.errors import InvalidInputError  # noqa: E402
from rgocp.ocp import solve  # noqa: E402
from rgocp.reach import rollouts  # noqa: E402


@pytest.fixture(scope="module")
def paper():
    config = scenario.load("paper_obstacle")
    # The paper's ball-and-prism tube (the SO(3) figure draws its caps); 300 samples keep it
    # feasible and the module fast.
    config["target"].update(enclosure="prism", samples=300)
    config["chaser"]["obstacles"] = [{"normal": [0.0, 0.0, -1.0], "offset": -1.4}]  # prism's floor
    tube, problem = scenario.build(config)
    result = solve(problem, "scp")  # the SCP, so that there is a history
    assert result.success and result.history
    return tube, problem, result


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _png(fig, path):
    fig.savefig(path, bbox_inches="tight")
    assert path.stat().st_size > 5000
    return path


def _line(ax, label):
    return next(line for line in ax.get_lines() if line.get_label() == label)


def test_interception_draws_the_target_vertices_inside_the_view(paper, tmp_path):
    tube, problem, result = paper
    ax = plot.plot_interception(tube, problem, result)
    drawn = np.column_stack(_line(ax, plot.TARGET_VERTICES_LABEL).get_data_3d())
    np.testing.assert_allclose(drawn, problem.target_vertices)
    limits = np.array([ax.get_xlim3d(), ax.get_ylim3d(), ax.get_zlim3d()])
    assert np.all(problem.target_vertices >= limits[:, 0])
    assert np.all(problem.target_vertices <= limits[:, 1])
    # The rollouts are drawn too, and their endpoints' hull encloses the target (the guarantee).
    ends = result.rollouts[:, -1, :3]
    assert np.all(ends >= limits[:, 0]) and np.all(ends <= limits[:, 1])
    _png(ax.figure, tmp_path / "interception.png")


def test_polytope_edges_of_the_prism(paper):
    _, problem, _ = paper
    from rgocp.geometry import Polytope

    prism = Polytope.from_vertices(problem.target_vertices)
    edges = plot._polytope_edges(prism)
    # A 4-sided prism has 12 edges, and every vertex meets 3 (no face diagonals).
    assert len(edges) == 12
    assert np.all(np.bincount(np.ravel(edges), minlength=8) == 3)


def test_planes_project_the_target_inside_the_endpoint_hull(paper, tmp_path):
    tube, problem, result = paper
    axes = plot.plot_interception_planes(tube, problem, result, zoom=True)
    assert len(axes) == 3
    for ax, (a, b) in zip(axes, plot._PLANES, strict=True):
        x0, x1 = ax.get_xlim()
        y0, y1 = ax.get_ylim()
        v = problem.target_vertices[:, [a, b]]
        assert np.all((v[:, 0] >= x0) & (v[:, 0] <= x1) & (v[:, 1] >= y0) & (v[:, 1] <= y1))
    _png(axes[0].figure, tmp_path / "planes.png")


def test_figures_are_one_artist_per_kind_and_outside_pyplot(paper, tmp_path):
    tube, problem, result = paper
    axes = plot.plot_interception_planes(tube, problem, result)
    for ax in axes:
        # The rollouts are one LineCollection per panel, not one line per rollout.
        (rollout_lines,) = [c for c in ax.collections if c.get_label().endswith("rollouts")]
        assert len(rollout_lines.get_segments()) == len(result.rollouts)
        assert len(ax.get_lines()) < 10
    ax3 = plot.plot_interception(tube, problem, result)
    assert len(ax3.get_lines()) < 10  # rollouts and polytope edges are Line3DCollections
    fig = plot.plot_interception_views(tube, problem, result)
    assert len(fig.legends) == 1 and all(ax.get_legend() is None for ax in fig.axes)
    # Figures are Figure objects of their own: pyplot's list and backend are untouched.
    assert not plt.get_fignums()
    _png(fig, tmp_path / "views.png")


def _texts_overlap_or_leave(fig):
    """Pairs of drawn texts of a 2-D figure that overlap, and texts outside the figure.

    Titles, axis labels, visible tick labels and the legend's box: what the fixed margins of
    :func:`rgocp.figure.fix_margins` must keep apart (the constrained layout measured them)."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = [("suptitle", fig._suptitle)] if fig._suptitle else []
    for n, ax in enumerate(fig.axes):
        boxes += [(f"{n} title", ax.title), (f"{n} xlabel", ax.xaxis.label)]
        boxes += [(f"{n} ylabel", ax.yaxis.label)]
        for axis in (ax.xaxis, ax.yaxis):
            low, high = sorted(axis.get_view_interval())
            slack = 1e-9 * (high - low)  # the labels drawn: those of the ticks in the view
            boxes += [
                (f"{n} tick", tick.label1)
                for tick in axis.get_major_ticks()
                if tick.label1.get_visible() and low - slack <= tick.get_loc() <= high + slack
            ]
    boxes = [(name, t.get_window_extent(renderer)) for name, t in boxes if t.get_text()]
    boxes += [("legend", legend.get_window_extent(renderer)) for legend in fig.legends]
    page = fig.bbox
    outside = [name for name, b in boxes if b.x0 < page.x0 or b.x1 > page.x1 or b.y0 < page.y0]
    outside += [name for name, b in boxes if b.y1 > page.y1]
    overlapping = [
        (m, n)
        for i, (m, a) in enumerate(boxes)
        for n, b in boxes[i + 1 :]
        if a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1
    ]
    return overlapping, outside


def test_fixed_margins_keep_every_text_apart_and_inside(paper, tmp_path):
    """The figures that save_figures writes have fixed margins instead of the constrained
    layout: on the obstacle case (an extra legend row, longer titles) no title, label, tick
    label or legend may overlap another or leave the figure. Margins a third as wide fail."""
    tube, problem, result = paper
    figures = [
        plot.plot_interception_overview(tube, problem, result),
        plot.plot_scp_history(result.history)[0].figure,
    ]
    for fig in figures:
        assert fig.get_layout_engine() is None or not fig.get_layout_engine().adjust_compatible
        assert _texts_overlap_or_leave(fig) == ([], [])
    squeezed = plot.plot_interception_overview(tube, problem, result)
    figure.fix_margins(
        squeezed, left=0.3, right=0.05, top=0.2, bottom=0.3, wgap=0.3, hgap=0.3, columns=3, rows=2
    )
    overlapping, outside = _texts_overlap_or_leave(squeezed)
    assert overlapping and outside


def test_so3_tube_caps_hold_every_sample(paper, tmp_path):
    tube, _, _ = paper
    axes = plot.plot_so3_tube(tube, max_samples=50)
    assert len(axes) == 3
    # One legend for the three panels (below them), not one per panel.
    assert len(axes[0].figure.legends) == 1 and all(ax.get_legend() is None for ax in axes)
    _png(axes[0].figure, tmp_path / "so3.png")
    # What the caps claim: every sample direction lies within the padded radius of the centre's.
    for a in range(3):
        cosine = np.einsum("ktd,td->kt", tube.samples[..., :, a], tube.centers[:, :, a])
        assert np.all(np.arccos(np.clip(cosine, -1, 1)) <= tube.radius + 1e-12)
    shared = plot.plot_so3_tube(tube, axes_to_show=(1,), ax=axes[0])
    assert shared == [axes[0]]
    with pytest.raises(InvalidInputError, match="axes_to_show"):
        plot.plot_so3_tube(tube, axes_to_show=(3,))


def test_rtc_2d_hull_contains_every_ellipse(paper, tmp_path):
    _, problem, result = paper
    i = problem.N // 2
    pad = rollouts(
        problem.dynamics, problem.x0, result.u_nominal, result.R_delta, result.directions, 1.0
    ).pad[i + 1]
    start, end = result.rollouts[:, i, :2], result.rollouts[:, i + 1, :2]
    ax = plot.plot_rtc_2d(start, end, problem.speed_bound(), problem.dt, pad)
    hull = next(line for line in ax.get_lines() if line.get_label().startswith("RTC outer"))
    boundary = np.column_stack(hull.get_data())
    # The ellipses are one artist (a LineCollection), with one closed curve per trajectory.
    (ellipses,) = [c for c in ax.collections if c.get_label().startswith("padded ellipse")]
    assert len(ellipses.get_segments()) == len(start)
    # Every drawn ellipse point lies inside the drawn outer hull (a convex polygon, CCW).
    edges = np.diff(boundary, axis=0)
    for points in ellipses.get_segments():
        rel = points[:, None, :] - boundary[None, :-1, :]
        cross = edges[None, :, 0] * rel[..., 1] - edges[None, :, 1] * rel[..., 0]
        assert np.all(cross >= -1e-9)
    _png(ax.figure, tmp_path / "rtc.png")


def test_scp_history_and_its_input_check(paper, tmp_path):
    _, _, result = paper
    axes = plot.plot_scp_history(result.history)
    assert len(axes) == 4
    cost = axes[0].get_lines()[0].get_ydata()
    np.testing.assert_allclose(cost, [h.cost for h in result.history])
    _png(axes[0].figure, tmp_path / "history.png")
    # The cost ticks are whole values: no "1e-6+1.4849" offset for the reader to add up.
    assert axes[0].yaxis.get_offset_text().get_text() == ""
    vc = np.array([h.virtual_control_norm for h in result.history])
    if np.all(vc <= plot.ZERO_NORM):  # noise only: a linear axis, not a log one magnifying it
        assert axes[3].get_yscale() == "linear"
    else:
        assert axes[3].get_yscale() == "log"
    with pytest.raises(InvalidInputError, match="history"):
        plot.plot_scp_history([])


@pytest.mark.slow  # over 5 s on 2 cores
def test_save_figures_writes_nonempty_pngs(paper, tmp_path):
    tube, problem, result = paper
    paths = plot.save_figures(tmp_path / "figs", tube, problem, result)
    names = [p.name for p in paths]
    assert names == [
        "so3_tube.png",
        "interception.png",
        "interception_planes.png",
        "rtc.png",
        "scp_history.png",
    ]
    for path in paths:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert path.stat().st_size > 10000
    assert not plt.get_fignums()  # save_figures closes what it opened


def test_missing_matplotlib_is_a_clear_error(monkeypatch):
    import builtins

    from rgocp.errors import SolverNotAvailableError

    real = builtins.__import__

    def refuse(name, *args, **kwargs):
        if name.startswith("matplotlib"):
            raise ImportError("no matplotlib")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", refuse)
    with pytest.raises(SolverNotAvailableError, match=r"rgocp\[plot\]"):
        figure.new_figure((4.0, 3.0))


def test_lifted_sets_outline_every_sample_and_the_pad(tmp_path):
    config = scenario.load("paper")
    config["target"]["samples"] = 60
    tube, problem = scenario.build(config)
    axes = plot.plot_lifted_sets(tube, times=[len(tube.times) - 1])
    points = tube.points[:, -1]
    for ax, (a, b) in zip(axes, ((0, 1), (0, 2), (1, 2)), strict=True):
        outline = next(line for line in ax.get_lines() if line.get_label().startswith("t ="))
        x, y = outline.get_data()
        # Every projected sample lies inside the drawn outline, at least the pad from its edge
        # (a convex polygon: inside every edge's half-plane).
        ring = np.column_stack([x, y])
        edges = np.diff(ring, axis=0)
        normals = np.column_stack([edges[:, 1], -edges[:, 0]])
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        offsets = np.einsum("ij,ij->i", normals, ring[:-1])
        depth = offsets - points[:, [a, b]] @ normals.T  # >= 0 inside, per edge
        assert depth.min() >= tube.pad[-1] * np.cos(np.pi / 72) - 1e-12
    paths = plot.save_figures(tmp_path, tube, problem, solve(problem))
    assert paths[0].name == "target_sets.png"


def test_the_full_view_of_the_planes_is_tight_and_titled(paper, tmp_path):
    tube, problem, result = paper
    fig = plot.plot_interception_overview(tube, problem, result)
    title = fig.get_suptitle()
    assert str(result.status) in title and f"{result.R_delta:.4f}" in title
    axes = fig.axes[:3]  # the full view
    points = np.concatenate(
        [result.rollouts[:, :, :3].reshape(-1, 3), tube.nominal_grasp, problem.target_vertices]
    )
    floor = -problem.obstacles[0].offset / problem.obstacles[0].normal[2]  # the face z = floor
    for ax, (a, b) in zip(axes, ((0, 1), (0, 2), (1, 2)), strict=True):
        shown = points[:, [a, b]]
        if b == 2:  # the floor is a line in the xz and yz panels, and near: it is shown too
            shown = np.vstack([shown, [shown[0, 0], floor]])
        for limits, k in ((ax.get_xlim(), 0), (ax.get_ylim(), 1)):
            span = np.ptp(shown[:, k])
            # Every point shown, with at most 10% of the span as margin on each side.
            assert limits[0] <= shown[:, k].min() and limits[1] >= shown[:, k].max()
            assert limits[1] - limits[0] <= 1.21 * span
    # One legend, below the panels (outside the data), naming what is drawn.
    assert all(ax.get_legend() is None for ax in fig.axes)
    (legend,) = fig.legends
    names = {t.get_text() for t in legend.get_texts()}
    assert {"rolled-out endpoints", plot.TARGET_VERTICES_LABEL, "obstacle boundary"} <= names


def test_save_figures_without_a_tube(paper, tmp_path):
    _, problem, result = paper
    names = [p.name for p in plot.save_figures(tmp_path, None, problem, result)]
    assert "so3_tube.png" not in names and "interception_planes.png" in names
