"""What a tracked instance detector would report for a planned drive. Pure, no pixels.

From the plan: each vehicle's detectable stretches become tracks (new id each time a vehicle
enters detection, ids growing with time); each detection is the vehicle's silhouette sampled as
20-60 integer contour points, jittered by a pixel or two, with its bounding box; a few frames
are missed (1-2 in a row). Events name the track that covers their manoeuvre.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from lcprep.prevention.model import LaneChange, ManualLabel, Track
from lcprep.synth.geometry import box_corners, perimeter, resample_outline
from lcprep.synth.scenario import Z_NEAR, Scenario, VehiclePlan, seeded_rng

MIN_TRACK_FRAMES = 3


@dataclass
class Truth:
    """Everything written to the label files, as the reader should give it back."""

    tracks: dict[int, Track]  # ascending track id
    events: list[LaneChange]  # file order (sorted by f0), ``line`` = 1-based line
    labels: list[ManualLabel]  # labels.txt rows
    track_vehicle: dict[int, int]  # track id -> index of the planned vehicle
    clean_boxes: dict[int, np.ndarray]  # track id -> (n, 4) un-jittered silhouette boxes


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of each run of True."""
    padded = np.concatenate([[False], mask, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True))


def vehicle_outlines(scn: Scenario, v: VehiclePlan, frames: np.ndarray) -> list[np.ndarray]:
    """Silhouette (k, 2) float64 of vehicle ``v`` in pixels at each of ``frames``."""
    t = np.asarray(frames)
    corners = box_corners(v.x(t, scn.road), v.z(t, scn.fps), v.shape, Z_NEAR)
    u, w = scn.camera.project(corners[..., 0], corners[..., 1], corners[..., 2])
    pts = np.stack([u, w], axis=-1)
    # cv2's hull works in float32; that is ~1e-4 px here, far below the integer contour.
    return [cv2.convexHull(p.astype(np.float32))[:, 0, :].astype(np.float64) for p in pts]


def _contour(outline: np.ndarray, rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    n = int(np.clip(round(perimeter(outline) / 12.0), 20, 60))
    pts = np.rint(resample_outline(outline, n)).astype(np.int64)
    pts += rng.integers(-1, 2, size=2)  # the whole mask shifts a pixel ...
    pts += rng.integers(-1, 2, size=pts.shape) * (rng.random(pts.shape) < 0.35)  # ... and frays
    pts[:, 0] = np.clip(pts[:, 0], 1, width - 1)
    pts[:, 1] = np.clip(pts[:, 1], 1, height - 1)
    keep = np.any(pts != np.roll(pts, 1, axis=0), axis=1)  # no repeated neighbours
    return pts[keep].astype(np.int32)


def detect(scn: Scenario) -> Truth:
    cfg = scn.config
    rng = seeded_rng(scn.seed, scn.record, scn.drive, 4)
    segments: list[tuple[int, int, int]] = []  # (start, stop, vehicle index)
    for v in scn.vehicles:
        lo, hi = max(v.first, 0), min(v.last, cfg.frames - 1)
        if lo > hi:
            continue
        seen = scn.detectable(v, np.arange(lo, hi + 1))
        for a, b in _runs(seen):
            if b - a >= MIN_TRACK_FRAMES:
                segments.append((lo + a, lo + b, v.index))
    segments.sort()

    by_index = {v.index: v for v in scn.vehicles}
    tracks: dict[int, Track] = {}
    track_vehicle: dict[int, int] = {}
    clean: dict[int, np.ndarray] = {}
    segment_of: dict[tuple[int, int], int] = {}  # (vehicle, frame) -> track id
    next_id = int(rng.integers(1, 40))
    for a, b, vi in segments:
        track_id = next_id
        # Real ids advance by about one per frame (short-lived false tracks use them up).
        next_id += 1 + int(rng.integers(0, 4))
        v = by_index[vi]
        keep = np.ones(b - a, dtype=bool)
        i = 1
        while i < b - a - 1:
            if rng.random() < cfg.miss_prob:
                length = 1 + int(rng.random() < 0.4)
                keep[i : min(i + length, b - a - 1)] = False
                i += length + 1
            else:
                i += 1
        kept = np.arange(a, b)[keep]
        contours, boxes, clean_boxes = [], [], []
        for outline in vehicle_outlines(scn, v, kept):
            c = _contour(outline, rng, scn.camera.width, scn.camera.height)
            contours.append(c)
            boxes.append([c[:, 0].min(), c[:, 1].min(), c[:, 0].max(), c[:, 1].max()])
            clean_boxes.append([*outline.min(axis=0), *outline.max(axis=0)])
        box = np.asarray(boxes, dtype=np.float32)
        conf = np.array([float(f"{c:.4f}") for c in rng.uniform(0.80, 0.999, len(kept))],
                        dtype=np.float32)
        tracks[track_id] = Track(track_id=track_id, category=v.category,
                                 frames=kept.astype(np.int32), box=box, det_box=box.copy(),
                                 conf=conf, contours=contours)
        track_vehicle[track_id] = vi
        clean[track_id] = np.asarray(clean_boxes, dtype=np.float64)
        for f in range(a, b):
            segment_of[(vi, f)] = track_id

    events: list[LaneChange] = []
    labels: list[ManualLabel] = []
    for v, m in scn.maneuvers():
        track_id = segment_of[(v.index, m.f0)]
        if segment_of.get((v.index, m.ff)) != track_id:
            raise AssertionError(f"planned lane change of vehicle {v.index} spans two tracks")
        events.append(LaneChange(id_l=v.manual_id, id_d=track_id, type=m.type, f0=m.f0, fe=m.fe,
                                 ff=m.ff, blinker=m.blinker, line=len(events) + 1))
        if v.manual_id >= 0:
            span = np.arange(m.f0, m.ff + 1)
            for f, outline in zip(span.tolist(), vehicle_outlines(scn, v, span), strict=True):
                x0, y0 = outline.min(axis=0)
                x1, y1 = outline.max(axis=0)
                labels.append(ManualLabel(frame=f, id=v.manual_id, x=x0, y=y0, w=x1 - x0,
                                          h=y1 - y0, xc=(x0 + x1) / 2, yc=(y0 + y1) / 2))
    labels.sort(key=lambda r: (r.frame, r.id))
    # Two events of one vehicle may overlap labelled frames only if they overlap in time, which
    # planning forbids, so (frame, id) pairs are unique.
    return Truth(tracks=dict(sorted(tracks.items())), events=events, labels=labels,
                 track_vehicle=track_vehicle, clean_boxes=clean)
