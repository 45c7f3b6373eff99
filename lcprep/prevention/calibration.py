"""Calibration .dat files: camera intrinsics, camera (LiDAR->camera) extrinsics, 4x4 transforms."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lcprep.errors import FormatError
from lcprep.prevention._text import numbered_lines, parse_float, parse_int, read_bytes
from lcprep.prevention.model import Extrinsics, Intrinsics

# keyword -> number of values, as fscanf reads them in the official toolkit
_INTRINSIC_KEYS = {"ImageSize": 2, "IntrinsicParams": 5, "DistortionCoefficients": 5}
_INTRINSIC_HELP = {
    "ImageSize": "'ImageSize <cols> <rows>'",
    "IntrinsicParams": "'IntrinsicParams <fx> <sk> <cx> <fy> <cy>'",
    "DistortionCoefficients": "'DistortionCoefficients <k1> <k2> <k3> <p1> <p2>'",
}


def _keyword_lines(
    path: str | Path, what: str, keys: dict[str, int], help_: dict[str, str]
) -> dict[str, tuple[int, str, list[str]]]:
    """Each keyword line once, with its value count checked: key -> (line no, line, values)."""
    data = read_bytes(path, what)
    found: dict[str, tuple[int, str, list[str]]] = {}
    for line_no, line in numbered_lines(path, data):
        tokens = line.split()
        key = tokens[0]
        if key not in keys:
            raise FormatError(path, line_no, line, f"one of {', '.join(help_.values())}")
        if key in found:
            raise FormatError(path, line_no, line, f"{key} once (first on line {found[key][0]})")
        if len(tokens) != keys[key] + 1:
            raise FormatError(path, line_no, line, f"{help_[key]} ({keys[key]} values)")
        found[key] = (line_no, line, tokens[1:])
    missing = [k for k in keys if k not in found]
    if missing:
        raise FormatError(path, None, "", f"a line {help_[missing[0]]} (missing)")
    return found


def read_intrinsics(path: str | Path) -> Intrinsics:
    """camera1_intrinsic_calibration.dat: ImageSize, IntrinsicParams, DistortionCoefficients lines."""
    lines = _keyword_lines(path, "camera intrinsics", _INTRINSIC_KEYS, _INTRINSIC_HELP)

    def values(key: str, parse) -> list:
        line_no, line, tokens = lines[key]
        return [parse(path, line_no, line, t, f"in {key}") for t in tokens]

    cols, rows = values("ImageSize", parse_int)
    if cols <= 0 or rows <= 0:
        line_no, line, _ = lines["ImageSize"]
        raise FormatError(path, line_no, line, "a positive image size")
    fx, sk, cx, fy, cy = values("IntrinsicParams", parse_float)
    k1, k2, k3, p1, p2 = values("DistortionCoefficients", parse_float)
    return Intrinsics(cols, rows, fx, sk, cx, fy, cy, k1, k2, k3, p1, p2)


def read_transform(path: str | Path) -> np.ndarray:
    """A 4x4 row-major homogeneous matrix written as 16 numbers (velodyne/radar extrinsics: one
    line in the dataset; any line split is accepted)."""
    data = read_bytes(path, "extrinsic calibration")
    values: list[float] = []
    last = (None, "")
    for line_no, line in numbered_lines(path, data):
        values += [parse_float(path, line_no, line, t, "in the 4x4 matrix") for t in line.split()]
        last = (line_no, line)
    if len(values) != 16:
        raise FormatError(
            path, last[0], last[1], f"16 numbers (a row-major 4x4 matrix), found {len(values)}"
        )
    return np.array(values, dtype=np.float64).reshape(4, 4)


def read_extrinsics(path: str | Path) -> Extrinsics:
    """camera1_extrinsic_calibration.dat: 'R r00 .. r22' and 't tx ty tz' lines (LiDAR -> camera).

    A file of 16 bare numbers (the 4x4 form of the other extrinsic files) is accepted as well.
    """
    data = read_bytes(path, "camera extrinsics")
    first = next(numbered_lines(path, data), None)
    if first is not None and first[1].split()[0] not in ("R", "t"):
        m = read_transform(path)
        return Extrinsics(rotation=m[:3, :3].copy(), translation=m[:3, 3].copy())
    lines = _keyword_lines(
        path,
        "camera extrinsics",
        {"R": 9, "t": 3},
        {"R": "'R r00 r01 r02 r10 r11 r12 r20 r21 r22'", "t": "'t tx ty tz'"},
    )

    def values(key: str) -> np.ndarray:
        line_no, line, tokens = lines[key]
        return np.array([parse_float(path, line_no, line, t, f"in {key}") for t in tokens])

    return Extrinsics(rotation=values("R").reshape(3, 3), translation=values("t"))
