"""The package's import graph has no cycle: data flows one way (STYLE.md, "Layers").

Every ``import`` of an rgocp module in ``src/``, at module level or inside a function, is an
edge; ``from .x import y`` resolves to the module ``x`` (a package to its ``__init__``). A cycle
means two modules that cannot be read, tested or changed apart.
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"


def _module_name(path: Path) -> str:
    parts = ["rgocp", *path.relative_to(SRC).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _graph() -> dict[str, set[str]]:
    modules = {_module_name(path): path for path in SRC.rglob("*.py")}
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")
                    base = base[: len(base) - node.level + 1]
                    target = ".".join([*base, *([node.module] if node.module else [])])
                else:
                    target = node.module or ""
                # `from package import module` depends on the module; any other name on the
                # package (its __init__).
                submodules = [f"{target}.{alias.name}" for alias in node.names]
                candidates = [c for c in submodules if c in modules]
                if len(candidates) < len(submodules):
                    candidates.append(target)
            elif isinstance(node, ast.Import):
                candidates = [alias.name for alias in node.names]
            else:
                continue
            for candidate in candidates:
                if candidate in modules and candidate != name:
                    graph[name].add(candidate)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_the_walker_sees_a_cycle_when_there_is_one():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]
    assert "rgocp.ocp.certificate" in _graph()["rgocp.ocp.assemble"]  # edges are found


def test_no_import_cycle_in_src():
    cycles = _cycles(_graph())
    assert not cycles, "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_the_default_solve_never_imports_cvxpy():
    """The facet QP (PIQP), the conic path and the nonlinear SCP (Clarabel direct, its start a
    sparse QP) need no cvxpy: a fresh process that solves the paper problem through them and
    the drag problem must not load it (a 0.5 s import on every command)."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from rgocp import scenario\n"
        "from rgocp.ocp import solve\n"
        "_, p = scenario.build(scenario.load('paper'))\n"
        "assert solve(p, solver='qp:piqp').certified\n"
        "assert solve(p.replace(containment='exact'), solver='conic:clarabel').certified\n"
        "_, drag = scenario.build(scenario.load('drag'))\n"
        "assert solve(drag, method='scp').certified\n"
        "print('cvxpy' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "False"


def _result_builders(source: str) -> int:
    """Calls in ``source`` that make an ``RGOCPResult``: ``RGOCPResult(...)`` or any of its
    class methods (``RGOCPResult.unsolved(...)``)."""
    count = 0
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call):
            f = node.func
            named = isinstance(f, ast.Name) and f.id == "RGOCPResult"
            method = (
                isinstance(f, ast.Attribute)
                and isinstance(f.value, ast.Name)
                and f.value.id == "RGOCPResult"
            )
            count += named or method
    return count


def test_results_are_made_by_the_gate_alone():
    """Issue 19: one module (``ocp/assemble.py``) turns every raw answer into a result, so no
    path can certify itself; ``result.py`` defines the class."""
    assert _result_builders("x = RGOCPResult(status=s)\ny = RGOCPResult.unsolved(p)") == 2
    allowed = {SRC / "ocp" / "assemble.py", SRC / "ocp" / "result.py"}
    elsewhere = {
        str(path.relative_to(SRC)): n
        for path in SRC.rglob("*.py")
        if path not in allowed and (n := _result_builders(path.read_text(encoding="utf-8")))
    }
    assert not elsewhere, f"RGOCPResult made outside ocp/assemble.py: {elsewhere}"
    assert _result_builders((SRC / "ocp" / "assemble.py").read_text(encoding="utf-8")) > 0
