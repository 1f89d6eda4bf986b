"""CSV flow files: ``lon,lat,u,v`` or ``x,y,u,v`` points, read line by line with a cap on the
points (:func:`~app.core.flow.importers.read_csv_flow` regrids them)."""

from __future__ import annotations

import csv
from array import array
from pathlib import Path

import numpy as np

from app.core.errors import FlowFileTooLarge, UnreadableFlowFile
from app.core.flow.flowfile import file_size

__all__ = ["CSV_BYTES_PER_POINT", "MAX_CSV_POINTS", "read_csv"]


MAX_CSV_POINTS = 250_000
"""Most points a CSV flow file may hold (a 2 m grid over 1 km² has as many cells)."""


CSV_BYTES_PER_POINT = 4 * 8
"""What :func:`_read_csv` keeps per point while it reads: four float64 columns (lon/x,
lat/y, u, v) in ``array('d')``; a line is decoded, split and dropped as it is read. So the
parser holds at most ``MAX_CSV_POINTS × 32 B`` = 8 MB of values and one line, whatever the
upload's size: a line of a flow CSV is ~30 bytes, ~1.1 MB of values per MiB of upload."""


def read_csv(path: Path, max_bytes: int) -> dict[str, np.ndarray]:
    """The ``lon,lat`` or ``x,y`` and ``u,v`` columns of a CSV file as float arrays, read
    line by line (see :data:`CSV_BYTES_PER_POINT`), at most :data:`MAX_CSV_POINTS` points."""
    file_size(path, max_bytes)
    with path.open("r", encoding="utf-8-sig", newline="") as f:
        rows = csv.reader(f)
        try:
            header = next((row for row in rows if any(cell.strip() for cell in row)), None)
            if header is None:
                raise UnreadableFlowFile(f"{path.name!r} is empty: expected a header lon,lat,u,v")
            names = [cell.strip().lower() for cell in header]
            index = _csv_columns(path, names)
            values = [array("d") for _ in index]
            points = 0
            for row in rows:
                if not any(cell.strip() for cell in row):
                    continue
                line = rows.line_num
                if len(row) != len(names):
                    raise UnreadableFlowFile(
                        f"{path.name!r} line {line} has {len(row)} fields but the header has "
                        f"{len(names)}"
                    )
                points += 1
                if points > MAX_CSV_POINTS:
                    raise FlowFileTooLarge(
                        f"{path.name!r} has more than {MAX_CSV_POINTS:,} points (line {line}); "
                        "thin it out or crop it to the mission area"
                    )
                for out, (name, k) in zip(values, index.items(), strict=True):
                    out.append(_csv_number(path, line, name, row[k]))
        except UnicodeDecodeError:
            raise UnreadableFlowFile(
                f"{path.name!r} is not UTF-8 text (after line {rows.line_num})"
            ) from None
        except csv.Error as exc:
            raise UnreadableFlowFile(f"{path.name!r} is not valid CSV: {exc}") from None
    return {
        name: np.array(column, dtype=np.float64) for name, column in zip(index, values, strict=True)
    }


def _csv_columns(path: Path, names: list[str]) -> dict[str, int]:
    duplicated = sorted({n for n in names if names.count(n) > 1})
    if duplicated:
        raise UnreadableFlowFile(f"{path.name!r} repeats the column(s) {', '.join(duplicated)}")
    has_lonlat, has_xy = {"lon", "lat"} <= set(names), {"x", "y"} <= set(names)
    if has_lonlat and has_xy:
        raise UnreadableFlowFile(f"{path.name!r} has both lon,lat and x,y columns; keep one pair")
    position = ("lon", "lat") if has_lonlat else ("x", "y")
    wanted = (*position, "u", "v")
    missing = [n for n in wanted if n not in names]
    if missing or not (has_lonlat or has_xy):
        raise UnreadableFlowFile(
            f"{path.name!r} lacks the column(s) {', '.join(missing)}; the header must name "
            f"lon,lat,u,v or x,y,u,v (it has {','.join(names)})"
        )
    return {n: names.index(n) for n in wanted}


def _csv_number(path: Path, line: int, name: str, cell: str) -> float:
    try:
        value = float(cell)
    except ValueError:
        raise UnreadableFlowFile(
            f"{path.name!r} line {line}, column {name}: {cell.strip()[:40]!r} is not a number"
        ) from None
    if not np.isfinite(value):
        raise UnreadableFlowFile(f"{path.name!r} line {line}, column {name}: {value} is not finite")
    return value
