"""lane_changes.txt: one lane-change event per line, seven integer columns.

Written by the dataset as ``%06d`` fields (``-1`` becomes ``-00001``); plain whitespace-separated
integers are accepted too, since the official reader is ``fscanf("%d %d %d %d %d %d %d")``.
"""

from __future__ import annotations

from pathlib import Path

from lcprep.errors import FormatError
from lcprep.prevention._text import numbered_lines, parse_int, read_bytes
from lcprep.prevention.model import EVENT_TYPES, LaneChange

COLUMNS = ("id_l", "id_d", "type", "f0", "fe", "ff", "blinker")
EXPECTED = "7 integers 'id_l id_d type f0 fe ff blinker'"


def read_lane_changes(path: str | Path) -> tuple[list[LaneChange], int]:
    """Parse lane_changes.txt into events (file order) and the count of rows skipped.

    Rows whose ``f0`` is -1 are skipped and counted, as every known reader does. An empty file is
    legal (a drive without events). Event types must be 1..6 and blinker 0 or 1.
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
        if type_ not in EVENT_TYPES:
            raise FormatError(path, line_no, line, f"event type 1..6, not {type_}")
        if blinker not in (0, 1):
            raise FormatError(path, line_no, line, f"blinker 0 or 1, not {blinker}")
        events.append(LaneChange(id_l, id_d, type_, f0, fe, ff, blinker, line=line_no))
    return events, skipped


def format_lane_changes(events: list[LaneChange]) -> str:
    """The dataset's exact writer format, ``%06d`` seven times per line (for tests and tools)."""
    return "".join(
        " ".join(f"{v:06d}" for v in (e.id_l, e.id_d, e.type, e.f0, e.fe, e.ff, e.blinker)) + "\n"
        for e in events
    )
