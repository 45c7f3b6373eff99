"""Plumb-line evidence: whether a frame is through the lens, from the scene's straight edges.

Lines that are straight in the world (lane markings, road edges, rails, the sides of vehicles) are
straight in the labels' (undistorted) geometry, and the lens bows them. Where the labelled contours
cannot tell the two geometries apart (traffic near the image centre, one track, a weak lens), these
edges often can: they reach the image's borders, where the lens moves pixels most.

Per frame: line segments (OpenCV's LSD) found in the frame as decoded and in the frame
undistorted, and the edge pixels (Canny) along each. Each segment's pixels are taken to the other
geometry with the lens's model and fitted with a parabola in both; its *bow* is how far the
parabola's middle sits off its chord. A segment counts when the lens changes its bow by at least
``MIN_BOW`` px and it is straight (fit residual under ``MAX_RMS`` px) in one geometry at least. Its
vote is ``(|bow as decoded| - |bow undistorted|) / |change|``, clipped to [-1, 1]: +1 when it is
straight in the undistorted frame (the frame is through the lens), -1 when it is straight as
decoded. A drive's score is the votes' mean, weighted by the change; its standard error is a
jackknife over frames. Segments are looked for in both frames so that neither geometry is favoured
by where they are found.

Curved scene edges (a bend in the road, wheel arches) bow in both geometries and vote by how the
lens's bow happens to fall on them: noise around 0, which the standard error carries.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from lcprep.errors import VideoError
from lcprep.prevention.model import Drive, Intrinsics

MIN_LENGTH = 40.0  # px: shorter segments bow by too little to measure
BAND = 1.5  # px either side of a segment within which its edge pixels are taken
MIN_COVER = 0.7  # edge pixels per px of segment length (a segment the edges do not follow is skipped)
MIN_BOW = 0.2  # px: the least change of bow that the lens must make for a segment to vote
MAX_RMS = 0.8  # px: the fit residual under which a segment is straight in a geometry


@dataclass(frozen=True)
class PlumbEvidence:
    """A drive's plumb-line score (+: the frames are through the lens), its jackknife standard
    error over frames, the segments that voted and the frames they were found on."""

    score: float
    se: float
    segments: int
    frames: int


@functools.lru_cache(maxsize=1)
def _lsd() -> cv2.LineSegmentDetector:
    return cv2.createLineSegmentDetector()


def undistort_points(intrinsics: Intrinsics, points: np.ndarray) -> np.ndarray:
    """Where pixels of a frame through the lens lie in the undistorted frame (N, 2): the inverse
    of ``undistort.distort_points`` (new camera matrix = K, as the toolkit's maps)."""
    k = intrinsics.camera_matrix.astype(np.float64)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 1, 2)
    # OpenCV's default 5 iterations leave up to 0.004 px at the corners; the bows compared are tenths
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-9)
    d = intrinsics.dist_coeffs.astype(np.float64)
    if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4.x; 5 took the criteria into undistortPoints
        return cv2.undistortPointsIter(p, k, d, None, k, criteria).reshape(-1, 2)
    return cv2.undistortPoints(p, k, d, None, None, k, criteria).reshape(-1, 2)


def bow(points: np.ndarray, centre: np.ndarray) -> tuple[float, float]:
    """(how far the middle of the parabola fitted to ``points`` sits off its chord, + toward
    ``centre``; the fit's rms residual), both in px."""
    m = points.mean(axis=0)
    q = points - m
    _, vecs = np.linalg.eigh(q.T @ q)
    along = vecs[:, 1]
    normal = np.array([-along[1], along[0]])
    u, v = q @ along, q @ normal
    a = np.column_stack([np.ones_like(u), u, u * u])
    coef, *_ = np.linalg.lstsq(a, v, rcond=None)
    rms = float(np.sqrt(np.mean((a @ coef - v) ** 2)))
    half = (float(u.max()) - float(u.min())) / 2.0
    toward = 1.0 if float(normal @ (centre - m)) >= 0 else -1.0
    return -float(coef[2]) * half * half * toward, rms


def segment_pixels(grey: np.ndarray) -> list[np.ndarray]:
    """The edge pixels (N, 2; x, y) along each line segment of at least MIN_LENGTH px in ``grey``."""
    found = _lsd().detect(grey)[0]
    if found is None:
        return []
    edges = cv2.Canny(cv2.GaussianBlur(grey, (0, 0), 1.0), 40, 120)
    ys, xs = np.nonzero(edges)
    pix = np.column_stack([xs, ys]).astype(np.float64)
    out = []
    for x1, y1, x2, y2 in found.reshape(-1, 4).astype(np.float64):
        a, b = np.array([x1, y1]), np.array([x2, y2])
        length = float(np.hypot(*(b - a)))
        if length < MIN_LENGTH:
            continue
        d = (b - a) / length
        n = np.array([-d[1], d[0]])
        lo, hi = np.minimum(a, b) - BAND - 1, np.maximum(a, b) + BAND + 1
        box = pix[(pix[:, 0] >= lo[0]) & (pix[:, 0] <= hi[0]) & (pix[:, 1] >= lo[1]) & (pix[:, 1] <= hi[1])]
        t, s = (box - a) @ d, (box - a) @ n
        p = box[(np.abs(s) <= BAND) & (t >= 0) & (t <= length)]
        if len(p) >= MIN_COVER * length:
            out.append(p)
    return out


def frame_votes(frame: np.ndarray, intrinsics: Intrinsics, fix: Callable[[np.ndarray], np.ndarray],
                distort: Callable[[Intrinsics, np.ndarray], np.ndarray]) -> tuple[float, float, int]:
    """(sum of weighted votes, sum of weights, segments) of one frame as decoded; ``fix``
    undistorts a frame, ``distort`` takes undistorted pixels into the frame through the lens."""
    centre = np.array([intrinsics.cx, intrinsics.cy])
    grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame
    fixed = fix(frame)
    grey_u = cv2.cvtColor(fixed, cv2.COLOR_BGR2GRAY) if fixed.ndim == 3 else fixed
    pairs = [(p, undistort_points(intrinsics, p)) for p in segment_pixels(grey)]
    pairs += [(distort(intrinsics, q), q) for q in segment_pixels(grey_u)]
    votes = weights = 0.0
    n = 0
    for p, q in pairs:
        bd, rd = bow(p, centre)
        bu, ru = bow(q, centre)
        change = abs(bu - bd)
        if change < MIN_BOW or min(rd, ru) > MAX_RMS:
            continue
        vote = float(np.clip((abs(bd) - abs(bu)) / change, -1.0, 1.0))
        votes += vote * change
        weights += change
        n += 1
    return votes, weights, n


def jackknife(per_frame: Sequence[tuple[float, float, int]]) -> PlumbEvidence:
    """The weighted mean vote of ``per_frame`` (votes, weights, segments) and its jackknife
    standard error over frames (inf with fewer than 3 frames that voted)."""
    rows = [r for r in per_frame if r[1] > 0]
    votes = sum(r[0] for r in rows)
    weights = sum(r[1] for r in rows)
    n = sum(r[2] for r in rows)
    if not weights:
        return PlumbEvidence(0.0, float("inf"), 0, 0)
    score = votes / weights
    if len(rows) < 3:
        return PlumbEvidence(score, float("inf"), n, len(rows))
    loo = np.array([(votes - r[0]) / (weights - r[1]) for r in rows])
    se = float(np.sqrt((len(loo) - 1) / len(loo) * np.sum((loo - loo.mean()) ** 2)))
    return PlumbEvidence(score, se, n, len(rows))


def plumb_evidence(drive: Drive, frames: Sequence[int], read: Callable[[Drive, int], np.ndarray],
                   fix: Callable[[np.ndarray], np.ndarray],
                   distort: Callable[[Intrinsics, np.ndarray], np.ndarray]) -> PlumbEvidence:
    """The plumb-line score of ``frames`` of ``drive`` (unreadable frames are left out)."""
    assert drive.intrinsics is not None
    per = []
    for f in frames:
        try:
            img = read(drive, f)
        except VideoError:
            continue
        per.append(frame_votes(img, drive.intrinsics, fix, distort))
    return jackknife(per)
