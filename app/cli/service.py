"""The service's commands: ``driftnav serve`` (migrates the database first), ``driftnav db
upgrade``, ``driftnav token create`` and ``driftnav openapi``. Each imports the service's modules
when it runs, so ``import app.cli`` loads none of them."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def openapi_json() -> str:
    """The service's OpenAPI schema as sorted, indented JSON (``frontend/openapi.json``)."""
    from app.api.app import create_app
    from app.settings import Settings

    schema = create_app(Settings(seed_demo=False)).openapi()
    return json.dumps(schema, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def run_openapi(args: argparse.Namespace) -> int:
    """Print the OpenAPI schema, or write it to --output (the frontend's client is made from it)."""
    text = openapi_json()
    if args.output:
        Path(args.output).write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)
    return 0


def _service_settings(args: argparse.Namespace):
    from app.settings import Settings

    overrides = {k: getattr(args, k) for k in ("host", "port") if getattr(args, k, None)}
    return Settings(**overrides)


def run_db_upgrade(args: argparse.Namespace) -> int:
    settings = _service_settings(args)
    _db_upgrade_quiet(settings)
    print(f"database at head: {settings.url.split('@')[-1]}")
    return 0


def run_token_create(args: argparse.Namespace) -> int:
    from app.db import make_engine, make_sessionmaker
    from app.services.tokens import create_token

    _db_upgrade_quiet(settings := _service_settings(args))
    engine = make_engine(settings.url)
    with make_sessionmaker(engine).begin() as session:
        _, secret = create_token(session, args.name, args.role)
    engine.dispose()
    print(secret)
    return 0


def _db_upgrade_quiet(settings) -> None:
    from app.db import upgrade

    settings.data_dir.mkdir(parents=True, exist_ok=True)
    upgrade(settings.url, settings.migrations_dir)


def _local_admin(settings) -> str:
    """The local admin token kept in the data directory (mode 600), made on first use."""
    from sqlalchemy import select

    from app.db import make_engine, make_sessionmaker
    from app.db.models import ApiToken
    from app.services.tokens import create_token, hash_token

    path = settings.data_dir / "local-admin.token"
    engine = make_engine(settings.url)
    try:
        with make_sessionmaker(engine).begin() as session:
            if path.is_file():
                secret = path.read_text().strip()
                row = session.scalar(
                    select(ApiToken).where(
                        ApiToken.token_hash == hash_token(secret), ApiToken.revoked_at.is_(None)
                    )
                )
                if row is not None:
                    return secret
            _, secret = create_token(session, "local-admin", "admin")
        path.touch(mode=0o600)
        path.write_text(secret + "\n")
        return secret
    finally:
        engine.dispose()


def run_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from app.api.app import create_app, server_options

    settings = _service_settings(args)
    _db_upgrade_quiet(settings)
    if args.local_admin:
        secret = _local_admin(settings)
        base = f"http://{settings.host}:{settings.port}"
        print(f"driftnav: open the app at {base}/#token={secret}", flush=True)
        print(f"driftnav: API docs {base}/api/v1/docs", flush=True)
        print(f"driftnav: local admin token (kept in {settings.data_dir}/local-admin.token):")
        print(f"  {secret}", flush=True)
        print(f"driftnav: try  curl -H 'Authorization: Bearer {secret}' {base}/api/v1/jobs")
    uvicorn.run(create_app(settings), **server_options(settings))
    return 0
