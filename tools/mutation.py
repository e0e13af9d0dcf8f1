"""Run mutmut over the code that decides certificates, and print its counts per file.

The package is ``rgocp`` but lives in ``src/`` (``package-dir``), which mutmut cannot map to
the module names the tests import (it strips a leading ``src.`` and would call the gate
``ocp.assemble``). So this script stages a copy in the layout mutmut expects
(``<stage>/rgocp`` = ``src``, ``<stage>/tests``, ``<stage>/pyproject.toml`` with a
``[tool.mutmut]`` section) and runs ``mutmut run`` there. The stage is a scratch directory
(``.mutation/`` by default, ignored by git); mutmut's own commands (``mutmut results``,
``mutmut show NAME``) work from inside it afterwards.

Usage::

    python tools/mutation.py                 # every target below
    python tools/mutation.py 'rgocp.ocp.assemble.*'   # mutmut's own name patterns
    python tools/mutation.py --fresh ...     # drop the stage (and mutmut's cache) first
    python tools/mutation.py --resume ...    # only the mutants without a verdict yet
    python tools/mutation.py --resume --block 'omega_max = ' 'pad = orientation_pad' \
        'rgocp.reach.lifted.x_lifted_tube__mutmut_*'   # the mutants of one block of lines

mutmut reruns every mutant that a name pattern matches (it keeps its verdicts only on a run
without patterns), so ``--resume`` expands the patterns to the mutants the stage has no
verdict for. One worker by default (``--max-children``): a mutant's tests are the module
fixtures' solves, and the machine is shared.

Documented in docs/mutation.md, with the results of the last recorded run.
"""

from __future__ import annotations

import argparse
import ast
import collections
import fnmatch
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: The files mutated, as paths inside the stage.
TARGETS = (
    "rgocp/ocp/assemble.py",
    "rgocp/ocp/certificate.py",
    "rgocp/ocp/between_samples.py",
    "rgocp/ocp/brouwer.py",
    "rgocp/reach/lifted.py",
    "rgocp/reach/thinning.py",
    "rgocp/reach/refined_cover.py",
    "rgocp/reach/facet_pad.py",
    "rgocp/reach/boundary_curvature.py",
    "rgocp/reach/axisymmetric_taylor.py",
)

#: The functions that decide a certificate, as mutmut's name patterns (the default run): the
#: whole gate and re-check; of the between-sample bounds the grid the re-check evaluates (not
#: the program's a-priori rows: ``prior_*``, ``substeps_for``, ``ocp.limits``, which only
#: make the program's answers pass or fail the re-check); the Brouwer certificate and its limit
#: rows (ocp/brouwer.py); the Gronwall pad (the closed form's pad lives in
#: reach/axisymmetric.py); the thinned polytope's excess (reach/thinning.py); the pads of
#: the refined cover (reach/refined_cover.py, every function: the cover term, the gaps and
#: their search), the per-direction pads (reach/facet_pad.py, not the report's methods), the
#: per-sample boundary case (reach/boundary_curvature.py) and the axisymmetric Taylor pad
#: (reach/axisymmetric_taylor.py), whole (tenth run, docs/mutation.md).
FUNCTIONS = (
    "rgocp.ocp.assemble.*",
    "rgocp.ocp.certificate.*",
    "rgocp.ocp.between_samples.x_bending_components__mutmut_*",
    "rgocp.ocp.between_samples.x_limited_components__mutmut_*",
    "rgocp.ocp.between_samples.x_interval_grid__mutmut_*",
    "rgocp.ocp.between_samples.x__grid_of__mutmut_*",
    "rgocp.ocp.between_samples.x__set_spread__mutmut_*",
    "rgocp.ocp.between_samples.xǁIntervalGridǁ__init____mutmut_*",
    "rgocp.ocp.between_samples.xǁIntervalGridǁnominal__mutmut_*",
    "rgocp.ocp.between_samples.xǁIntervalGridǁcurvature__mutmut_*",
    "rgocp.ocp.between_samples.xǁIntervalGridǁworst__mutmut_*",
    "rgocp.ocp.brouwer.xǁBrouwerCertifierǁcheck__mutmut_*",
    "rgocp.ocp.brouwer.x_limit_rows__mutmut_*",
    "rgocp.reach.lifted.x_lifted_tube__mutmut_*",
    "rgocp.reach.thinning.*",
    "rgocp.reach.refined_cover.*",
    "rgocp.reach.facet_pad.x_directional_sample_miss__mutmut_*",
    "rgocp.reach.facet_pad.x_direction_pads__mutmut_*",
    "rgocp.reach.facet_pad.x_direction_pad_set__mutmut_*",
    "rgocp.reach.facet_pad.x_chosen_target_set__mutmut_*",
    "rgocp.reach.boundary_curvature.*",
    "rgocp.reach.axisymmetric_taylor.*",
)

#: The quick tests that exercise those files.
TESTS = (
    "tests/test_gate.py",
    "tests/test_between_samples.py",
    "tests/test_certified_scp.py",
    "tests/test_general_bound.py",
    "tests/test_lifted.py",
    "tests/test_thinning.py",
    "tests/test_axisymmetric.py",
    "tests/test_containment.py",
    "tests/test_verify.py",
    "tests/test_refined_cover.py",
    "tests/test_facet_pad.py",
    "tests/test_boundary_curvature.py",
    "tests/test_boundary_curvature_constants.py",
    "tests/test_axisymmetric_taylor.py",
    # lifted_tube's pad checked against independent motions (the interior samples' route, the
    # grid's interior term, the rate pads): the twelfth and thirteenth runs' 16 fail-open
    # lifted_tube mutants were killed only by tests in these files (docs/mutation.md).
    "tests/test_boundary_jacobians.py",
    "tests/test_world_orientation.py",
    "tests/test_world_rates.py",
    # the other callers of lifted_tube (mutC37): a mutant of the tube met only there survived
    "tests/test_gates.py",
    "tests/test_sensitivity_error.py",
    "tests/test_refined_rates.py",
    "tests/test_local_bounds.py",
    "tests/test_online_cycle.py",
    "tests/test_public_api.py",
)


def _toml_list(items: tuple[str, ...] | list[str]) -> str:
    return "[" + ", ".join(f'"{item}"' for item in items) + "]"


def stage(where: Path, fresh: bool) -> None:
    """Copy the package, the tests and the project file into ``where`` for mutmut."""
    if fresh and where.exists():
        shutil.rmtree(where)
    where.mkdir(parents=True, exist_ok=True)
    for name, source in (("rgocp", ROOT / "src"), ("tests", ROOT / "tests")):
        target = where / name
        if target.exists():
            shutil.rmtree(target)
        shutil.copytree(source, target, ignore=shutil.ignore_patterns("__pycache__"))
    tests = [t for t in TESTS if (ROOT / t).exists()]
    config = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    config += (
        "\n[tool.mutmut]\n"
        'source_paths = ["rgocp"]\n'
        f"only_mutate = {_toml_list(TARGETS)}\n"
        f"pytest_add_cli_args_test_selection = {_toml_list(tests)}\n"
        'pytest_add_cli_args = ["-m", "not slow", "-x", "-q", "-p", "no:cacheprovider"]\n'
    )
    (where / "pyproject.toml").write_text(config, encoding="utf-8")


def verdicts(where: Path) -> list[tuple[str, str]]:
    """Every mutant's name and state, from ``mutmut results --all``."""
    out = subprocess.run(
        [sys.executable, "-m", "mutmut", "results", "--all", "true"],
        cwd=where,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    rows = (line.strip().rpartition(": ") for line in out.splitlines())
    return [(name, state) for name, _, state in rows if "__mutmut_" in name]


def counts(where: Path) -> dict[str, collections.Counter]:
    """Per file, how many mutants ended in each state."""
    table: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for name, state in verdicts(where):
        table[name.split(".x")[0]][state] += 1
    return table


def unchecked(where: Path, patterns: list[str]) -> list[str]:
    """The mutants matching ``patterns`` that have no verdict in the stage yet."""
    if not (where / "mutants").exists():
        return patterns  # nothing generated yet: every mutant is new
    return [
        name
        for name, state in verdicts(where)
        if state == "not checked" and any(fnmatch.fnmatchcase(name, p) for p in patterns)
    ]


def _block(original: list[str], start: str, end: str) -> tuple[int, int]:
    """First and last line of ``original`` from ``start`` to the end of ``end``'s statement."""
    first = next(i for i, line in enumerate(original) if start in line)
    last = next(i for i in range(first, len(original)) if end in original[i])
    depth = 0  # extend to the end of that statement (its brackets closed)
    for i in range(last, len(original)):
        depth += sum(original[i].count(c) for c in "([{") - sum(original[i].count(c) for c in ")]}")
        if depth <= 0:
            return first, i
    return first, len(original) - 1


def in_block(where: Path, patterns: list[str], start: str, end: str) -> list[str]:
    """The generated mutants matching ``patterns`` whose changed lines all lie in one block of
    their original function: from the first line containing ``start`` to the end of the first
    statement after it whose line contains ``end``. Needs the mutants (any earlier run)."""
    chosen = []
    for path in sorted({p.split(".x")[0] for p in patterns}):
        source = (where / "mutants" / (path.replace(".", "/") + ".py")).read_text("utf-8")
        lines = source.splitlines()
        functions = {
            node.name: lines[node.lineno - 1 : node.end_lineno]
            for node in ast.parse(source).body
            if isinstance(node, ast.FunctionDef) and "__mutmut_" in node.name
        }
        for name, body in functions.items():
            stem, _, number = name.rpartition("__mutmut_")
            full = f"{path}.{name}"
            if number == "orig" or not any(fnmatch.fnmatchcase(full, p) for p in patterns):
                continue
            original = functions[f"{stem}__mutmut_orig"]
            first, last = _block(original, start, end)
            body = [line.replace(name, f"{stem}__mutmut_orig") for line in body]
            pairs = list(zip(original, body, strict=False))
            head = next((i for i, (a, b) in enumerate(pairs) if a != b), len(pairs))
            back = list(zip(original[::-1], body[::-1], strict=False))
            tail = next((i for i, (a, b) in enumerate(back) if a != b), len(back))
            if first <= head and len(original) - tail - 1 <= last:
                chosen.append(full)
    return chosen


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("patterns", nargs="*", help="mutmut name patterns (default: FUNCTIONS)")
    parser.add_argument("--stage", type=Path, default=ROOT / ".mutation")
    parser.add_argument("--fresh", action="store_true", help="drop the stage and its cache first")
    parser.add_argument("--resume", action="store_true", help="skip mutants with a verdict")
    parser.add_argument("--max-children", type=int, default=1)
    parser.add_argument(
        "--block",
        nargs=2,
        metavar=("START", "END"),
        help="only the mutants changing lines from START to END's statement (see in_block)",
    )
    args = parser.parse_args(argv)
    stage(args.stage, args.fresh)
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    patterns = args.patterns or list(FUNCTIONS)
    if args.block:
        if not (args.stage / "mutants").exists():
            print("--block reads the generated mutants: run the patterns once without it first")
            return 2
        patterns = in_block(args.stage, patterns, *args.block)
    if args.resume:
        patterns = unchecked(args.stage, patterns)
        if not patterns:
            print("every mutant matching the patterns has a verdict")
            return 0
    command = [sys.executable, "-m", "mutmut", "run", "--max-children", str(args.max_children)]
    run = subprocess.run(
        [*command, *patterns],
        cwd=args.stage,
        env=env,
    )
    for module, states in sorted(counts(args.stage).items()):
        print(module, dict(sorted(states.items())))
    return run.returncode


if __name__ == "__main__":
    raise SystemExit(main())
