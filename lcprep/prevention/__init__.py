"""PREVENTION dataset reader: find a drive's files, parse them strictly, decode its frames."""

from lcprep.prevention.detections import NEGATIVE_ID_POLICIES, read_detections
from lcprep.prevention.lane_changes import format_lane_changes, read_lane_changes
from lcprep.prevention.model import (
    VEHICLE_CATEGORIES,
    Detections,
    Drive,
    DriveFiles,
    LaneChange,
    Problem,
    Track,
)
from lcprep.prevention.tracks import build_tracks

__all__ = [
    "NEGATIVE_ID_POLICIES",
    "VEHICLE_CATEGORIES",
    "Detections",
    "Drive",
    "DriveFiles",
    "LaneChange",
    "Problem",
    "Track",
    "build_tracks",
    "format_lane_changes",
    "read_detections",
    "read_lane_changes",
]
