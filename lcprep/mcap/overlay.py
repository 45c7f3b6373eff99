"""What to draw on a drive frame or a sample frame: pure geometry, no pixels, no protobuf.

The MCAP export turns an ``Overlay`` into ``foxglove.ImageAnnotations``; ``lcprep.datasets.preview`` draws the
same ``Overlay`` with OpenCV, so the PNG and the Foxglove view cannot disagree.

Coordinates follow Foxglove: pixel units, origin at the top-left CORNER of the top-left pixel. A
track's box holds inclusive pixel extremes (x0..x1), so its outline runs from x0 to x1 + 1; contour
points are pixel indices, drawn at pixel centres (+0.5).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lcprep.pipeline.roi import square_roi
from lcprep.prevention.model import CATEGORY_NAMES, CLASS_NAMES, Drive, LaneChange

RGBA = tuple[float, float, float, float]

VEHICLE = (0.2, 0.95, 0.3, 1.0)  # tracked vehicle, no lane change now
ROI = (0.3, 0.65, 1.0, 1.0)  # ROI square at the chosen scale
LANE_CHANGE: dict[str, RGBA] = {  # vehicle between f0 and ff of an event
    "LLC": (1.0, 0.55, 0.0, 1.0),
    "RLC": (1.0, 0.2, 0.85, 1.0),
    "other": (1.0, 0.9, 0.1, 1.0),
}
WHITE = (1.0, 1.0, 1.0, 1.0)


@dataclass(frozen=True)
class Polygon:
    points: tuple[tuple[float, float], ...]  # closed loop
    colour: RGBA
    thickness: float
    role: str  # "contour", "box", "roi"
    track_id: int


@dataclass(frozen=True)
class Label:
    position: tuple[float, float]  # bottom-left of the text
    text: str
    colour: RGBA
    font_size: float
    track_id: int


@dataclass(frozen=True)
class Overlay:
    polygons: tuple[Polygon, ...] = ()
    labels: tuple[Label, ...] = ()

    def boxes(self, role: str = "box") -> dict[int, tuple[float, float, float, float]]:
        """track id -> (x0, y0, x1, y1) edge coordinates of its polygon of ``role``."""
        out = {}
        for p in self.polygons:
            if p.role == role:
                xs = [q[0] for q in p.points]
                ys = [q[1] for q in p.points]
                out[p.track_id] = (min(xs), min(ys), max(xs), max(ys))
        return out


def rect(x0: float, y0: float, x1: float, y1: float) -> tuple[tuple[float, float], ...]:
    return ((x0, y0), (x1, y0), (x1, y1), (x0, y1))


def box_edges(box: Sequence[float]) -> tuple[float, float, float, float]:
    """Inclusive pixel extremes -> edge coordinates of the pixels they cover."""
    x0, y0, x1, y1 = (float(v) for v in box)
    return x0, y0, x1 + 1.0, y1 + 1.0


def roi_square(box: Sequence[float], scale: int) -> tuple[float, float, float, float]:
    """Edge coordinates of the paper's ROI square, exactly the one the build crops (lcprep.pipeline.roi)."""
    roi = square_roi(tuple(float(v) for v in box), scale)
    return float(roi.x), float(roi.y), float(roi.x + roi.side), float(roi.y + roi.side)


def event_class(event: LaneChange) -> str:
    label = event.label
    return CLASS_NAMES[label] if label is not None else "other"


class DriveOverlays:
    """Per-frame overlays of a drive, indexed once so each frame costs only its own vehicles."""

    def __init__(self, drive: Drive, roi_scale: int = 3):
        if roi_scale < 1:
            raise ValueError(f"roi_scale must be >= 1, got {roi_scale}")
        self.drive = drive
        self.roi_scale = roi_scale
        self._at: dict[int, list[tuple[int, int]]] = defaultdict(list)
        for tid in sorted(drive.tracks):
            for i, f in enumerate(drive.tracks[tid].frames.tolist()):
                self._at[int(f)].append((tid, i))
        self._events: dict[int, list[LaneChange]] = defaultdict(list)
        for ev in drive.events:
            self._events[ev.id_d].append(ev)

    def active_event(self, track_id: int, frame: int) -> LaneChange | None:
        """The event of this vehicle whose f0..ff holds the frame (the earliest if several)."""
        for ev in self._events.get(track_id, ()):
            if ev.f0 <= frame <= ev.ff:
                return ev
        return None

    def vehicles_at(self, frame: int) -> list[int]:
        return [tid for tid, _ in self._at.get(frame, ())]

    def at(self, frame: int) -> Overlay:
        polygons: list[Polygon] = []
        labels: list[Label] = []
        for tid, i in self._at.get(frame, ()):
            track = self.drive.tracks[tid]
            ev = self.active_event(tid, frame)
            colour = VEHICLE if ev is None else LANE_CHANGE[event_class(ev)]
            width = 2.0 if ev is None else 4.0
            contour = track.contours[i]
            if len(contour) >= 2:
                pts = tuple((float(x) + 0.5, float(y) + 0.5) for x, y in np.asarray(contour).tolist())
                polygons.append(Polygon(pts, colour, 1.0, "contour", tid))
            bx = box_edges(track.box[i])
            polygons.append(Polygon(rect(*bx), colour, width, "box", tid))
            polygons.append(Polygon(rect(*roi_square(track.box[i], self.roi_scale)), ROI, 1.0,
                                    "roi", tid))
            text = f"#{tid} {CATEGORY_NAMES.get(track.category, str(track.category))}"
            if ev is not None:
                text += f" {event_class(ev)} {ev.type_name} fe{frame - ev.fe:+d}"
            # Above the box, or inside it when the box touches the top of the image.
            y = bx[1] - 4.0 if bx[1] >= 18.0 else bx[1] + 16.0
            labels.append(Label((bx[0], y), text, colour if ev is not None else WHITE, 14.0, tid))
        return Overlay(tuple(polygons), tuple(labels))


def sample_overlay(
    box: Sequence[float], roi_box: Sequence[float], size: int, text: str, colour: RGBA
) -> Overlay:
    """The vehicle's box mapped into the S x S ROI crop, plus a caption: shows the ROI is centred.

    ``box`` and ``roi_box`` are the sample json's inclusive pixel boxes in image pixels.
    """
    rx0, ry0, rx1, ry1 = box_edges(roi_box)
    side = max(rx1 - rx0, ry1 - ry0)
    k = size / side
    x0, y0, x1, y1 = box_edges(box)
    mapped = ((x0 - rx0) * k, (y0 - ry0) * k, (x1 - rx0) * k, (y1 - ry0) * k)
    labels = (Label((2.0, 12.0), text, colour, 10.0, 0),) if text else ()
    return Overlay((Polygon(rect(*mapped), colour, 1.0, "box", 0),), labels)
