"""Line-level helpers shared by the text parsers: reading, numbering and strict token checks."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

from lcprep.errors import FormatError, MissingInputError
from lcprep.io.urls import read_capped

INT_RE = re.compile(r"[+-]?\d+\Z")
FLOAT_RE = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")


# A real drive's largest text file (detections_tracked.txt of a long drive) is tens of MB.
MAX_TEXT_BYTES = 1 << 30


def read_bytes(path: str | Path, what: str) -> bytes:
    """The file's bytes, or MissingInputError naming what the file was for; a file over
    MAX_TEXT_BYTES is an error, read no further than the cap."""
    p = Path(path)
    if not p.is_file():
        raise MissingInputError(f"{what} not found: {p}")
    with open(p, "rb") as f:
        data = read_capped(f, MAX_TEXT_BYTES)
    if len(data) > MAX_TEXT_BYTES:
        raise FormatError(p, None, f"more than {MAX_TEXT_BYTES} bytes",
                          f"a {what} file of at most {MAX_TEXT_BYTES} bytes")
    return data


def decode_ascii(path: str | Path, data: bytes) -> str:
    """The files are plain ASCII; a non-ASCII byte is reported on its own line."""
    try:
        return data.decode("ascii")
    except UnicodeDecodeError as exc:
        line_no = data.count(b"\n", 0, exc.start) + 1
        start = data.rfind(b"\n", 0, exc.start) + 1
        end = data.find(b"\n", exc.start)
        text = data[start : end if end >= 0 else len(data)].decode("ascii", "replace")
        raise FormatError(path, line_no, text, "plain ASCII text") from None


def numbered_lines(path: str | Path, data: bytes) -> Iterator[tuple[int, str]]:
    """(1-based line number, line) for every non-blank line; blank lines are tolerated
    because fscanf in the official toolkit skips them too."""
    text = decode_ascii(path, data)
    for i, line in enumerate(text.split("\n"), start=1):
        if line.strip():
            yield i, line


def parse_int(path: str | Path, line_no: int, line: str, token: str, what: str) -> int:
    if not INT_RE.match(token):
        raise FormatError(path, line_no, line, f"an integer {what}, not {token!r}")
    return int(token)


def parse_float(path: str | Path, line_no: int, line: str, token: str, what: str) -> float:
    if not FLOAT_RE.match(token):
        raise FormatError(path, line_no, line, f"a number {what}, not {token!r}")
    return float(token)
