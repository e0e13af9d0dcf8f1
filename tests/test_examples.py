"""Every example runs in its --quick form, in-process, and says what it should."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SCRIPTS = sorted(EXAMPLES.glob("*.py"))

#: A line each example must print in --quick mode.
HEADLINES = {
    "01_scp_from_scratch.py": r"status\s+converged",
    "02_paper_interception.py": r"status\s+solved",
    "03_hcw_rendezvous.py": r"HCW\s+solved",
    "04_nonlinear_drag.py": r"status\s+solved",
    "05_own_problem.py": r"status\s+solved \(success=True\)",
    "06_online_interception.py": r"guarantee\s+kept at every step",
    "07_quadrotor_obstacles.py": r"dense check 0 crossings",
    "08_rendezvous_approach_cone.py": r"dense check 0 crossings",
    "09_powered_descent.py": r"dense check 0 crossings",
    # Optional: OpenSCvx's table (its crossings are its own result), or the missing extra named.
    "10_quadrotor_openscvx.py": r"openscvx (dense check \d+ crossings|not installed)",
}


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(f"example_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_example_is_known_and_indexed():
    assert [p.name for p in SCRIPTS] == sorted(HEADLINES)
    index = (EXAMPLES / "README.md").read_text(encoding="utf-8")
    for path in SCRIPTS:
        assert path.name in index, f"{path.name} is not listed in examples/README.md"


#: Examples whose --quick run takes over about 4 s on 2 cores.
SLOW = {
    "04_nonlinear_drag.py",
    "08_rendezvous_approach_cone.py",
    "09_powered_descent.py",
    "10_quadrotor_openscvx.py",  # JAX compiles OpenSCvx's problem: about 15 s
}


@pytest.mark.parametrize(
    "path",
    [pytest.param(p, marks=pytest.mark.slow) if p.name in SLOW else p for p in SCRIPTS],
    ids=[p.stem for p in SCRIPTS],
)
def test_example_runs_quick(path, capsys):
    module = _load(path)
    assert module.__doc__ and "teaches" in module.__doc__
    assert module.main(["--quick"]) == 0
    out = capsys.readouterr().out
    assert re.search(HEADLINES[path.name], out), out


def test_openscvx_example_says_so_without_openscvx(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "openscvx", None)  # `import openscvx` raises ImportError
    module = _load(EXAMPLES / "10_quadrotor_openscvx.py")
    assert module.main(["--quick"]) == 0
    assert "openscvx not installed" in capsys.readouterr().out


def test_example_writes_figures_with_plot(tmp_path, capsys):
    pytest.importorskip("matplotlib", reason="plotting needs the `plot` extra")
    module = _load(EXAMPLES / "01_scp_from_scratch.py")
    assert module.main(["--quick", "--plot", str(tmp_path)]) == 0
    for name in ("scp_convergence.png", "trajectory.png"):
        assert (tmp_path / name).stat().st_size > 5000
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize("N", [15, 40])
def test_example_01_keeps_the_whole_flight_out_of_the_zone(N):
    """Dense simulation of the exact flight (200 points per interval, piecewise-constant control)
    stays outside the disk with the sub-sampled keep-out; the samples-only form cuts it between
    samples at the quick size (what the fix is for)."""
    from rgocp.sequential import solve_scp

    module = _load(EXAMPLES / "01_scp_from_scratch.py")
    dt = 5.0 / N

    def flight(naive):
        problem, guess = module.build(N, dt, naive=naive)
        result = solve_scp(problem, guess, trust_radius=5.0, penalty=1e3)
        assert result.success, result.reason
        # An independent simulation: positions from the controls alone, from rest at the origin.
        u = result["u"]
        v = np.vstack([np.zeros((1, 2)), dt * np.cumsum(u, axis=0)])
        p = np.vstack([np.zeros((1, 2)), np.cumsum(dt * v[:-1] + 0.5 * dt**2 * u, axis=0)])
        np.testing.assert_allclose(p, result["p"], atol=1e-6)
        tau = np.linspace(0.0, dt, 201)[:, None, None]
        dense = p[None, :-1] + tau * v[None, :-1] + 0.5 * tau**2 * u[None]
        return np.linalg.norm(dense - module.CENTER, axis=-1).min() - module.RADIUS

    assert flight(naive=False) >= -1e-9
    if N == 15:
        assert flight(naive=True) < -0.01  # the samples-only optimum cuts the disk by ~4 cm
