"""The hand-made mutants of issue 19's audit, each run against the tests of its module.

Each mutant is a copy of ``src`` (imported as ``rgocp`` through ``PYTHONPATH``) with one edit
that breaks a certificate; a test of the quick subset must fail on every one of them. mutmut
(``tools/mutation.py``) makes operator-level mutants; these are the statement-level ones the
audit found surviving (a row dropped, a term dropped, a verdict forced).

Usage::

    python tools/hand_mutants.py            # prints one line per mutant, exit 1 if one survives
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: name: (file under src, text replaced, replacement, the tests run).
MUTANTS = {
    "re-check without its velocity row": (
        "ocp/certificate.py",
        "    if p.v_max is not None:\n        vel = np.asarray(p.dynamics.velocity_indices)",
        "    if False:\n        vel = np.asarray(p.dynamics.velocity_indices)",
        "tests/test_gate.py",
    ),
    "re-check ignoring the control set's spread in the state rows": (
        "ocp/certificate.py",
        "_state_worst(p, u, x, R, response, spread)",
        "_state_worst(p, u, x, 0.0, response, spread)",
        "tests/test_gate.py",
    ),
    "re-check without its control-limit row": (
        "ocp/certificate.py",
        '    out.append(Excess("control", excess, excess / p.u_max, f"u_max: worst control '
        '{worst_u:.9g}"))\n',
        "",
        "tests/test_gate.py",
    ),
    "Brouwer certificate always certified": (
        "ocp/brouwer.py",
        "holds = rank_ok and worst <= 0.0",
        "holds = True",
        "tests/test_certified_scp.py",
    ),
    "Brouwer limit rows without K": (
        "ocp/brouwer.py",
        "limits = (X[:, comps] * signs + R * spread + R**2 * khalf - bounds)",
        "limits = (X[:, comps] * signs + R * spread - bounds)",
        "tests/test_certified_scp.py",
    ),
    "Brouwer limit rows without the bound's validity region": (
        "ocp/brouwer.py",
        "    if b.region is not None:\n        lower = np.maximum(lower, b.region[0])\n"
        "        upper = np.minimum(upper, b.region[1])\n",
        "",
        "tests/test_certified_scp.py",
    ),
    "lifted pad without its interior case (step 6)": (
        "reach/lifted.py",
        "pad_second = np.maximum(boundary_miss, interior_miss)",
        "pad_second = boundary_miss",
        "tests/test_lifted.py",
    ),
    # mutmut's lifted_tube 724 and 730 before L_f moved into _segment_lipschitz (seventh run):
    # fail-open only where L_P c_b >= 1, which no non-vacuous tube reaches.
    "lifted L_f solved up to L_P c < 2 (a negative bound past 1)": (
        "reach/lifted.py",
        "return np.where(jacobian * chord < 1.0,",
        "return np.where(jacobian * chord < 2.0,",
        "tests/test_lifted.py",
    ),
    "lifted L_f as |r| / L_P where L_P c >= 1": (
        "reach/lifted.py",
        "np.minimum(size * jacobian, solved), size * jacobian)",
        "np.minimum(size * jacobian, solved), size / jacobian)",
        "tests/test_lifted.py",
    ),
}


def main() -> int:
    survivors = 0
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as scratch:
        for name, (path, old, new, tests) in MUTANTS.items():
            copy = Path(scratch) / "rgocp"
            if copy.exists():
                shutil.rmtree(copy)
            shutil.copytree(ROOT / "src", copy, ignore=shutil.ignore_patterns("__pycache__"))
            text = (copy / path).read_text(encoding="utf-8")
            if text.count(old) != 1:
                print(f"stale: {name} (the text to replace is not in {path} once)")
                survivors += 1
                continue
            (copy / path).write_text(text.replace(old, new), encoding="utf-8")
            run = subprocess.run(
                [sys.executable, "-m", "pytest", "-q", "-x", "-m", "not slow", "-p",
                 "no:cacheprovider", tests],
                cwd=ROOT,
                env=dict(env, PYTHONPATH=scratch),
                capture_output=True,
                text=True,
            )  # fmt: skip
            killed = run.returncode != 0
            survivors += not killed
            failed = [line for line in run.stdout.splitlines() if line.startswith("FAILED")]
            print(f"{'killed' if killed else 'SURVIVED'}: {name}  {failed[0] if failed else ''}")
    return 1 if survivors else 0


if __name__ == "__main__":
    raise SystemExit(main())
