"""The target's box drawn into its crops (``lcprep build --mark-target``; Liang, Wang & Bhalerao,
ECCV-W 2022, "RGB+BB": the target vehicle's bounding box drawn into each frame).

What is drawn, exactly (also in docs/dataset-format.md):

* The vehicle box ``(x0, y0, x1, y1)`` of the frame (inclusive pixels, continuous extent
  ``[x0, x1 + 1) x [y0, y1 + 1)``, as in lcprep.pipeline.roi) is mapped into the ``S x S`` crop of
  its ROI ``(X, Y, L)`` by ``u = (x - X) * S / L``. Its rectangle in the crop is the inclusive pixel
  box ``c0 = round(u(x0))``, ``c1 = max(c0, round(u(x1 + 1)) - 1)``, rows likewise (``round`` is
  half-up, as for ROIs), so its edges are the crop's pixel edges nearest the box's.
* The outline is every pixel of that rectangle within ``t = max(1, round(S / 56))`` pixels of its
  border (2 px at S = 112), drawn inside the rectangle so no context around the vehicle is
  covered; pixels outside the crop are not drawn (a box that leaves a fixed ROI, ``--roi-anchor
  last``, keeps the sides that are inside).
* Colour: pure green, RGB ``(0, 255, 0)``, written over the pixels (no blending).

Only the RGB frames are marked. Flow is computed from the unmarked crops: the box is a label
already known exactly, and painted edges that move with the vehicle would add flow of their own.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lcprep.pipeline.roi import Roi, round_half_up

MARK_RGB = (0, 255, 0)


def mark_thickness(size: int) -> int:
    """Outline thickness in pixels of an ``size x size`` crop."""
    return max(1, round_half_up(size / 56.0))


def mark_rect(box: Sequence[float] | np.ndarray, roi: Roi, size: int) -> tuple[int, int, int, int]:
    """The box's rectangle in the crop: inclusive ``(c0, r0, c1, r1)``, possibly past its edges."""
    x0, y0, x1, y1 = (float(v) for v in box)
    f = size / float(roi.side)
    c0 = round_half_up((x0 - roi.x) * f)
    r0 = round_half_up((y0 - roi.y) * f)
    c1 = max(c0, round_half_up((x1 + 1.0 - roi.x) * f) - 1)
    r1 = max(r0, round_half_up((y1 + 1.0 - roi.y) * f) - 1)
    return c0, r0, c1, r1


def outline_mask(rect: tuple[int, int, int, int], size: int, thickness: int) -> np.ndarray:
    """(size, size) bool: the pixels of ``rect``'s outline inside the crop."""
    c0, r0, c1, r1 = rect
    mask = np.zeros((size, size), dtype=bool)
    inner = np.zeros((size, size), dtype=bool)

    def fill(m: np.ndarray, a0: int, b0: int, a1: int, b1: int) -> None:  # rows a, columns b, inclusive
        ra, rb = max(a0, 0), min(a1, size - 1)
        ca, cb = max(b0, 0), min(b1, size - 1)
        if ra <= rb and ca <= cb:
            m[ra : rb + 1, ca : cb + 1] = True

    fill(mask, r0, c0, r1, c1)
    fill(inner, r0 + thickness, c0 + thickness, r1 - thickness, c1 - thickness)
    return mask & ~inner


def mark_rects(boxes: np.ndarray, rois: Sequence[Roi], size: int) -> list[tuple[int, int, int, int]]:
    """``mark_rect`` of every frame of a window."""
    return [mark_rect(b, r, size) for b, r in zip(np.asarray(boxes, dtype=np.float64), rois, strict=True)]


def draw_marks(rgb: np.ndarray, rects: Sequence[tuple[int, int, int, int]]) -> np.ndarray:
    """A copy of the (N, S, S, 3) RGB clip with each frame's rectangle outlined in ``MARK_RGB``."""
    n, size = rgb.shape[:2]
    t = mark_thickness(size)
    out = np.array(rgb, copy=True)
    for i, rect in enumerate(rects):
        out[i][outline_mask(rect, size, t)] = MARK_RGB
    return out


def mark_record(rects: Sequence[tuple[int, int, int, int]], size: int) -> dict:
    """What the sample json says about the mark (``mark``; schemas/sample.schema.json)."""
    return {"rgb": list(MARK_RGB), "thickness": mark_thickness(size), "rects": [list(r) for r in rects]}
