"""Files in the data directory: policy files, their previews, and uploaded flow files.

Content-addressed by SHA-256 and written whole-or-not-at-all (a temporary file in the same
directory, flushed to disk, then renamed over the final name), so a crash never leaves a
half-written file under a name that is served. Reads check the digest again.
"""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
from pathlib import Path

__all__ = ["BlobStore", "CorruptBlob", "sha256_hex"]

_DIGEST = re.compile(r"[0-9a-f]{64}")


class CorruptBlob(RuntimeError):
    """A stored file no longer matches its digest (disk fault or tampering)."""


def sha256_hex(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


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
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=".tmp-")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, target)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return name

    def get(self, kind: str, digest: str, suffix: str = "") -> bytes:
        """The stored bytes, checked against their digest (content-addressed blobs only)."""
        data = self.path(kind, digest, suffix).read_bytes()
        if not suffix and sha256_hex(data) != digest:
            raise CorruptBlob(f"{kind}/{digest} does not match its SHA-256")
        return data

    def delete(self, kind: str, digest: str, suffix: str = "") -> None:
        self.path(kind, digest, suffix).unlink(missing_ok=True)
