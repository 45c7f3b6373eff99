"""lane_changes.txt: one lane-change event per line, seven integer columns.

Written by the dataset as ``%06d`` fields (``-1`` becomes ``-00001``); plain whitespace-separated
integers are accepted too, since the official reader is ``fscanf("%d %d %d %d %d %d %d")``.
"""

from __future__ import annotations

from pathlib import Path

from lcprep.errors import FormatError
from lcprep.prevention._text import numbered_lines, parse_int, read_bytes
from lcprep.prevention.model import LaneChange

COLUMNS = ("id_l", "id_d", "type", "f0", "fe", "ff", "blinker")
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1
EXPECTED = "7 integers 'id_l id_d type f0 fe ff blinker'"


def read_lane_changes(path: str | Path) -> tuple[list[LaneChange], int]:
    """Parse lane_changes.txt into events (file order) and the count of rows skipped.

    Rows whose ``f0`` is -1 are skipped and counted, as every known reader does. An empty file is
    legal (a drive without events). Any integer type and blinker is read, as the official
    reader does: a type outside 1..6 or a blinker outside {0, 1} is kept (``LaneChange.odd``),
    reported by the drive's checks and never makes a positive.
    """
    data = read_bytes(path, "lane_changes.txt")
    events: list[LaneChange] = []
    skipped = 0
    for line_no, line in numbered_lines(path, data):
        tokens = line.split()
        if len(tokens) != len(COLUMNS):
            raise FormatError(path, line_no, line, f"{EXPECTED} ({len(tokens)} fields found)")
        values = [
            parse_int(path, line_no, line, t, name) for t, name in zip(tokens, COLUMNS, strict=True)
        ]
        id_l, id_d, type_, f0, fe, ff, blinker = values
        if f0 == -1:
            skipped += 1
            continue
        if not all(_INT32_MIN <= v <= _INT32_MAX for v in values):
            # the toolkit's %d would wrap such a value; a 10-digit field is a corrupt file
            raise FormatError(path, line_no, line, "integers that fit in 32 bits")
        events.append(LaneChange(id_l, id_d, type_, f0, fe, ff, blinker, line=line_no))
    return events, skipped


def format_lane_changes(events: list[LaneChange]) -> str:
    """The dataset's exact writer format, ``%06d`` seven times per line (for tests and tools)."""
    return "".join(
        " ".join(f"{v:06d}" for v in (e.id_l, e.id_d, e.type, e.f0, e.fe, e.ff, e.blinker)) + "\n"
        for e in events
    )
