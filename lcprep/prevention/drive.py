"""Open a drive: find its files, parse them, probe its video, check it for consistency."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from pathlib import Path

from lcprep.errors import ConfigError, MissingInputError
from lcprep.prevention.calibration import read_extrinsics, read_intrinsics
from lcprep.prevention.camera_log import read_camera_log
from lcprep.prevention.checks import check_detections, check_events
from lcprep.prevention.detections import apply_negative_id_policy, read_detections
from lcprep.prevention.labels import read_labels
from lcprep.prevention.lane_changes import read_lane_changes
from lcprep.prevention.layout import PATH_OVERRIDES, find_drives
from lcprep.prevention.model import VEHICLE_CATEGORIES, Drive, DriveFiles, Problem
from lcprep.prevention.tracks import build_tracks
from lcprep.prevention.video import DATASET_FPS, probe_video, raw_size


def _resolve(
    path_or_files: str | Path | DriveFiles, overrides: dict, require_video: bool
) -> DriveFiles:
    if not isinstance(path_or_files, DriveFiles):
        drives = find_drives(path_or_files, require_video=require_video, **overrides)
        if len(drives) != 1:
            names = ", ".join(d.name for d in drives)
            raise ConfigError(f"{path_or_files} holds {len(drives)} drives ({names}); open one")
        return drives[0]
    files = path_or_files
    for key, value in overrides.items():
        if key not in PATH_OVERRIDES:
            raise ConfigError(f"unknown drive override: {key}")
        if value is not None:
            if not Path(value).is_file():
                raise MissingInputError(f"{key} override not found: {value}")
            files = dataclasses.replace(files, **{key: Path(value)})
            if key == "video":
                kind = "raw" if Path(value).suffix.lower() == ".raw" else "mp4"
                files = dataclasses.replace(files, video_kind=kind)
    return files


MIN_VIDEO_SIDE = 16  # pixels; PREVENTION's camera gives 1920x600


def open_drive(
    path_or_files: str | Path | DriveFiles,
    *,
    frame_offset: int = 0,
    negative_ids: str = "abs",
    categories: Iterable[int] | None = VEHICLE_CATEGORIES,
    probe_video: bool = True,
    count_frames: bool = False,
    **overrides,
) -> Drive:
    """Parse one drive into a Drive (tracks, events, video facts, problems).

    ``frame_offset``: video frame = label frame + offset (one published loader needed -1).
    ``negative_ids``: "abs" (default), "drop" or "keep", see read_detections. ``categories``:
    detection categories that become tracks (None: all). ``probe_video=False`` skips the video:
    n_frames is then 0 (unknown), fps 10 and the size that of the intrinsics (or 1920x600), and
    no check against the video end runs, and the video may be absent. ``count_frames`` decodes an mp4
    to count its frames exactly instead of trusting the container. Overrides replace discovered paths.
    """
    files = _resolve(path_or_files, overrides, require_video=probe_video)
    categories = None if categories is None else frozenset(int(c) for c in categories)
    events, skipped = read_lane_changes(files.lane_changes)
    det = read_detections(files.detections_tracked, negative_ids="keep")
    negative_rows = int((det.raw_id < 0).sum())
    zero_rows = int((det.raw_id == 0).sum())
    det = apply_negative_id_policy(det, negative_ids)
    intrinsics = read_intrinsics(files.intrinsics) if files.intrinsics else None
    extrinsics = read_extrinsics(files.extrinsics) if files.extrinsics else None
    camera_log = read_camera_log(files.camera_log) if files.camera_log else None
    labels = read_labels(files.labels) if files.labels else None

    problems: list[Problem] = []
    if probe_video:
        if files.video is None:
            raise MissingInputError(f"drive {files.drive_dir}: no video to probe")
        info = _probe(files, intrinsics, count_frames)
        n_frames, fps, width, height, exact = (
            info.n_frames,
            info.fps,
            info.width,
            info.height,
            info.exact,
        )
        if width < MIN_VIDEO_SIDE or height < MIN_VIDEO_SIDE or n_frames < 2:
            # An image, or a stub, under the video's name: no window can be cut from it.
            problems.append(
                Problem(
                    "error",
                    "video-too-small",
                    f"{files.video} is {width}x{height} with {n_frames} frame(s): not a camera video "
                    f"(at least {MIN_VIDEO_SIDE}x{MIN_VIDEO_SIDE} and 2 frames)",
                )
            )
        if info.decoder_errors:
            problems.append(
                Problem(
                    "warning",
                    "mp4-decoder-errors",
                    f"{files.video}: {info.decoder_errors} libav decoder error(s) while decoding "
                    f"{'every frame' if exact else 'the first frame'} (damaged stretches; the decoder conceals "
                    "them; lcprep -v info shows libav's lines)",
                    info.decoder_errors,
                )
            )
        partial = info.partial_bytes
        if partial:
            problems.append(
                Problem(
                    "warning",
                    "raw-partial-frame",
                    f"{files.video}: {partial} bytes after the last of {n_frames} whole "
                    f"{width}x{height} frames are ignored (cut-off last frame)",
                    1,
                )
            )
        if intrinsics and (intrinsics.width, intrinsics.height) != (width, height):
            problems.append(
                Problem(
                    "warning",
                    "size-mismatch",
                    f"video is {width}x{height} but ImageSize in {files.intrinsics} says "
                    f"{intrinsics.width}x{intrinsics.height}",
                )
            )
    else:
        width, height = raw_size(intrinsics)
        n_frames, fps, exact, partial = 0, DATASET_FPS, False, 0
    # Boxes are taken from contour points inside the image only (contour_boxes), so the size first.
    tracks = build_tracks(det, categories, width, height)
    known_frames = n_frames if probe_video else None
    all_ids = set(map(int, set(det.track_id.tolist()))) - {0}  # id 0 is never a track
    problems += check_events(events, tracks, all_ids, known_frames, frame_offset)
    problems += check_detections(
        det, categories, known_frames, frame_offset, width, height, negative_ids, negative_rows
    )
    if not tracks:
        problems.append(Problem("warning", "no-tracks", "no detection of the kept categories"))
    return Drive(
        files=files,
        tracks=tracks,
        events=events,
        n_frames=n_frames,
        fps=fps,
        width=width,
        height=height,
        frame_offset=frame_offset,
        intrinsics=intrinsics,
        camera_log=camera_log,
        skipped_events=skipped,
        n_detections=len(det),
        problems=problems,
        labels=labels,
        extrinsics=extrinsics,
        n_frames_exact=exact,
        negative_ids=negative_ids,
        negative_id_rows=negative_rows,
        zero_id_rows=zero_rows,
        partial_frame_bytes=partial,
    )


def _probe(files: DriveFiles, intrinsics, count_frames: bool):
    return probe_video(files.video, files.video_kind or "mp4", intrinsics, count=count_frames)
