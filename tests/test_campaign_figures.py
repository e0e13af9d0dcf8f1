"""Campaign figures: written for the tables they apply to, refused for those they do not."""

import math

import pytest

from rgocp.campaign.figures import earliest_curve, feasibility_map, save_figures
from rgocp.errors import InvalidInputError

pytest.importorskip("matplotlib", reason="figures need the plot extra")


def _rows(earliest=False):
    rows = []
    for i, (radius, u_max) in enumerate((r, u) for r in (0.1, 0.2, 0.3) for u in (0.5, 0.8)):
        solved = not (radius == 0.3 and u_max == 0.5)
        row = {"case": i, "target.orientation_radius": radius, "chaser.u_max": u_max}
        row |= {"status": "solved" if solved else "infeasible", "T_f": 30.0}
        row["R_delta"] = 0.01 * (1 + radius) if solved else math.nan
        if earliest:
            row["earliest_T_f"] = 25.0 + 10 * radius if solved else math.nan
        rows.append(row)
    return rows


def test_map_and_curve_are_written(tmp_path):
    swept = ["target.orientation_radius", "chaser.u_max"]
    written = save_figures(tmp_path, _rows(earliest=True), swept)
    assert [p.name for p in written] == ["feasibility.png", "earliest.png"]
    for path in written:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 5000
    assert save_figures(tmp_path / "none", _rows(), ["chaser.u_max"]) == []


def test_figures_refuse_tables_they_cannot_draw(tmp_path):
    rows = _rows()
    with pytest.raises(InvalidInputError, match="one case per"):
        feasibility_map(
            [*rows, dict(rows[0], case=99)],
            "target.orientation_radius",
            "chaser.u_max",
            tmp_path / "x.png",
        )
    with pytest.raises(InvalidInputError, match="--earliest"):
        earliest_curve(rows, tmp_path / "y.png")
    with pytest.raises(InvalidInputError, match=r"column `chaser\.v_max`"):
        feasibility_map(rows, "chaser.v_max", "chaser.u_max", tmp_path / "z.png")


def test_axis_labels_carry_units():
    from rgocp.campaign.figures import LABELS, label

    assert label("chaser.u_max").endswith("[N]")
    assert label("target.orientation_radius").endswith("[rad]")
    assert all(text.endswith("]") for text in LABELS.values())
    # A key without its own label takes the unit `rgocp scenario` writes beside it.
    assert label("target.grasp_point") == "target.grasp_point [m]"
    assert label("made.up") == "made.up"
