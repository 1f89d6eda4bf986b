"""The scale-out deployment on one machine: several ``driftnav serve`` behind a real nginx.

:class:`Cluster` starts ``processes`` API processes at the same moment (so they race for the
migrations and the demo seeding, as a fleet's servers restarting together would) on free
loopback ports, one data directory and one database (SQLite in the data directory, or a new
database made on a PostgreSQL server and dropped afterwards), optionally solving on a Dask
scheduler, and, with ``proxy=True``, Debian's nginx in front of them running the committed
``deploy/nginx/default.conf.template`` with the upstream servers filled in, as
``docker-compose.yml`` runs it. Everything it started is stopped again on exit.

Used by ``tests/deploy/test_scale_out.py`` and ``bench/load.py``.
"""

from __future__ import annotations

import getpass
import os
import re
import shutil
import signal
import subprocess
import tempfile
import time
import uuid
from collections import Counter
from pathlib import Path

import httpx
from _server import API, ROOT, free_port, tree_cpu_s

__all__ = ["NGINX", "NGINX_TEMPLATE", "Cluster", "render_nginx"]

NGINX = Path("/usr/sbin/nginx")
NGINX_TEMPLATE = ROOT / "deploy" / "nginx" / "default.conf.template"
UPSTREAM = re.compile(r" upstream=(\S+) ")


def render_nginx(upstreams: list[str], listen: str, access_log: str) -> str:
    """The committed template with its placeholders filled, as the nginx image's envsubst
    does (only the three named variables; nginx's own ``$variables`` stay)."""
    servers = " ".join(f"server {u} max_fails=3 fail_timeout=10s;" for u in upstreams)
    values = {"UPSTREAM_SERVERS": servers, "LISTEN_ADDRESS": listen, "ACCESS_LOG": access_log}
    text = NGINX_TEMPLATE.read_text()
    names = set(re.findall(r"\$\{(\w+)\}", text))
    assert names == set(values), f"the template's placeholders are {sorted(names)}"
    return re.sub(r"\$\{(\w+)\}", lambda m: values[m.group(1)], text)


def _main_conf(directory: Path, site: Path) -> str:
    """nginx's main context for a private instance: pid, logs and temp files in ``directory``."""
    user = f"user {getpass.getuser()};\n" if os.geteuid() == 0 else ""
    temps = "\n".join(
        f"    {name}_temp_path {directory / name};"
        for name in ("client_body", "proxy", "fastcgi", "uwsgi", "scgi")
    )
    return (
        f"{user}worker_processes 1;\npid {directory / 'nginx.pid'};\n"
        f"error_log {directory / 'error.log'} warn;\n"
        "events { worker_connections 4096; }\n"
        "http {\n"
        f"{temps}\n"
        f"    include {site};\n"
        "}\n"
    )


class Cluster:
    """``processes`` × ``driftnav serve`` (and nginx in front with ``proxy``), stopped on exit."""

    def __init__(
        self,
        *,
        processes: int,
        server_url: str | None = None,
        dask_scheduler: str = "",
        proxy: bool = False,
        env: dict[str, str] | None = None,
    ) -> None:
        self.tmp = Path(tempfile.mkdtemp(prefix="driftnav-cluster-"))
        self.data_dir = self.tmp / "data"
        self.processes = processes
        self.server_url = server_url
        self.dask_scheduler = dask_scheduler
        self.proxy = proxy
        self.extra_env = env or {}
        self.ports = [free_port() for _ in range(processes)]
        self.proxy_port = free_port() if proxy else None
        self.db_name: str | None = None
        self.database_url = ""
        self.procs: list[subprocess.Popen] = []
        self.nginx: subprocess.Popen | None = None

    # -- addresses -------------------------------------------------------------------------

    @property
    def base(self) -> str:
        """Where clients go: nginx, or the only API process."""
        port = self.proxy_port if self.proxy else self.ports[0]
        return f"http://127.0.0.1:{port}"

    @property
    def upstreams(self) -> list[str]:
        return [f"127.0.0.1:{p}" for p in self.ports]

    def log(self, i: int) -> Path:
        return self.tmp / f"api{i + 1}.log"

    @property
    def access_log(self) -> Path:
        return self.tmp / "nginx" / "access.log"

    # -- lifecycle -------------------------------------------------------------------------

    def env(self, port: int | None = None) -> dict[str, str]:
        env = {
            **{k: v for k, v in os.environ.items() if not k.startswith("DRIFTNAV_")},
            "DRIFTNAV_DATA_DIR": str(self.data_dir),
            "DRIFTNAV_HOST": "127.0.0.1",
            "DRIFTNAV_DATABASE_URL": self.database_url,
            "DRIFTNAV_DASK_SCHEDULER": self.dask_scheduler,
            # nginx on this host is the one proxy whose X-Forwarded-For is believed.
            **({"DRIFTNAV_TRUSTED_PROXIES": "127.0.0.1"} if self.proxy else {}),
            **self.extra_env,
        }
        if port is not None:
            env["DRIFTNAV_PORT"] = str(port)
        return env

    def __enter__(self) -> Cluster:
        try:
            self.database_url = self._database()
            self.data_dir.mkdir(parents=True)
            for i, port in enumerate(self.ports):  # all at once: they race for the start-up
                with self.log(i).open("wb") as log:
                    proc = subprocess.Popen(
                        [str(ROOT / ".venv/bin/driftnav"), "serve"],
                        cwd=self.tmp, env=self.env(port), stdout=log,
                        stderr=subprocess.STDOUT, start_new_session=True,
                    )  # fmt: skip
                self.procs.append(proc)
            if self.proxy:
                self._start_nginx()
        except BaseException:
            self.__exit__()
            raise
        return self

    def _start_nginx(self) -> None:
        if not NGINX.exists():
            raise RuntimeError(f"{NGINX} is missing: run .ci/ensure-nginx (Debian's nginx)")
        directory = self.tmp / "nginx"
        directory.mkdir()
        if os.geteuid() == 0:  # the workers run as this user: let them into the temp dirs
            self.tmp.chmod(0o755)
        site = directory / "driftnav.conf"
        site.write_text(
            render_nginx(self.upstreams, f"127.0.0.1:{self.proxy_port}", str(self.access_log))
        )
        main = directory / "nginx.conf"
        main.write_text(_main_conf(directory, site))
        command = [str(NGINX), "-p", str(directory), "-c", str(main), "-e", "stderr"]
        check = subprocess.run([*command, "-t"], capture_output=True, text=True, check=False)
        if check.returncode:
            raise RuntimeError(f"nginx -t refused the rendered config:\n{check.stderr}")
        with (directory / "stderr.log").open("wb") as log:
            self.nginx = subprocess.Popen(
                [*command, "-g", "daemon off;"], stdout=log, stderr=subprocess.STDOUT,
                start_new_session=True,
            )  # fmt: skip

    def _admin_sql(self, statement: str) -> None:
        from sqlalchemy import create_engine, make_url, text

        admin = create_engine(make_url(self.server_url), isolation_level="AUTOCOMMIT")
        try:
            with admin.connect() as c:
                c.execute(text(statement))
        finally:
            admin.dispose()

    def _database(self) -> str:
        if not self.server_url:
            return ""  # SQLite in the data directory
        from sqlalchemy import make_url

        name = f"driftnav_cluster_{uuid.uuid4().hex[:12]}"
        self._admin_sql(f'CREATE DATABASE "{name}"')
        self.db_name = name
        return make_url(self.server_url).set(database=name).render_as_string(hide_password=False)

    def _drop_database(self) -> None:
        from sqlalchemy.exc import ProgrammingError

        for attempt in range(20):  # an autovacuum worker of another role may hold it a moment
            try:
                self._admin_sql(f'DROP DATABASE IF EXISTS "{self.db_name}" WITH (FORCE)')
                return
            except ProgrammingError:
                if attempt == 19:
                    raise
                time.sleep(0.5)

    def __exit__(self, *_exc) -> None:
        try:
            for proc in [self.nginx, *self.procs]:
                if proc is not None and proc.poll() is None:
                    proc.send_signal(signal.SIGTERM)
            for proc in [self.nginx, *self.procs]:
                if proc is None:
                    continue
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
            if self.db_name:
                self._drop_database()
        finally:
            shutil.rmtree(self.tmp, ignore_errors=True)

    # -- use -------------------------------------------------------------------------------

    def wait_ready(self, timeout: float) -> None:
        """Until every API process and the proxy answer ``/health``."""
        deadline = time.monotonic() + timeout
        bases = [f"http://{u}" for u in self.upstreams] + ([self.base] if self.proxy else [])
        with httpx.Client(timeout=5) as client:
            for base in bases:
                while True:
                    self.check_running()
                    try:
                        if client.get(f"{base}{API}/health").status_code == 200:
                            break
                    except httpx.TransportError:
                        pass
                    if time.monotonic() > deadline:
                        raise RuntimeError(f"{base} not healthy after {timeout} s:\n{self.tail()}")
                    time.sleep(0.2)

    def check_running(self) -> None:
        for i, proc in enumerate(self.procs):
            if proc.poll() is not None:
                raise RuntimeError(f"api{i + 1} exited ({proc.returncode}):\n{self.tail(i)}")
        if self.nginx is not None and self.nginx.poll() is not None:
            log = (self.tmp / "nginx" / "stderr.log").read_text(errors="replace")
            raise RuntimeError(f"nginx exited ({self.nginx.returncode}):\n{log}")

    def token(self, role: str, name: str | None = None) -> str:
        """A new operator token, made with ``driftnav token create`` on the cluster's database."""
        result = subprocess.run(
            [str(ROOT / ".venv/bin/driftnav"), "token", "create", "--role", role,
             "--name", name or role],
            cwd=self.tmp, env=self.env(), capture_output=True, text=True, timeout=120,
            check=False,
        )  # fmt: skip
        if result.returncode:
            raise RuntimeError(f"driftnav token create failed:\n{result.stderr}")
        return result.stdout.strip().splitlines()[-1]

    def pids(self) -> list[int]:
        return [p.pid for p in self.procs] + ([self.nginx.pid] if self.nginx else [])

    def cpu_s(self) -> float:
        """CPU seconds used so far by the API processes, their children and nginx."""
        return sum(tree_cpu_s(pid) for pid in self.pids())

    def tail(self, i: int = 0, lines: int = 30) -> str:
        path = self.log(i)
        text = path.read_text(errors="replace") if path.exists() else ""
        return f"--- {path.name}:\n" + "\n".join(text.splitlines()[-lines:])

    def errors(self) -> Counter:
        """The exception line of each traceback in the API processes' logs, counted."""
        found: Counter = Counter()
        for i in range(self.processes):
            path = self.log(i)
            lines = path.read_text(errors="replace").splitlines() if path.exists() else []
            for j, line in enumerate(lines):
                if line.startswith("Traceback"):
                    rest = (x for x in lines[j + 1 :] if x and not x[0].isspace())
                    found[next(rest, "?")[:300]] += 1
        return found

    def upstream_counts(self, path_prefix: str = "") -> Counter:
        """Requests nginx passed to each API process (by ``host:port``), from its access log,
        for request paths starting with ``path_prefix``."""
        counts: Counter = Counter()
        if not self.access_log.exists():
            return counts
        for line in self.access_log.read_text(errors="replace").splitlines():
            request = line.split('"')[1] if line.count('"') >= 2 else ""
            parts = request.split()
            if len(parts) >= 2 and parts[1].startswith(path_prefix):
                match = UPSTREAM.search(line)
                if match:
                    counts[match.group(1)] += 1
        return counts
