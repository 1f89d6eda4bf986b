"""The numeric core stays free of web, database and queue layers (ARCHITECTURE.md, layer 1)."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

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


def imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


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
