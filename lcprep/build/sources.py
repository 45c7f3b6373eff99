"""A build's inputs: every drive under the SRC arguments found, parsed, checked and recorded."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from lcprep.config import BuildConfig
from lcprep.errors import DriveError, LcprepError, MissingInputError
from lcprep.format.records import input_record
from lcprep.prevention.model import Drive


@dataclass
class Source:
    drive: Drive
    root: str  # the SRC argument it was found under (input paths are recorded relative to it)
    undistort: Any = None  # lcprep.prevention.UndistortDecision of the drive's frames

    def record(self) -> dict[str, Any]:
        """The drive's entry in build.json's and the manifests' ``inputs``."""
        return input_record(self.drive.files, self.root, facts=drive_facts(self.drive, self.undistort))


def drive_facts(drive: Drive, undistort: Any) -> dict[str, Any]:
    """What the reader decided about a drive's odd parts, recorded with its files."""
    return {
        "undistort": None if undistort is None else undistort.to_dict(),
        "ids": {"negative_rows": drive.negative_id_rows, "zero_rows": drive.zero_id_rows},
        "odd_event_rows": sum(1 for e in drive.events if e.odd),
        "partial_frame_bytes": drive.partial_frame_bytes,
    }


def load_drives(
    sources: Sequence[str | Path], config: BuildConfig, failed: list[tuple[Any, str, str]] | None = None
) -> list[Source]:
    """Find and parse every drive under the SRC arguments (strict: errors name file and line).

    With ``failed`` (a list, ``--keep-going``), a drive that cannot be opened (corrupt video, bad
    label file) is appended to it as ``(DriveFiles, root, error)`` instead of stopping the build.

    A drive with a problem that ``lcprep info`` calls an error (events on unknown tracks, event
    frames out of order, a video too small to be one) is refused like a malformed file
    (:func:`check_drive`): its windows would be silently wrong or missing. Warnings go into the
    build's report (``drive_warnings``), which the CLI prints.
    """
    from lcprep import prevention

    if not sources:
        raise MissingInputError("no SRC given: name at least one drive, record or root folder")
    found: list[Source] = []
    for src in sources:
        for files in prevention.find_drives(src):
            try:
                drive = prevention.open_drive(files, frame_offset=config.frame_offset)
                check_drive(drive)
                # Decided once per drive, before any unit: every chunk then cuts the same pixels.
                decision = prevention.decide_undistort(drive, config.undistort)
            except LcprepError as exc:
                if failed is None:
                    raise
                failed.append((files, str(src), str(exc)))
                continue
            found.append(Source(drive, str(src), decision))
    found.sort(key=lambda s: (s.drive.files.record, s.drive.files.drive, s.drive.name))
    # A drive the frames alone could not decide takes its record's pooled evidence (same camera).
    pooled = prevention.decide_undistort_drives([s.drive for s in found], config.undistort,
                                                decisions=[s.undistort for s in found])
    return [replace(s, undistort=replace(d, kernel=config.undistort_interp) if d is not None and d.apply else d)
            for s, d in zip(found, pooled, strict=True)]


def check_drive(drive: Drive) -> None:
    """DriveError (one line) when the drive has error-level problems, as ``lcprep info`` shows them."""
    errors = [p for p in drive.problems if p.level == "error"]
    if errors:
        listed = "; ".join(f"{p.code}: {p.message}" for p in errors)
        raise DriveError(
            f"{drive.files.drive_dir}: {listed} (lcprep info lists the drive's problems; fix the drive's files, "
            "or pass --keep-going to build without this drive)"
        )


def drive_warnings(sources: Sequence[Source]) -> list[str]:
    """One line per warning-level problem of each drive (``lcprep info`` has the details)."""
    from lcprep.prevention import calibration_warning

    out = [f"{s.drive.name}: {p.code}: {p.message}" for s in sources for p in s.drive.problems if p.level == "warning"]
    # A raw drive undistorted although its scores say "as decoded": the calibration is suspect.
    return out + [w for s in sources if s.undistort is not None and (w := calibration_warning(s.drive, s.undistort))]


def input_records(sources: Sequence[Source]) -> list[dict[str, Any]]:
    return [s.record() for s in sources]
