"""PREVENTION dataset reader: find a drive's files, parse them strictly, decode its frames.

Typical use::

    from lcprep.prevention import find_drives, open_drive, iter_frames
    for files in find_drives("data/RECORD4"):
        drive = open_drive(files)
        for index, frame in iter_frames(drive):
            ...
"""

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


def decide_undistort_drives(drives: list[Drive], mode: str, **kw) -> list[UndistortDecision]:
    """:func:`decide_undistort` of each drive, then the undecided ``auto`` mp4 drives decided by
    the pooled evidence of their record where it can tell (``pool_by_record``)."""
    return pool_by_record([(d.name, record_key(d), decide_undistort(d, mode, **kw)) for d in drives])
