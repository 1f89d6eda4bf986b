"""The numeric core stays free of web, database and queue layers (ARCHITECTURE.md, layer 1)."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.imports import imported_modules

CORE = Path(__file__).resolve().parents[2] / "app" / "core"
FORBIDDEN = {
    "fastapi",
    "starlette",
    "uvicorn",
    "sqlalchemy",
    "alembic",
    "psycopg",
    "dask",
    "distributed",
    "httpx",
    "requests",
}


def layer_violations(path: Path) -> list[str]:
    bad = []
    for name in imported_modules(path):
        top = name.split(".")[0]
        if top in FORBIDDEN or (
            top == "app" and not (name == "app" or name.startswith("app.core"))
        ):
            bad.append(name)
    return bad


@pytest.mark.parametrize("path", sorted(CORE.rglob("*.py")), ids=lambda p: str(p.relative_to(CORE)))
def test_core_module_imports_no_outer_layer(path):
    assert layer_violations(path) == []


def test_checker_catches_forbidden_imports(tmp_path):
    offender = tmp_path / "offender.py"
    offender.write_text(
        "import fastapi\nfrom sqlalchemy.orm import Session\nfrom app.api import x\n"
    )
    assert sorted(layer_violations(offender)) == ["app.api", "fastapi", "sqlalchemy.orm"]


def test_importing_core_loads_no_outer_layer():
    code = (
        "import sys, app.core, app.core.reach;"
        f"print(sorted(m for m in sys.modules if m.split('.')[0] in {sorted(FORBIDDEN)!r}))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# The core's own import graph ----------------------------------------------------------------


def package_modules(package: Path) -> dict[str, Path]:
    """Dotted name → file of every module under ``package`` (a directory ``…/app/core``)."""
    root = package.parents[len(package.relative_to(package.parents[1]).parts) - 1]
    modules = {}
    for path in sorted(package.rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return modules


def import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Which of ``modules`` each one imports anywhere in its body (module level or inside a
    function): ``from a.b import c`` imports ``a.b.c`` when that is a module, else ``a.b``."""
    graph = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.rsplit(".", node.level - 1)[0]
                    base = f"{anchor}.{base}" if base else anchor
                for alias in node.names:
                    submodule = f"{base}.{alias.name}"
                    targets.add(submodule if submodule in modules else base)
        graph[name] = set()
        for target in targets:
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target and target != name:
                graph[name].add(target)
    return graph


def import_cycle(graph: dict[str, set[str]]) -> list[str]:
    """One cycle of ``graph`` as ``[a, b, …, a]``, or ``[]`` if it is acyclic."""
    done: set[str] = set()
    path: list[str] = []

    def visit(node: str) -> list[str]:
        path.append(node)
        for nxt in sorted(graph[node]):
            if nxt in path:
                return [*path[path.index(nxt) :], nxt]
            if nxt not in done and (cycle := visit(nxt)):
                return cycle
        done.add(path.pop())
        return []

    for node in sorted(graph):
        if node not in done and (cycle := visit(node)):
            return cycle
    return []


def reachable(graph: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for nxt in graph[todo.pop()] - seen:
            seen.add(nxt)
            todo.append(nxt)
    return seen


CORE_GRAPH = import_graph(package_modules(CORE))
GRID_AND_GEOMETRY = sorted(
    m for m in CORE_GRAPH if m == "app.core.grid" or m.split(".")[:3] == ["app", "core", "geometry"]
)


def test_core_import_graph_is_acyclic():
    assert import_cycle(CORE_GRAPH) == []


@pytest.mark.parametrize("start", GRID_AND_GEOMETRY)
def test_grid_and_geometry_import_nothing_from_reach(start):
    assert sorted(m for m in reachable(CORE_GRAPH, start) if m.startswith("app.core.reach")) == []


def test_importing_grid_and_geometry_loads_no_solver():
    code = (
        "import sys, app.core.grid, app.core.geometry;"
        "print(sorted(m for m in sys.modules if m.startswith('app.core.reach')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_graph_checker_sees_function_level_and_relative_imports(tmp_path):
    core = tmp_path / "app" / "core"
    (core / "sub").mkdir(parents=True)
    (core / "a.py").write_text("def f():\n    from app.core.sub import b\n")
    (core / "sub" / "__init__.py").write_text("from . import b\n")
    (core / "sub" / "b.py").write_text("from ..a import f\nimport app.core.sub\nimport numpy\n")
    graph = import_graph(package_modules(core))
    assert graph == {
        "app.core.a": {"app.core.sub.b"},
        "app.core.sub": {"app.core.sub.b"},
        "app.core.sub.b": {"app.core.a", "app.core.sub"},
    }
    assert import_cycle(graph) == ["app.core.a", "app.core.sub.b", "app.core.a"]
    assert reachable(graph, "app.core.sub") == set(graph)
    assert import_cycle({**graph, "app.core.sub.b": set()}) == []


def test_core_package_loads_the_solvers_on_first_use():
    code = """
import sys, app.core
assert "app.core.reach" not in sys.modules
for name in app.core.__all__:
    exec(f"from app.core import {name}")
    assert locals()[name] is getattr(sys.modules["app.core.reach"], name), name
print(sorted(app.core.__all__))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "['min_time_to_reach', 'optimal_heading']"


# Module size (issue 14: no non-kernel module over ~500 lines) --------------------------------

APP = CORE.parent
MAX_MODULE_LINES = 500

COMPILED_KERNELS = {
    # numba kernels: one @njit routine per step of the sweep, long by nature and kept apart
    # from their Python drivers (reach/levelset.py, reach/fast.py). Other modules with a
    # jitted helper (certificate.py, geometry/raster.py) are not exempt.
    "core/reach/_levelset_kernel.py",
    "core/reach/_fast_kernel.py",
}


def module_lines(path: Path) -> int:
    return len(path.read_text().splitlines())


def oversized_modules(root: Path, limit: int) -> dict[str, int]:
    """``root``-relative path → line count of every module under ``root`` over ``limit``."""
    sizes = {str(p.relative_to(root)): module_lines(p) for p in sorted(root.rglob("*.py"))}
    return {name: n for name, n in sizes.items() if n > limit}


def test_no_module_is_over_500_lines_but_the_compiled_kernels():
    oversized = oversized_modules(APP, MAX_MODULE_LINES)
    assert sorted(set(oversized) - COMPILED_KERNELS) == []


@pytest.mark.parametrize("name", sorted(COMPILED_KERNELS))
def test_every_size_allowance_names_a_module_that_needs_it(name):
    """A kernel that was renamed or removed must leave the list."""
    assert (APP / name).is_file()


def test_size_checker_counts_lines(tmp_path):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "big.py").write_text("x = 1\n" * 11)
    (tmp_path / "pkg" / "small.py").write_text("x = 1\n" * 10)
    assert oversized_modules(tmp_path, 10) == {"pkg/big.py": 11}
