"""Crops of mostly-outside ROIs without their zero-padded square (issue 12 item 3).

``crop`` must stay byte for byte ``resize_square(cut(frame, roi), size)`` (the documented crop),
for odd and even sides, at every border and corner, 1 and 3 channels; and its peak memory must
follow the image part the ROI covers, not the ROI's side squared. ``bilinear.window`` (the replica
of OpenCV's uint8 INTER_LINEAR on a window) is checked against ``cv2.resize`` directly too.
"""

from __future__ import annotations

import os
import tracemalloc

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lcprep.pipeline import bilinear
from lcprep.pipeline import roi as roi_mod
from lcprep.pipeline.roi import Roi, crop, cut, resize_square

EXAMPLES = int(os.environ.get("LCPREP_FUZZ_EXAMPLES", "60"))


def reference(frame: np.ndarray, roi: Roi, size: int) -> np.ndarray:
    return resize_square(cut(frame, roi), size)


def assert_same(frame: np.ndarray, roi: Roi, size: int) -> None:
    want, got = reference(frame, roi, size), crop(frame, roi, size)
    assert got.shape == want.shape and got.dtype == want.dtype, (roi, size, got.shape, want.shape)
    np.testing.assert_array_equal(got, want, err_msg=f"{roi} size {size} frame {frame.shape}")


@pytest.fixture
def windows(monkeypatch):
    """Counts the crops that went through the replica (so a sweep cannot pass by never using it)."""
    calls = []
    real = bilinear.window

    def spy(*args, **kwargs):
        calls.append(args[3:5])
        return real(*args, **kwargs)

    bilinear.calibrated()  # the probes call window too: not counted
    monkeypatch.setattr(bilinear, "window", spy)
    return calls


def mostly_outside(rng: np.random.Generator, w: int, h: int, side: int, where: str) -> Roi:
    """An ROI of ``side`` overlapping the image by 1 to 40 pixels past the border(s) named in
    ``where`` (l, r, t, b, or a corner: lt, rb, ...), anywhere along the other axis."""
    o = int(rng.integers(1, 41))
    x, y = int(rng.integers(-side + 1, w)), int(rng.integers(-side + 1, h))
    x = o - side if "l" in where else w - o if "r" in where else x
    y = o - side if "t" in where else h - o if "b" in where else y
    return Roi(x, y, side)


@pytest.mark.parametrize("channels", [(3,), (), (1,)])
def test_mostly_outside_rois_equal_the_padded_square_resized_byte_for_byte(channels, windows):
    rng = np.random.default_rng(11)
    frame = rng.integers(0, 256, (150, 260) + channels, dtype=np.uint8)
    h, w = frame.shape[:2]
    n = 0
    for size in (56, 112, 23):
        for side in (size + 1, 3 * size - 1, 4 * size + 1, 5 * size, 7 * size + 3, 9 * size + 1, 1000, 1999):
            for where in ("l", "r", "t", "b", "lt", "rt", "lb", "rb"):
                for _ in range(2):
                    assert_same(frame, mostly_outside(rng, w, h, side, where), size)
                    n += 1
    assert n == 3 * 8 * 8 * 2
    assert len(windows) > n // 2, "most of these crops must go through the window replica"
    assert any(side % 2 for side, _ in windows) and any(side % 2 == 0 for side, _ in windows)


def test_seeded_random_sweep_of_padded_rois(windows):
    rng = np.random.default_rng(2026)
    for i in range(400):
        h, w = int(rng.integers(16, 220)), int(rng.integers(16, 330))
        channels = [(3,), (), (1,)][i % 3]
        frame = rng.integers(0, 256, (h, w) + channels, dtype=np.uint8)
        size = int(rng.choice([8, 23, 32, 56, 112]))
        side = int(rng.integers(size + 1, max(size + 2, 4 * max(h, w) + 1)))
        roi = Roi(int(rng.integers(-side - 3, w + 3)), int(rng.integers(-side - 3, h + 3)), side)
        assert_same(frame, roi, size)
    assert len(windows) > 100


@settings(max_examples=EXAMPLES, deadline=None, derandomize=EXAMPLES <= 60,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_any_roi_crop_equals_the_documented_definition(data):
    h, w = data.draw(st.integers(8, 90)), data.draw(st.integers(8, 120))
    channels = data.draw(st.sampled_from([(3,), (), (1,)]))
    seed = data.draw(st.integers(0, 2**32 - 1))
    frame = np.random.default_rng(seed).integers(0, 256, (h, w) + channels, dtype=np.uint8)
    size = data.draw(st.sampled_from([4, 7, 8, 16, 23, 56]))
    side = data.draw(st.integers(1, 4 * max(h, w) + 8))
    roi = Roi(data.draw(st.integers(-side - 2, w + 2)), data.draw(st.integers(-side - 2, h + 2)), side)
    assert_same(frame, roi, size)


def test_large_odd_and_even_rois_on_a_full_size_frame(windows):
    """The sides the 4x bound allows on a 1920x600 video, at 112 px, partly and wholly outside."""
    rng = np.random.default_rng(5)
    frame = rng.integers(0, 256, (600, 1920, 3), dtype=np.uint8)
    for roi in (Roi(1500, -1000, 2001), Roi(-1200, 100, 1601), Roi(1900, 590, 3583), Roi(-1000, -2500, 3000),
                Roi(2000, 0, 901), Roi(-500, 550, 1001)):
        assert_same(frame, roi, 112)
    assert len(windows) >= 4  # (the 7679/7680 bound itself: test_peak_memory_...)


def test_fully_inside_rois_stay_on_the_cv2_path(windows):
    frame = np.random.default_rng(1).integers(0, 256, (300, 400, 3), dtype=np.uint8)
    for roi in (Roi(0, 0, 300), Roi(50, 10, 251), Roi(100, 100, 113)):
        assert_same(frame, roi, 112)
    assert windows == []


def test_without_a_calibrated_replica_the_square_is_built_and_bytes_are_unchanged(monkeypatch, windows):
    monkeypatch.setattr(bilinear, "calibrated", lambda: None)
    frame = np.random.default_rng(3).integers(0, 256, (120, 200, 3), dtype=np.uint8)
    for roi in (Roi(-900, -300, 1001), Roi(150, 100, 999), Roi(-400, 0, 448)):
        assert_same(frame, roi, 56)
    assert windows == []


def test_peak_memory_follows_the_image_part_not_the_roi_side():
    """A 7679 px ROI (odd: no 2x2 mean first) over a 679 x 600 corner of a 1920x600 frame: today's
    square would be 7679**2 * 3 = 177 MB; the crop may use a few times the 1.2 MB image part."""
    assert bilinear.calibrated() is not None, "the replica does not match this OpenCV: crop builds squares"
    frame = np.random.default_rng(0).integers(0, 256, (600, 1920, 3), dtype=np.uint8)
    part = 679 * 600 * 3
    for roi in (Roi(-7000, -3000, 7679), Roi(-7000, -3000, 7680), Roi(1241, 599 - 7678, 7679)):
        want = reference(frame, roi, 112)
        tracemalloc.start()
        got = crop(frame, roi, 112)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        np.testing.assert_array_equal(got, want)
        assert peak < 3 * part, f"{roi}: peak {peak / 1e6:.1f} MB for a {part / 1e6:.1f} MB image part"


@pytest.mark.parametrize("channels", [(3,), ()])
def test_the_window_replica_equals_cv2_resize_on_large_sparse_squares(channels):
    rng = np.random.default_rng(9)
    lanes = bilinear.calibrated()
    assert lanes is not None
    for src, dst in ((2001, 1792), (1601, 896), (449, 448), (225, 224), (999, 896), (3583, 1792), (155, 112)):
        for _ in range(3):
            v0, u0 = int(rng.integers(0, src - 2)), int(rng.integers(0, src - 2))
            v1, u1 = (int(rng.integers(v0 + 1, min(src, v0 + 700) + 1)),
                      int(rng.integers(u0 + 1, min(src, u0 + 900) + 1)))
            region = rng.integers(0, 256, (v1 - v0, u1 - u0) + channels, dtype=np.uint8)
            square = np.zeros((src, src) + channels, np.uint8)
            square[v0:v1, u0:u1] = region
            want = cv2.resize(square, (dst, dst), interpolation=cv2.INTER_LINEAR)
            got = np.zeros_like(want)
            res = bilinear.window(region, v0, u0, src, dst, lanes)
            if res is not None:
                vals, r0, c0 = res
                got[r0 : r0 + vals.shape[0], c0 : c0 + vals.shape[1]] = vals
            np.testing.assert_array_equal(got, want, err_msg=f"{src}->{dst} region {(v0, v1, u0, u1)}")


def _documented(square: np.ndarray, dst: int, lanes: tuple[int, int]) -> np.ndarray:
    """The module docstring's arithmetic on the whole square, element by element in int64."""
    src = square.shape[0]
    px = square.reshape(src, src, -1).astype(np.int64)
    ch = px.shape[2]
    cols, rows = bilinear.column_taps(src, dst), bilinear.row_taps(src, dst)
    hz = px[:, cols.i0] * cols.w0[None, :, None] + px[:, cols.i1] * cols.w1[None, :, None]
    s0, s1 = hz[rows.i0], hz[rows.i1]
    b0, b1 = rows.w0[:, None, None].astype(np.int64), rows.w1[:, None, None].astype(np.int64)
    vec = ((((s0 >> 4) * b0) >> 16) + (((s1 >> 4) * b1) >> 16) + 2) >> 2
    sca = (s0 * b0 + s1 * b1 + (1 << 21)) >> 22
    elem = (np.arange(dst)[:, None] * ch + np.arange(ch)[None, :])[None]
    out = np.where(elem < bilinear.vector_elements(dst * ch, lanes), vec, sca)
    return np.clip(out, 0, 255).astype(np.uint8).reshape((dst, dst) + square.shape[2:])


@pytest.mark.parametrize("lanes", bilinear.LANE_CANDIDATES)
def test_every_lane_hypothesis_computes_the_documented_arithmetic(lanes):
    """The branches this machine's OpenCV does not select (a scalar tail after 16/32/64-element
    vectors, or no SIMD) still compute what the docstring says, on the window only."""
    rng = np.random.default_rng(4)
    for src, dst, channels in ((151, 100, (3,)), (77, 45, ()), (120, 101, (3,)), (90, 50, ())):
        square = np.zeros((src, src) + channels, np.uint8)
        v0, v1, u0, u1 = 7, src - 20, 30, src - 3
        square[v0:v1, u0:u1] = rng.integers(0, 256, (v1 - v0, u1 - u0) + channels, dtype=np.uint8)
        want = _documented(square, dst, lanes)
        vals, r0, c0 = bilinear.window(square[v0:v1, u0:u1], v0, u0, src, dst, lanes)
        got = np.zeros_like(want)
        got[r0 : r0 + vals.shape[0], c0 : c0 + vals.shape[1]] = vals
        np.testing.assert_array_equal(got, want, err_msg=f"{lanes} {src}->{dst}")


def test_vector_elements_follow_opencvs_loops():
    assert [bilinear.vector_elements(n, (16, 8)) for n in (40, 41, 48, 57, 63, 64)] == [32, 40, 48, 56, 56, 64]
    assert [bilinear.vector_elements(n, (32, 16)) for n in (40, 49, 64)] == [32, 48, 64]
    assert bilinear.vector_elements(41, (1, 0)) == 41 and bilinear.vector_elements(41, (0, 0)) == 0


def test_the_calibration_rejects_a_replica_that_is_off_anywhere(monkeypatch):
    real = bilinear.window

    def off_by_one(*args, **kwargs):
        res = real(*args, **kwargs)
        if res is not None and res[0].size:
            res[0].reshape(-1)[-1] ^= 1
        return res

    monkeypatch.setattr(bilinear, "window", off_by_one)
    assert not any(bilinear._agrees(lanes, np.random.default_rng(12)) for lanes in bilinear.LANE_CANDIDATES)


def test_the_place_and_halve_helpers_keep_offsets_on_the_2x2_grid():
    square = np.zeros((12, 12), np.uint8)
    square[3:8, 5:12] = np.arange(35, dtype=np.uint8).reshape(5, 7) + 1
    half, v0, u0 = roi_mod._halve(square[3:8, 5:12], 3, 5)
    np.testing.assert_array_equal(roi_mod._place(half, v0, u0, 6),
                                  cv2.resize(square, (6, 6), interpolation=cv2.INTER_AREA))


def test_extracted_clips_of_mostly_outside_rois_equal_those_of_the_definition(monkeypatch, windows):
    """The extractor end to end (RGB crops, their grey versions and the Farneback flow between
    them): vehicles at the borders of a 24 px high video at x3 (odd sides) and x4 (even) give
    the same clips as with the crop written as its definition."""
    from lcprep.config import FlowConfig
    from lcprep.pipeline import extract as extract_mod
    from lcprep.pipeline.flow import flow_function
    from lcprep.pipeline.windows import Window, sample_key

    rng = np.random.default_rng(8)
    base = cv2.resize(rng.integers(0, 255, (6, 60, 3), dtype=np.uint8), (240, 24))
    frames = [np.ascontiguousarray(base[:, i : i + 160]) for i in range(12)]

    def track(tid: int, x0: float, dx: float) -> Window:
        boxes = np.array([[x0 + dx * f, 4 + 0.25 * f, x0 + dx * f + 30, 19 + 0.25 * f] for f in range(2, 10)])
        return Window(key=sample_key(1, 1, tid, None, 9), drive="r1d1", track_id=tid, category=3, label=0, tte=0,
                      first=2, last=9, boxes=boxes, interpolated=(), split="train")

    wins = [track(1, 0.0, 0.5), track(2, 129.0, -0.25)]  # at the left and the right border
    flow = flow_function(FlowConfig())

    def clips() -> list:
        out = list(extract_mod.extract(enumerate(frames), wins, (3, 4), 8, flow, 4.0))
        assert len(out) == 4 and all(isinstance(o, extract_mod.Extracted) for o in out)
        return sorted(out, key=lambda o: (o.window.track_id, o.scale))

    got = clips()
    assert len(windows) == 2 * 2 * 8  # every crop of these clips went through the window replica
    monkeypatch.setattr(extract_mod, "crop", reference)
    for a, b in zip(got, clips(), strict=True):
        assert a.rois == b.rois
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.flow_codes, b.flow_codes)
