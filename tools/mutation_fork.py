"""Run a block of mutmut's mutants of one file through a fork server, without mutmut's runs.

``tools/mutation.py`` runs ``mutmut run``, which on a fresh stage traces the whole test list
(15 minutes under load) and then starts a process per mutant that imports the mutated file
again (``lifted.py`` becomes 900 000 lines, a minute or more to import on shared cores). This
script stages like ``tools/mutation.py`` but mutates only ``--file``, generates its mutants
with mutmut's own generator, picks those of ``--block`` (the same rule as
:func:`mutation.in_block`), imports the mutated package and the tests once, and forks one child
per mutant that selects it (``MUTANT_UNDER_TEST``'s module global) and runs the given tests
with ``-x`` in the order given (cheap, sensitive tests first). A verdict is pytest's exit code:
1 killed, 0 survived; anything else is printed as it is.

Usage::

    python tools/mutation_fork.py --stage /tmp/stage --file rgocp/reach/lifted.py \
        --function lifted_tube --block 'omega_max = ' 'pad = orientation_pad' \
        --tests tests.txt --out results.jsonl [--first 1172 ... 833 ...] [--stop-at EPOCH]

``tests.txt`` holds one pytest node id per line. ``results.jsonl`` gets one line per mutant
(name, exit code, wall seconds, the child's CPU seconds, and with ``--cover`` how many tests it
ran); a rerun skips the mutants it already holds. Each child's pytest output is kept in
``<out>.logs/``.

``--cover cover.json`` (a trace of the test list on the original code, see
``tools/mutation_cover.py``) runs each mutant against only the tests of the list that execute
the statement it changes, in the list's order; a mutant no test reaches is written as
``"unreached"`` (survived, no run).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path

import mutation  # tools/mutation.py, next to this file
import mutation_cover  # tools/mutation_cover.py


def generate(stage: Path, target: str) -> None:
    """Stage the worktree with ``target`` the only mutated file, and generate its mutants."""
    mutation.TARGETS = (target,)
    stage = stage.resolve()
    mutation.stage(stage, fresh=True)
    os.chdir(stage)
    from mutmut.__main__ import create_mutants, store_lines_covered_by_tests
    from mutmut.configuration import config, get_mutants_dir
    from mutmut.mutation.trampoline import set_mutant_under_test
    from mutmut.utils.file_utils import copy_also_copy_files, copy_src_dir, setup_source_paths

    set_mutant_under_test("mutant_generation")
    config()
    os.makedirs(get_mutants_dir(), exist_ok=True)
    copy_src_dir()
    copy_also_copy_files()
    setup_source_paths()
    store_lines_covered_by_tests()
    print(create_mutants(1))


def changed_lines(stage: Path, target: str, names: list[str]) -> dict[str, list[int]]:
    """Per mutant of ``names`` (all of one file), the lines it changes, as line numbers of the
    original file ``<stage>/<target>`` (mutmut keeps each function's text, renamed)."""
    import ast

    module = target.removesuffix(".py").replace("/", ".")
    mutated = stage / "mutants" / target
    lines = mutated.read_text("utf-8").splitlines()
    # mutmut's span file: each generated function's first and last line (parsing the mutated
    # file instead takes minutes)
    spans = json.loads(mutated.with_name(mutated.name + ".spans").read_text("utf-8"))["spans"]
    bodies = {name: (a, lines[a - 1 : b]) for name, (a, b) in spans.items()}
    source = (stage / target).read_text("utf-8")
    starts = {
        node.name: node.lineno
        for node in ast.parse(source).body
        if isinstance(node, ast.FunctionDef | ast.ClassDef)
    }
    original = source.splitlines()
    out = {}
    for name in names:
        short = name.removeprefix(module + ".")
        stem = short.rpartition("__mutmut_")[0]
        _, orig = bodies[f"{stem}__mutmut_orig"]
        _, body = bodies[short]
        start = starts[stem.removeprefix("x_")]  # module-level functions only
        # a span starts with the blank lines before the function: line `lead` is its `def`
        lead = next(i for i, line in enumerate(orig) if line.startswith(("def ", "async def ")))
        start -= lead
        text = [line.replace(f"{stem}__mutmut_orig", stem.removeprefix("x_")) for line in orig]
        while text and not text[-1].strip():
            text.pop()
        if text[lead:] != original[start - 1 + lead : start - 1 + len(text)]:
            raise ValueError(f"{stem}'s text in the stage differs from {target}")
        body = [line.replace(short, f"{stem}__mutmut_orig") for line in body]
        head = next((i for i, (a, b) in enumerate(zip(orig, body, strict=False)) if a != b), 0)
        back = list(zip(orig[::-1], body[::-1], strict=False))
        tail = next((i for i, (a, b) in enumerate(back) if a != b), 0)
        last = max(head, len(orig) - tail - 1)
        out[name] = [start + i for i in range(head, last + 1)]
    return out


def run(
    stage: Path,
    names: list[str],
    tests: list[str] | dict[str, list[str]],
    out: Path,
    stop_at: float,
    marker: str = "not slow",
) -> None:
    """One forked child per mutant of ``names`` not yet in ``out``; ``tests`` one list for
    all, or a list per mutant (an empty one: written as ``"unreached"``, not run); ``marker``
    pytest's ``-m`` (``""``: the slow tests too, for a second pass over the survivors)."""
    # Absolute: after the chdir a relative entry on sys.path would name no directory, and the
    # tests would import the installed, unmutated package (every mutant "survives"; mut35).
    mutants = stage.resolve() / "mutants"
    os.chdir(mutants)
    sys.path.insert(0, str(mutants))
    import pytest
    from mutmut.mutation import trampoline

    # --tb=no: a traceback through the mutated file costs minutes (pytest parses all of it).
    args = ["-p", "no:cacheprovider", *(["-m", marker] if marker else []), "-q", "--tb=no", "-rf"]
    per = tests if isinstance(tests, dict) else dict.fromkeys(names, tests)
    files = sorted({t.split("::")[0] for ids in per.values() for t in ids})
    pytest.main(["--collect-only", *args, *files])
    package = sys.modules.get("rgocp")
    if package is None or not str(package.__file__).startswith(str(mutants)):
        raise RuntimeError(
            f"the tests import rgocp from {package and package.__file__}, not the stage"
        )
    logs = out.with_suffix(".logs")
    logs.mkdir(exist_ok=True)
    done = {json.loads(line)["name"] for line in out.open()} if out.exists() else set()
    for name in names:
        if name in done:
            continue
        if time.time() > stop_at:
            print("stop time reached")
            return
        if not per[name]:
            with out.open("a") as f:
                f.write(json.dumps({"name": name, "rc": "unreached", "seconds": 0.0}) + "\n")
            print(name, "unreached", flush=True)
            continue
        start = time.time()
        pid = os.fork()
        if pid == 0:  # the child: its own mutant, its own output
            fd = os.open(logs / f"{name.rpartition('.')[2]}.log", os.O_WRONLY | os.O_CREAT)
            os.ftruncate(fd, 0)
            os.dup2(fd, 1)
            os.dup2(fd, 2)
            trampoline.set_mutant_under_test(name)
            try:
                code = int(pytest.main(["-x", *args, *per[name]]))
            except BaseException:
                code = 99
            os._exit(code)
        code: int | str = "timeout"
        cpu = float("nan")
        while time.time() - start < 900:
            done_pid, status, usage = os.wait4(pid, os.WNOHANG)
            if done_pid:
                code = os.waitstatus_to_exitcode(status)
                cpu = usage.ru_utime + usage.ru_stime  # the child's process CPU
                break
            time.sleep(0.5)
        else:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        seconds = round(time.time() - start, 1)
        with out.open("a") as f:
            entry = {"name": name, "rc": code, "seconds": seconds, "cpu": round(cpu, 2)}
            if isinstance(tests, dict):
                entry["tests"] = len(per[name])
            f.write(json.dumps(entry) + "\n")
        print(name, code, seconds, flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stage", type=Path, required=True)
    parser.add_argument("--file", required=True, help="the file mutated, inside the stage")
    parser.add_argument("--function", required=True, help="the function whose mutants run")
    parser.add_argument("--block", nargs=2, metavar=("START", "END"), required=True)
    parser.add_argument("--tests", type=Path, required=True, help="pytest node ids, in order")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument(
        "--first", type=int, nargs="*", default=[], help="mutants run first, in this order"
    )
    parser.add_argument("--stop-at", type=float, default=float("inf"), help="epoch seconds")
    parser.add_argument("--reuse", action="store_true", help="keep the stage's mutants")
    parser.add_argument(
        "--cover",
        type=Path,
        help="a trace of the tests (tools/mutation_cover.py): run each "
        "mutant against the tests that reach its statement only",
    )
    args = parser.parse_args()
    out, tests = args.out.resolve(), args.tests.resolve().read_text().split()
    if not args.reuse:
        generate(args.stage, args.file)
    module = args.file.removesuffix(".py").replace("/", ".")
    pattern = f"{module}.x_{args.function}__mutmut_*"
    names = mutation.in_block(args.stage, [pattern], *args.block)
    first = {f"{module}.x_{args.function}__mutmut_{n}": i for i, n in enumerate(args.first)}
    names.sort(key=lambda n: (first.get(n, len(first)), int(n.rpartition("_")[2])))
    print(len(names), "mutants in the block")
    if args.cover:
        cover = json.loads(args.cover.read_text("utf-8"))
        source = (args.stage / args.file).read_text("utf-8")
        changed = changed_lines(args.stage, args.file, names)
        tests = mutation_cover.reaching_tests(changed, source, cover, tests)
    run(args.stage, names, tests, out, args.stop_at)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
