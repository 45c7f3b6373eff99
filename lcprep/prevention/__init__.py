"""PREVENTION dataset reader: find a drive's files, parse them strictly, decode its frames.

Typical use::

    from lcprep.prevention import find_drives, open_drive, iter_frames
    for files in find_drives("data/RECORD4"):
        drive = open_drive(files)
        for index, frame in iter_frames(drive):
            ...
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lcprep.errors import LcprepError
from lcprep.prevention.calibration import read_extrinsics, read_intrinsics, read_transform
from lcprep.prevention.camera_log import read_camera_log
from lcprep.prevention.detections import NEGATIVE_ID_POLICIES, contour_boxes, read_detections
from lcprep.prevention.drive import open_drive
from lcprep.prevention.labels import read_labels
from lcprep.prevention.lane_changes import format_lane_changes, read_lane_changes
from lcprep.prevention.layout import find_drives
from lcprep.prevention.model import (
    CATEGORY_NAMES,
    EVENT_TYPES,
    VEHICLE_CATEGORIES,
    CameraLogEntry,
    Detections,
    Drive,
    DriveFiles,
    Extrinsics,
    Intrinsics,
    LaneChange,
    ManualLabel,
    Problem,
    Track,
)
from lcprep.prevention.tracks import build_tracks
from lcprep.prevention.undistort import (
    UNDISTORT_MODES,
    UndistortDecision,
    calibration_warning,
    drive_region_undistorter,
    pool_by_record,
    record_key,
)
from lcprep.prevention.undistort import decide as _decide_undistort
from lcprep.prevention.video import VideoInfo, iter_frames, probe_video, read_frame

__all__ = [
    "CATEGORY_NAMES",
    "EVENT_TYPES",
    "NEGATIVE_ID_POLICIES",
    "UNDISTORT_MODES",
    "VEHICLE_CATEGORIES",
    "CameraLogEntry",
    "Detections",
    "Drive",
    "DriveFiles",
    "Extrinsics",
    "Intrinsics",
    "LaneChange",
    "ManualLabel",
    "Problem",
    "Track",
    "UndistortDecision",
    "VideoInfo",
    "build_tracks",
    "contour_boxes",
    "calibration_warning",
    "decide_undistort",
    "decide_undistort_drives",
    "decide_by_record",
    "UndistortEvidence",
    "drive_region_undistorter",
    "find_drives",
    "format_lane_changes",
    "iter_frames",
    "open_drive",
    "pool_by_record",
    "record_key",
    "probe_video",
    "read_camera_log",
    "read_detections",
    "read_extrinsics",
    "read_frame",
    "read_intrinsics",
    "read_labels",
    "read_lane_changes",
    "read_transform",
]


def decide_undistort(drive: Drive, mode: str, **kw) -> UndistortDecision:
    """Whether the frames of ``drive`` are undistorted for ``mode`` (auto/on/off), reading the
    frames ``auto`` scores with :func:`read_frame`."""
    return _decide_undistort(drive, mode, read_frame, **kw)


@dataclass(frozen=True)
class UndistortEvidence:
    """What pooling needs of one drive once it is decided (the parsed drive can then be let go)."""

    name: str
    files: DriveFiles
    key: Any  # record_key: None for a drive that joins no pool
    decision: UndistortDecision
    frame_offset: int = 0

    @classmethod
    def of(cls, drive: Drive, decision: UndistortDecision) -> UndistortEvidence:
        return cls(drive.name, drive.files, record_key(drive), decision, drive.frame_offset)


def decide_undistort_drives(drives: list[Drive], mode: str, *, decisions: list[UndistortDecision] | None = None,
                            **kw) -> list[UndistortDecision]:
    """:func:`decide_undistort` of each drive (or ``decisions``, made already), then the undecided
    ``auto`` mp4 drives decided by their record's pooled evidence: :func:`decide_by_record`."""
    if decisions is None:
        decisions = [decide_undistort(d, mode, **kw) for d in drives]
    return decide_by_record([UndistortEvidence.of(d, dec) for d, dec in zip(drives, decisions, strict=True)], mode,
                            **kw)


def decide_by_record(given: list[UndistortEvidence], mode: str, **kw) -> list[UndistortDecision]:
    """The decisions of ``given``, with each undecided ``auto`` mp4 drive decided, where it can
    tell, by the pooled evidence of its record (``pool_by_record``): the drives given, and the other
    drives of that record found beside them on disk (the same camera, given or not), so that one
    drive alone (preview, export-mcap, a build or predict of one drive) is decided as its whole
    record is."""
    members = [(e.name, e.key, e.decision) for e in given]
    dirs = {e.files.drive_dir.resolve() for e in given}
    looked: set[tuple[Path, int]] = set()
    for e in given:
        where = (e.files.drive_dir.resolve().parent, e.files.record)
        if e.decision.decided or e.decision.mode != "auto" or e.key is None or where in looked:
            continue
        looked.add(where)
        members += _record_siblings(*where, dirs, e.frame_offset, mode, **kw)
    return pool_by_record(members)[: len(given)]


def _record_siblings(folder: Path, record: int, given: set[Path], frame_offset: int, mode: str, **kw) -> list:
    """(name, record_key, decision) of the drives of ``record`` in ``folder`` that were not given;
    a sibling that cannot be read adds no evidence (its own command would say why)."""
    try:
        found = [f for f in find_drives(folder) if f.record == record and f.drive_dir.resolve() not in given]
    except LcprepError:
        return []
    out = []
    for files in found:
        try:
            other = open_drive(files, frame_offset=frame_offset)
            out.append((other.name, record_key(other), decide_undistort(other, mode, **kw)))
        except LcprepError:
            continue
    return out
