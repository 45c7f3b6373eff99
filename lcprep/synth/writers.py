"""The PREVENTION file formats as the dataset (and the writer recipe of the reference) has them.

Text formatting is pure (lines in, strings out); the ``write_*`` functions are the I/O edge.
"""

# The formats are specified as C printf strings (the toolkit's fscanf/printf); %-formatting keeps
# them literally the same here.
# ruff: noqa: UP031

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from pathlib import Path

import cv2
import numpy as np

from lcprep.errors import VideoError
from lcprep.io.atomic import atomic_path
from lcprep.prevention.model import Intrinsics, LaneChange, ManualLabel, Track


def lane_changes_text(events: Iterable[LaneChange]) -> str:
    """Byte-exact form of the real file: every field ``%06d`` (so -1 is ``-00001``)."""
    return "".join(
        "%06d %06d %06d %06d %06d %06d %06d\n"
        % (e.id_l, e.id_d, e.type, e.f0, e.fe, e.ff, e.blinker)
        for e in events
    )


def detection_lines(tracks: dict[int, Track],
                    extra: Iterable[tuple[int, int, int, int]] = ()) -> Iterator[str]:
    """``frame id category x0 y0 xf yf conf n x1 y1 ...`` grouped by frame, then by id.

    ``extra``: (frame, written id, track id, k) rows repeating detection k of a track under
    another id (odd rows: id 0, a negative id), written after that frame's regular rows.
    """
    rows = [(int(f), 0, tid, tid, k) for tid, t in tracks.items() for k, f in enumerate(t.frames.tolist())]
    rows += [(f, 1, written, tid, k) for f, written, tid, k in extra]
    rows.sort()
    for frame, _, written, tid, k in rows:
        t = tracks[tid]
        x0, y0, x1, y1 = (float(a) for a in t.det_box[k])
        c = t.contours[k]
        head = "%d %d %d %.2f %.2f %.2f %.2f %.4f %d" % (
            frame, written, t.category, x0, y0, x1, y1, float(t.conf[k]), len(c))
        yield head + "".join(" %d %d" % (int(x), int(y)) for x, y in c.tolist()) + "\n"


def labels_text(labels: Iterable[ManualLabel]) -> str:
    """labels.txt: eight ``%.7e`` fields, frame id x y w h xc yc (the toolkit reads ``%e``)."""
    return "".join(
        " ".join("%.7e" % v for v in (r.frame, r.id, r.x, r.y, r.w, r.h, r.xc, r.yc)) + "\n"
        for r in labels
    )


def camera_log_text(n_frames: int, fps: float, t_start_us: int, jitter_us: np.ndarray,
                    cloud_lead: int = 0) -> str:
    """``cloud frame t_0 t_1`` per frame; microsecond clock, t_1 a few ms after t_0. The LiDAR
    cloud index runs ``cloud_lead`` ahead of the frame, so a reader that swaps the two columns
    gets visibly wrong frame numbers."""
    lines = []
    for f in range(n_frames):
        t0 = t_start_us + round(f * 1e6 / fps) + int(jitter_us[f])
        lines.append("%d %d %d %d\n" % (f + cloud_lead, f, t0, t0 + 6000 + int(jitter_us[f]) // 3))
    return "".join(lines)


def intrinsics_text(k: Intrinsics) -> str:
    return (
        "ImageSize %d %d\n" % (k.width, k.height)
        + "IntrinsicParams %f %f %f %f %f\n" % (k.fx, k.sk, k.cx, k.fy, k.cy)
        + "DistortionCoefficients %f %f %f %f %f\n" % (k.k1, k.k2, k.k3, k.p1, k.p2)
    )


def extrinsics_text(rotation: np.ndarray, translation: np.ndarray) -> str:
    r = np.asarray(rotation, dtype=np.float64).reshape(9)
    t = np.asarray(translation, dtype=np.float64).reshape(3)
    return "R " + " ".join("%f" % v for v in r) + "\nt " + " ".join("%f" % v for v in t) + "\n"


def transform_text(matrix: np.ndarray) -> str:
    """A 4x4 homogeneous transform as 16 numbers on one line (row-major)."""
    # + 0.0 turns -0.0 (from rotations) into 0.0
    return " ".join("%f" % (v + 0.0) for v in np.asarray(matrix, dtype=np.float64).reshape(16)) + "\n"


def write_text(path: Path, text: str) -> None:
    """Write under a temporary name, then rename: a reader never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "w", encoding="ascii", newline="\n") as fh:
        fh.write(text)


def write_lines(path: Path, lines: Iterable[str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "w", encoding="ascii", newline="\n") as fh:
        fh.writelines(lines)


def bayer_bg(frame: np.ndarray) -> np.ndarray:
    """8-bit mosaic that ``cv2.cvtColor(m, cv2.COLOR_BayerBG2BGR)`` turns back into ``frame``.

    OpenCV's "BG" names the pattern from the second row and column, so in array terms the red
    sample sits at (0, 0) and the blue one at (1, 1) (checked by tests against cvtColor).
    """
    h, w = frame.shape[:2]
    out = np.empty((h, w), dtype=np.uint8)
    out[0::2, 0::2] = frame[0::2, 0::2, 2]
    out[0::2, 1::2] = frame[0::2, 1::2, 1]
    out[1::2, 0::2] = frame[1::2, 0::2, 1]
    out[1::2, 1::2] = frame[1::2, 1::2, 0]
    return out


class VideoSink:
    """Writes the mp4 (and optionally the raw Bayer video) under temporary names; ``close``
    renames them into place, ``abort`` removes them. Not :func:`lcprep.io.atomic.atomic_path`:
    OpenCV picks the container from the name's extension, so the temp name must end in .mp4, and
    the files commit together when the video is complete."""

    def __init__(self, mp4: Path, raw: Path | None, width: int, height: int, fps: float,
                 mp4_distorted: bool = False):
        self.mp4_distorted = mp4_distorted
        self.paths = [(mp4.with_name(mp4.stem + ".partial.mp4"), mp4)]
        self.size = (width, height)
        # mp4v (MPEG-4 part 2) is in every OpenCV build; its output is deterministic.
        self.writer = cv2.VideoWriter(str(self.paths[0][0]), cv2.VideoWriter_fourcc(*"mp4v"),
                                      float(fps), (width, height))
        if not self.writer.isOpened():
            raise VideoError(f"{mp4}: OpenCV cannot open an mp4v writer")
        self.raw = None
        if raw is not None:
            tmp = raw.with_name(raw.name + ".partial")
            self.paths.append((tmp, raw))
            self.raw = open(tmp, "wb")  # noqa: SIM115 -- closed by close()/abort()

    def write(self, frame: np.ndarray, camera: np.ndarray | None = None) -> None:
        """``frame``: the ideal (undistorted) image; ``camera``: the same through the lens (the
        raw video always shows it; the mp4 when ``mp4_distorted``). None: no lens."""
        camera = frame if camera is None else camera
        for img in (frame, camera):
            if img.shape[1::-1] != self.size:
                raise ValueError(f"frame size {img.shape[1::-1]} != video size {self.size}")
        self.writer.write(camera if self.mp4_distorted else frame)
        if self.raw is not None:
            self.raw.write(bayer_bg(camera).tobytes())

    def close(self) -> None:
        self.writer.release()
        if self.raw is not None:
            self.raw.close()
        for tmp, final in self.paths:
            os.replace(tmp, final)

    def abort(self) -> None:
        self.writer.release()
        if self.raw is not None:
            self.raw.close()
        for tmp, _ in self.paths:
            tmp.unlink(missing_ok=True)
