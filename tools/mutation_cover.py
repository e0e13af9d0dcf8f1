"""Which tests can see a mutant: the tests whose run (fixtures included) executes its line.

A mutant of mutmut changes one function's lines; the rest of the program is the original. A
test whose run in the original program never executes the statement that the mutant changes
runs the same instructions with the mutant in place, so it passes as it did: running it
cannot kill the mutant. ``tools/mutation_fork.py --cover`` therefore runs each mutant against
only the tests of its list that execute its statement (in the list's order), and a mutant
that no test of the list reaches is recorded as survived without a run (``rc`` ``"unreached"``).

Two steps:

1. Trace the test list once on the original code, as a pytest plugin (``-p
   mutation_cover``, with ``tools/`` on ``PYTHONPATH``; the environment variable
   ``MUTATION_COVER`` names the output file, ``MUTATION_COVER_INCLUDE`` the traced file
   patterns, comma-separated, default ``*/reach/lifted.py``; with several files put
   ``{name}`` in the output name: one map per file, ``{name}`` its stem, since a map's line
   numbers are one file's). A fixture's lines are kept under the fixture's name
   and joined to every test that requests it: a module fixture runs in the setup of whichever
   test asks first, and that is another test when the list is cut.
2. :func:`reaching_tests` maps a mutant to the statement it changes (the smallest statement of
   the original file around each changed line; for a compound statement its header only, the
   part that runs when the statement is reached) and keeps the tests that executed a line of it.

Why this is sound here, and where it would not be: it assumes a test's path does not depend on
what earlier tests left behind. The tests share state only through fixtures, which step 1
accounts for, and through the caches of ``src/``. A cache breaks the argument only for a
mutant of a function whose results it holds: a later test could read what the mutant computed
in an earlier one without executing the line (and the trace shows it: a cached call's lines
are recorded under the first test only; ``lifted._tangent_cover``'s, for one). The caches on
this path (``_tangent_cover``, ``_quadratic_system``, ``_sphere_cover``) hold inputs of
``lifted_tube``, with read-only or copied arrays, and none of the mutated functions
(``lifted_tube`` and the helpers its pad block calls) is cached.
"""

from __future__ import annotations

import ast
import json
import os
import time
from pathlib import Path

OUTPUT = os.environ.get("MUTATION_COVER", "cover.json")
INCLUDE = os.environ.get("MUTATION_COVER_INCLUDE", "*/reach/lifted.py").split(",")


# --- step 1: the pytest plugin ---------------------------------------------------------------

_state: dict = {}


def pytest_configure(config):
    import coverage

    cov = coverage.Coverage(include=INCLUDE, data_file=None, branch=False)
    cov.start()
    _state.update(cov=cov, stack=["none"], tests={})


def _switch(name: str) -> None:
    _state["cov"].switch_context(name)


def _wrap_fixture(fixturedef):
    name = "fixture:" + fixturedef.argname
    _state["stack"].append(name)
    _switch(name)
    yield
    _state["stack"].pop()
    _switch(_state["stack"][-1])


def _wrap_test(item):
    _state["stack"][:] = ["test:" + item.nodeid]
    _switch(_state["stack"][0])
    start = time.process_time()
    yield
    _state["tests"][item.nodeid] = (time.process_time() - start, list(item.fixturenames))
    _state["stack"][:] = ["none"]
    _switch("none")


try:  # the hooks, only where pytest is there (the module is also imported by mutation_fork)
    import pytest

    @pytest.hookimpl(hookwrapper=True)
    def pytest_fixture_setup(fixturedef, request):
        yield from _wrap_fixture(fixturedef)

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        yield from _wrap_test(item)

except ImportError:  # pragma: no cover
    pass


def pytest_sessionfinish(session):
    cov = _state["cov"]
    cov.stop()
    data = cov.get_data()
    paths = sorted(data.measured_files())
    if "{name}" not in OUTPUT:
        _write(OUTPUT, data, paths)
        return
    for path in paths:  # one map per traced file: a map's lines are one file's
        _write(OUTPUT.replace("{name}", Path(path).stem), data, [path])


def _write(output: str, data, paths: list[str]) -> None:
    lines: dict[str, set[int]] = {}
    for path in paths:
        for line, contexts in data.contexts_by_lineno(path).items():
            for context in contexts:
                lines.setdefault(context, set()).add(line)
    fixtures = {k[8:]: sorted(v) for k, v in lines.items() if k.startswith("fixture:")}
    tests = {
        nodeid: {
            "lines": sorted(lines.get("test:" + nodeid, ())),
            "fixtures": [f for f in names if f in fixtures],
            "seconds": round(seconds, 3),
        }
        for nodeid, (seconds, names) in _state["tests"].items()
    }
    Path(output).write_text(json.dumps({"tests": tests, "fixtures": fixtures}), "utf-8")


# --- step 2: the tests that reach a mutant ---------------------------------------------------


def lines_per_test(cover: dict) -> dict[str, set[int]]:
    """Per test node id, every traced line its run executed, its fixtures' included."""
    fixtures = {k: set(v) for k, v in cover["fixtures"].items()}
    out = {}
    for nodeid, entry in cover["tests"].items():
        lines = set(entry["lines"])
        for name in entry["fixtures"]:
            lines |= fixtures.get(name, set())
        out[nodeid] = lines
    return out


def statement_lines(source: str) -> list[tuple[int, int]]:
    """Every statement's executable line range (1-based, inclusive): a simple statement whole,
    a compound one by its header (its body's statements are ranges of their own)."""
    ranges = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.stmt | ast.excepthandler):
            continue
        end = node.end_lineno
        header = getattr(node, "test", None) or getattr(node, "iter", None)
        if isinstance(node, ast.With | ast.AsyncWith):
            header = node.items[-1].context_expr
        if isinstance(node, ast.ExceptHandler):
            header = node.type or node
            end = node.lineno
        if isinstance(node, ast.FunctionDef | ast.ClassDef | ast.Try):
            header = node  # not mutated inside a block: only their own first line
            end = node.lineno
        elif header is not None and header is not node:
            end = header.end_lineno
        ranges.append((node.lineno, max(node.lineno, end)))
    return ranges


def reaching_tests(
    changed: dict[str, list[int]], source: str, cover: dict, pool: list[str]
) -> dict[str, list[str]]:
    """Per mutant, the tests of ``pool`` (in its order) that executed a changed statement.

    ``changed`` gives each mutant's changed lines as line numbers of the original file.
    """
    ranges = statement_lines(source)
    lines = lines_per_test(cover)
    missing = [t for t in pool if t not in lines]
    if missing:
        raise ValueError(f"the cover map has no entry for {missing[:3]} (trace the pool first)")
    out = {}
    for name, changed_lines in changed.items():
        wanted = set()
        for line in changed_lines:  # a comment or blank line between two changes: none
            around = [r for r in ranges if r[0] <= line <= r[1]]
            if around:
                first, last = min(around, key=lambda r: r[1] - r[0])
                wanted.update(range(first, last + 1))
        # No statement found (cannot happen for a mutmut edit): every test of the pool.
        out[name] = [t for t in pool if lines[t] & wanted] if wanted else list(pool)
    return out
