"""Smoke test of ``python -m rgocp.bench hard``: rows print, certificates sit above the limit."""

import pytest
from test_bench_reach import parse_table

from rgocp.bench.__main__ import main
from rgocp.bench.hard_tumbles import _WIDE, CASES, COLUMNS, run


def test_hard_benchmark_prints_its_table(capsys):
    assert main(["hard", "--realisations", "2000", "--cases", "paper, 20 samples"]) == 0
    header, rows = parse_table(capsys.readouterr().out)
    assert tuple(header) == COLUMNS
    (row,) = rows
    # The certified set contains the realisations, so no certificate is below their limit; the
    # pad is not below the bare hull's measured miss.
    assert float(row["x limit"]) >= 1.0
    assert float(row["pad / miss"]) >= 1.0
    # 20 boundary samples: the refined cover sets the pad (28.1 mm against a bare-hull miss of
    # 23.8), which the per-direction polytope does not beat, so the program gets the hull.
    assert row["target set"] != "per-direction"
    assert float(row["pad / miss"]) <= 1.5


def test_refused_cases_are_rows(monkeypatch):
    # An 80-degree orientation ball tumbling at 0.3 rad/s for 60 s: the pad is metres, so the
    # case is refused at once (0.4 s) with the key to change; the table keeps it as a row.
    case = ({"orientation_radius": 1.4, "omega": [0.0, 0.3, 0.0]}, {"N": 60, **_WIDE})
    monkeypatch.setitem(CASES, "refused", case)
    (row,) = run(500, ["refused"])
    assert "R_delta (N)" not in row
    assert row["note"].startswith("refused: The certified pad")
    assert "`target.samples`" in row["note"]


def test_unknown_cases_are_named():
    with pytest.raises(ValueError, match="Unknown cases"):
        run(10, ["nope"])


def test_cap_extremes_are_the_caps_farthest_points():
    # Against a brute force over dense rotations of the ball (scipy's Rotation, half on its
    # boundary): every extreme is a point of some cap (a realisation) and no sampled rotation
    # of any u goes farther along b; a cap of half the radius is caught as too short.
    import numpy as np
    from scipy.spatial.transform import Rotation

    from rgocp.bench.hard_tumbles import _cap_extremes

    rng = np.random.default_rng(5)
    size, rho = 1.3, 0.3
    u = rng.normal(size=(4, 3))
    u *= size / np.linalg.norm(u, axis=1, keepdims=True)
    b = rng.normal(size=(300, 3))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    b[:3] = u[:3] / size  # directions inside a cap: the extreme is size b itself
    xi = rng.normal(size=(20_000, 3))
    xi *= rho / np.linalg.norm(xi, axis=1, keepdims=True)
    xi[10_000:] *= rng.random((10_000, 1)) ** (1 / 3)
    moved = np.einsum("kij,uj->kui", Rotation.from_rotvec(xi).as_matrix(), u).reshape(-1, 3)
    brute = (b @ moved.T).max(1)

    p = _cap_extremes(u, b, rho)
    assert np.allclose(np.linalg.norm(p, axis=1), size, rtol=0, atol=1e-12)
    angles = np.arccos(np.clip(p @ u.T / size**2, -1, 1)).min(1)
    assert np.all(angles <= rho + 1e-9)
    values = np.sum(p * b, axis=1)
    assert np.all(values >= brute - 1e-12)
    assert np.allclose(values[:3], size, rtol=0, atol=1e-12)
    # The brute force is dense enough to see a too short turn.
    short = np.sum(_cap_extremes(u, b, rho / 2) * b, axis=1)
    assert np.any(short < brute - 1e-3)
