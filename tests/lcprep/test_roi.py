"""ROI geometry and crops, pixel-exact on hand-made frames (lcprep.pipeline.roi)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lcprep.pipeline.roi import (
    Roi,
    box_side,
    crop,
    cut,
    resize_square,
    round_half_up,
    square_roi,
    square_rois,
)


def ramp(h: int = 60, w: int = 80) -> np.ndarray:
    """A frame whose every pixel is distinct (uint16 keeps them distinct), 3 channels."""
    v = np.arange(h * w, dtype=np.uint16).reshape(h, w) + 1  # never 0, so padding is visible
    return np.stack([v, v + 7, v + 13], axis=-1)


def test_square_around_box_same_centre_side_max_w_h():
    # Inclusive box: columns 10..19 (w=10), rows 20..29 (h=10), centre (15, 25).
    assert square_roi((10, 20, 19, 29), 1) == Roi(10, 20, 10)
    assert square_roi((10, 20, 19, 29), 2) == Roi(5, 15, 20)
    assert square_roi((10, 20, 19, 29), 3) == Roi(0, 10, 30)
    assert square_roi((10, 20, 19, 29), 4) == Roi(-5, 5, 40)


def test_wide_box_becomes_square_centred_vertically():
    # w = 20 (x 0..19), h = 6 (y 10..15, centre 13): side 20, top = 13 - 10 = 3.
    assert square_roi((0, 10, 19, 15), 1) == Roi(0, 3, 20)
    # tall box: w = 4 (x 8..11, centre 10), h = 12: side 12, left = 10 - 6 = 4.
    assert square_roi((8, 0, 11, 11), 1) == Roi(4, 0, 12)


def test_rounding_is_half_up_and_fractional_boxes():
    assert [round_half_up(v) for v in (0.5, 1.5, 2.5, -0.5, -1.5)] == [1, 2, 3, 0, -1]
    # w = 11 -> side 22 at x2: cx = 15.5, left = round(4.5) = 5 (half up, not banker's 4).
    assert square_roi((10, 10, 20, 20), 2) == Roi(5, 5, 22)
    # Interpolated box with fractional extremes: w = h = 10.5 -> side round(31.5) = 32 at x3.
    r = square_roi((10.25, 10.25, 19.75, 19.75), 3)
    assert r.side == 32 and r.x == round_half_up(15.5 - 16) == 0


def test_roi_box_is_inclusive_and_may_leave_the_image():
    assert Roi(-5, 5, 40).box == (-5, 5, 34, 44)


def test_bad_box_is_rejected():
    with pytest.raises(ValueError):
        square_roi((10, 10, 5, 20), 1)


def test_crop_inside_is_an_exact_copy_when_side_equals_size():
    f = ramp()
    out = crop(f, Roi(12, 7, 16), 16)
    np.testing.assert_array_equal(out, f[7:23, 12:28])


@pytest.mark.parametrize(
    "roi, valid",
    [
        # left border: columns -6..9, image columns 0..9 land at 6..15
        (Roi(-6, 10, 16), (slice(0, 16), slice(6, 16), slice(10, 26), slice(0, 10))),
        # top border: rows -4..11
        (Roi(20, -4, 16), (slice(4, 16), slice(0, 16), slice(0, 12), slice(20, 36))),
        # right border (W = 80): columns 70..85, image columns 70..79 -> 0..9
        (Roi(70, 20, 16), (slice(0, 16), slice(0, 10), slice(20, 36), slice(70, 80))),
        # bottom border (H = 60): rows 50..65
        (Roi(30, 50, 16), (slice(0, 10), slice(0, 16), slice(50, 60), slice(30, 46))),
        # top-left corner
        (Roi(-3, -5, 16), (slice(5, 16), slice(3, 16), slice(0, 11), slice(0, 13))),
    ],
)
def test_zero_padding_at_every_border(roi, valid):
    f = ramp()
    out = crop(f, roi, 16)
    oy, ox, fy, fx = valid
    expected = np.zeros((16, 16, 3), np.uint16)
    expected[oy, ox] = f[fy, fx]
    np.testing.assert_array_equal(out, expected)
    inside = (oy.stop - oy.start) * (ox.stop - ox.start)
    assert roi.padding_fraction(80, 60) == pytest.approx(1 - inside / 256)


def test_roi_entirely_outside_is_all_padding():
    f = ramp()
    out = cut(f, Roi(200, 200, 8))
    assert out.shape == (8, 8, 3) and not out.any()
    assert Roi(200, 200, 8).padding_fraction(80, 60) == 1.0


def test_shrinking_is_an_area_average():
    # 2x2 blocks of constant value: shrinking a 32 px square to 16 gives the block grid exactly.
    blocks = np.arange(30 * 40, dtype=np.uint8).reshape(30, 40)
    f = np.repeat(np.repeat(blocks, 2, axis=0), 2, axis=1)[..., None].repeat(3, axis=2)
    out = crop(f, Roi(8, 4, 32), 16)
    np.testing.assert_array_equal(out, blocks[2:18, 4:20, None].repeat(3, axis=2))


def test_shrinking_with_padding_averages_zeros_in():
    f = np.full((60, 80, 3), 200, np.uint8)
    out = crop(f, Roi(-16, 0, 32), 16)  # left half of the square is outside
    assert (out[:, :8] == 0).all() and (out[:, 8:] == 200).all()


def test_enlarging_keeps_a_constant_region_constant_and_the_size():
    f = np.full((60, 80, 3), 77, np.uint8)
    out = crop(f, Roi(10, 10, 8), 112)
    assert out.shape == (112, 112, 3) and (out == 77).all()


def test_crop_is_centred_on_the_vehicle():
    # A single bright vehicle box: its crop at every scale has the vehicle in the middle.
    f = np.zeros((600, 1920, 3), np.uint8)
    f[300:340, 900:960] = 255  # box x 900..959, y 300..339
    for k in (1, 2, 3, 4):
        r = square_roi((900, 300, 959, 339), k)
        out = crop(f, r, 112)
        ys, xs = np.nonzero(out[..., 0] > 127)
        assert abs((xs.min() + xs.max()) / 2 - 55.5) <= 1
        assert abs((ys.min() + ys.max()) / 2 - 55.5) <= 1


def test_power_of_two_shrinks_are_exact_area_averages():
    # 64 -> 16 takes the 2x2-mean-first path twice; 4x4 blocks of constant value come out exactly,
    # and equal to what plain INTER_AREA gives.
    blocks = np.arange(16 * 16 * 3, dtype=np.uint8).reshape(16, 16, 3)
    square = np.repeat(np.repeat(blocks, 4, axis=0), 4, axis=1)
    out = resize_square(square, 16)
    np.testing.assert_array_equal(out, blocks)
    np.testing.assert_array_equal(out, cv2.resize(square, (16, 16), interpolation=cv2.INTER_AREA))


@pytest.mark.parametrize("side", [17, 31, 33, 48, 63, 67, 100, 130])
def test_any_shrink_keeps_a_constant_square_constant(side):
    out = resize_square(np.full((side, side, 3), 77, np.uint8), 16)
    assert out.shape == (16, 16, 3) and out.dtype == np.uint8 and (out == 77).all()


def test_box_side_is_the_largest_power_of_two_multiple_not_above_the_side():
    assert [box_side(v, 112) for v in (113, 223, 224, 447, 448, 895, 896)] == [224, 224, 224, 224, 448, 448, 896]


@pytest.mark.parametrize("side", [150, 270, 333, 500, 661])
def test_shrink_stays_close_to_inter_area_on_a_smooth_image(side):
    # A smooth colour pattern (no detail finer than the output pixel): the cheap resize is an area
    # average too, so it differs from cv2.INTER_AREA by rounding only.
    y, x = np.mgrid[0:side, 0:side].astype(np.float32) / side
    img = np.stack([128 + 100 * np.sin(6 * x + 2 * y), 128 + 100 * np.cos(5 * y), 255 * x * y], axis=-1)
    img = img.astype(np.uint8)
    ref = cv2.resize(img, (32, 32), interpolation=cv2.INTER_AREA).astype(int)
    out = resize_square(img, 32).astype(int)
    assert np.abs(out - ref).max() <= 2


def test_vectorised_rois_equal_the_scalar_rule_including_half_pixel_ties():
    rng = np.random.default_rng(3)
    x0 = rng.integers(-50, 1900, 400).astype(np.float32)
    y0 = rng.integers(-50, 580, 400).astype(np.float32)
    boxes = np.stack([x0, y0, x0 + rng.integers(0, 300, 400), y0 + rng.integers(0, 200, 400)], axis=1)
    boxes[:200] += rng.choice([0.0, 0.25, 0.5, 0.75], (200, 4)).astype(np.float32)  # interpolated boxes
    boxes = np.concatenate([boxes, [[10, 10, 20, 20], [10.25, 10.25, 19.75, 19.75]]]).astype(np.float32)
    for k in (1, 2, 3, 4, 1.5):
        assert square_rois(boxes, k) == [square_roi(b, k) for b in boxes]
    with pytest.raises(ValueError):
        square_rois(np.array([[0, 0, 9, 9], [10, 10, 5, 20]], np.float32), 1)


@pytest.mark.parametrize("channels", [(3,), ()])
def test_large_padded_rois_equal_the_zero_padded_square_resized_pixel_for_pixel(channels):
    """crop() halves a large ROI's in-image part only: it must equal resizing the whole zero-padded
    square, at every border, for even and odd offsets, partly and wholly outside the image."""
    rng = np.random.default_rng(7)
    frame = rng.integers(0, 256, (60, 90) + channels, dtype=np.uint8)
    size = 8
    rois = [Roi(x, y, side) for side in (32, 34, 40, 64, 66, 130) for x in (-41, -20, -7, -1, 0, 3, 50, 61, 75)
            for y in (-33, -8, -1, 0, 1, 30, 41, 59)]
    rois += [Roi(-200, 0, 64), Roi(0, 100, 64), Roi(95, -70, 64)]  # wholly outside
    for roi in rois:
        want = resize_square(cut(frame, roi), size)
        got = crop(frame, roi, size)
        assert got.shape == want.shape and got.dtype == want.dtype
        np.testing.assert_array_equal(got, want, err_msg=str(roi))
