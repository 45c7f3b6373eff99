"""The one-pass extractor on hand-made frames and windows (lcprep.pipeline.extract)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lcprep.config import FlowConfig
from lcprep.pipeline.extract import Extracted, ExtractStats, Failed, extract
from lcprep.pipeline.flow import flow_function, quantise
from lcprep.pipeline.roi import crop, square_roi
from lcprep.pipeline.windows import Window, sample_key

S = 32
BOUND = 4.0
FLOW = flow_function(FlowConfig())


def make_frames(n: int, h: int = 120, w: int = 200, seed: int = 0) -> list[np.ndarray]:
    """A textured scene drifting right 1 px per frame, BGR."""
    rng = np.random.default_rng(seed)
    base = cv2.resize(rng.integers(0, 255, (h // 4, (w + n) // 4, 3), dtype=np.uint8), ((w + n), h))
    return [np.ascontiguousarray(base[:, n - i : n - i + w]) for i in range(n)]


def box_at(track: int, f: int) -> np.ndarray:
    # Vehicle 20x14 px drifting diagonally; track 2 sits at the right border (padding).
    if track == 1:
        return np.array([40 + f * 0.5, 30 + f * 0.25, 59 + f * 0.5, 43 + f * 0.25], np.float32)
    return np.array([180, 50, 199, 69], np.float32)


def window(track: int, last: int, horizon: int, tte: int = 0, label: int = 0) -> Window:
    first = last - horizon + 1
    boxes = np.stack([box_at(track, f) for f in range(first, last + 1)])
    return Window(
        key=sample_key(1, 1, track, None, last),
        drive="r1d1",
        track_id=track,
        category=3,
        label=label,
        tte=tte,
        first=first,
        last=last,
        boxes=boxes,
        interpolated=(),
        split="train",
    )


def reference(frames: list[np.ndarray], w: Window, scale: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-window recomputation, the naive way: crop every frame, flow every pair."""
    bgr = [crop(frames[f], square_roi(w.boxes[i], scale), S) for i, f in enumerate(w.frames)]
    grey = [cv2.cvtColor(b, cv2.COLOR_BGR2GRAY) for b in bgr]
    codes = np.stack([quantise(FLOW(a, b), BOUND)[0] for a, b in zip(grey[:-1], grey[1:], strict=True)])
    return np.stack(bgr)[..., ::-1], codes


def run(frames, windows, scales, stats=None):
    return list(extract(enumerate(frames), windows, scales, S, FLOW, BOUND, stats))


def test_reused_flow_equals_per_window_recomputation_exactly():
    frames = make_frames(40)
    # Overlapping windows of one track (stride 3, horizon 8), two TTE datasets, two scales.
    windows = [window(1, last, 8, tte=t) for last in range(10, 30, 3) for t in (0, 10)]
    windows.append(window(2, 20, 8))
    stats = ExtractStats()
    out = run(frames, windows, (1, 3), stats)
    assert len(out) == 2 * len(windows) and all(isinstance(o, Extracted) for o in out)
    for o in out:
        rgb, codes = reference(frames, o.window, o.scale)
        np.testing.assert_array_equal(o.rgb, rgb)
        np.testing.assert_array_equal(o.flow_codes, codes)
        assert o.rgb.shape == (8, S, S, 3) and o.flow_codes.shape == (7, S, S, 2)
    # One crop per (track, scale, frame) and one field per (track, scale, pair), whatever the overlap.
    frames_t1 = set().union(*(set(w.frames) for w in windows if w.track_id == 1))
    assert stats.crops == 2 * (len(frames_t1) + 8)
    assert stats.flows == 2 * ((len(frames_t1) - 1) + 7)
    naive_fields = sum(2 * 7 for _ in windows)
    assert stats.flows < naive_fields / 3


def test_padding_and_roi_boxes_are_reported_per_frame():
    frames = make_frames(12)
    (o,) = run(frames, [window(2, 10, 4)], (2,))
    r = square_roi(box_at(2, 10), 2)
    assert o.rois[-1] == r and r.box[2] > 199  # leaves the 200 px wide image
    assert o.padding[-1] == pytest.approx(r.padding_fraction(200, 120)) and o.padding[-1] == 0.25  # 10 of 40 columns


def test_unreadable_frame_fails_only_the_windows_over_it():
    frames: list[np.ndarray | None] = list(make_frames(30))
    frames[12] = None
    windows = [window(1, 10, 5), window(1, 14, 5), window(1, 25, 5)]
    out = {(o.window.key, type(o).__name__) for o in run(frames, windows, (1,))}
    assert out == {(windows[0].key, "Extracted"), (windows[1].key, "Failed"), (windows[2].key, "Extracted")}
    failed = [o for o in run(frames, windows, (1,)) if isinstance(o, Failed)]
    assert failed[0].reason == "unreadable-frame" and "12" in failed[0].detail


def test_frames_ending_early_fail_with_past_video_end():
    frames = make_frames(20)
    out = run(frames, [window(1, 10, 5), window(1, 22, 5), window(1, 30, 5)], (1,))
    reasons = sorted(o.reason for o in out if isinstance(o, Failed))
    assert reasons == ["past-video-end", "past-video-end"]


def test_reading_stops_after_the_last_window():
    frames = make_frames(50)
    pulled = []

    def source():
        for i, f in enumerate(frames):
            pulled.append(i)
            yield i, f

    list(extract(source(), [window(1, 12, 5)], (1,), S, FLOW, BOUND))
    assert pulled[-1] == 12


@pytest.mark.parametrize("n_frames", [120, 480])
def test_memory_follows_windows_in_flight_not_drive_length(n_frames):
    frames = make_frames(n_frames)
    windows = [window(1, last, 10) for last in range(12, n_frames, 4)]
    stats = ExtractStats()
    for _ in extract(enumerate(frames), windows, (1, 2), S, FLOW, BOUND, stats):
        pass
    # Stride 4, horizon 10: at most 3 windows in flight, sharing crops: 10 + 2*4 frames per scale.
    assert stats.peak_crops <= 2 * (10 + 8)
    assert stats.peak_flows <= 2 * (10 + 8)
    assert stats.emitted == 2 * len(windows)


def test_frames_starting_after_a_window_are_a_programming_error():
    frames = make_frames(20)
    with pytest.raises(ValueError, match="after the first frame"):
        list(extract(((i, frames[i]) for i in range(5, 20)), [window(1, 8, 5)], (1,), S, FLOW, BOUND))


def test_a_frame_the_source_skips_counts_as_unreadable():
    frames = make_frames(30)
    source = ((i, frames[i]) for i in range(30) if i != 12)
    out = list(extract(source, [window(1, 10, 5), window(1, 14, 5)], (1,), S, FLOW, BOUND))
    assert [type(o).__name__ for o in out] == ["Extracted", "Failed"]
    assert out[1].reason == "unreadable-frame" and "12" in out[1].detail


def test_windows_with_the_same_clip_share_read_only_pixels_but_keep_their_own_window():
    frames = make_frames(20)
    a, b = window(1, 15, 6, tte=0, label=0), window(1, 15, 6, tte=20, label=0)
    stats = ExtractStats()
    out = run(frames, [a, b], (2,), stats)
    assert [o.window.tte for o in out] == [0, 20] and stats.emitted == 2
    assert out[0].rgb is out[1].rgb and out[0].flow_codes is out[1].flow_codes
    assert not out[0].rgb.flags.writeable and not out[0].flow_codes.flags.writeable
    rgb, codes = reference(frames, b, 2)
    np.testing.assert_array_equal(out[1].rgb, rgb)
    np.testing.assert_array_equal(out[1].flow_codes, codes)


def test_a_field_encoder_runs_once_per_unique_field_and_its_result_is_shared():
    frames = make_frames(30)
    windows = [window(1, last, 8) for last in (12, 15, 18)]  # overlapping: 7 + 3 + 3 pairs
    calls: list[np.ndarray] = []

    def encoder(codes: np.ndarray) -> bytes:
        calls.append(codes)
        return codes.tobytes()

    stats = ExtractStats()
    out = list(extract(enumerate(frames), windows, (2,), S, FLOW, BOUND, stats, encoder))
    assert len(calls) == stats.flows == 13
    for o in out:
        assert [e == f.tobytes() for e, f in zip(o.flow_encoded, o.flow_codes, strict=True)] == [True] * 7
    # window 15 starts 3 frames after window 12: its first 4 fields are window 12's last 4, same objects
    assert all(a is b for a, b in zip(out[0].flow_encoded[3:], out[1].flow_encoded[:4], strict=True))
    assert run(frames, windows[:1], (2,))[0].flow_encoded is None


@pytest.mark.parametrize("n_frames", [120, 480])
def test_roi_anchor_last_cuts_once_per_distinct_roi_with_memory_of_the_windows_in_flight(n_frames):
    frames = make_frames(n_frames)
    windows = [window(1, last, 10) for last in range(12, n_frames, 4)]
    windows += [window(1, last, 10, tte=10) for last in range(12, n_frames, 4)]  # the same clips again
    stats = ExtractStats()
    out = list(extract(enumerate(frames), windows, (1, 2), S, FLOW, BOUND, stats, roi_anchor="last"))
    assert len(out) == 2 * len(windows) and all(isinstance(o, Extracted) for o in out)
    keys = set()
    for o in out[:: max(1, len(out) // 12)]:
        fixed = square_roi(o.window.boxes[-1], o.scale)
        assert o.rois == [fixed] * 10
        bgr = [crop(frames[f], fixed, S) for f in o.window.frames]  # the naive way, one ROI
        grey = [cv2.cvtColor(b, cv2.COLOR_BGR2GRAY) for b in bgr]
        np.testing.assert_array_equal(o.rgb, np.stack(bgr)[..., ::-1])
        np.testing.assert_array_equal(o.flow_codes, np.stack([quantise(FLOW(a, b), BOUND)[0]
                                                              for a, b in zip(grey[:-1], grey[1:], strict=True)]))
    for o in out:
        keys |= {(o.scale, f, r) for f, r in zip(o.window.frames, o.rois, strict=True)}
    # One crop per distinct (scale, frame, ROI): the TTE-10 copies share every crop and field.
    assert stats.crops == len(keys)
    assert stats.flows == len({(s, f, r) for s, f, r in keys if f > 0 and (s, f - 1, r) in keys})
    # Stride 4, horizon 10: at most 3 windows in flight, each with its own ROI: 3 x 10 crops a scale.
    assert stats.peak_crops <= 2 * 3 * 10
