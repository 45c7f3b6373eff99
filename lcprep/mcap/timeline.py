"""Log times of label frames, in integer nanoseconds.

Two clocks, and a choice between them:

* ``frames``: ``t = frame * 10**9 // fps`` with PREVENTION's 10 Hz, i.e. frame 0 at
  1970-01-01T00:00:00 in Foxglove and 100 ms per frame. Reproducible, and a frame number can be read
  straight off the timeline (seconds * 10).
* ``camera-log``: ``t_0`` of ``logs/log_camera1.txt``. Its units are not documented, so they are
  inferred from the median spacing of consecutive frames, which must be close to 1/fps in one of
  ns, us or ms (within a factor of 3); otherwise the clock is refused with the spacing it saw.

``auto`` (the CLI's default) takes the camera log when the drive has one that is strictly
increasing and covers every exported frame, and the frame clock otherwise; the export records
which clock it used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lcprep.errors import ConfigError
from lcprep.prevention.model import CameraLogEntry

DEFAULT_FPS = 10.0
CLOCKS = ("auto", "frames", "camera-log")
_UNITS = {"ns": 1, "us": 1_000, "ms": 1_000_000}


@dataclass(frozen=True)
class Clock:
    kind: str  # "frames" or "camera-log"
    description: str  # recorded in the file's metadata
    period_ns: int
    table: dict[int, int] | None = None  # frame -> ns (camera-log only)

    def ns(self, frame: int) -> int:
        if self.table is None:
            return frame * self.period_ns
        return self.table[frame]


def frame_clock(fps: float = DEFAULT_FPS) -> Clock:
    if not fps > 0:
        raise ConfigError(f"fps must be > 0, got {fps}")
    period = round(1e9 / fps)
    return Clock("frames", f"frame index at {fps:g} Hz ({period} ns per frame, frame 0 at t=0)", period)


def camera_log_clock(entries: list[CameraLogEntry], fps: float = DEFAULT_FPS) -> Clock:
    """Clock from t_0 of the camera log, in ns; raises ConfigError when it cannot be trusted."""
    if len(entries) < 2:
        raise ConfigError("camera log has fewer than 2 entries; cannot infer its time unit")
    by_frame = sorted((e.frame, e.t0) for e in entries)
    frames = np.array([f for f, _ in by_frame], dtype=np.int64)
    t = np.array([t for _, t in by_frame], dtype=np.float64)
    if np.any(np.diff(frames) <= 0):
        raise ConfigError("camera log lists a frame twice; cannot use it as a clock")
    step = np.diff(t) / np.diff(frames)
    if np.any(step <= 0):
        bad = int(frames[1:][step <= 0][0])
        raise ConfigError(f"camera log time does not increase at frame {bad}; cannot use it as a clock")
    median = float(np.median(step))
    want = 1e9 / fps
    unit, factor = min(_UNITS.items(), key=lambda u: abs(np.log(median * u[1] / want)))
    if abs(np.log(median * factor / want)) > np.log(3.0):
        raise ConfigError(
            f"camera log spacing of {median:g} per frame fits none of ns/us/ms at {fps:g} Hz"
        )
    table = {int(f): int(t0) * factor for f, t0 in by_frame}
    return Clock("camera-log", f"camera log t_0 in {unit} (inferred from {median:g} per frame), as ns",
                 round(want), table)


def choose_clock(kind: str, camera_log: list[CameraLogEntry] | None, frames: range,
                 fps: float = DEFAULT_FPS) -> Clock:
    """The clock for exporting ``frames``; ``auto`` falls back to the frame clock, saying why."""
    if kind not in CLOCKS:
        raise ConfigError(f"unknown clock {kind!r}; choose from {', '.join(CLOCKS)}")
    if kind == "frames":
        return frame_clock(fps)
    try:
        if not camera_log:
            raise ConfigError("the drive has no camera log (logs/log_camera1.txt)")
        clock = camera_log_clock(camera_log, fps)
        missing = [f for f in frames if f not in clock.table]  # type: ignore[operator]
        if missing:
            raise ConfigError(f"camera log has no entry for {len(missing)} exported frame(s), "
                              f"first {missing[0]}")
        return clock
    except ConfigError as exc:
        if kind == "camera-log":
            raise
        fallback = frame_clock(fps)
        return Clock(fallback.kind, f"{fallback.description}; camera log not used: {exc}",
                     fallback.period_ns)
