"""CSV flow files are read line by line with a point cap (issue 13, 2): the parser's memory
is bounded per point (and so per MiB of upload), not a multiple of the file held as text and
Python floats (a 23 MiB CSV took the API from 520 MB to 2 GB)."""

import tracemalloc

import pytest

from app.core.errors import FlowFileTooLarge
from app.core.flow import importers
from app.core.flow.importers import CSV_BYTES_PER_POINT, MAX_CSV_POINTS

MiB = 2**20


def write_csv(path, points: int):
    with path.open("w") as f:
        f.write("lon,lat,u,v,depth\n")
        for i in range(points):
            f.write(
                f"{-121.5 + i * 1e-7:.7f},{38.24 + i * 1e-7:.7f},0.{i % 97:02d},-0.{i % 89:02d},4.5\n"
            )
    return path


def test_the_csv_parser_holds_a_bounded_amount_per_point(tmp_path):
    points = 100_000
    path = write_csv(tmp_path / "flow.csv", points)
    size = path.stat().st_size
    tracemalloc.start()
    try:
        columns = importers._read_csv(path, 64 * MiB)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert len(columns["u"]) == points
    # The columns (32 B a point), their copy into numpy, one line and the reader's buffers.
    bound = 2.5 * CSV_BYTES_PER_POINT * points + MiB
    assert peak <= bound, (peak, bound)
    per_mib = peak / (size / MiB)
    print(
        f"{size / MiB:.1f} MiB, {points:,} points: peak {peak / MiB:.1f} MiB, {per_mib / MiB:.2f} per MiB"
    )
    assert per_mib <= 3 * MiB


def test_more_points_than_the_cap_are_refused_while_reading(tmp_path):
    path = write_csv(tmp_path / "dense.csv", MAX_CSV_POINTS + 1)
    with pytest.raises(FlowFileTooLarge, match=f"more than {MAX_CSV_POINTS:,} points"):
        importers._read_csv(path, 64 * MiB)
