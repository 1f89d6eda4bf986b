"""A private PostgreSQL server for tests that stop, crash and restart it.

The shared cluster of ``.ci/services`` serves every other test, so it is never stopped; this
one is a fresh ``initdb`` in a temporary directory owned by ``postgres`` (the tests run as
root, as ``make test`` does here), listening on a free 127.0.0.1 port and a socket in that
directory, with a random superuser password. ``fsync=off``: a crash of the server process
(``stop("immediate")``) loses nothing the kernel holds, and the tests never crash the kernel.
"""

from __future__ import annotations

import os
import pwd
import secrets
import shutil
import subprocess
import tempfile
from pathlib import Path

from tests.support.serverproc import free_port

__all__ = ["PgServer", "pg_bin"]


def pg_bin() -> Path:
    """The newest installed PostgreSQL's ``bin`` directory (as ``.ci/services`` finds the
    version it runs)."""
    root = Path("/usr/lib/postgresql")
    versions = sorted(
        (p for p in root.glob("*") if (p / "bin" / "pg_ctl").is_file()),
        key=lambda p: [int(x) if x.isdigit() else x for x in p.name.split(".")],
    )
    if not versions:
        raise RuntimeError(
            f"no PostgreSQL server under {root}: `.ci/services up` (or make test) installs it"
        )
    return versions[-1] / "bin"


class PgServer:
    """``initdb`` + ``pg_ctl start | stop -m MODE`` on a private data directory."""

    def __init__(self) -> None:
        if os.geteuid() != 0:
            raise RuntimeError(
                "the private PostgreSQL server is started as the postgres user with runuser, "
                "which needs root: run the fault tests as root (make test does here)"
            )
        self.bin = pg_bin()
        self.user = pwd.getpwnam("postgres")
        # Not under pytest's tmp_path: that is root's, mode 0700, and postgres cannot enter it.
        self.root = Path(tempfile.mkdtemp(prefix="driftnav-pg-"))
        os.chown(self.root, self.user.pw_uid, self.user.pw_gid)
        self.data = self.root / "data"
        self.log = self.root / "server.log"
        self.port = free_port()
        self.password = secrets.token_hex(16)
        self.initialized = False

    @property
    def url(self) -> str:
        """The superuser's SQLAlchemy URL of database ``postgres``."""
        return f"postgresql+psycopg://postgres:{self.password}@127.0.0.1:{self.port}/postgres"

    def database_url(self, name: str) -> str:
        return self.url.rsplit("/", 1)[0] + f"/{name}"

    def _run(self, *args: str) -> None:
        done = subprocess.run(
            ["runuser", "-u", "postgres", "--", *args], capture_output=True, text=True
        )
        if done.returncode != 0:
            log = self.log.read_text()[-2000:] if self.log.exists() else ""
            raise RuntimeError(
                f"{' '.join(args[:2])}… failed ({done.returncode}): {done.stderr.strip()}\n{log}"
            )

    def init(self) -> None:
        secret = self.root / "pwfile"
        secret.write_text(self.password + "\n")
        os.chown(secret, self.user.pw_uid, self.user.pw_gid)
        secret.chmod(0o600)
        self._run(
            str(self.bin / "initdb"), "-D", str(self.data), "-U", "postgres", "--no-sync",
            "--auth-host=scram-sha-256", "--auth-local=peer", f"--pwfile={secret}",
        )  # fmt: skip
        secret.unlink()
        self.initialized = True

    def start(self) -> None:
        if not self.initialized:
            self.init()
        options = (
            f"-p {self.port} -k {self.root} -c listen_addresses=127.0.0.1 -c fsync=off "
            "-c full_page_writes=off -c max_connections=100"
        )
        self._run(
            str(self.bin / "pg_ctl"), "-D", str(self.data), "-l", str(self.log), "-o", options,
            "-w", "-t", "60", "start",
        )  # fmt: skip

    def stop(self, mode: str = "fast") -> None:
        """``pg_ctl stop -m fast`` (sessions ended, a clean shutdown) or ``immediate`` (the
        processes quit at once, as in a crash; the next start recovers from the WAL)."""
        self._run(str(self.bin / "pg_ctl"), "-D", str(self.data), "-m", mode, "-w", "stop")

    def running(self) -> bool:
        pid = self.data / "postmaster.pid"
        return pid.exists()

    def close(self) -> None:
        """Stop (if running) and delete everything."""
        try:
            if self.running():
                self.stop("immediate")
        finally:
            shutil.rmtree(self.root, ignore_errors=True)
