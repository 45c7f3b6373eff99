"""libav's own lines while OpenCV decodes an mp4: caught, counted and kept off the terminal.

OpenCV's FFmpeg backend leaves libav's log (``av_log``) on its default callback, which writes to
file descriptor 2 from C ("[mpeg4 @ 0x...] Error at MB: 2484", "moov atom not found"). A damaged
stretch of video then prints the decoder's chatter beside lcprep's own lines while the frames
decode "successfully" (concealed), and nothing counts it. OpenCV offers no log callback to
Python, so around each call into the decoder fd 2 points at a temporary file; what libav wrote
there is counted (one decoder error per line: the backend logs at AV_LOG_ERROR and above) and
logged at debug level (``lcprep -v``), and anything else that reached fd 2 meanwhile (another
thread's line) is passed on to the real stderr.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import sys
import tempfile
from collections.abc import Callable
from typing import TypeVar

log = logging.getLogger("lcprep.video")
T = TypeVar("T")
_LIBAV_LINE = re.compile(rb"^\[[\w:.-]+ @ (0x)?[0-9a-fA-F]+\] ")


class AvLog:
    """Catches fd 2 around decoder calls (:meth:`call`); ``errors`` counts libav's lines."""

    def __init__(self, where: str = ""):
        self.where = where
        self.errors = 0
        self.first: str | None = None  # the first line, for a report
        self._tmp = tempfile.TemporaryFile()  # noqa: SIM115 (held until close())
        self._read = 0
        self._partial = b""

    def call(self, fn: Callable[..., T], *args) -> T:
        with contextlib.suppress(OSError, ValueError):
            sys.stderr.flush()  # what Python buffered goes out before fd 2 moves
        saved = os.dup(2)
        os.dup2(self._tmp.fileno(), 2)
        try:
            return fn(*args)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            self._drain()

    def _drain(self) -> None:
        size = os.fstat(self._tmp.fileno()).st_size
        if size == self._read:
            return
        self._tmp.seek(self._read)
        data = self._partial + self._tmp.read(size - self._read)
        self._read = size
        *lines, self._partial = data.split(b"\n")
        self._lines(lines)

    def _lines(self, lines: list[bytes]) -> None:
        for line in lines:
            if _LIBAV_LINE.match(line):
                self.errors += 1
                text = line.decode("utf-8", "replace")
                self.first = self.first or text
                log.debug("%s: libav: %s", self.where, text)
            elif line:
                os.write(2, line + b"\n")

    def close(self) -> None:
        if self._partial:
            self._lines([self._partial])
            self._partial = b""
        self._tmp.close()
