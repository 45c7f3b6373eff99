"""logs/log_camera1.txt: ``cloud frame t_0 t_1`` per camera frame (``fscanf("%d %d %lu %lu")``)."""

from __future__ import annotations

from pathlib import Path

from lcprep.errors import FormatError
from lcprep.prevention._text import numbered_lines, parse_int, read_bytes
from lcprep.prevention.model import CameraLogEntry

COLUMNS = ("cloud", "frame", "t_0", "t_1")
EXPECTED = "4 integers 'cloud frame t_0 t_1'"
_U64 = 2**64 - 1


def read_camera_log(path: str | Path) -> list[CameraLogEntry]:
    """Parse log_camera1.txt (timestamps are unsigned 64-bit; their unit is not documented)."""
    data = read_bytes(path, "log_camera1.txt")
    out: list[CameraLogEntry] = []
    for line_no, line in numbered_lines(path, data):
        tokens = line.split()
        if len(tokens) != len(COLUMNS):
            raise FormatError(path, line_no, line, f"{EXPECTED} ({len(tokens)} fields found)")
        cloud, frame, t0, t1 = (
            parse_int(path, line_no, line, t, name) for t, name in zip(tokens, COLUMNS, strict=True)
        )
        if not (0 <= t0 <= _U64 and 0 <= t1 <= _U64):
            raise FormatError(path, line_no, line, "unsigned 64-bit timestamps t_0 t_1")
        out.append(CameraLogEntry(cloud, frame, t0, t1))
    return out
