"""The deployment files agree with each other and with the code they start.

Dockerfile, docker-compose.yml, .dockerignore, the Makefile and .ci/services are not run by the
other tests (there is no Docker engine in CI), so a renamed subcommand, a moved port or a path
left out of the build context would only show on someone's first ``docker compose up``.
"""

import json
import os
import re
import shlex
import subprocess
import sys
import sysconfig
import threading
from fnmatch import fnmatch
from functools import cache
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import urlsplit

import pytest
import yaml

from app.api.app import create_app
from app.settings import Settings

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = Path(sysconfig.get_path("scripts"))
HEALTH_PATH = "/api/v1/health"


# ----------------------------------------------------------------- parsing


def dockerfile_stages() -> list[list[tuple[str, str]]]:
    """Instructions ``(KEYWORD, arguments)`` of each stage, continuation lines joined."""
    logical, pending = [], ""
    for line in (ROOT / "Dockerfile").read_text().splitlines():
        if not pending and (not line.strip() or line.lstrip().startswith("#")):
            continue
        if line.endswith("\\"):
            pending += line[:-1] + " "
            continue
        logical.append(pending + line)
        pending = ""
    stages: list[list[tuple[str, str]]] = []
    for text in logical:
        keyword, _, arguments = text.strip().partition(" ")
        if keyword.upper() == "FROM":
            stages.append([])
        stages[-1].append((keyword.upper(), arguments.strip()))
    return stages


def instructions(stage: list[tuple[str, str]], keyword: str) -> list[str]:
    return [arguments for key, arguments in stage if key == keyword]


def runtime_stage() -> list[tuple[str, str]]:
    return dockerfile_stages()[-1]


def runtime_env() -> dict[str, str]:
    env = {}
    for arguments in instructions(runtime_stage(), "ENV"):
        for item in shlex.split(arguments):
            name, _, value = item.partition("=")
            env[name] = value
    return env


def healthcheck_argv(arguments: str) -> list[str]:
    """The exec-form command of ``HEALTHCHECK [--option=value ...] CMD [...]``."""
    _, _, command = arguments.partition("CMD ")
    return json.loads(command)


def image_cmd() -> list[str]:
    (cmd,) = instructions(runtime_stage(), "CMD")
    return json.loads(cmd)


def compose() -> dict:
    return yaml.safe_load((ROOT / "docker-compose.yml").read_text())


def built_from_dockerfile(service: dict) -> bool:
    return "build" in service


def service_argv(service: dict) -> list[str]:
    if "command" in service:
        assert isinstance(service["command"], list), "compose commands are exec form (lists)"
        return service["command"]
    assert built_from_dockerfile(service), "a service without a command must run our image"
    return image_cmd()


def our_services() -> dict[str, dict]:
    return {name: s for name, s in compose()["services"].items() if built_from_dockerfile(s)}


def option_value(argv: list[str], option: str) -> str:
    assert option in argv, f"{shlex.join(argv)} has no {option}"
    return argv[argv.index(option) + 1]


def url_port(url: str) -> int:
    return urlsplit(url).port


def address_port(address: str) -> int:
    """Port of a Dask ``--dashboard-address`` such as ``:8787`` or ``0.0.0.0:8787``."""
    return int(address.rsplit(":", 1)[1])


def healthcheck_url(argv: list[str]) -> str:
    (url,) = re.findall(r"https?://[^'\"]+", " ".join(argv))
    return url


@cache
def help_text(*argv: str) -> str:
    result = subprocess.run(
        [str(SCRIPTS / argv[0]), *argv[1:], "--help"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 0, f"{shlex.join(argv)} --help failed:\n{result.stderr}"
    return result.stdout


def options(argv: list[str]) -> list[str]:
    return [arg.split("=", 1)[0] for arg in argv if arg.startswith("--")]


def driftnav_invocations() -> list[list[str]]:
    """Every ``driftnav ...`` command line the deployment files run."""
    invocations = [service_argv(s) for s in our_services().values()]
    makefile = (ROOT / "Makefile").read_text()
    invocations += [
        ["driftnav", *command_words(rest)]
        for rest in re.findall(r"^\t.*\$\(BIN\)/driftnav (.+)$", makefile, re.MULTILINE)
    ]
    return [argv for argv in invocations if argv[0] == "driftnav"]


def command_words(line: str) -> list[str]:
    """The words of a recipe's shell line up to its first operator (a redirection, ``&``,
    ``;``, ``|``), its continuation backslash dropped."""
    lexer = shlex.shlex(line.removesuffix("\\").strip(), posix=True, punctuation_chars=True)
    words = []
    for token in lexer:
        if set(token) <= set("<>&|;()"):
            break
        words.append(token)
    return words


# ------------------------------------------------------------------- tests


def test_runtime_image_runs_as_a_non_root_user_owning_the_data_volume() -> None:
    stage = runtime_stage()
    users = instructions(stage, "USER")
    assert users, "the runtime stage sets no USER, so it runs as root"
    user = users[-1].split(":")[0]
    assert user not in {"root", "0"}
    setup = " ".join(instructions(stage, "RUN"))
    data_dir = runtime_env()["DRIFTNAV_DATA_DIR"]
    assert f"-o {user}" in setup and data_dir in setup, f"{data_dir} is not created owned by {user}"
    assert instructions(stage, "VOLUME") == [data_dir]
    assert f"data:{data_dir}" in compose()["services"]["api"]["volumes"]


def stage_named(name: str) -> list[tuple[str, str]]:
    (stage,) = [s for s in dockerfile_stages() if instructions(s, "FROM")[0].split()[-1] == name]
    return stage


def python_stages() -> list[list[tuple[str, str]]]:
    return [s for s in dockerfile_stages() if instructions(s, "FROM")[0].startswith("python:")]


def run_commands(stage: list[tuple[str, str]]) -> list[str]:
    """The stage's RUN commands without their ``--mount=…`` style options."""
    return [
        " ".join(word for word in shlex.split(arguments) if not word.startswith("--mount"))
        for arguments in instructions(stage, "RUN")
    ]


def makefile_npm_commands() -> list[str]:
    """The Makefile's npm commands with ``$(FRONTEND)`` filled in."""
    makefile = (ROOT / "Makefile").read_text()
    (frontend,) = re.findall(r"^FRONTEND\s*:=\s*(\S+)$", makefile, re.MULTILINE)
    return [
        line.replace("$(FRONTEND)", frontend)
        for line in re.findall(r"^\t(npm (?:ci|run build) .+)$", makefile, re.MULTILINE)
    ]


def test_the_venv_is_built_and_run_on_the_same_python() -> None:
    # The runtime stage copies the builder's venv, whose interpreter is a link into the base.
    stages = python_stages()
    assert len(stages) >= 2, "a builder and a runtime stage"
    assert stages[-1] == runtime_stage()
    assert {instructions(s, "FROM")[0].split()[0] for s in stages} == {"python:3.11-slim"}
    assert "COPY --from=builder /opt/venv /opt/venv" in [
        f"COPY {a}" for a in instructions(stages[-1], "COPY")
    ]


def test_the_frontend_is_built_as_make_builds_it() -> None:
    # Same lockfile install and same build script as `make install`, on a Node that Vite 8
    # accepts (20.19+; the node:20 images are past it).
    stage = stage_named("frontend")
    assert instructions(stage, "FROM")[0].split()[0] == "node:20-slim"
    (workdir,) = instructions(stage, "WORKDIR")
    npm = makefile_npm_commands()
    assert [c.split()[:3] for c in npm] == [["npm", "ci", "--prefix"], ["npm", "run", "build"]]
    assert run_commands(stage) == npm
    # The lockfile is copied before `npm ci` (a cached layer), the sources before the build.
    steps = [(k, a) for k, a in stage if k in ("COPY", "RUN")]
    assert steps[0] == ("COPY", "frontend/package.json frontend/package-lock.json ./frontend/")
    assert steps[2] == ("COPY", "frontend ./frontend")
    # The runtime image serves what that build wrote, from where DRIFTNAV_FRONTEND_DIR says.
    copies = [a.split() for a in instructions(runtime_stage(), "COPY")]
    target = runtime_env()["DRIFTNAV_FRONTEND_DIR"]
    assert ["--from=frontend", f"{workdir}/frontend/dist", target] in copies
    assert "frontend_dir" in Settings.model_fields


def test_the_build_context_has_the_frontend_sources_but_not_its_outputs() -> None:
    for path in ("frontend/package.json", "frontend/package-lock.json", "frontend/src/main.ts"):
        assert not dockerignored(path), f"{path} is left out of the build context"
    for path in ("frontend/node_modules", "frontend/node_modules/vite", "frontend/dist"):
        assert dockerignored(path), f"{path} (a build output) is sent to the Docker daemon"


def test_every_command_is_an_executable_the_project_installs() -> None:
    for name, service in our_services().items():
        executable = service_argv(service)[0]
        assert (SCRIPTS / executable).exists(), (
            f"service {name} runs {executable!r}, which is not in {SCRIPTS}"
        )


def test_driftnav_commands_name_existing_subcommands_and_options() -> None:
    invocations = driftnav_invocations()
    assert invocations, "neither the image nor the Makefile runs driftnav"
    for argv in invocations:
        subcommand = argv[1]
        (choices,) = re.findall(r"\{([^}]*)\}", help_text("driftnav").split("\n\n")[0])
        assert subcommand in choices.split(","), (
            f"{shlex.join(argv)}: 'driftnav --help' lists no {subcommand!r} (only {choices})"
        )
        sub_help = help_text("driftnav", subcommand)
        for option in options(argv):
            assert option in sub_help, (
                f"{shlex.join(argv)}: 'driftnav {subcommand}' has no {option}"
            )


def test_dask_commands_use_existing_options() -> None:
    for name, service in our_services().items():
        argv = service_argv(service)
        if argv[0] != "dask":
            continue
        sub_help = help_text("dask", argv[1])
        for option in options(argv):
            assert option in sub_help, f"service {name}: 'dask {argv[1]}' has no {option}"


class HealthServer(ThreadingHTTPServer):
    """A loopback server answering ``status`` on the health route and 404 elsewhere."""

    def __init__(self, status: int) -> None:
        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                self.send_response(status if self.path == HEALTH_PATH else 404)
                self.end_headers()

            def log_message(self, *args: object) -> None:
                pass

        super().__init__(("127.0.0.1", 0), Handler)
        threading.Thread(target=self.serve_forever, daemon=True).start()


@pytest.mark.parametrize(("status", "healthy"), [(200, True), (503, False)])
def test_image_healthcheck_asks_the_health_route_on_the_served_port(
    status: int, healthy: bool
) -> None:
    (healthcheck,) = instructions(runtime_stage(), "HEALTHCHECK")
    argv = healthcheck_argv(healthcheck)
    assert argv[0] == "python", "the slim image has python but no curl"
    with HealthServer(status) as server:
        port = server.server_address[1]
        result = subprocess.run(
            [sys.executable, *argv[1:]],
            env={**os.environ, "DRIFTNAV_PORT": str(port)},
            capture_output=True,
            timeout=30,
            check=False,
        )
        server.shutdown()
    assert (result.returncode == 0) == healthy, result.stderr


def test_api_listens_on_the_exposed_port_and_nginx_forwards_to_it() -> None:
    services = compose()["services"]
    api = services["api"]
    assert "healthcheck" not in api, "the api uses the image's HEALTHCHECK"
    env = runtime_env()
    assert env["DRIFTNAV_HOST"] == "0.0.0.0", "the server must listen beyond the container"
    port = env["DRIFTNAV_PORT"]
    assert instructions(runtime_stage(), "EXPOSE") == [port]
    assert "ports" not in api, "the API replicas are reached through nginx only"
    nginx = services["nginx"]["environment"]
    assert re.fullmatch(rf"server api:{port}( \S+)*;", nginx["UPSTREAM_SERVERS"])
    assert services["nginx"]["ports"] == [f"127.0.0.1:8000:{nginx['LISTEN_ADDRESS']}"]
    health = urlsplit(healthcheck_url(services["nginx"]["healthcheck"]["test"]))
    assert (health.port, health.path) == (int(nginx["LISTEN_ADDRESS"]), HEALTH_PATH)


def test_health_route_is_served_by_the_app() -> None:
    assert HEALTH_PATH in create_app(Settings()).openapi()["paths"]


def test_every_driftnav_variable_set_is_a_setting() -> None:
    variables = dict(runtime_env())
    for service in compose()["services"].values():
        variables.update(service.get("environment", {}))
    names = {name for name in variables if name.startswith("DRIFTNAV_")}
    assert names >= {"DRIFTNAV_DATA_DIR", "DRIFTNAV_DATABASE_URL", "DRIFTNAV_DASK_SCHEDULER"}
    unknown = {n for n in names if n.removeprefix("DRIFTNAV_").lower() not in Settings.model_fields}
    assert not unknown, f"not settings of app.settings.Settings: {sorted(unknown)}"


def test_image_points_the_service_at_the_migrations_it_copies(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    target = runtime_env()["DRIFTNAV_MIGRATIONS_DIR"]
    copies = [a.split() for a in instructions(runtime_stage(), "COPY")]
    assert ["migrations", target] in copies
    assert (ROOT / "migrations" / "env.py").is_file()
    monkeypatch.setenv("DRIFTNAV_MIGRATIONS_DIR", target)
    assert Settings().migrations_dir == Path(target)


def test_dask_ports_agree() -> None:
    services = compose()["services"]
    scheduler = service_argv(services["scheduler"])
    worker = service_argv(services["worker"])
    port = int(option_value(scheduler, "--port"))
    address = f"tcp://scheduler:{port}"
    assert services["api"]["environment"]["DRIFTNAV_DASK_SCHEDULER"] == address
    assert worker[:3] == ["dask", "worker", address]
    for name, argv in [("scheduler", scheduler), ("worker", worker)]:
        dashboard = address_port(option_value(argv, "--dashboard-address"))
        url = healthcheck_url(services[name]["healthcheck"]["test"])
        assert url_port(url) == dashboard and urlsplit(url).path == "/health", name


def test_database_url_matches_the_db_service() -> None:
    services = compose()["services"]
    url = urlsplit(services["api"]["environment"]["DRIFTNAV_DATABASE_URL"])
    db = services["db"]
    env = db["environment"]
    assert url.scheme == "postgresql+psycopg"
    assert (url.hostname, url.port) == ("db", 5432)
    assert url.username == env["POSTGRES_USER"] and url.path == f"/{env['POSTGRES_DB']}"
    assert url.password == env["POSTGRES_PASSWORD"]
    assert env["POSTGRES_USER"] in db["healthcheck"]["test"]
    assert "pgdata:/var/lib/postgresql/data" in db["volumes"]


def test_depends_on_healthy_only_services_with_a_healthcheck() -> None:
    services = compose()["services"]
    for name, service in services.items():
        for dependency, condition in service.get("depends_on", {}).items():
            assert condition == {"condition": "service_healthy"}, f"{name} → {dependency}"
            ours = built_from_dockerfile(services[dependency])  # the image's HEALTHCHECK
            assert ours or "healthcheck" in services[dependency], f"{dependency}: no healthcheck"


def test_only_nginx_is_published_and_only_on_loopback() -> None:
    # The Dask scheduler runs whatever code it is sent and the database holds the tokens.
    for name, service in compose()["services"].items():
        ports = service.get("ports", [])
        if name == "nginx":
            assert ports and all(str(p).startswith("127.0.0.1:") for p in ports)
        else:
            assert not ports, f"service {name} publishes {ports}"


def dockerignored(path: str) -> bool:
    """Whether the last .dockerignore pattern matching ``path`` or a parent excludes it."""
    parts = Path(path).parts
    candidates = ["/".join(parts[: i + 1]) for i in range(len(parts))]
    excluded = False
    for line in (ROOT / ".dockerignore").read_text().splitlines():
        pattern = line.strip()
        if not pattern or pattern.startswith("#"):
            continue
        negated = pattern.startswith("!")
        pattern = pattern.lstrip("!").rstrip("/")
        patterns = {pattern, pattern.removeprefix("**/")}
        if any(fnmatch(c, p) for c in candidates for p in patterns):
            excluded = not negated
    return excluded


def test_copied_paths_exist_and_are_in_the_build_context() -> None:
    for stage in dockerfile_stages():
        for arguments in instructions(stage, "COPY"):
            words = arguments.split()
            if any(w.startswith("--from=") for w in words):
                continue
            for source in [w for w in words if not w.startswith("--")][:-1]:
                assert (ROOT / source).exists(), f"COPY {source}: no such path"
                assert not dockerignored(source), f"COPY {source}: excluded by .dockerignore"
    assert dockerignored(".venv") and dockerignored(".git") and dockerignored("data")
    assert dockerignored("app/core/__pycache__")


def test_services_env_prints_the_test_variables() -> None:
    result = subprocess.run(
        [str(ROOT / ".ci" / "services"), "env"],
        capture_output=True,
        text=True,
        timeout=30,
        check=True,
    )
    exported = dict(
        line.removeprefix("export ").split("=", 1) for line in result.stdout.splitlines()
    )
    assert set(exported) == {"DRIFTNAV_TEST_POSTGRES_URL", "DRIFTNAV_TEST_DASK_SCHEDULER"}
    postgres = urlsplit(exported["DRIFTNAV_TEST_POSTGRES_URL"])
    assert (postgres.scheme, postgres.hostname, postgres.path) == (
        "postgresql+psycopg",
        "127.0.0.1",
        "/driftnav_test",
    )
    assert exported["DRIFTNAV_TEST_DASK_SCHEDULER"] == "tcp://127.0.0.1:8786"


def test_services_refuses_an_unknown_subcommand() -> None:
    result = subprocess.run(
        [str(ROOT / ".ci" / "services"), "start"], capture_output=True, text=True, check=False
    )
    assert result.returncode == 2 and "up|down|env" in result.stderr


# ------------------------------------------------------- scale-out: nginx, docs, CI test

NGINX_TEMPLATE = "deploy/nginx/default.conf.template"


def nginx_template() -> str:
    return (ROOT / NGINX_TEMPLATE).read_text()


def scale_out_cluster():
    """``bench/_cluster.py``, which tests/deploy/test_scale_out.py and bench/load.py run."""
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        import _cluster
    finally:
        sys.path.remove(str(ROOT / "bench"))
    return _cluster


def test_compose_and_the_ci_test_run_the_same_nginx_config() -> None:
    nginx = compose()["services"]["nginx"]
    mount = f"./{NGINX_TEMPLATE}:/etc/nginx/templates/default.conf.template:ro"
    assert nginx["volumes"] == [mount]
    cluster = scale_out_cluster()
    assert cluster.NGINX_TEMPLATE == ROOT / NGINX_TEMPLATE
    # The template's placeholders are exactly what compose sets (envsubst leaves others as
    # they are, and nginx would fail on them) and what the CI test fills in.
    placeholders = set(re.findall(r"\$\{(\w+)\}", nginx_template()))
    assert placeholders == set(nginx["environment"])
    rendered = cluster.render_nginx(["127.0.0.1:1", "127.0.0.1:2"], "127.0.0.1:3", "/dev/null")
    assert "${" not in rendered and rendered.count("server 127.0.0.1:") == 2


def test_the_nginx_config_streams_unbuffered_and_takes_the_largest_body() -> None:
    text = nginx_template()
    (stream,) = re.findall(r"location = (\S+) \{([^}]*)\}", text)
    assert stream[0] == "/api/v1/stream"
    assert stream[0] in create_app(Settings()).openapi()["paths"]
    assert "proxy_buffering off;" in stream[1]
    (size,) = re.findall(r"client_max_body_size (\d+)m;", text)
    assert int(size) * 2**20 == Settings().max_upload_bytes >= Settings().max_body_bytes
    assert "proxy_set_header Host $http_host;" in text, "absolute URLs need the port"


def test_the_ci_cluster_runs_the_api_as_compose_does() -> None:
    api = compose()["services"]["api"]
    assert service_argv(api) == image_cmd() == ["driftnav", "serve"]
    source = (ROOT / "bench" / "_cluster.py").read_text()
    assert '[str(ROOT / ".venv/bin/driftnav"), "serve"]' in source
    set_by_the_test = set(re.findall(r'"(DRIFTNAV_[A-Z_]+)"', source))
    assert set_by_the_test, "the CI cluster sets no DRIFTNAV_ variable"
    configured = set(api["environment"]) | set(runtime_env())
    assert set_by_the_test <= configured | {"DRIFTNAV_PORT"}, set_by_the_test - configured


def test_the_deployment_doc_matches_compose() -> None:
    doc = (ROOT / "docs" / "deployment.md").read_text()
    services = compose()["services"]
    assert NGINX_TEMPLATE.rsplit("/", 1)[1] in doc and "tests/deploy/test_scale_out.py" in doc
    for name in re.findall(r"`(DRIFTNAV_[A-Z_]+)`", doc):
        assert name.removeprefix("DRIFTNAV_").lower() in Settings.model_fields, name
    # The connection budget it states is what compose gives PostgreSQL and what app.db opens.
    from app.db import POOL_CONNECTIONS

    (per_process,) = {int(n) for n in re.findall(r"≥ (\d+) × API processes", doc)}
    assert per_process == POOL_CONNECTIONS + 3  # + the live relay's 2 + a start-up lock's 1
    (limit,) = re.findall(r"max_connections=(\d+)", " ".join(services["db"]["command"]))
    assert f"max_connections={limit}" in doc
    assert f"replicas: {services['api']['deploy']['replicas']}" in doc
    assert per_process * services["api"]["deploy"]["replicas"] + 10 <= int(limit)
    for argv in (service_argv(services[n]) for n in ("scheduler", "worker")):
        assert shlex.join(argv[:3]).replace("tcp://scheduler:8786", "") in doc or (
            " ".join(argv[:2]) in doc
        )
