"""Export one drive (a frame range of it) to MCAP: camera frames, vehicle annotations, events.

The video is decoded once, front to back (``lcprep.prevention.iter_frames``); each frame's image,
annotations and events are written together, in time order, so Foxglove seeks over ordered chunks.
"""

from __future__ import annotations

import os
import sys
from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from lcprep._version import __version__
from lcprep.errors import ConfigError, VideoError
from lcprep.mcap import schemas
from lcprep.mcap.overlay import DriveOverlays, event_class
from lcprep.mcap.timeline import DEFAULT_FPS, Clock, choose_clock
from lcprep.mcap.writer import McapFile
from lcprep.prevention.model import Drive, LaneChange

IMAGE_TOPIC = "/camera/image"
ANNOTATIONS_TOPIC = "/camera/annotations"
EVENTS_TOPIC = "/events"
EVENTS_JSON_TOPIC = "/events/lane_change"
PHASES = ("f0", "fe", "ff")
PHASE_WORDS = {"f0": "starts", "fe": "crosses the marking", "ff": "ends"}

FrameSource = Iterable[tuple[int, np.ndarray | None]]
# extra(out, label frame, log time ns): more messages at a frame, after the drive's own (lctrain
# predict adds its predictions this way; lcprep itself knows nothing of them).
FrameExtra = Callable[[McapFile, int, int], None]


@dataclass
class DriveExport:
    path: Path
    drive: str
    first: int
    last: int
    images: int
    unreadable: list[int] = field(default_factory=list)
    events: int = 0
    clock: str = ""
    counts: dict[str, int] = field(default_factory=dict)


def label_frame_range(drive: Drive) -> range:
    """Label frames that have a video frame (video frame = label frame + frame_offset).

    When the frame count is unknown (0: video not probed) the labels bound the range instead.
    """
    n = drive.n_frames
    if n <= 0:
        ends = [t.last + 1 for t in drive.tracks.values()] + [e.ff + 1 for e in drive.events]
        return range(max(0, -drive.frame_offset), max(ends, default=0))
    return range(max(0, -drive.frame_offset), max(0, n - drive.frame_offset))


def resolve_range(drive: Drive, start: int | None, end: int | None) -> range:
    """The inclusive ``start..end`` clipped to the video; an empty result is the user's error."""
    valid = label_frame_range(drive)
    lo = valid.start if start is None else start
    hi = valid.stop - 1 if end is None else end
    frames = range(max(lo, valid.start), min(hi, valid.stop - 1) + 1)
    if len(frames) == 0:
        have = f"{valid.start}..{valid.stop - 1}" if len(valid) else "none"
        raise ConfigError(f"empty frame range {lo}..{hi} for drive {drive.name} "
                          f"(its label frames with video: {have})")
    return frames


def _relative(path: Path, root: Path) -> str:
    try:
        return Path(os.path.relpath(path, root)).as_posix()
    except ValueError:  # another drive letter on Windows
        return path.as_posix()


def source_files(drive: Drive) -> dict[str, dict[str, object]]:
    """role -> {path relative to the folder above RECORDn, bytes}: provenance without host paths."""
    f = drive.files
    root = f.drive_dir.parent.parent
    roles = {"video": f.video, "detections_tracked": f.detections_tracked,
             "lane_changes": f.lane_changes, "labels": f.labels, "intrinsics": f.intrinsics,
             "extrinsics": f.extrinsics, "camera_log": f.camera_log}
    out: dict[str, dict[str, object]] = {}
    for role, p in roles.items():
        if p is None:
            continue
        p = Path(p)
        out[role] = {"path": _relative(p, root), "bytes": p.stat().st_size if p.exists() else None}
    return out


def _event_marks(events: list[LaneChange], frames: range) -> dict[int, list[tuple[str, LaneChange]]]:
    marks: dict[int, list[tuple[str, LaneChange]]] = defaultdict(list)
    for ev in sorted(events, key=lambda e: (e.fe, e.id_d, e.f0, e.ff, e.type)):
        for phase in PHASES:
            f = getattr(ev, phase)
            if f in frames:
                marks[f].append((phase, ev))
    return marks


def _write_event(out: McapFile, drive: Drive, clock: Clock, frame: int, phase: str,
                 ev: LaneChange) -> None:
    ns = clock.ns(frame)
    cls = event_class(ev)
    text = (f"track {ev.id_d}: {ev.type_name} ({cls}) {PHASE_WORDS[phase]} at frame {frame} "
            f"[f0={ev.f0} fe={ev.fe} ff={ev.ff} blinker={ev.blinker}]")
    src = drive.files.lane_changes.name if drive.files.lane_changes else ""
    out.proto(EVENTS_TOPIC, schemas.log(ns, text, f"lcprep.{drive.name}", src, ev.line), ns)
    out.json(EVENTS_JSON_TOPIC, schemas.EVENT_SCHEMA, {
        "drive": drive.name, "track_id": ev.id_d, "type": ev.type, "type_name": ev.type_name,
        "class_name": cls if cls != "other" else ev.type_name, "phase": phase, "frame": frame,
        "f0": ev.f0, "fe": ev.fe, "ff": ev.ff, "blinker": ev.blinker, "id_l": ev.id_l,
        "source_line": ev.line, "time": schemas.time_dict(ns)}, ns)


def export_drive(
    drive: Drive,
    out_path: str | Path,
    start: int | None = None,
    end: int | None = None,
    roi_scale: int = 3,
    clock: str = "auto",
    fps: float = DEFAULT_FPS,
    jpeg_quality: int = 85,
    frames: FrameSource | None = None,
    progress: bool = False,
    extra: FrameExtra | None = None,
    undistort: bool = False,
) -> DriveExport:
    """Write ``out_path`` (atomically) for label frames ``start..end`` inclusive.

    ``frames`` replaces the video decoder (pairs of label frame, BGR image or None); by default
    ``lcprep.prevention.iter_frames`` decodes the drive once, sequentially (``undistort``: each
    frame undistorted as the toolkit does, so the contours sit on the picture). ``extra`` is called at
    every frame of the range, after that frame's messages.
    """
    span = resolve_range(drive, start, end)
    clk = choose_clock(clock, drive.camera_log, span, fps)
    overlays = DriveOverlays(drive, roi_scale)
    marks = _event_marks(drive.events, span)
    if frames is None:
        from lcprep.prevention import iter_frames

        frames = iter_frames(drive, span.start, span.stop, undistort=undistort)
    result = DriveExport(Path(out_path), drive.name, span.start, span.stop - 1, 0, clock=clk.description)
    with McapFile(out_path) as out:
        out.metadata("lcprep.drive", {
            "drive": drive.name, "record": str(drive.files.record), "drive_number": str(drive.files.drive),
            "layout": drive.files.layout, "source_files": source_files(drive),
            "lcprep_version": __version__, "n_frames": str(drive.n_frames),
            "width": str(drive.width), "height": str(drive.height),
            "frame_offset": str(drive.frame_offset), "first_frame": str(span.start),
            "last_frame": str(span.stop - 1), "roi_scale": str(roi_scale), "clock": clk.description,
            "coordinates": "pixels, origin at the top-left corner of the top-left pixel",
            "undistorted": str(bool(undistort)).lower(),
        })
        bar = tqdm(total=len(span), desc=f"export {drive.name}", unit="frame", file=sys.stderr,
                   disable=None if progress else True)
        seen = _sequential(frames, span)
        for frame, image in seen:
            ns = clk.ns(frame)
            if image is None:
                result.unreadable.append(frame)
            else:
                ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
                if not ok:
                    raise VideoError(f"{drive.name}: cannot JPEG-encode frame {frame}")
                out.proto(IMAGE_TOPIC, schemas.compressed_image(buf.tobytes(), "jpeg", ns, "camera"), ns)
                out.proto(ANNOTATIONS_TOPIC, schemas.image_annotations(overlays.at(frame), ns), ns)
                result.images += 1
            for phase, ev in marks.get(frame, ()):
                _write_event(out, drive, clk, frame, phase, ev)
                result.events += 1
            if extra is not None:
                extra(out, frame, ns)
            bar.update(1)
        bar.close()
        if result.images == 0:
            raise VideoError(f"{drive.name}: no decodable frame in {span.start}..{span.stop - 1}")
        out.metadata("lcprep.export", {
            "message_counts": out.message_counts, "unreadable_frames": result.unreadable,
            "images": str(result.images), "events": str(result.events),
        })
        result.counts = out.message_counts
    return result


def _sequential(frames: FrameSource, span: range) -> Iterator[tuple[int, np.ndarray | None]]:
    """Frames of ``span`` in order; a frame the decoder skipped counts as unreadable."""
    expect = span.start
    for frame, image in frames:
        frame = int(frame)
        if frame >= span.stop:
            break  # never decode past the range
        if frame < expect:
            continue
        while expect < frame:
            yield expect, None
            expect += 1
        yield frame, image
        expect += 1
    while expect < span.stop:
        yield expect, None
        expect += 1
