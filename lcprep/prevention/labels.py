"""labels.txt: manual box labels, eight numbers per line in scientific notation.

The official reader is ``fscanf("%e %e %e %e %e %e %e %e")`` into ``frame id x y w h xc yc``.
"""

from __future__ import annotations

from pathlib import Path

from lcprep.errors import FormatError
from lcprep.prevention._text import numbered_lines, parse_float, read_bytes
from lcprep.prevention.model import ManualLabel

COLUMNS = ("frame", "id", "x", "y", "w", "h", "xc", "yc")
EXPECTED = "8 numbers 'frame id x y w h xc yc' (scientific notation such as 1.2300000e+02)"


def read_labels(path: str | Path) -> list[ManualLabel]:
    """Parse labels.txt. ``frame`` and ``id`` are written as floats but must hold whole numbers;
    an empty file is legal (no manual labels)."""
    data = read_bytes(path, "labels.txt")
    out: list[ManualLabel] = []
    for line_no, line in numbered_lines(path, data):
        tokens = line.split()
        if len(tokens) != len(COLUMNS):
            raise FormatError(path, line_no, line, f"{EXPECTED} ({len(tokens)} fields found)")
        v = [
            parse_float(path, line_no, line, t, name)
            for t, name in zip(tokens, COLUMNS, strict=True)
        ]
        for k in (0, 1):
            if not v[k].is_integer():
                raise FormatError(
                    path, line_no, line, f"a whole number for {COLUMNS[k]}, not {tokens[k]!r}"
                )
        out.append(ManualLabel(int(v[0]), int(v[1]), v[2], v[3], v[4], v[5], v[6], v[7]))
    return out
