"""Consistency checks of a parsed drive: pure functions from parsed data to Problems."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from lcprep.prevention.model import EVENT_TYPES, Detections, LaneChange, Problem, Track
from lcprep.prevention.tracks import track_order

_SHOW = 5  # examples named in a message


def _examples(items: list[str]) -> str:
    more = f", ... (+{len(items) - _SHOW})" if len(items) > _SHOW else ""
    return ", ".join(items[:_SHOW]) + more


def check_events(
    events: list[LaneChange],
    tracks: dict[int, Track],
    all_ids: set[int],
    n_frames: int | None,
    frame_offset: int,
) -> list[Problem]:
    """Events against tracks and video: unknown ids, frames outside the track or the video."""
    problems: list[Problem] = []
    odd_type = [e for e in events if e.type not in EVENT_TYPES]
    if odd_type:
        problems.append(
            Problem(
                "warning",
                "event-unknown-type",
                f"{len(odd_type)} events have a type outside 1..6 (read as 'unknown', never a "
                "positive): " + _examples([f"line {e.line} type {e.type}" for e in odd_type]),
                len(odd_type),
            )
        )
    odd_blinker = [e for e in events if e.blinker not in (0, 1)]
    if odd_blinker:
        problems.append(
            Problem(
                "warning",
                "event-odd-blinker",
                f"{len(odd_blinker)} events have a blinker outside {{0, 1}} (kept, never a "
                "positive): " + _examples([f"line {e.line} blinker {e.blinker}" for e in odd_blinker]),
                len(odd_blinker),
            )
        )
    unordered = [e for e in events if not e.f0 <= e.fe <= e.ff]
    if unordered:
        problems.append(
            Problem(
                "error",
                "event-frames-unordered",
                f"{len(unordered)} events do not satisfy f0 <= fe <= ff: "
                + _examples([f"line {e.line}" for e in unordered]),
                len(unordered),
            )
        )
    unknown = [e for e in events if e.id_d not in all_ids]
    if unknown:
        problems.append(
            Problem(
                "error",
                "event-unknown-track",
                f"{len(unknown)} events name track ids absent from detections_tracked.txt: "
                + _examples([f"id {e.id_d} (line {e.line})" for e in unknown]),
                len(unknown),
            )
        )
    filtered = [e for e in events if e.id_d in all_ids and e.id_d not in tracks]
    if filtered:
        problems.append(
            Problem(
                "warning",
                "event-track-filtered",
                f"{len(filtered)} events name tracks of a category outside the filter: "
                + _examples([f"id {e.id_d} (line {e.line})" for e in filtered]),
                len(filtered),
            )
        )
    outside = [
        e
        for e in events
        if e.id_d in tracks
        and not all(tracks[e.id_d].first <= f <= tracks[e.id_d].last for f in (e.f0, e.fe, e.ff))
    ]
    if outside:
        problems.append(
            Problem(
                "warning",
                "event-outside-track",
                f"{len(outside)} events have f0/fe/ff outside their track's frames: "
                + _examples(
                    [
                        f"id {e.id_d} fe {e.fe} vs track {tracks[e.id_d].first}..{tracks[e.id_d].last}"
                        for e in outside
                    ]
                ),
                len(outside),
            )
        )
    if n_frames is not None:
        past = [
            e
            for e in events
            if not all(0 <= f + frame_offset < n_frames for f in (e.f0, e.fe, e.ff))
        ]
        if past:
            # A warning, not an error: the planner skips each window of such an event that
            # leaves the video (before-video-start / past-video-end, recorded in samples.jsonl),
            # so the datasets stay right; a video cut shorter than its labels is common enough.
            problems.append(
                Problem(
                    "warning",
                    "event-outside-video",
                    f"{len(past)} events have frames outside the video (video frames 0..{n_frames - 1}, "
                    f"label frame offset {frame_offset:+d}): "
                    + _examples([f"line {e.line} ff {e.ff}" for e in past]),
                    len(past),
                )
            )
    return problems


def check_detections(
    det: Detections,
    categories: Iterable[int] | None,
    n_frames: int | None,
    frame_offset: int,
    width: int,
    height: int,
    negative_ids: str,
    negative_rows: int | None = None,
) -> list[Problem]:
    """Detections against the video and themselves: past the end, contours outside the image,
    empty contours, repeated (frame, id) rows, negative ids and the collisions folding makes."""
    problems: list[Problem] = []
    order, dup = track_order(det, categories)
    kept = np.zeros(len(det), dtype=bool)
    kept[order] = True
    if kept.any():
        # Frames before the video's start are known without probing it; its end is not.
        video_frame = det.frame[kept].astype(np.int64) + frame_offset
        out = video_frame < 0
        if n_frames is not None:
            out |= video_frame >= n_frames
        n_out = int(out.sum())
        if n_out:
            span = f"video frames 0..{n_frames - 1}" if n_frames is not None else "video frames from 0"
            problems.append(
                Problem(
                    "warning",
                    "detection-outside-video",
                    f"{n_out} vehicle detections are on frames outside the video "
                    f"({span}, offset {frame_offset:+d}; label frames "
                    f"{int(det.frame[kept].min())}..{int(det.frame[kept].max())})",
                    n_out,
                )
            )
    n_points = np.diff(det.offsets)
    point_kept = np.repeat(kept, n_points)
    pts = det.points
    bad_point = (pts[:, 0] < 0) | (pts[:, 0] >= width) | (pts[:, 1] < 0) | (pts[:, 1] >= height)
    bad_point &= point_kept
    if bad_point.any():
        row_of_point = np.repeat(np.arange(len(det)), n_points)
        rows = np.unique(row_of_point[bad_point])
        problems.append(
            Problem(
                "warning",
                "contour-outside-image",
                f"{rows.size} vehicle detections have contour points outside the "
                f"{width}x{height} image (left out of their boxes): "
                + _examples([f"line {int(det.line[r])}" for r in rows]),
                int(rows.size),
            )
        )
    empty = np.flatnonzero(kept & (n_points == 0))
    if empty.size:
        problems.append(
            Problem(
                "warning",
                "empty-contour",
                f"{empty.size} vehicle detections have no contour points (their detector box is "
                "used instead): " + _examples([f"line {int(det.line[r])}" for r in empty]),
                int(empty.size),
            )
        )
    if dup.any():
        rows = order[dup]
        problems.append(
            Problem(
                "warning",
                "duplicate-detection",
                f"{rows.size} rows repeat a (frame, track id) pair; the first line is kept: "
                + _examples([f"line {int(det.line[r])}" for r in np.sort(rows)]),
                int(rows.size),
            )
        )
    zero = det.raw_id == 0
    if zero.any():
        n_zero = int(zero.sum())
        problems.append(
            Problem(
                "warning",
                "zero-ids",
                f"{n_zero} detection rows have track id 0, which is never made a track (the "
                "toolkit draws only ids > 0): "
                + _examples([f"line {int(r)}" for r in det.line[zero]]),
                n_zero,
            )
        )
    negative = det.raw_id < 0
    # Under "drop" the rows are gone from ``det``; the reader passes how many there were.
    n_neg = int(negative.sum()) if negative_rows is None else negative_rows
    if n_neg:
        what = {"abs": "folded with abs()", "keep": "kept as separate tracks",
                "drop": "dropped"}[negative_ids]
        problems.append(
            Problem(
                "warning",
                "negative-ids",
                f"{n_neg} detection rows have negative track ids ({what})",
                n_neg,
            )
        )
    if negative_ids == "abs" and negative.any():
        clash = np.intersect1d(-det.raw_id[negative], det.raw_id[~negative])
        if clash.size:
            problems.append(
                Problem(
                    "warning",
                    "id-collision",
                    f"{clash.size} track ids appear both negative and positive and are merged by "
                    "abs(): " + _examples([str(int(i)) for i in clash]),
                    int(clash.size),
                )
            )
    return problems
