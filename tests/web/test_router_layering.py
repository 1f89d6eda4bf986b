"""Routers are thin: they parse, make one service call and answer a schema. No module under
``app/api/routes/`` imports SQLAlchemy or ``app.db`` (database work lives in ``app/services``),
nor reaches the app's state (``request.app``, ``app.state``): what a route needs of the running
app comes from the typed dependencies of ``app.api.deps``."""

import ast
from pathlib import Path

import pytest

APP = Path(__file__).resolve().parents[2] / "app"
ROUTES = sorted((APP / "api" / "routes").rglob("*.py"))
FORBIDDEN_MODULES = ("sqlalchemy", "app.db")


def _module_of(path: Path) -> str:
    parts = path.relative_to(APP.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _absolute(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    """The absolute module a ``from … import`` names (relative ones resolved)."""
    if node.level == 0:
        return node.module or ""
    base = module.split(".")
    base = base if is_package else base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


def _forbidden(name: str) -> bool:
    return any(name == m or name.startswith(m + ".") for m in FORBIDDEN_MODULES)


def violations(source: str, module: str = "app.api.routes.example", is_package=False) -> list:
    """What in ``source`` (a module named ``module``) a router may not do, one line each."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [f"import {a.name}" for a in node.names if _forbidden(a.name)]
        elif isinstance(node, ast.ImportFrom):
            base = _absolute(node, module, is_package)
            if _forbidden(base):
                found.append(f"from {base} import …")
            else:  # from app import db
                found += [
                    f"import {base}.{a.name}" for a in node.names if _forbidden(f"{base}.{a.name}")
                ]
        elif isinstance(node, ast.Attribute):
            if node.attr == "app":
                found.append(f"line {node.lineno}: .app")
            elif node.attr == "state" and (
                (isinstance(node.value, ast.Name) and node.value.id == "app")
                or (isinstance(node.value, ast.Attribute) and node.value.attr == "app")
            ):
                found.append(f"line {node.lineno}: app.state")
        elif isinstance(node, ast.Constant) and node.value in ("app", "state"):
            found.append(
                f"line {node.lineno}: {node.value!r}"
            )  # getattr(request, "app"), scope["app"]
    return found


@pytest.mark.parametrize("path", ROUTES, ids=lambda p: str(p.relative_to(APP)))
def test_router_does_no_database_work_and_reads_no_app_state(path):
    source = path.read_text()
    assert violations(source, _module_of(path), path.name == "__init__.py") == []


def test_there_are_routers_to_check():
    assert len(ROUTES) > 5


@pytest.mark.parametrize(
    "source",
    [
        "import sqlalchemy",
        "import sqlalchemy.orm as orm",
        "from sqlalchemy import select",
        "from sqlalchemy.exc import DBAPIError",
        "import app.db",
        "from app.db.models import Mission",
        "from app import db",
        "from ...db import models",
        "from ... import db",
        "def f(request):\n    return request.app.state.store",
        "def f(request):\n    return request.app.url_path_for('x')",
        "def f(app):\n    return app.state.settings",
        "def f(request):\n    return getattr(request, 'app')",
        "def f(request):\n    return request.scope['app']",
    ],
)
def test_the_checker_sees(source):
    assert violations(source) != []


@pytest.mark.parametrize(
    "source",
    [
        "from app.api.deps import DB, SettingsDep",
        "from app.services import missions",
        "from app.api.schemas import MissionOut",
        "from .. import deps",
        "def f(settings):\n    return settings.max_cells",
        "def f(request):\n    return request.headers",
    ],
)
def test_the_checker_lets_through(source):
    assert violations(source) == []
