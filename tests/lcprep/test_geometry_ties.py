"""Exact geometry: interpolated boxes and their ROIs against exact rational arithmetic, with ties
(a value of exactly k + 1/2) at the side, the left and the top edge, at every image border."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

from lcprep.pipeline.plan import cut_window
from lcprep.pipeline.roi import square_roi, square_rois
from lcprep.prevention.model import Track

W, H = 1920, 600


def _track(b0, b3, g: int = 3) -> Track:
    """A track seen at frames 0 and g only: frames 1..g-1 are interpolated."""
    box = np.array([b0, b3], dtype=np.float32)
    return Track(7, 3, np.array([0, g], dtype=np.int32), box, box.copy(),
                 np.ones(2, np.float32), [np.zeros((0, 2), np.int32)] * 2)


def _half_up(v: Fraction) -> int:
    return math.floor(v + Fraction(1, 2))


def _exact_roi(b0, b3, f: int, scale: int, g: int = 3) -> tuple[tuple[int, int, int], set[str]]:
    """ROI (x, y, side) of frame f by the documented rule in exact arithmetic, and which of its
    roundings were exact ties."""
    x0, y0, x1, y1 = (Fraction(a) + (Fraction(b) - Fraction(a)) * Fraction(f, g) for a, b in zip(b0, b3, strict=True))
    w, h = x1 - x0 + 1, y1 - y0 + 1
    raw_side = scale * max(w, h)
    side = max(1, _half_up(raw_side))
    rx = (x0 + x1 + 1) / 2 - Fraction(side, 2)
    ry = (y0 + y1 + 1) / 2 - Fraction(side, 2)
    ties = {name for name, v in (("side", raw_side), ("x", rx), ("y", ry)) if v.denominator == 2}
    return (_half_up(rx), _half_up(ry), side), ties


def _border(x: int, y: int, side: int) -> set[str]:
    out = set()
    if x < 0:
        out.add("left")
    if y < 0:
        out.add("top")
    if x + side > W:
        out.add("right")
    if y + side > H:
        out.add("bottom")
    return out or {"inside"}


def test_interpolated_rois_match_exact_arithmetic_with_ties_at_every_border():
    rng = np.random.default_rng(11)
    seen: dict[tuple[str, str], int] = {}
    old_wrong = 0
    checked = 0
    for _ in range(3000):
        # Boxes anywhere from past the left/top border to past the right/bottom one.
        cx, cy = rng.integers(-40, W + 40), rng.integers(-40, H + 40)
        bw, bh = rng.integers(8, 200, 2)
        b0 = (cx - bw // 2, cy - bh // 2, cx + bw // 2, cy + bh // 2)
        d = rng.integers(-9, 10, 4)
        b3 = tuple(int(a + e) for a, e in zip(b0, d, strict=True))
        if b3[2] <= b3[0] or b3[3] <= b3[1]:
            continue
        g = int(rng.integers(2, 5))  # gaps of 1..3 frames (max_gap 3): halves, thirds, quarters
        cut = cut_window(_track(b0, b3, g), 0, g, max_gap=3)
        assert cut.boxes is not None and cut.boxes.dtype == np.float64
        scale = int(rng.integers(1, 5))
        rois = square_rois(cut.boxes, scale)
        for f in range(1, g):
            want, ties = _exact_roi(b0, b3, f, scale, g)
            got = rois[f]
            assert (got.x, got.y, got.side) == want, (b0, b3, f, scale)
            one = square_roi(cut.boxes[f], scale)  # the scalar path agrees
            assert (one.x, one.y, one.side) == want
            checked += 1
            for t in ties:
                for b in _border(*want):
                    seen[(t, b)] = seen.get((t, b), 0) + 1
            # The former float32 interpolation: it misses some of these ties.
            old = square_rois(cut.boxes.astype(np.float32).astype(np.float64)[f : f + 1], scale)[0]
            old_wrong += (old.x, old.y, old.side) != want
    assert checked > 4000
    for tie in ("side", "x", "y"):
        for border in ("inside", "left", "right", "top", "bottom"):
            assert seen.get((tie, border), 0) >= 1, (tie, border, seen)
    assert old_wrong > 0  # the test can tell: float32 boxes round some ties the wrong way


def test_exact_tie_of_the_issue_rounds_up():
    # cy - L/2 = 206.5 exactly must give Y0 = 207 (it gave 206 through float32).
    b0, b3 = (100, 190, 140, 221), (100, 191, 140, 223)
    cut = cut_window(_track(b0, b3), 0, 3, max_gap=3)
    for f in (1, 2):
        want, _ = _exact_roi(b0, b3, f, 1)
        r = square_rois(cut.boxes, 1)[f]
        assert (r.x, r.y, r.side) == want
