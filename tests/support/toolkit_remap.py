"""The frame and lens of tests/lcprep/fixtures/toolkit-remap-*.png: the toolkit's undistortion of a
fixed frame, computed under OpenCV 4.14 (the toolkit's remap, float maps), so that a test under any
OpenCV can compare lcprep's pixels with the toolkit's.

Regenerate (needs an OpenCV 4.x, e.g. ``pip install --target DIR opencv-python-headless==4.14.0.94``):

    PYTHONPATH=DIR python -m tests.support.toolkit_remap
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lcprep.prevention.model import Intrinsics

W, H = 200, 120
# Strong barrel distortion: the kernels reach past the image near every border.
LENS = Intrinsics(W, H, 150.0, 0.0, 101.3, 150.0, 58.7, -0.45, 0.2, -0.03, 0.002, -0.001)
FIXTURES = Path(__file__).resolve().parents[1] / "lcprep" / "fixtures"


def frame() -> np.ndarray:
    """A 3-channel frame with edges, gradients and noise, made by numpy alone (no OpenCV)."""
    rng = np.random.default_rng(22)
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    base = 128 + 60 * np.sin(x / 7.0) * np.cos(y / 11.0)
    img = np.stack([base, base[::-1], 255 - base], axis=-1) + rng.normal(0, 12, (H, W, 3))
    img[(x.astype(int) // 25 + y.astype(int) // 20) % 2 == 0] += 40  # hard edges
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def fixture(kernel: str) -> Path:
    return FIXTURES / f"toolkit-remap-{kernel}.png"


def main() -> None:
    import cv2

    assert int(cv2.__version__.split(".")[0]) < 5, "the toolkit's remap is OpenCV 3.4-4.x's"
    k = LENS.camera_matrix
    mx, my = cv2.initUndistortRectifyMap(k, LENS.dist_coeffs, None, k, (W, H), cv2.CV_32FC1)
    for name, interp in (("cubic", cv2.INTER_CUBIC), ("linear", cv2.INTER_LINEAR)):
        ok, png = cv2.imencode(".png", cv2.remap(frame(), mx, my, interp), [cv2.IMWRITE_PNG_COMPRESSION, 9])
        assert ok
        fixture(name).write_bytes(png.tobytes())
        print(fixture(name), len(png), "bytes, OpenCV", cv2.__version__)


if __name__ == "__main__":
    main()
