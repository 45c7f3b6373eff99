"""Plain data that the PREVENTION reader returns and everything downstream consumes.

No parsing and no pixels here: these classes are the contract between the reader, the synthetic
drive generator, the planner, the extractor and the MCAP export.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# Event type codes of lane_changes.txt (official toolkit, draw_lane_change_events).
EVENT_TYPES: dict[int, str] = {
    1: "cut-in",
    2: "cut-out",
    3: "left-lc",
    4: "right-lc",
    5: "hazardous",
    6: "pedestrian",
}
LLC_TYPE = 3
RLC_TYPE = 4

# Classes of a sample: what the model predicts.
NLC, LLC, RLC = 0, 1, 2
CLASS_NAMES: tuple[str, ...] = ("NLC", "LLC", "RLC")

# COCO-style category ids as used by the Mask R-CNN that produced detections_tracked.txt.
CATEGORY_NAMES: dict[int, str] = {
    1: "person",
    2: "bicycle",
    3: "car",
    4: "motorcycle",
    6: "bus",
    8: "truck",
}
VEHICLE_CATEGORIES: frozenset[int] = frozenset({3, 4, 6, 8})


@dataclass(frozen=True)
class LaneChange:
    """One row of lane_changes.txt (all seven columns)."""

    id_l: int  # id in labels.txt, -1 when none
    id_d: int  # track id in detections_tracked.txt
    type: int  # 1..6 named in EVENT_TYPES; any other value is read and kept as "unknown"
    f0: int  # first frame of the manoeuvre
    fe: int  # event frame: middle of the rear bumper over the marking
    ff: int  # last frame of the manoeuvre
    blinker: int  # 1 when the turn indicator was used, 0 when not; other values are odd
    line: int = 0  # 1-based line in the source file (0 when not read from a file)

    @property
    def odd(self) -> str:
        """Why the row is outside the documented values ('' when it is not): a type outside 1..6
        or a blinker outside {0, 1}. The toolkit reads such rows ("unknown"); lcprep keeps them,
        counts them, and never makes a positive of them."""
        why = []
        if self.type not in EVENT_TYPES:
            why.append(f"event type {self.type} outside 1..6")
        if self.blinker not in (0, 1):
            why.append(f"blinker {self.blinker} outside {{0, 1}}")
        return "; ".join(why)

    @property
    def label(self) -> int | None:
        """Sample class this event makes positives of (LLC/RLC), None for other types and for
        odd rows (a blinker of 2 leaves the whole row in doubt)."""
        if self.odd:
            return None
        return {LLC_TYPE: LLC, RLC_TYPE: RLC}.get(self.type)

    @property
    def type_name(self) -> str:
        return EVENT_TYPES.get(self.type, "unknown")


@dataclass
class Detections:
    """detections_tracked.txt, columnar: one entry per line, contours flattened.

    The contour of row i is ``points[offsets[i]:offsets[i + 1]]`` (int32 pairs x, y).
    """

    frame: np.ndarray  # (n,) int32
    track_id: np.ndarray  # (n,) int32, after the negative-id policy
    raw_id: np.ndarray  # (n,) int32, as written in the file
    category: np.ndarray  # (n,) int16
    box: np.ndarray  # (n, 4) float32 x0 y0 xf yf as written
    conf: np.ndarray  # (n,) float32
    offsets: np.ndarray  # (n + 1,) int64 into points
    points: np.ndarray  # (m, 2) int32
    line: np.ndarray  # (n,) int32, 1-based source line

    def __len__(self) -> int:
        return int(self.frame.shape[0])


@dataclass
class Track:
    """All detections of one vehicle, sorted by frame.

    ``box`` is the bounding box of the contour (x0, y0, x1, y1, inclusive pixel extremes), which is
    what the paper builds ROIs from; ``det_box`` is the detector's box as written in the file.
    """

    track_id: int
    category: int  # most frequent category of the track
    frames: np.ndarray  # (n,) int32 ascending, unique
    box: np.ndarray  # (n, 4) float32 contour bounding box
    det_box: np.ndarray  # (n, 4) float32
    conf: np.ndarray  # (n,) float32
    contours: list[np.ndarray]  # n arrays of (k, 2) int32

    @property
    def first(self) -> int:
        return int(self.frames[0])

    @property
    def last(self) -> int:
        return int(self.frames[-1])

    def __len__(self) -> int:
        return int(self.frames.shape[0])


@dataclass(frozen=True)
class Intrinsics:
    width: int
    height: int
    fx: float
    sk: float
    cx: float
    fy: float
    cy: float
    k1: float
    k2: float
    k3: float
    p1: float
    p2: float

    @property
    def camera_matrix(self) -> np.ndarray:
        return np.array(
            [[self.fx, self.sk, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )

    @property
    def dist_coeffs(self) -> np.ndarray:
        # OpenCV order (k1, k2, p1, p2, k3), as the official toolkit rebuilds it.
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3], dtype=np.float64)


@dataclass(frozen=True)
class Extrinsics:
    rotation: np.ndarray  # (3, 3) LiDAR -> camera
    translation: np.ndarray  # (3,)


@dataclass(frozen=True)
class CameraLogEntry:
    cloud: int
    frame: int
    t0: int
    t1: int


@dataclass(frozen=True)
class ManualLabel:
    """One row of labels.txt: frame id x y w h xc yc (floats in the file)."""

    frame: int
    id: int
    x: float
    y: float
    w: float
    h: float
    xc: float
    yc: float


@dataclass(frozen=True)
class Problem:
    """A consistency finding: ``level`` is 'warning' or 'error'; ``count`` how many cases."""

    level: str
    code: str
    message: str
    count: int = 1


# The input files of a drive, by role (DriveFiles attributes), in the order they are recorded.
FILE_ROLES: tuple[str, ...] = (
    "video",
    "detections_tracked",
    "lane_changes",
    "labels",
    "intrinsics",
    "extrinsics",
    "camera_log",
)


@dataclass
class DriveFiles:
    """Where the files of one drive are. Optional files are None when absent."""

    name: str  # e.g. "r4d3"
    record: int
    drive: int
    drive_dir: Path
    layout: str  # "web" or "toolkit"
    video: Path | None
    video_kind: str | None  # "mp4" or "raw"
    detections_tracked: Path | None
    lane_changes: Path | None
    labels: Path | None = None
    intrinsics: Path | None = None
    extrinsics: Path | None = None
    camera_log: Path | None = None


@dataclass
class Drive:
    """A parsed drive: what the planner and the extractor need, and what `lcprep info` shows."""

    files: DriveFiles
    tracks: dict[int, Track]
    events: list[LaneChange]
    n_frames: int  # frames in the video (the decodable count once decoded)
    fps: float
    width: int
    height: int
    frame_offset: int = 0  # video frame = label frame + frame_offset
    intrinsics: Intrinsics | None = None
    camera_log: list[CameraLogEntry] | None = None
    skipped_events: int = 0  # rows with f0 == -1
    n_detections: int = 0
    problems: list[Problem] = field(default_factory=list)
    # Added by the reader (additive): optional files and how the drive was read.
    labels: list[ManualLabel] | None = None
    extrinsics: Extrinsics | None = None
    n_frames_exact: bool = False  # False: mp4 container's frame count (a hint), not decoded
    negative_ids: str = "abs"  # policy applied to negative track ids
    negative_id_rows: int = 0  # detection rows with an id < 0 (whatever the policy did)
    zero_id_rows: int = 0  # detection rows with id 0: never a track (the toolkit draws id > 0)
    partial_frame_bytes: int = 0  # raw video: bytes after the last whole frame (ignored)

    @property
    def name(self) -> str:
        return self.files.name
