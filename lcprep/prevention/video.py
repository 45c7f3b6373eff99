"""Video of camera 1: probe it, and decode its frames sequentially.

mp4 (web distribution) goes through cv2.VideoCapture. The raw file (toolkit layout) is a headerless
stack of 8-bit Bayer BG frames of rows*cols bytes; frame n starts at byte n*rows*cols.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from lcprep.errors import ConfigError, VideoError
from lcprep.prevention.avlog import AvLog
from lcprep.prevention.model import Drive, Intrinsics
from lcprep.prevention.undistort import drive_undistorter

DATASET_FPS = 10.0  # PREVENTION's camera rate; raw files carry no rate of their own
RAW_DEFAULT_SIZE = (1920, 600)  # (cols, rows) when no intrinsics file gives ImageSize
# Consecutive failed reads after which an mp4 is taken to have ended. Failures followed by a
# good frame are unreadable frames and are reported; trailing ones are the end of the video.
MAX_CONSECUTIVE_FAILURES = 25


@dataclass(frozen=True)
class VideoInfo:
    n_frames: int
    fps: float
    width: int
    height: int
    exact: bool  # n_frames counted (raw: always) rather than taken from the container's header
    partial_bytes: int = 0  # raw: bytes after the last whole frame (a cut-off frame), ignored
    decoder_errors: int = 0  # mp4: libav's error lines while probing (every frame when counted)


def raw_size(intrinsics: Intrinsics | None) -> tuple[int, int]:
    return (intrinsics.width, intrinsics.height) if intrinsics else RAW_DEFAULT_SIZE


def probe_video(
    path: str | Path, kind: str, intrinsics: Intrinsics | None = None, *, count: bool = False
) -> VideoInfo:
    """Frame count, rate and size of a video; VideoError when it cannot be opened or decoded.

    For mp4 the container's frame count is a hint only (it can disagree with what decodes);
    ``count=True`` decodes the whole file to count exactly (slow on a full drive).
    """
    path = Path(path)
    if kind == "raw":
        cols, rows = raw_size(intrinsics)
        size = path.stat().st_size
        frame_bytes = cols * rows
        # As the toolkit: n_frames = floor(size / frame size); a cut-off last frame is ignored
        # (the drive reports it). Not even one whole frame is no video at all.
        if size < frame_bytes:
            raise VideoError(
                f"{path}: raw video of {size} bytes holds no whole {cols}x{rows} Bayer frame "
                f"({frame_bytes} bytes each); truncated file or wrong ImageSize?"
            )
        return VideoInfo(size // frame_bytes, DATASET_FPS, cols, rows, exact=True,
                         partial_bytes=size % frame_bytes)
    if kind != "mp4":
        raise ConfigError(f"unknown video kind {kind!r} (expected 'mp4' or 'raw')")
    avlog = AvLog(str(path))
    try:
        cap = _open_mp4(path, avlog)
        try:
            ok, frame = avlog.call(cap.read)
            if not ok or frame is None:
                raise VideoError(f"{path}: no decodable frame (truncated or corrupt video?)")
            height, width = frame.shape[:2]
            fps = cap.get(cv2.CAP_PROP_FPS) or DATASET_FPS
            hint = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            if not count:
                return VideoInfo(max(hint, 1), float(fps), width, height, exact=False, decoder_errors=avlog.errors)
            last = 0
            for index, _ in _read_mp4(cap, 1, hint or 2**31, avlog, decode=False):
                last = index
            return VideoInfo(last + 1, float(fps), width, height, exact=True, decoder_errors=avlog.errors)
        finally:
            avlog.call(cap.release)  # the decoder's threads may still report errors as it closes
    finally:
        avlog.close()


def _open_mp4(path: Path, avlog: AvLog) -> cv2.VideoCapture:
    if not path.is_file():
        raise VideoError(f"{path}: video file not found")
    # One decoder thread: libav then logs only from inside our calls (a frame-threaded decoder
    # reported damage of frames it decoded ahead between two reads, straight to the terminal),
    # and the build's parallelism comes from its processes anyway.
    cap = avlog.call(cv2.VideoCapture, str(path), cv2.CAP_FFMPEG, [cv2.CAP_PROP_N_THREADS, 1])
    if not cap.isOpened():
        cap.release()
        why = f": libav says {avlog.first.split('] ', 1)[-1]}" if avlog.first else ""
        raise VideoError(f"{path}: cannot open video (truncated, corrupt or unknown codec){why}")
    return cap


def _read_mp4(
    cap: cv2.VideoCapture, first: int, hint: int, avlog: AvLog | None = None, *, decode: bool = True,
    declared: bool = False,
) -> Iterator[tuple[int, np.ndarray | None]]:
    """(video index, frame or None) from the capture's current position. Failed reads are held
    back until a later read succeeds, so a video that simply ends yields no trailing Nones.

    ``declared``: ``hint`` is the container's own frame count. Frames before it exist, so a read
    that fails there is a damaged frame, yielded as None at once (the build records it as
    ``unreadable-frame``), not the end of the video (``past-video-end``), however many fail in a
    row; reading goes on while the consumer asks (it stops at its last frame).
    """
    call = avlog.call if avlog is not None else (lambda fn, *a: fn(*a))
    index, pending = first, 0
    while True:
        ok = call(cap.grab)
        frame = None
        if ok and decode:
            ok, frame = call(cap.retrieve)
            ok = ok and frame is not None
        if ok:
            for k in range(index - pending, index):
                yield k, None
            pending = 0
            yield index, frame
        elif declared and index < hint:
            yield index, None
        else:
            pending += 1
            if pending >= MAX_CONSECUTIVE_FAILURES or index >= hint:
                return
        index += 1


def iter_frames(
    drive: Drive, start: int = 0, stop: int | None = None, *, undistort: bool = False, avlog: AvLog | None = None
) -> Iterator[tuple[int, np.ndarray | None]]:
    """Decode label frames ``start`` .. ``stop - 1`` in order, with at most one seek.

    Yields (label frame index, BGR uint8 HxWx3); video frame = label frame + drive.frame_offset.
    A frame that exists but cannot be decoded yields (index, None) and decoding goes on, so later
    frames are never shifted. Label frames before the video start or past its end are not
    yielded: a video that ends early just stops. libav's lines go to ``avlog`` (counted there; a
    private one when None), never to the terminal.
    """
    if drive.files.video is None:
        raise ConfigError(f"{drive.name}: no video")
    offset = drive.frame_offset
    start = max(start, -offset)
    if stop is not None and stop <= start:
        return
    fix = drive_undistorter(drive) if undistort else None
    v_start = start + offset
    v_stop = None if stop is None else stop + offset
    if drive.files.video_kind == "raw":
        frames = _read_raw(drive.files.video, drive.width, drive.height, v_start, v_stop)
    else:
        frames = _iter_mp4_range(drive.files.video, v_start, v_stop, avlog)
    for v_index, frame in frames:
        if fix is not None and frame is not None:
            frame = fix(frame)
        yield v_index - offset, frame


def _iter_mp4_range(
    path: Path, v_start: int, v_stop: int | None, avlog: AvLog | None = None
) -> Iterator[tuple[int, np.ndarray | None]]:
    own = avlog is None
    log = AvLog(str(path)) if avlog is None else avlog
    try:
        cap = _open_mp4(Path(path), log)
        try:
            declared = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            hint = declared if declared > 0 else 2**31
            if v_start > 0:
                log.call(cap.set, cv2.CAP_PROP_POS_FRAMES, v_start)
            for index, frame in _read_mp4(cap, v_start, hint, log, declared=declared > 0):
                if v_stop is not None and index >= v_stop:
                    return
                yield index, frame
        finally:
            log.call(cap.release)  # the decoder's threads may still report errors as it closes
    finally:
        if own:
            log.close()


def _read_raw(
    path: Path, cols: int, rows: int, v_start: int, v_stop: int | None
) -> Iterator[tuple[int, np.ndarray]]:
    frame_bytes = cols * rows
    with open(path, "rb") as fh:
        fh.seek(v_start * frame_bytes)
        index = v_start
        while v_stop is None or index < v_stop:
            buf = fh.read(frame_bytes)
            if len(buf) < frame_bytes:
                return
            mosaic = np.frombuffer(buf, dtype=np.uint8).reshape(rows, cols)
            yield index, cv2.cvtColor(mosaic, cv2.COLOR_BayerBG2BGR)
            index += 1


def read_frame(drive: Drive, index: int, *, undistort: bool = False) -> np.ndarray:
    """One label frame (seeks; for previews, never for bulk work). VideoError when it does not
    exist or cannot be decoded."""
    for got, frame in iter_frames(drive, index, index + 1, undistort=undistort):
        if got == index and frame is not None:
            return frame
        break
    raise VideoError(
        f"{drive.files.video}: label frame {index} (video frame {index + drive.frame_offset}) "
        "is missing or cannot be decoded"
    )
