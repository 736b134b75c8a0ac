"""The package's shape: one front door to the study code, dependencies one way, no import cycle.

Every import statement of every module is read from its source (imports inside functions
included), so a cycle hidden inside a function is found too."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"orthodem.kernels": ROOT / "kernels", "orthodem.schemas": ROOT / "schemas",
           "orthodem.service": ROOT / "service", "orthodem": ROOT / "service" / "root"}


def _modules() -> dict[str, Path]:
    out = {}
    for package, folder in FOLDERS.items():
        for path in folder.rglob("*.py"):
            rel = path.relative_to(folder).with_suffix("")
            if package == "orthodem.service" and rel.parts[0] == "root":
                continue  # the package orthodem itself, listed on its own
            parts = [p for p in rel.parts if p != "__init__"]
            out[".".join([package, *parts])] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> list[tuple[str, bool]]:
    """(imported orthodem module, inside a function) of every import statement of module ``name``."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    tree = ast.parse(path.read_text())
    inside = {id(n) for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))
              for n in ast.walk(f)}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, id(node) in inside) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else []))
            for a in node.names:
                sub = f"{base}.{a.name}"
                out.append((sub if sub in MODULES else base, id(node) in inside))
    return [(m, f) for m, f in out if m == "orthodem" or m.startswith("orthodem.")]


GRAPH = {name: sorted({m for m, _ in _imports(name, path) if m in MODULES and m != name})
         for name, path in MODULES.items()}


def _cycles(graph: dict[str, list[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10_000)
    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": ["b"], "b": ["c"], "c": ["a"], "d": ["a"]}) == [["a", "b", "c"]]
    assert _cycles({"a": ["b"], "b": [], "c": ["a", "b"]}) == []


def test_the_graph_reads_the_package():
    assert len(MODULES) > 50
    assert "orthodem.service.study" in GRAPH["orthodem.service.python_api"]
    assert "orthodem.kernels.tuning" in GRAPH["orthodem.kernels.registry"]


def test_no_import_cycle_inside_orthodem():
    assert _cycles(GRAPH) == []


def test_dependencies_point_one_way():
    """service reads schemas and drives kernels; kernels and schemas import neither; all may read
    the package root's constants (orthodem.paper, orthodem.presets), which import nothing; the root
    itself imports the Python API on first use only."""
    for name, deps in GRAPH.items():
        if name.startswith("orthodem.kernels"):
            assert not [d for d in deps if d.startswith(("orthodem.schemas", "orthodem.service"))], name
        if name.startswith("orthodem.schemas"):
            assert not [d for d in deps if d.startswith(("orthodem.kernels", "orthodem.service"))], name
        if name in ("orthodem.paper", "orthodem.presets"):
            assert deps == [], name
    assert GRAPH["orthodem"] == ["orthodem.service.python_api"]  # resolved on first use


DOORS = ("orthodem.service.python_api", "orthodem.service.cli", "orthodem.service.jobs")


def test_the_doors_use_the_front_door_only():
    """The Python API, the job worker and the CLI import the study code only through
    ``orthodem.service.study`` (its ``__init__``)."""
    for name, deps in GRAPH.items():
        if name.startswith(DOORS):
            inner = [d for d in deps if d.startswith("orthodem.service.study.")]
            assert inner == [], f"{name} imports {inner}"


OPTIONAL = {"ray", "pandas", "cma", "plotly"}
"""Imported where they are used: the optional dependencies, cma (about 1.1 s of scipy.stats that
every process start would pay for the searches alone) and plotly's figures (notebooks only)."""


def test_imports_sit_at_the_top_of_modules():
    """Inside a function only an optional dependency, and the package root's lazy Python API."""
    for name, path in MODULES.items():
        tree = ast.parse(path.read_text())
        for f in ast.walk(tree):
            if not isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(f):
                if isinstance(node, (ast.Import, ast.ImportFrom)):
                    what = node.module if isinstance(node, ast.ImportFrom) else node.names[0].name
                    top = (what or "").split(".")[0]
                    allowed = top in OPTIONAL or (name == "orthodem" and what == "orthodem.service")
                    assert allowed, f"{name}: import of {what} inside {f.name}() (line {node.lineno})"


@pytest.mark.parametrize("package", ["orthodem", "orthodem.kernels", "orthodem.schemas", "orthodem.paper"])
def test_a_lower_layer_loads_no_service_code(package):
    code = (f"import sys, {package}; print(sorted(m for m in sys.modules if m.startswith('orthodem.service')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_the_front_door_exports_what_the_doors_use():
    import orthodem.service.study as study

    for name in ("run_studies", "run_study", "calibrate", "build_specimen", "Runner", "LocalRunner",
                 "ProcessRunner", "RayRunner", "paper_sweep", "parse_set", "resolve_device", "write_json",
                 "write_study_h5", "write_specimen_h5", "write_specimen_vtk", "write_study_vtk", "StudyFile",
                 "bench"):
        assert name in study.__all__ and hasattr(study, name), name


def test_every_package_is_installed():
    """pyproject lists every package folder (an unlisted one is missing from a wheel)."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    packages = {name for name, path in MODULES.items() if path.name == "__init__.py"}
    assert packages <= listed, sorted(packages - listed)
