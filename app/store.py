"""Files in the data directory: policy files, their previews, and uploaded flow files.

Content-addressed by SHA-256 and written whole-or-not-at-all (a temporary file in the same
directory, flushed to disk, then renamed over the final name), so a crash never leaves a
half-written file under a name that is served. Reads check the digest again. A temporary
file is named after its writer (``.tmp-<pid>.<host>.``): :meth:`BlobStore.sweep_temporary`,
run when the service starts, removes those a killed process left behind. A full file
system (or quota) raises :class:`StorageFull` and leaves no temporary file behind.
"""

from __future__ import annotations

import errno
import hashlib
import logging
import os
import re
import socket
import tempfile
import time
from pathlib import Path

__all__ = ["BlobStore", "CorruptBlob", "StorageFull", "sha256_hex"]

log = logging.getLogger(__name__)

_DIGEST = re.compile(r"[0-9a-f]{64}")
_FULL = (errno.ENOSPC, errno.EDQUOT)


class CorruptBlob(RuntimeError):
    """A stored file no longer matches its digest (disk fault or tampering)."""


class StorageFull(RuntimeError):
    """The data directory's file system is full (``ENOSPC``) or over quota (``EDQUOT``):
    nothing was stored. The message names the setting, not the server's path (which is
    logged); the API answers 507, a solve job records it as its error."""


def sha256_hex(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


_TEMP = ".tmp-"


def _temp_prefix() -> str:
    return f"{_TEMP}{os.getpid()}.{socket.gethostname()}."


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


_WHAT = {"policies": "policy file", "contours": "contour file", "previews": "preview image",
         "flows": "flow file"}  # fmt: skip


class BlobStore:
    """``<root>/<kind>/<sha256><suffix>`` files, written atomically."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    def path(self, kind: str, digest: str, suffix: str = "") -> Path:
        if not _DIGEST.fullmatch(digest) or not re.fullmatch(r"[a-z-]+", kind):
            raise ValueError(f"not a blob name: {kind}/{digest}")
        if suffix and not re.fullmatch(r"\.[a-z0-9._-]+", suffix):
            raise ValueError(f"not a blob suffix: {suffix!r}")
        return self.root / kind / f"{digest}{suffix}"

    def put(self, kind: str, data: bytes, suffix: str = "", *, digest: str | None = None) -> str:
        """Store ``data``; returns its SHA-256 (or stores it under ``digest``'s name, for the
        artifacts that belong to one policy)."""
        name = digest or sha256_hex(data)
        target = self.path(kind, name, suffix)
        tmp: str | None = None
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=_temp_prefix())
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, target)
        except BaseException as error:
            if tmp is not None:
                Path(tmp).unlink(missing_ok=True)
            if isinstance(error, OSError) and error.errno in _FULL:
                log.error("%s: no space left storing %s/%s (%s)", self.root, kind, name, error)
                raise StorageFull(
                    f"the data directory (DRIFTNAV_DATA_DIR) is full: a {len(data):,}-byte "
                    f"{_WHAT.get(kind, kind)} could not be written and nothing was stored; "
                    "free disk space there and retry"
                ) from error
            raise
        return name

    def sweep_temporary(self, *, max_age_s: float = 3600.0) -> list[Path]:
        """Remove the temporary files of writers that died between creating and renaming
        them (a SIGKILL, a power cut): those of a process of this host that no longer runs,
        and any older than ``max_age_s`` (another host's, on a shared data directory). A
        live writer's file is left alone. Returns the removed paths."""
        host, now, removed = socket.gethostname(), time.time(), []
        for path in self.root.glob(f"*/{_TEMP}*"):
            pid, _, rest = path.name.removeprefix(_TEMP).partition(".")
            dead = rest.rpartition(".")[0] == host and pid.isdigit() and not _alive(int(pid))
            try:
                if dead or now - path.stat().st_mtime > max_age_s:
                    path.unlink()
                    removed.append(path)
            except FileNotFoundError:
                continue  # removed meanwhile
        if removed:
            log.warning("removed %d temporary files left by killed writers", len(removed))
        return removed

    def get(self, kind: str, digest: str, suffix: str = "") -> bytes:
        """The stored bytes, checked against their digest (content-addressed blobs only)."""
        data = self.path(kind, digest, suffix).read_bytes()
        if not suffix and sha256_hex(data) != digest:
            raise CorruptBlob(f"{kind}/{digest} does not match its SHA-256")
        return data

    def delete(self, kind: str, digest: str, suffix: str = "") -> None:
        self.path(kind, digest, suffix).unlink(missing_ok=True)
