"""Lens correction of only the pixels the crops read (lcprep.prevention.undistort.region_undistorter):
the same bytes as the toolkit's whole-frame remap on every pixel of the regions, and the same crops
and flow out of the extractor."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lcprep.config import BuildConfig
from lcprep.pipeline.extract import extract
from lcprep.prevention.undistort import (
    INTERPOLATIONS,
    _maps,
    disjoint_rects,
    region_undistorter,
    remap_family,
    undistorter,
)
from tests.lcprep.test_extract import BOUND, FLOW, S, make_frames, window
from tests.support import toolkit_remap
from tests.support.toolkit_remap import LENS, H, W  # strong barrel: the kernels reach past every border


def _mask(rects, w=W, h=H) -> np.ndarray:
    m = np.zeros((h, w), np.int32)
    for x0, y0, x1, y1 in rects:
        m[y0:y1, x0:x1] += 1
    return m


def test_disjoint_rects_cover_the_union_once():
    rng = np.random.default_rng(0)
    for _ in range(200):
        rects = []
        for _ in range(int(rng.integers(0, 9))):
            x0, y0 = int(rng.integers(0, W)), int(rng.integers(0, H))
            rects.append((x0, y0, int(rng.integers(x0, W + 1)), int(rng.integers(y0, H + 1))))
        got = disjoint_rects(rects)
        assert _mask(got).max() <= 1
        np.testing.assert_array_equal(_mask(got) > 0, _mask(rects) > 0)
        assert disjoint_rects(rects[::-1]) == got  # deterministic, whatever the order
    # A stack of equal spans stays one rectangle.
    assert disjoint_rects([(10, 0, 50, 30), (10, 30, 50, 60), (20, 10, 40, 50)]) == [(10, 0, 50, 60)]


def _full(img: np.ndarray, interp: str) -> np.ndarray:
    if interp == "cubic":
        return undistorter(LENS, W, H)(img)  # the toolkit's whole-frame call
    return cv2.remap(img, *_maps(LENS, W, H), INTERPOLATIONS[interp])


@pytest.mark.parametrize("interp", ["cubic", "linear"])
@pytest.mark.parametrize("channels", [3, 1])
def test_regions_are_byte_identical_to_the_whole_frame_remap(channels, interp):
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (H, W, channels) if channels == 3 else (H, W), dtype=np.uint8)
    full = _full(img, interp)
    fix = region_undistorter(LENS, W, H, interp)
    # Corners, edges, single pixels and rows, overlapping boxes, and random ones.
    cases = [[(0, 0, 1, 1)], [(W - 1, H - 1, W, H)], [(0, 0, W, 1), (0, H - 1, W, H)], [(0, 0, 3, H)],
             [(5, 5, 60, 40), (30, 20, 90, 110), (150, 0, W, 50)]]
    for _ in range(40):
        x0, y0 = int(rng.integers(0, W - 1)), int(rng.integers(0, H - 1))
        cases.append([(x0, y0, int(rng.integers(x0 + 1, W + 1)), int(rng.integers(y0 + 1, H + 1)))])
    for rects in cases:
        out = fix(img, rects)
        assert out.shape == full.shape and out.dtype == full.dtype
        inside = _mask(rects) > 0
        np.testing.assert_array_equal(out[inside], full[inside])
    # Regions covering most of the frame: the whole frame is remapped, the same bytes everywhere.
    np.testing.assert_array_equal(fix(img, [(0, 0, W, H - 2)]), full)


@pytest.mark.parametrize("interp", ["linear", "cubic"])
def test_extract_with_region_undistortion_equals_undistorted_frames(interp):
    frames = make_frames(30, H, W)
    # Track 1 inside the image, track 2 at the right border (its ROIs leave the image at x3).
    windows = [window(1, last, 6, tte=t) for last in range(8, 28, 4) for t in (0, 10)] + [window(2, 20, 6)]
    want = list(extract(((i, _full(f, interp)) for i, f in enumerate(frames)), windows, (1, 3), S, FLOW, BOUND))
    got = list(extract(enumerate(frames), windows, (1, 3), S, FLOW, BOUND,
                       undistort=region_undistorter(LENS, W, H, interp)))
    assert len(got) == len(want) == 2 * len(windows)
    for a, b in zip(got, want, strict=True):
        assert (a.window.key, a.scale) == (b.window.key, b.scale)
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.flow_codes, b.flow_codes)
    plain = list(extract(enumerate(frames), windows, (1,), S, FLOW, BOUND))
    assert not np.array_equal(plain[0].rgb, want[0].rgb)  # the lens does move these pixels


@pytest.mark.parametrize("fixed_point", [False, True])
@pytest.mark.parametrize("kernel", [cv2.INTER_CUBIC, cv2.INTER_LINEAR])
def test_remap_of_a_map_window_is_that_window_of_the_full_remap(kernel, fixed_point):
    # The premise, on this process's OpenCV: cv2.remap's output pixel depends on its map entry only.
    rng = np.random.default_rng(2)
    img = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    m1, m2 = cv2.initUndistortRectifyMap(LENS.camera_matrix, LENS.dist_coeffs, None, LENS.camera_matrix, (W, H),
                                         cv2.CV_32FC1)
    if fixed_point:
        m1, m2 = cv2.convertMaps(m1, m2, cv2.CV_16SC2)
    full = cv2.remap(img, m1, m2, kernel)
    for y0, y1, x0, x1 in [(0, 7, 0, 9), (50, 51, 3, 199), (113, 120, 190, 200), (0, H, 17, 18)]:
        sub = cv2.remap(img, m1[y0:y1, x0:x1], m2[y0:y1, x0:x1], kernel)
        np.testing.assert_array_equal(sub, full[y0:y1, x0:x1])


def _toolkit(kernel: str) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(toolkit_remap.fixture(kernel).read_bytes(), np.uint8), cv2.IMREAD_UNCHANGED)


def test_the_default_kernel_gives_the_same_pixels_on_every_opencv():
    # The fixture is OpenCV 4.14's remap with float maps (the toolkit's call, bilinear): lcprep's
    # fixed-point maps give exactly those bytes on this OpenCV too, 5.x included, where float maps
    # do not. So a linear build's bytes do not depend on the day OpenCV was installed.
    assert BuildConfig().undistort_interp == "linear"
    frame = toolkit_remap.frame()
    got = region_undistorter(toolkit_remap.LENS, toolkit_remap.W, toolkit_remap.H)(frame, [(0, 0, W, H)])
    np.testing.assert_array_equal(got, _toolkit("linear"))


def test_cubic_gives_the_toolkits_pixels():
    # The toolkit's own pixels (OpenCV 4.14, float maps, cubic), checked in as a PNG: exactly those
    # under OpenCV 3.4-4.x; under 5.x, whose cubic remap changed, one grey level on a few values.
    frame = toolkit_remap.frame()
    want = _toolkit("cubic").astype(np.int16)
    for got in (undistorter(toolkit_remap.LENS, W, H)(frame),
                region_undistorter(toolkit_remap.LENS, W, H, "cubic")(frame, [(0, 0, W, H)])):
        d = np.abs(got.astype(np.int16) - want)
        if remap_family(cv2.__version__) == "3.4-4.x":
            assert not d.any()
        else:
            assert d.max() <= 1 and (d > 0).mean() < 0.002, (d.max(), (d > 0).mean())
