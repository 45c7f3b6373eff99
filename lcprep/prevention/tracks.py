"""Group columnar detections into one Track per vehicle id."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from lcprep.prevention.detections import contour_boxes
from lcprep.prevention.model import VEHICLE_CATEGORIES, Detections, Track


def track_order(
    det: Detections, categories: Iterable[int] | None = VEHICLE_CATEGORIES
) -> tuple[np.ndarray, np.ndarray]:
    """Row indices of the kept detections sorted by (track id, frame, line), and a mask of the
    rows among them that repeat an earlier (track id, frame) pair.

    Rows whose track id is 0 are never kept: the toolkit draws only ids > 0, and under the
    ``abs`` policy 0 is the one id that cannot say which sign it had (the drive's checks count
    these rows as ``zero-ids``)."""
    keep = det.track_id != 0
    if categories is not None:
        keep &= np.isin(det.category, np.fromiter(categories, dtype=np.int64))
    rows = np.flatnonzero(keep)
    order = rows[np.lexsort((det.line[rows], det.frame[rows], det.track_id[rows]))]
    tid, fr = det.track_id[order], det.frame[order]
    dup = np.zeros(order.shape[0], dtype=bool)
    dup[1:] = (tid[1:] == tid[:-1]) & (fr[1:] == fr[:-1])
    return order, dup


def build_tracks(
    det: Detections,
    categories: Iterable[int] | None = VEHICLE_CATEGORIES,
    width: int | None = None,
    height: int | None = None,
) -> dict[int, Track]:
    """One Track per track id among detections whose category is in ``categories`` (None: all).

    Frames are sorted and unique: when a (frame, id) pair repeats, the first line wins (the drive's
    consistency check counts the repeats). A track's category is its most frequent one (ties go to
    the lower code). Dict order is ascending track id. Given the image size, boxes leave out
    contour points outside the image (``contour_boxes``).
    """
    order, dup = track_order(det, categories)
    order = order[~dup]
    if order.size == 0:
        return {}
    boxes = contour_boxes(det, width, height)
    tid = det.track_id[order]
    bounds = np.flatnonzero(np.diff(tid)) + 1
    starts = np.concatenate(([0], bounds)).tolist()
    ends = np.concatenate((bounds, [order.size])).tolist()
    offsets = det.offsets.tolist()
    points = det.points
    tracks: dict[int, Track] = {}
    for s, e in zip(starts, ends, strict=True):
        rows = order[s:e]
        cats = det.category[rows]
        values, counts = np.unique(cats, return_counts=True)
        track_id = int(tid[s])
        tracks[track_id] = Track(
            track_id=track_id,
            category=int(values[np.argmax(counts)]),
            frames=det.frame[rows],
            box=boxes[rows],
            det_box=det.box[rows],
            conf=det.conf[rows],
            contours=[points[offsets[r] : offsets[r + 1]] for r in rows.tolist()],
        )
    return tracks
