"""Every example runs in its --quick form, in-process, and says what it should."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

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
SLOW = {"04_nonlinear_drag.py", "08_rendezvous_approach_cone.py", "09_powered_descent.py"}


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


def test_example_writes_figures_with_plot(tmp_path, capsys):
    pytest.importorskip("matplotlib", reason="plotting needs the `plot` extra")
    module = _load(EXAMPLES / "01_scp_from_scratch.py")
    assert module.main(["--quick", "--plot", str(tmp_path)]) == 0
    for name in ("scp_convergence.png", "trajectory.png"):
        assert (tmp_path / name).stat().st_size > 5000
    assert "wrote" in capsys.readouterr().out
