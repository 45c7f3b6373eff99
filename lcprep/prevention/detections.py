"""detections_tracked.txt: tracked instance detections with their contour polygons.

One detection per line: ``frame id category x0 y0 xf yf conf nPoints px1 py1 ... pxN pyN``
(the official reader's ``fscanf("%d %d %d %f %f %f %f %f %d")`` then nPoints ``" %d %d"`` pairs).

A full drive is ~300k lines and ~100 MB, so the parse is columnar: one Python pass splits each line
into its integer part and its float part, then numpy parses each part in a single call. Only when
that fast path finds something wrong does a slow per-line pass run, to name the offending line.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from lcprep.errors import ConfigError, FormatError
from lcprep.prevention._text import FLOAT_RE, INT_RE, decode_ascii, read_bytes
from lcprep.prevention.model import Detections

NEGATIVE_ID_POLICIES = ("abs", "drop", "keep")
HEADER = ("frame", "id", "category", "x0", "y0", "xf", "yf", "conf", "nPoints")
EXPECTED = "'frame id category x0 y0 xf yf conf nPoints' followed by nPoints integer 'x y' pairs"
_INT32 = np.iinfo(np.int32)
_INT16 = np.iinfo(np.int16)
_ODD_SPACE = re.compile(rb"[ \t\r\x0b\x0c]+")
_SPACE_AT_EOL = re.compile(rb" ?\n ?")


class _FastPathFailed(Exception):
    """Internal: the vectorised parse met something it cannot name; diagnose line by line."""


def read_detections(path: str | Path, negative_ids: str = "abs") -> Detections:
    """Parse detections_tracked.txt into columnar arrays.

    ``negative_ids`` decides what a negative track id means (the official viewer draws only
    ``id > 0``; published loaders fold ids with ``abs()``): ``"abs"`` folds (default), ``"drop"``
    removes those rows, ``"keep"`` keeps the signed id as its own track. ``raw_id`` always holds the
    id as written. Id 0 is never made a track (see ``build_tracks``). Frames before 0 and any
    16-bit category are read, as the toolkit reads them: such rows are counted by the drive's
    checks (a frame before the video, a category outside the vehicle filter). An empty file is an
    error: a drive always has detections, and a 0-byte file is the usual trace of an interrupted copy.
    """
    if negative_ids not in NEGATIVE_ID_POLICIES:
        raise ConfigError(
            f"--negative-ids must be one of {', '.join(NEGATIVE_ID_POLICIES)}, not {negative_ids!r}"
        )
    data = read_bytes(path, "detections_tracked.txt")
    if not data.strip():
        raise FormatError(
            path, 1, "", f"at least one detection line {EXPECTED} (the file is empty)"
        )
    if not data.isascii():
        decode_ascii(path, data)  # raises, naming the line
    lines = _normalise(data).split(b"\n")
    del data  # a full drive is ~100 MB: hold one copy of the text at a time
    try:
        det = _parse_fast(lines)  # empties ``lines`` as it goes
    except _FastPathFailed:
        _diagnose(path, _normalise(read_bytes(path, "detections_tracked.txt")).split(b"\n"))
        raise FormatError(path, None, "", EXPECTED) from None  # unreachable in practice
    return apply_negative_id_policy(det, negative_ids)


def _normalise(data: bytes) -> bytes:
    """Collapse runs of blanks and drop blanks at line ends, so fields are single-space separated
    (fscanf accepts any whitespace; the fast path needs exactly one space)."""
    if b"\r" in data or b"\t" in data or b"  " in data or b"\x0b" in data or b"\x0c" in data:
        data = _ODD_SPACE.sub(b" ", data)
    if b" \n" in data or b"\n " in data:
        data = _SPACE_AT_EOL.sub(b"\n", data)
    if data.startswith(b" "):
        data = data[1:]
    if data.endswith(b" "):
        data = data[:-1]
    return data


def _parse_fast(lines: list[bytes]) -> Detections:
    int_parts: list[bytes] = []
    float_parts: list[bytes] = []
    line_nos: list[int] = []
    for i, ln in enumerate(lines):
        if not ln:
            continue
        p = ln.split(b" ", 8)
        if len(p) < 9:
            raise _FastPathFailed
        float_parts.append(b" ".join(p[3:8]))
        int_parts.append(b" ".join((p[0], p[1], p[2], p[8])))
        line_nos.append(i + 1)
    lines.clear()
    n = len(int_parts)
    n_int = np.fromiter((s.count(b" ") for s in int_parts), dtype=np.int64, count=n) + 1
    int_text = b" ".join(int_parts)
    del int_parts
    float_text = b" ".join(float_parts)
    del float_parts
    try:
        with warnings.catch_warnings(record=True) as caught:
            # numpy stops at unparsable text with a DeprecationWarning ("could not be read to
            # its end"), a ValueError in later versions. A bad last token ("12x") still gives the
            # expected count, so the warning itself must fail the fast path, and no other warning.
            warnings.simplefilter("always")
            ints = np.fromstring(int_text, dtype=np.int64, sep=" ")
            del int_text
            floats = np.fromstring(float_text, dtype=np.float64, sep=" ")
    except ValueError:
        raise _FastPathFailed from None
    if any("read to its end" in str(w.message) for w in caught):
        raise _FastPathFailed
    if ints.size != int(n_int.sum()) or floats.size != 5 * n:
        raise _FastPathFailed
    starts = np.cumsum(n_int) - n_int
    frame, raw_id, category, n_points = (ints[starts + k] for k in range(4))
    floats = floats.reshape(n, 5)
    bad = (
        (n_points < 0)
        | (n_int != 4 + 2 * n_points)
        | (np.abs(frame) > _INT32.max)
        | (np.abs(raw_id) > _INT32.max)
        | (category < _INT16.min)
        | (category > _INT16.max)
        | ~np.isfinite(floats).all(axis=1)
    )
    if bad.any():
        raise _FastPathFailed
    keep = np.ones(ints.size, dtype=bool)
    keep[(starts[:, None] + np.arange(4)).ravel()] = False
    points = ints[keep]
    del ints, keep
    if points.size and (points.min() < _INT32.min or points.max() > _INT32.max):
        raise _FastPathFailed
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(n_points, out=offsets[1:])
    return Detections(
        frame=frame.astype(np.int32),
        track_id=raw_id.astype(np.int32),
        raw_id=raw_id.astype(np.int32),
        category=category.astype(np.int16),
        box=floats[:, :4].astype(np.float32),
        conf=floats[:, 4].astype(np.float32),
        offsets=offsets,
        points=points.astype(np.int32).reshape(-1, 2),
        line=np.asarray(line_nos, dtype=np.int32),
    )


def _diagnose(path: str | Path, lines: list[bytes]) -> None:
    """Raise FormatError for the first line breaking the format (slow; runs only on bad input)."""
    for i, raw in enumerate(lines):
        if not raw:
            continue
        line = raw.decode("ascii")
        tokens = line.split(" ")
        line_no = i + 1
        if len(tokens) < len(HEADER):
            raise FormatError(
                path, line_no, line, f"{EXPECTED}; only {len(tokens)} fields (truncated line?)"
            )
        for k, (tok, name) in enumerate(zip(tokens[:9], HEADER, strict=True)):
            if k in (3, 4, 5, 6, 7):
                if not FLOAT_RE.match(tok):
                    raise FormatError(
                        path, line_no, line, f"a number for {name} (field {k + 1}), not {tok!r}"
                    )
            elif not INT_RE.match(tok):
                raise FormatError(
                    path, line_no, line, f"an integer {name} (field {k + 1}), not {tok!r}"
                )
        frame, ident, category, n_points = (int(tokens[k]) for k in (0, 1, 2, 8))
        if abs(frame) > _INT32.max:
            raise FormatError(path, line_no, line, f"a frame index that fits in 32 bits, not {frame}")
        if abs(ident) > _INT32.max or not _INT16.min <= category <= _INT16.max:
            raise FormatError(path, line_no, line, "an id (32 bits) and a category (16 bits) in range")
        for k in range(3, 8):
            if not np.isfinite(float(tokens[k])):
                raise FormatError(path, line_no, line, f"a finite {HEADER[k]}, not {tokens[k]!r}")
        if n_points < 0:
            raise FormatError(path, line_no, line, f"nPoints >= 0, not {n_points}")
        for k, tok in enumerate(tokens[9:], start=10):
            if not INT_RE.match(tok):
                raise FormatError(
                    path, line_no, line, f"an integer contour coordinate (field {k}), not {tok!r}"
                )
            if not _INT32.min <= int(tok) <= _INT32.max:
                raise FormatError(
                    path, line_no, line, f"a contour coordinate in range, not {tok!r}"
                )
        got = len(tokens) - len(HEADER)
        if got != 2 * n_points:
            raise FormatError(
                path,
                line_no,
                line,
                f"nPoints={n_points} contour points ({2 * n_points} integers), found {got} integers",
            )


def apply_negative_id_policy(det: Detections, policy: str) -> Detections:
    """Derive ``track_id`` from ``raw_id`` under the chosen policy (see read_detections)."""
    if policy == "keep":
        det.track_id = det.raw_id.copy()
        return det
    if policy == "abs":
        det.track_id = np.abs(det.raw_id).astype(np.int32)
        return det
    rows = det.raw_id >= 0
    if rows.all():
        det.track_id = det.raw_id.copy()
        return det
    n_points = np.diff(det.offsets)
    point_rows = np.repeat(rows, n_points)
    offsets = np.zeros(int(rows.sum()) + 1, dtype=np.int64)
    np.cumsum(n_points[rows], out=offsets[1:])
    return Detections(
        frame=det.frame[rows],
        track_id=det.raw_id[rows].copy(),
        raw_id=det.raw_id[rows],
        category=det.category[rows],
        box=det.box[rows],
        conf=det.conf[rows],
        offsets=offsets,
        points=det.points[point_rows],
        line=det.line[rows],
    )


def contour_boxes(det: Detections, width: int | None = None, height: int | None = None) -> np.ndarray:
    """(n, 4) float32 bounding box of each row's contour (x0, y0, x1, y1, inclusive extremes);
    rows without contour points fall back to the detector's box.

    Given the image size, contour points outside the image (x outside 0..width-1 or y outside
    0..height-1) are left out: a contour is traced on the image, so such a point is an error of
    the file, and one point at x = 99999 would otherwise stretch the box, and the ROI made from
    it, over a hundred thousand pixels. A row left with no point falls back to its detector box,
    clipped to the image. ``lcprep info`` and the build report such rows (``contour-outside-image``).
    """
    boxes = det.box.copy()
    n_points = np.diff(det.offsets)
    xs, ys = det.points[:, 0], det.points[:, 1]
    if width is not None and height is not None:
        inside = (xs >= 0) & (xs < width) & (ys >= 0) & (ys < height)
        if not inside.all():
            row_of_point = np.repeat(np.arange(len(det)), n_points)
            n_points = np.bincount(row_of_point[inside], minlength=len(det)).astype(np.int64)
            xs, ys = xs[inside], ys[inside]
        np.clip(boxes[:, 0::2], 0, width - 1, out=boxes[:, 0::2])
        np.clip(boxes[:, 1::2], 0, height - 1, out=boxes[:, 1::2])
    has = n_points > 0
    if has.any():
        starts = np.concatenate(([0], np.cumsum(n_points)[:-1]))[has]
        boxes[has, 0] = np.minimum.reduceat(xs, starts)
        boxes[has, 1] = np.minimum.reduceat(ys, starts)
        boxes[has, 2] = np.maximum.reduceat(xs, starts)
        boxes[has, 3] = np.maximum.reduceat(ys, starts)
    return boxes
