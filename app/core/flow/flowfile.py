"""What every flow-file reader shares: the size limit of an upload and of what it decodes to,
and WGS84 lon/lat (:mod:`app.core.flow.importers`)."""

from __future__ import annotations

from pathlib import Path

from pyproj import CRS

from app.core.errors import FlowFileTooLarge, UnreadableFlowFile

__all__ = ["DEFAULT_MAX_BYTES", "LONLAT", "file_size"]


DEFAULT_MAX_BYTES = 256 * 2**20
"""Default size limit of a flow file, and of the u and v arrays it decodes to, bytes."""


LONLAT = CRS.from_epsg(4326)


def file_size(path: Path, max_bytes: int) -> int:
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise UnreadableFlowFile(
            f"flow file {path.name!r} cannot be read: {exc.strerror}"
        ) from None
    if size > max_bytes:
        raise FlowFileTooLarge(
            f"flow file {path.name!r} has {size:,} bytes, more than the limit of {max_bytes:,}"
        )
    return size
