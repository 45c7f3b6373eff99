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

Memory (issue 12 item 3): ``crop`` returns exactly ``resize_square(cut(frame, roi), S)`` but never
builds the ROI's zero-padded square, nor the bilinear step's ``T x T`` output, when most of it is
outside the image. It carries the image part and its offset in the square through the steps: the
2x2 means average only that part (widened to the 2x2 grid), and the bilinear step is computed on
the window of its output that the part reaches (``lcprep.pipeline.bilinear``, a replica of
OpenCV's uint8 fixed-point arithmetic, checked against ``cv2.resize`` once per process); every
other output pixel is exactly 0. A square is built only where it holds at most ``PAD_FACTOR``
(4) times the image part plus ``S x S`` pixels (there cv2 on the square is faster), so a crop's
peak extra memory is a few times its image part plus the output, whatever the side, odd or even.
ROIs inside the image go straight to ``resize_square`` (cv2) as before. If the replica does not
reproduce this process's OpenCV, or the frame is not uint8 with 1 or 3 channels, the square is
built as before (bounded by ``extract.max_roi_side``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from lcprep.pipeline import bilinear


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


def window_rois(boxes: np.ndarray, scale: float, anchor: str = "vehicle") -> list[Roi]:
    """The ROI of each frame of a window of (N, 4) boxes. ``vehicle`` (the paper's): each frame's
    own ``square_roi``, so the vehicle stays centred. ``last``: the last frame's ROI for every
    frame, so the vehicle's drift across the window stays visible and flow between consecutive
    crops measures its own motion too."""
    if anchor == "vehicle":
        return square_rois(boxes, scale)
    if anchor == "last":
        b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
        return square_rois(b[-1:], scale) * len(b)
    raise ValueError(f"ROI anchor {anchor!r} is not vehicle or last")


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


def _halve(region: np.ndarray, v0: int, u0: int) -> tuple[np.ndarray, int, int]:
    """One exact 2x2 mean of a zero-padded square (even side) that is zero except ``region`` at
    rows ``v0..``, columns ``u0..``: only the region, widened to the 2x2 grid of the square (at
    most one zero row or column per side), is averaged. Returns the half-size region and its
    offset; the rest of the halved square is zero (every 2x2 block of zeros averages to 0)."""
    h, w = region.shape[:2]
    ev0, eu0 = v0 - v0 % 2, u0 - u0 % 2
    ev1, eu1 = v0 + h + (v0 + h) % 2, u0 + w + (u0 + w) % 2
    if (ev0, eu0, ev1, eu1) != (v0, u0, v0 + h, u0 + w):
        grid = np.zeros((ev1 - ev0, eu1 - eu0) + region.shape[2:], dtype=region.dtype)
        grid[v0 - ev0 : v0 - ev0 + h, u0 - eu0 : u0 - eu0 + w] = region
        region = grid
    half = cv2.resize(region, ((eu1 - eu0) // 2, (ev1 - ev0) // 2), interpolation=cv2.INTER_AREA)
    return half.reshape(((ev1 - ev0) // 2, (eu1 - eu0) // 2) + region.shape[2:]), ev0 // 2, eu0 // 2


def _place(region: np.ndarray, v0: int, u0: int, side: int) -> np.ndarray:
    """The ``side x side`` square that is ``region`` at rows ``v0..``, columns ``u0..``, else 0."""
    out = np.zeros((side, side) + region.shape[2:], dtype=region.dtype)
    out[v0 : v0 + region.shape[0], u0 : u0 + region.shape[1]] = region
    return out


# The zero-padded square (or the bilinear step's full output) is built only where it holds at
# most this many times the pixels of the image part plus S x S: there cv2 on the whole square is
# faster than the replica of lcprep.pipeline.bilinear on its non-zero window, and the memory is
# still proportional to the image part (docs/reliability.md, docs/performance.md).
PAD_FACTOR = 4


def crop(frame: np.ndarray, roi: Roi, size: int) -> np.ndarray:
    """The ROI of ``frame`` resized to ``size x size`` (same channels and dtype as the frame):
    byte for byte ``resize_square(cut(frame, roi), size)``, without building the ROI's full
    zero-padded square when most of it is outside the image.

    A padded ROI larger than ``size`` is kept as its part inside the image plus an offset in the
    square. Its first 2x2 means (``L >= 4S``, even) are taken on that part only (``_halve``);
    then, if the square is still more than ``PAD_FACTOR`` times the pixels it must hold, the
    bilinear step is computed on its non-zero window only (``bilinear.window``, a replica of
    OpenCV's arithmetic checked against ``cv2.resize`` once per process) and the last 2x2 means
    on the window too, and the window is placed in a zero ``size x size`` output. Otherwise the
    square is built and resized as usual. Peak extra memory: at most ``PAD_FACTOR`` times (image
    part + ``size**2``) pixels, plus about 4 x 32 int32 rows of the window; never the ROI's
    square. Where the replica does not reproduce this process's OpenCV (not seen: it would need
    a new OpenCV build's arithmetic) or for non-uint8 frames, the square is built (bounded by
    ``max_roi_side``)."""
    h, w = frame.shape[:2]
    side = roi.side
    fx0, fy0 = max(roi.x, 0), max(roi.y, 0)
    fx1, fy1 = min(roi.x + side, w), min(roi.y + side, h)
    inside = fx0 == roi.x and fy0 == roi.y and fx1 == roi.x + side and fy1 == roi.y + side
    if inside or side <= size:
        return resize_square(cut(frame, roi), size)
    img = frame[:, :, 0] if frame.ndim == 3 and frame.shape[2] == 1 else frame  # cv2 drops it too
    if fx1 <= fx0 or fy1 <= fy0:  # wholly outside: every step maps zeros to zeros
        return np.zeros((size, size) + img.shape[2:], dtype=frame.dtype)
    region, v0, u0 = img[fy0:fy1, fx0:fx1], fy0 - roi.y, fx0 - roi.x
    while side >= 4 * size and side % 2 == 0:
        region, v0, u0 = _halve(region, v0, u0)
        side //= 2
    t = box_side(side, size)
    held = region.shape[0] * region.shape[1] + size * size
    exact = frame.dtype == np.uint8 and (region.ndim == 2 or region.shape[2] == 3)
    # The replica covers a shrink by 1-2x (never OpenCV's special cases of exactly 2x).
    lanes = bilinear.calibrated() if exact and t < side < 2 * t else None
    if side * side <= PAD_FACTOR * held or (side != t and lanes is None):
        return resize_square(_place(region, v0, u0, side), size)
    if lanes is not None:
        res = bilinear.window(region, v0, u0, side, t, lanes)
        if res is None:
            return np.zeros((size, size) + img.shape[2:], dtype=frame.dtype)
        region, v0, u0 = res
    while t > size:
        region, v0, u0 = _halve(region, v0, u0)
        t //= 2
    return _place(region, v0, u0, size)
