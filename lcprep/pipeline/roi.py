"""Square, vehicle-centred ROI geometry and the crop that follows it (paper, Fig. 2).

Pixel conventions (also in docs/dataset-format.md):

* Pixel ``i`` of an image covers the continuous interval ``[i, i + 1)``; pixel centres sit at
  ``i + 0.5``. Image pixels are ``0 .. W-1`` by ``0 .. H-1``.
* A vehicle box ``(x0, y0, x1, y1)`` holds the *inclusive* extreme pixels of the contour (the
  reader's ``Track.box``); it may be fractional after gap interpolation. Its continuous extent is
  ``[x0, x1 + 1) x [y0, y1 + 1)``: width ``w = x1 - x0 + 1``, height ``h = y1 - y0 + 1``, centre
  ``((x0 + x1 + 1) / 2, (y0 + y1 + 1) / 2)``.
* The ROI of scale ``k`` is the integer square of side ``L = max(1, round(k * max(w, h)))`` whose
  left/top edge is ``round(cx - L / 2)`` / ``round(cy - L / 2)``. ``round`` is half-up
  (``floor(v + 0.5)``), never banker's rounding, so the result does not depend on numpy's mode.
  Boxes are interpolated and rounded in float64 (through float32, 206.5 became 206.49998 and
  rounded down); tests check ties against exact rational arithmetic at every border.
  When ``L`` and the box extent differ in parity the ROI centre sits half a pixel right/below the
  box centre; that is the closest an integer square can get.
* ROI boxes are recorded like vehicle boxes, as inclusive pixels ``[X0, Y0, X0 + L - 1, Y0 + L - 1]``;
  they may extend past the image (negative, or >= W/H).
* The crop is the ``L x L`` square of the frame with every pixel outside the image set to 0 (zero
  padding, as in the paper), resized to ``S x S`` (``resize_square``). Shrinking (``L > S``) is
  an area average done in cheap steps: while ``L >= 4S`` and even, an exact 2x2 mean halves it;
  then ``cv2.INTER_LINEAR`` to ``T = S * 2**m``, the largest such side ``<= L`` with ``m >= 1`` (a
  resampling by less than 2x, or an enlargement when ``L < 2S``, so bilinear does not alias),
  then ``m`` exact 2x2 means (OpenCV's integer ``INTER_AREA`` path, ``(a+b+c+d+2) >> 2``). When
  ``L = S * 2**j`` this is exactly ``cv2.INTER_AREA``; otherwise its PSNR against it is at least
  39 dB, median 45-50 (benchmarks/bench_resize.py), at a fifth of the cost: generic ``INTER_AREA``
  of a 660 px square takes as long as two thirds of a Farneback field at 112 px.
  Enlarging (``L < S``, distant vehicles) is ``cv2.INTER_LINEAR``; ``L == S`` is copied pixel for
  pixel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


def round_half_up(v: float) -> int:
    return int(math.floor(v + 0.5))


@dataclass(frozen=True)
class Roi:
    """An integer square: columns ``x .. x + side - 1``, rows ``y .. y + side - 1``."""

    x: int
    y: int
    side: int

    @property
    def box(self) -> tuple[int, int, int, int]:
        """Inclusive pixel box, the form recorded in the sample json."""
        return (self.x, self.y, self.x + self.side - 1, self.y + self.side - 1)

    def padding_fraction(self, width: int, height: int) -> float:
        """Fraction of the square's pixels that fall outside a ``width x height`` image."""
        iw = max(0, min(self.x + self.side, width) - max(self.x, 0))
        ih = max(0, min(self.y + self.side, height) - max(self.y, 0))
        return 1.0 - (iw * ih) / float(self.side * self.side)


def square_roi(box: tuple[float, float, float, float] | np.ndarray, scale: float) -> Roi:
    """The paper's ROI: the square around the box (side max(w, h), same centre) times ``scale``."""
    x0, y0, x1, y1 = (float(v) for v in box)
    w, h = x1 - x0 + 1.0, y1 - y0 + 1.0
    if not (w > 0 and h > 0) or scale <= 0:
        raise ValueError(f"box {tuple(box)} and scale {scale} do not make a square ROI")
    side = max(1, round_half_up(scale * max(w, h)))
    cx, cy = (x0 + x1 + 1.0) / 2.0, (y0 + y1 + 1.0) / 2.0
    return Roi(round_half_up(cx - side / 2.0), round_half_up(cy - side / 2.0), side)


def square_rois(boxes: np.ndarray, scale: float) -> list[Roi]:
    """``square_roi`` of every row of an (N, 4) box array, the same arithmetic (float64) vectorised:
    the extractor needs the ROIs of a whole window at once."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    w, h = b[:, 2] - b[:, 0] + 1.0, b[:, 3] - b[:, 1] + 1.0
    if not (bool(np.all(w > 0)) and bool(np.all(h > 0))) or scale <= 0:
        bad = int(np.argmin(np.minimum(w, h))) if len(b) else 0
        raise ValueError(f"box {tuple(b[bad].tolist()) if len(b) else ()} and scale {scale} do not make a square ROI")
    side = np.maximum(1.0, np.floor(scale * np.maximum(w, h) + 0.5))
    x = np.floor((b[:, 0] + b[:, 2] + 1.0) / 2.0 - side / 2.0 + 0.5)
    y = np.floor((b[:, 1] + b[:, 3] + 1.0) / 2.0 - side / 2.0 + 0.5)
    return [Roi(int(a), int(c), int(s)) for a, c, s in zip(x.tolist(), y.tolist(), side.tolist(), strict=True)]


def cut(frame: np.ndarray, roi: Roi) -> np.ndarray:
    """The ``side x side`` square of ``frame`` (H, W[, C]), zero where it leaves the image."""
    h, w = frame.shape[:2]
    fx0, fy0 = max(roi.x, 0), max(roi.y, 0)
    fx1, fy1 = min(roi.x + roi.side, w), min(roi.y + roi.side, h)
    if fx0 == roi.x and fy0 == roi.y and fx1 == roi.x + roi.side and fy1 == roi.y + roi.side:
        return frame[fy0:fy1, fx0:fx1]  # fully inside: a view, no copy
    out = np.zeros((roi.side, roi.side) + frame.shape[2:], dtype=frame.dtype)
    if fx1 > fx0 and fy1 > fy0:
        out[fy0 - roi.y : fy1 - roi.y, fx0 - roi.x : fx1 - roi.x] = frame[fy0:fy1, fx0:fx1]
    return out


def box_side(side: int, size: int) -> int:
    """``T = size * 2**m``, the largest with ``m >= 1`` and ``T <= side`` (``2 * size`` if none):
    the side the bilinear step of a shrink resamples to before ``m`` 2x2 box averages."""
    return size << max(1, (side // size).bit_length() - 1)


def resize_square(square: np.ndarray, size: int) -> np.ndarray:
    """A square image (L, L[, C]) resized to ``size x size``; see the module docstring."""
    side = square.shape[0]
    if side == size:
        return np.ascontiguousarray(square)
    if side < size:
        return cv2.resize(square, (size, size), interpolation=cv2.INTER_LINEAR)
    img = square
    while side >= 4 * size and side % 2 == 0:
        # An exact 2x2 mean first: the bilinear step that follows then writes 4x fewer pixels.
        side //= 2
        img = cv2.resize(img, (side, side), interpolation=cv2.INTER_AREA)
    t = box_side(side, size)
    if side != t:
        img = cv2.resize(img, (t, t), interpolation=cv2.INTER_LINEAR)
    while t > size:
        t //= 2
        img = cv2.resize(img, (t, t), interpolation=cv2.INTER_AREA)  # exact 2x2 mean, integer path
    return img


def _halved_cut(frame: np.ndarray, roi: Roi) -> np.ndarray:
    """``cv2.resize(cut(frame, roi), side / 2, INTER_AREA)`` for an even side, without the zeros.

    A large ROI of a near vehicle is often half outside the image: its zero-padded square costs a
    copy of mostly zeros and a 2x2 mean over them. Here only the part inside the image, widened to
    the 2x2 grid of the square (at most one zero row or column per side), is averaged and placed in
    a zero square of half the side: the same 2x2 means, pixel for pixel (tested).
    """
    h, w = frame.shape[:2]
    side = roi.side
    u0, u1 = max(0, -roi.x), min(side, w - roi.x)  # the image's columns, in square coordinates
    v0, v1 = max(0, -roi.y), min(side, h - roi.y)
    out = np.zeros((side // 2, side // 2) + frame.shape[2:], dtype=frame.dtype)
    if u1 <= u0 or v1 <= v0:
        return out
    eu0, eu1, ev0, ev1 = u0 - u0 % 2, u1 + u1 % 2, v0 - v0 % 2, v1 + v1 % 2  # on the 2x2 grid
    inside = frame[roi.y + v0 : roi.y + v1, roi.x + u0 : roi.x + u1]
    if (eu0, eu1, ev0, ev1) == (u0, u1, v0, v1):
        region = inside
    else:
        region = np.zeros((ev1 - ev0, eu1 - eu0) + frame.shape[2:], dtype=frame.dtype)
        region[v0 - ev0 : v1 - ev0, u0 - eu0 : u1 - eu0] = inside
    half = cv2.resize(region, ((eu1 - eu0) // 2, (ev1 - ev0) // 2), interpolation=cv2.INTER_AREA)
    out[ev0 // 2 : ev1 // 2, eu0 // 2 : eu1 // 2] = half.reshape((ev1 - ev0) // 2, (eu1 - eu0) // 2, *frame.shape[2:])
    return out


def crop(frame: np.ndarray, roi: Roi, size: int) -> np.ndarray:
    """The ROI of ``frame`` resized to ``size x size`` (same channels and dtype as the frame):
    ``resize_square(cut(frame, roi), size)``, the first 2x2 mean of a large padded ROI done on
    its part inside the image only."""
    h, w = frame.shape[:2]
    padded = roi.x < 0 or roi.y < 0 or roi.x + roi.side > w or roi.y + roi.side > h
    if padded and roi.side >= 4 * size and roi.side % 2 == 0:
        return resize_square(_halved_cut(frame, roi), size)
    return resize_square(cut(frame, roi), size)
