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
(name, exit code, seconds); a rerun skips the mutants it already holds. Each child's pytest
output is kept in ``<out>.logs/``.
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


def generate(stage: Path, target: str) -> None:
    """Stage the worktree with ``target`` the only mutated file, and generate its mutants."""
    mutation.TARGETS = (target,)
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


def run(stage: Path, names: list[str], tests: list[str], out: Path, stop_at: float) -> None:
    """One forked child per mutant of ``names`` not yet in ``out``."""
    mutants = stage / "mutants"
    os.chdir(mutants)
    sys.path.insert(0, str(mutants))
    import pytest
    from mutmut.mutation import trampoline

    # --tb=no: a traceback through the mutated file costs minutes (pytest parses all of it).
    args = ["-p", "no:cacheprovider", "-m", "not slow", "-q", "--tb=no", "-rf"]
    pytest.main(["--collect-only", *args, *sorted({t.split("::")[0] for t in tests})])
    logs = out.with_suffix(".logs")
    logs.mkdir(exist_ok=True)
    done = {json.loads(line)["name"] for line in out.open()} if out.exists() else set()
    for name in names:
        if name in done:
            continue
        if time.time() > stop_at:
            print("stop time reached")
            return
        start = time.time()
        pid = os.fork()
        if pid == 0:  # the child: its own mutant, its own output
            fd = os.open(logs / f"{name.rpartition('.')[2]}.log", os.O_WRONLY | os.O_CREAT)
            os.ftruncate(fd, 0)
            os.dup2(fd, 1)
            os.dup2(fd, 2)
            trampoline.set_mutant_under_test(name)
            try:
                code = int(pytest.main(["-x", *args, *tests]))
            except BaseException:
                code = 99
            os._exit(code)
        code: int | str = "timeout"
        while time.time() - start < 900:
            done_pid, status = os.waitpid(pid, os.WNOHANG)
            if done_pid:
                code = os.waitstatus_to_exitcode(status)
                break
            time.sleep(0.5)
        else:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        seconds = round(time.time() - start, 1)
        with out.open("a") as f:
            f.write(json.dumps({"name": name, "rc": code, "seconds": seconds}) + "\n")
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
    run(args.stage, names, tests, out, args.stop_at)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
