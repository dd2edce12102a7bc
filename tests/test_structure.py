"""The house keeps its shape: no job imports another job, the numeric core imports no edge, no import circles.

Read from the source (every ``import``, lazy ones inside functions included, ``TYPE_CHECKING`` ones
left out since they never run), so a change that breaks a rule fails here with the import that does.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "mcs_replay"

JOBS = {"filter", "replay", "sweep", "tune", "fit", "reproduce"}
"""The job modules of ``mcs_replay/jobs``; the package's other modules are shared infrastructure."""

CORE = ("signals", "ticks", "spec", "pipeline", "filters", "plants", "controllers", "sim", "metrics",
        "units", "orientation", "frames", "pairing", "pareto")
"""The numeric core: it may import only itself and ``exceptions``/``_resources``."""

EDGES = ("io", "cli", "jobs", "export")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _type_checking_lines(tree: ast.AST) -> set[int]:
    lines: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for sub in node.body:
                lines.update(range(sub.lineno, (sub.end_lineno or sub.lineno) + 1))
    return lines


def imports_of(path: Path) -> set[str]:
    """The package modules ``path`` imports at run time (``from . import x`` counts ``x`` if a module)."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    tree = ast.parse(path.read_text())
    skip = _type_checking_lines(tree)
    out: set[str] = set()
    for node in ast.walk(tree):
        if getattr(node, "lineno", None) in skip:
            continue
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("mcs_replay"):
                continue
            out.add(target)
            for alias in node.names:  # a submodule imported by name
                sub = f"{target}.{alias.name}"
                if (PACKAGE.parent / (sub.replace(".", "/") + ".py")).exists() or \
                        (PACKAGE.parent / sub.replace(".", "/") / "__init__.py").exists():
                    out.add(sub)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("mcs_replay"))
    out.discard(name)
    return out


GRAPH = {module_name(p): imports_of(p) for p in sorted(PACKAGE.rglob("*.py"))}


def test_the_graph_was_read():
    assert "mcs_replay.jobs.replay" in GRAPH and "mcs_replay.sim.registry" in GRAPH["mcs_replay.jobs.replay"]


@pytest.mark.parametrize("job", sorted(JOBS))
def test_no_job_imports_another_job(job):
    name = f"mcs_replay.jobs.{job}"
    others = {f"mcs_replay.jobs.{j}" for j in JOBS - {job}}
    bad = sorted(GRAPH[name] & others)
    assert not bad, f"{name} imports the job(s) {', '.join(bad)}: move what they share below the jobs"


def test_the_numeric_core_imports_no_edge():
    bad = []
    for name, deps in GRAPH.items():
        if name.split(".")[1:2] and name.split(".")[1] in CORE:
            bad += [f"{name} -> {d}" for d in sorted(deps) if d.split(".")[1:2] and d.split(".")[1] in EDGES]
    assert not bad, "the numeric core imports a file format, the CLI or a job:\n" + "\n".join(bad)


def test_no_import_circles():
    def owner(dep: str) -> str:  # `from .x import y` names the module x (or the package)
        while dep not in GRAPH and "." in dep:
            dep = dep.rsplit(".", 1)[0]
        return dep

    graph = {n: {owner(d) for d in deps} - {n} for n, deps in GRAPH.items()}
    # a package's __init__ importing its own submodules is how a face is built: not a circle
    graph = {n: {d for d in deps if not d.startswith(n + ".")} for n, deps in graph.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for d in sorted(graph.get(n, ())):
            if state.get(d) == 1:
                return [*stack[stack.index(d):], d]
            if d not in state and (found := visit(d)):
                return found
        state[n] = 2
        stack.pop()
        return None

    for n in sorted(graph):
        if n not in state and (cycle := visit(n)):
            pytest.fail("import circle: " + " -> ".join(cycle))
