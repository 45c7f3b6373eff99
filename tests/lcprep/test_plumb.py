"""The plumb-line evidence (lcprep/prevention/plumb.py): straight scene lines are straight in the
undistorted geometry, and the lens bows them."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lcprep.prevention import undistort as und
from lcprep.prevention.model import Intrinsics
from lcprep.prevention.plumb import PlumbEvidence, bow, frame_votes, jackknife, undistort_points

LENS = Intrinsics(width=960, height=600, fx=550.0, sk=0.0, cx=480.0, fy=550.0, cy=300.0,
                  k1=-0.14, k2=0.035, k3=0.0, p1=0.0006, p2=-0.0004)


def test_bow_of_a_line_and_of_a_parabola() -> None:
    t = np.linspace(-50, 50, 201)
    line = np.column_stack([t, 0.3 * t + 10])
    b, rms = bow(line, centre=np.array([0.0, 100.0]))
    assert abs(b) < 1e-9 and rms < 1e-9
    # a parabola 2 px off its chord in the middle, bulging toward the centre (+y): +2
    arc = np.column_stack([t, 2.0 - 2.0 * (t / 50) ** 2 + 10])
    b, _ = bow(arc, centre=np.array([0.0, 100.0]))
    assert b == pytest.approx(2.0, abs=1e-6)
    assert bow(arc, centre=np.array([0.0, -100.0]))[0] == pytest.approx(-2.0, abs=1e-6)


def test_undistort_points_inverts_the_lens_model() -> None:
    p = np.array([[20.0, 30.0], [900.0, 580.0], [480.0, 300.0], [100.0, 500.0]])
    back = und.distort_points(LENS, undistort_points(LENS, p))
    assert np.abs(back - p).max() < 1e-3


def _scene() -> np.ndarray:
    """An ideal (undistorted) frame: straight dark lines on grey, reaching the borders."""
    img = np.full((LENS.height, LENS.width, 3), 170, np.uint8)
    for (x0, y0), (x1, y1) in [((0, 590), (400, 320)), ((959, 590), (560, 320)), ((40, 80), (920, 110)),
                               ((60, 520), (900, 540)), ((30, 100), (60, 560)), ((930, 90), (900, 560))]:
        cv2.line(img, (x0 * 16, y0 * 16), (x1 * 16, y1 * 16), (40, 40, 40), 3, cv2.LINE_AA, shift=4)
    return img


def _through_the_lens(ideal: np.ndarray) -> np.ndarray:
    v, u = np.mgrid[0:LENS.height, 0:LENS.width].astype(np.float64)
    src = undistort_points(LENS, np.column_stack([u.ravel(), v.ravel()])).reshape(LENS.height, LENS.width, 2)
    return cv2.remap(ideal, src[..., 0].astype(np.float32), src[..., 1].astype(np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)


def test_straight_lines_vote_for_the_geometry_they_are_straight_in() -> None:
    fix = und.undistorter(LENS, LENS.width, LENS.height)
    ideal = _scene()
    votes, weights, n = frame_votes(ideal, LENS, fix, und.distort_points)
    assert n >= 6 and votes / weights < -0.6  # straight as decoded: already undistorted
    votes, weights, n = frame_votes(_through_the_lens(ideal), LENS, fix, und.distort_points)
    assert n >= 6 and votes / weights > 0.6  # straight once undistorted: through the lens


def test_jackknife_over_frames() -> None:
    assert jackknife([]) == PlumbEvidence(0.0, float("inf"), 0, 0)
    two = jackknife([(1.0, 2.0, 3), (1.0, 2.0, 3)])
    assert two.score == 0.5 and two.se == float("inf") and two.segments == 6
    same = jackknife([(1.0, 2.0, 3)] * 4)
    assert same.score == 0.5 and same.se == pytest.approx(0.0) and same.frames == 4
    mixed = jackknife([(2.0, 2.0, 1), (-2.0, 2.0, 1), (2.0, 2.0, 1), (-2.0, 2.0, 1)])
    assert mixed.score == 0.0 and mixed.se > 0.3
