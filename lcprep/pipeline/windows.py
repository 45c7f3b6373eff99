"""What the planner hands the extractor: windows to cut, and windows it had to skip."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def sample_key(record: int, drive: int, track_id: int, event_frame: int | None, last: int) -> str:
    """Key from the input only, no dots: ``r4d3-v000882-e000991-f000971`` (``en`` for no event)."""
    event = "n" if event_frame is None else f"{event_frame:06d}"
    return f"r{record}d{drive}-v{track_id:06d}-e{event}-f{last:06d}"


@dataclass(frozen=True)
class Window:
    """One sample to emit for one TTE: ``horizon`` frames of one track ending at ``last``.

    Frame numbers are label frames (the extractor adds the drive's frame offset when decoding).
    ``boxes`` holds the contour bounding box per frame, gaps already filled by interpolation.
    """

    key: str
    drive: str  # drive name, e.g. "r4d3"
    track_id: int
    category: int
    label: int  # 0 NLC, 1 LLC, 2 RLC
    tte: int
    first: int
    last: int
    boxes: np.ndarray  # (horizon, 4) float64 x0 y0 x1 y1 (interpolated in float64)
    interpolated: tuple[int, ...]  # frames whose box was filled in
    split: str  # "train" or "val"
    event_type: int | None = None
    event_f0: int | None = None
    event_fe: int | None = None
    event_ff: int | None = None
    blinker: int | None = None
    jitter: int = 0  # frames this window ends before fe - tte
    # Other lane-change rows of the same vehicle whose [f0, ff] overlaps the window, as
    # (type, f0, fe, ff, blinker, line) in file order: positives can hold a second manoeuvre.
    other_events: tuple[tuple[int, int, int, int, int, int], ...] = ()

    @property
    def frames(self) -> range:
        return range(self.first, self.last + 1)

    @property
    def frames_to_event(self) -> int | None:
        return None if self.event_fe is None else self.event_fe - self.last


@dataclass(frozen=True)
class Skipped:
    """A window the planner could not emit, and why (recorded in samples.jsonl)."""

    key: str
    drive: str
    track_id: int
    label: int
    tte: int
    last: int
    reason: str  # e.g. "gap>3", "before-video-start", "past-video-end", "unreadable-frame"
    detail: str = ""
