"""Find the files of PREVENTION drives on disk, in the web layout and in the toolkit layout.

web:     RECORDr/DRIVEd/video_camera1.mp4 + RECORDr/DRIVEd/processed_data/detection_camera1/*.txt
toolkit: RECORDr/DRIVEd/video_camera1.raw + RECORDr/DRIVEd/detection_camera1/*.txt,
         calibration in RECORDr/
"""

from __future__ import annotations

import re
from pathlib import Path

from lcprep.errors import ConfigError, MissingInputError
from lcprep.prevention.model import FILE_ROLES, DriveFiles

_DRIVE_RE = re.compile(r"(?i)^drive[_-]?0*(\d+)$")
_RECORD_RE = re.compile(r"(?i)^record(?:ing)?[_-]?0*(\d+)$")
# Any file role can be overridden with an explicit path.
PATH_OVERRIDES = FILE_ROLES
_DETECTION_DIRS = ("processed_data/detection_camera1", "detection_camera1")
_LOG_DIRS = ("processed_data/logs", "logs")
_VIDEOS = (("video_camera1.mp4", "mp4"), ("video_camera1.raw", "raw"))


def _detection_dir(drive_dir: Path) -> Path | None:
    for rel in _DETECTION_DIRS:
        if (drive_dir / rel).is_dir():
            return drive_dir / rel
    return None


def _is_drive_dir(path: Path) -> bool:
    return path.is_dir() and (
        _detection_dir(path) is not None or any((path / v).is_file() for v, _ in _VIDEOS)
    )


def _number(regex: re.Pattern[str], name: str) -> int | None:
    m = regex.match(name)
    return int(m.group(1)) if m else None


def _first(*candidates: Path) -> Path | None:
    return next((c for c in candidates if c.is_file()), None)


def _drive_files(drive_dir: Path, overrides: dict, require_video: bool) -> DriveFiles:
    record_dir = drive_dir.parent
    record = overrides.get("record", _number(_RECORD_RE, record_dir.name))
    drive = overrides.get("drive", _number(_DRIVE_RE, drive_dir.name))
    if record is None or drive is None:
        raise ConfigError(
            f"{drive_dir}: cannot tell the record and drive numbers from the folder names "
            "(expected RECORD<r>/DRIVE<d>); pass record= and drive="
        )
    det_dir = _detection_dir(drive_dir)
    layout = "web" if det_dir is not None and det_dir.parent.name == "processed_data" else "toolkit"
    if det_dir is None:
        det_dir = drive_dir / _DETECTION_DIRS[0]
    video = video_kind = None
    for name, kind in _VIDEOS:
        if (drive_dir / name).is_file():
            video, video_kind = drive_dir / name, kind
            break
    calib_dirs = (drive_dir, drive_dir / "processed_data", record_dir)
    found: dict[str, Path | None] = {
        "video": video,
        "detections_tracked": _first(det_dir / "detections_tracked.txt"),
        "lane_changes": _first(det_dir / "lane_changes.txt"),
        "labels": _first(det_dir / "labels.txt"),
        "intrinsics": _first(*(d / "camera1_intrinsic_calibration.dat" for d in calib_dirs)),
        "extrinsics": _first(*(d / "camera1_extrinsic_calibration.dat" for d in calib_dirs)),
        "camera_log": _first(*(drive_dir / d / "log_camera1.txt" for d in _LOG_DIRS)),
    }
    for key in PATH_OVERRIDES:
        if overrides.get(key) is not None:
            p = Path(overrides[key])
            if not p.is_file():
                raise MissingInputError(f"{key} override not found: {p}")
            found[key] = p
            if key == "video":
                video_kind = "raw" if p.suffix.lower() == ".raw" else "mp4"
    missing = [
        (k, hint)
        for k, hint in (
            ("video", f"{drive_dir}/video_camera1.mp4 or video_camera1.raw"),
            ("detections_tracked", f"{det_dir}/detections_tracked.txt"),
            ("lane_changes", f"{det_dir}/lane_changes.txt"),
        )
        if found[k] is None and (k != "video" or require_video)
    ]
    if missing:
        raise MissingInputError(
            f"drive {drive_dir}: missing " + "; ".join(f"{k} ({hint})" for k, hint in missing)
        )
    return DriveFiles(
        name=f"r{record}d{drive}",
        record=int(record),
        drive=int(drive),
        drive_dir=drive_dir,
        layout=layout,
        video=found["video"],
        video_kind=video_kind,
        detections_tracked=found["detections_tracked"],
        lane_changes=found["lane_changes"],
        labels=found["labels"],
        intrinsics=found["intrinsics"],
        extrinsics=found["extrinsics"],
        camera_log=found["camera_log"],
    )


def _sorted_dirs(path: Path) -> list[Path]:
    return sorted(p for p in path.iterdir() if p.is_dir())


def find_drives(path: str | Path, *, require_video: bool = True, **overrides) -> list[DriveFiles]:
    """The drives under ``path``: a drive folder, a record folder, or a root holding records.

    Sorted by (record, drive). ``overrides`` replace any discovered path (video=,
    detections_tracked=, lane_changes=, labels=, intrinsics=, extrinsics=, camera_log=) or the
    numbers (record=, drive=); they need ``path`` to hold exactly one drive.
    ``require_video=False`` accepts drives without a video (labels only; ``video`` is None).
    """
    unknown = set(overrides) - set(PATH_OVERRIDES) - {"record", "drive"}
    if unknown:
        raise ConfigError(f"unknown drive override(s): {', '.join(sorted(unknown))}")
    root = Path(path)
    if not root.exists():
        raise MissingInputError(f"drive, record or root folder not found: {root}")
    if not root.is_dir():
        raise MissingInputError(f"not a folder: {root} (expected a drive, record or root folder)")
    if root.name == "processed_data":  # the web zip's folder: its parent is the drive
        root = root.parent
    if _is_drive_dir(root) or _DRIVE_RE.match(root.name):
        dirs = [root]
    else:
        dirs = [d for d in _sorted_dirs(root) if _is_drive_dir(d)]
        if not dirs:
            dirs = [d for r in _sorted_dirs(root) for d in _sorted_dirs(r) if _is_drive_dir(d)]
    if not dirs:
        raise MissingInputError(
            f"no PREVENTION drive under {root} (looked for DRIVE<d>/ folders holding "
            "detection_camera1/ or processed_data/detection_camera1/ or video_camera1.*)"
        )
    if len(dirs) > 1 and any(v is not None for v in overrides.values()):
        raise ConfigError(f"{root} holds {len(dirs)} drives; path overrides need a single drive")
    drives = [_drive_files(d, overrides, require_video) for d in dirs]
    drives.sort(key=lambda f: (f.record, f.drive, str(f.drive_dir)))
    return drives
