"""Optical flow -> colour image, on a FIXED magnitude scale so frames and samples compare.

Hue is the direction of motion (OpenCV convention: angle of (dx, dy) with y pointing down, so
rightward motion is red, downward yellow-green, leftward cyan, upward violet), brightness is the
magnitude, and full brightness is reached at ``max_magnitude`` pixels per frame. A per-frame
normalisation would make a still background look as busy as a fast pass, which is exactly what a
person inspecting a dataset must be able to tell apart.
"""

from __future__ import annotations

import cv2
import numpy as np

# Pixels per frame at the stored crop size that saturate the colour. Typical context motion in a
# 112 px ROI at 10 Hz is a few pixels; 8 keeps those visible and leaves headroom before saturation.
DEFAULT_MAX_MAGNITUDE = 8.0


def flow_to_rgb(flow: np.ndarray, max_magnitude: float = DEFAULT_MAX_MAGNITUDE) -> np.ndarray:
    """(H, W, 2) flow in pixels (x, y) -> (H, W, 3) uint8 RGB; zero motion is black."""
    flow = np.asarray(flow, dtype=np.float32)
    if flow.ndim != 3 or flow.shape[2] != 2:
        raise ValueError(f"flow must be (H, W, 2), got shape {flow.shape}")
    if not max_magnitude > 0:
        raise ValueError(f"max_magnitude must be > 0, got {max_magnitude}")
    mag, ang = cv2.cartToPolar(flow[..., 0], flow[..., 1])  # ang in radians, 0..2pi
    hsv = np.empty(flow.shape[:2] + (3,), dtype=np.uint8)
    # OpenCV's 8-bit hue runs 0..179; 180 would wrap to red anyway, so fold it explicitly.
    hsv[..., 0] = np.rint(ang * (90.0 / np.pi)).astype(np.int32) % 180
    hsv[..., 1] = 255
    hsv[..., 2] = np.clip(np.rint(mag * (255.0 / max_magnitude)), 0, 255).astype(np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


def flow_stack_to_rgb(
    flow: np.ndarray, max_magnitude: float = DEFAULT_MAX_MAGNITUDE
) -> np.ndarray:
    """(N, H, W, 2) flow fields -> (N, H, W, 3) uint8 RGB, all on the same scale."""
    flow = np.asarray(flow, dtype=np.float32)
    if flow.ndim != 4:
        raise ValueError(f"flow stack must be (N, H, W, 2), got shape {flow.shape}")
    out = np.empty(flow.shape[:3] + (3,), dtype=np.uint8)
    for i in range(flow.shape[0]):
        out[i] = flow_to_rgb(flow[i], max_magnitude)
    return out


def colour_wheel(size: int = 64, max_magnitude: float = DEFAULT_MAX_MAGNITUDE) -> np.ndarray:
    """Legend: the colour of every flow vector up to ``max_magnitude`` (centre = no motion)."""
    c = (size - 1) / 2.0
    ys, xs = np.mgrid[0:size, 0:size].astype(np.float32)
    flow = np.stack([(xs - c) / c * max_magnitude, (ys - c) / c * max_magnitude], axis=-1)
    return flow_to_rgb(flow, max_magnitude)
