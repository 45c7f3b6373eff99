"""Planner: windows, labels, gaps, video bounds, NLC selection, keys, on hand-made drives."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lcprep.build import format_plan
from lcprep.config import BuildConfig
from lcprep.errors import ConfigError, FormatError, LcprepError
from lcprep.pipeline.plan import (
    check_unique_keys,
    plan_drive,
    plan_drives,
    spread,
    summarise,
)
from lcprep.pipeline.windows import sample_key
from lcprep.prevention.model import LLC, NLC, RLC, Drive, DriveFiles, LaneChange, Track


def box_at(f: int) -> tuple[float, float, float, float]:
    # A box that moves 2 px per frame and grows, so interpolation errors would show.
    return (2.0 * f, 100.0 + f % 7, 2.0 * f + 40.0 + f / 10, 150.0)


def make_track(tid: int, frames, category: int = 3) -> Track:
    frames = np.array(sorted(frames), dtype=np.int32)
    box = np.array([box_at(int(f)) for f in frames], dtype=np.float32).reshape(-1, 4)
    return Track(
        track_id=tid,
        category=category,
        frames=frames,
        box=box,
        det_box=box.copy(),
        conf=np.ones(len(frames), dtype=np.float32),
        contours=[np.zeros((0, 2), dtype=np.int32) for _ in frames],
    )


def make_drive(tracks, events=(), n_frames: int = 1000, name: str = "r1d1", frame_offset: int = 0) -> Drive:
    rec, drv = int(name[1 : name.index("d")]), int(name[name.index("d") + 1 :])
    files = DriveFiles(
        name=name,
        record=rec,
        drive=drv,
        drive_dir=Path(f"/data/RECORD{rec}/DRIVE{drv}"),
        layout="web",
        video=None,
        video_kind=None,
        detections_tracked=None,
        lane_changes=Path(f"/data/RECORD{rec}/DRIVE{drv}/lane_changes.txt"),
    )
    return Drive(
        files=files,
        tracks={t.track_id: t for t in tracks},
        events=list(events),
        n_frames=n_frames,
        fps=10.0,
        width=1920,
        height=600,
        frame_offset=frame_offset,
    )


def ev(id_d: int, type_: int, f0: int, fe: int, ff: int, line: int = 1) -> LaneChange:
    return LaneChange(id_l=-1, id_d=id_d, type=type_, f0=f0, fe=fe, ff=ff, blinker=1, line=line)


CFG = BuildConfig(ttes=(0, 10, 20), horizon=40, nlc_per_track=0, nlc_stride=20)


def positives(plan, tte):
    return [w for w in plan[tte].windows if w.label != NLC]


def test_positive_window_ends_at_fe_minus_tte_with_the_track_boxes():
    drive = make_drive([make_track(7, range(0, 400))], [ev(7, 3, 250, 280, 300), ev(7, 4, 330, 350, 380, 2)])
    plan = plan_drive(drive, CFG)
    for tte in (0, 10, 20):
        pos = sorted(positives(plan, tte), key=lambda w: w.last)
        assert [(w.label, w.last) for w in pos] == [(LLC, 280 - tte), (RLC, 350 - tte)]
        for w, fe in zip(pos, (280, 350), strict=True):
            assert w.first == w.last - 39 and len(w.frames) == 40
            assert w.frames_to_event == tte and w.tte == tte and w.event_fe == fe
            assert w.key == sample_key(1, 1, 7, fe, w.last)
            np.testing.assert_array_equal(w.boxes, np.array([box_at(f) for f in w.frames], np.float32))
            assert w.interpolated == () and w.jitter == 0


def test_jitter_adds_earlier_windows_with_the_same_label():
    drive = make_drive([make_track(7, range(0, 400))], [ev(7, 4, 250, 280, 300)])
    plan = plan_drive(drive, replace(CFG, ttes=(10,), jitter=2))
    pos = sorted(positives(plan, 10), key=lambda w: w.last)
    assert [(w.last, w.jitter, w.label) for w in pos] == [(268, 2, RLC), (269, 1, RLC), (270, 0, RLC)]
    assert len({w.key for w in pos}) == 3


def test_other_event_types_make_no_positives_but_block_nlc_windows():
    # A cut-in (type 1) of vehicle 7 over frames 200..260: no positive, and no NLC window of 7 near it.
    drive = make_drive([make_track(7, range(0, 600))], [ev(7, 1, 200, 230, 260)])
    plan = plan_drive(drive, replace(CFG, ttes=(20,)))
    ws = plan[20].windows
    assert ws and all(w.label == NLC for w in ws)
    for w in ws:
        assert w.last + 20 < 200 or w.first > 260, (w.first, w.last)
    # Candidates on the stride were 39, 59, ...; the ones touching 200..260 (+20 after) are gone.
    lasts = [w.last for w in ws]
    assert 179 in lasts and 199 not in lasts and 299 not in lasts and 319 in lasts


def test_nlc_window_must_keep_tte_frames_after_it_clear():
    track = make_track(3, range(0, 300))
    drive = make_drive([track], [ev(3, 3, 150, 170, 190)])
    lasts = {t: [w.last for w in plan_drive(drive, CFG)[t].windows if w.label == NLC] for t in (0, 20)}
    assert 139 in lasts[0] and 139 not in lasts[20]  # 139 + 20 reaches f0 = 150
    assert 119 in lasts[20]
    margin = [w.last for w in plan_drive(drive, replace(CFG, ttes=(0,), nlc_margin=40))[0].windows
              if w.label == NLC]
    assert 139 not in margin and 119 not in margin and 99 in margin


def test_nlc_stride_and_cap_spread_along_the_track():
    drive = make_drive([make_track(5, range(0, 1000))], [])
    all_ = [w.last for w in plan_drive(drive, replace(CFG, ttes=(0,), nlc_per_track=0))[0].windows]
    assert all_ == list(range(39, 1000, 20))  # 49 candidates
    capped = [w.last for w in plan_drive(drive, replace(CFG, ttes=(0,), nlc_per_track=4))[0].windows]
    assert capped == spread(all_, 4) and len(capped) == 4
    # spread: one pick per quarter of the track, not the first four windows
    assert capped[0] < 250 < capped[1] < 500 < capped[2] < 750 < capped[3]
    assert spread(list(range(10)), 3) == [1, 5, 8] and spread([1, 2], 5) == [1, 2]


def test_gap_up_to_max_gap_is_interpolated_longer_gap_skips():
    frames = [f for f in range(0, 200) if f not in (101, 102)]
    drive = make_drive([make_track(9, frames)], [ev(9, 3, 100, 140, 160)])
    w = positives(plan_drive(drive, replace(CFG, ttes=(20,))), 20)[0]
    assert (w.first, w.last) == (81, 120) and w.interpolated == (101, 102)
    lo, hi = np.array(box_at(100)), np.array(box_at(103))
    np.testing.assert_allclose(w.boxes[101 - 81], lo + (hi - lo) / 3, rtol=1e-6)
    np.testing.assert_allclose(w.boxes[102 - 81], lo + 2 * (hi - lo) / 3, rtol=1e-6)
    frames = [f for f in range(0, 200) if not 101 <= f <= 104]
    plan = plan_drive(make_drive([make_track(9, frames)], [ev(9, 3, 100, 140, 160)]), replace(CFG, ttes=(20,)))
    assert not positives(plan, 20)
    (s,) = [s for s in plan[20].skipped if s.label == LLC]
    assert s.reason == "gap" and "101..104" in s.detail and s.key == sample_key(1, 1, 9, 140, 120)


def test_missing_first_frame_is_interpolated_from_outside_the_window():
    # Window 81..120: frame 81 is missing, 80 (outside the window) and 82 bracket it.
    frames = [f for f in range(0, 200) if f != 81]
    w = positives(plan_drive(make_drive([make_track(9, frames)], [ev(9, 3, 100, 140, 160)]),
                             replace(CFG, ttes=(20,))), 20)[0]
    assert w.interpolated == (81,) and w.boxes.shape == (40, 4)
    np.testing.assert_allclose(w.boxes[0], (np.array(box_at(80)) + np.array(box_at(82))) / 2, rtol=1e-6)
    np.testing.assert_array_equal(w.boxes[1:], np.array([box_at(f) for f in range(82, 121)], np.float32))


def test_gap_run_counts_whole_even_when_window_holds_part_of_it():
    # Detections stop at 115 and resume at 125 (9 missing); the window 81..120 sees only 116..120.
    frames = [f for f in range(0, 200) if not 116 <= f <= 124]
    plan = plan_drive(make_drive([make_track(9, frames)], [ev(9, 3, 100, 140, 160)]), replace(CFG, ttes=(20,)))
    assert [s.reason for s in plan[20].skipped if s.label == LLC] == ["gap"]


def test_video_bounds_and_frame_offset():
    track = make_track(1, range(0, 500))
    events = [ev(1, 3, 5, 30, 40), ev(1, 4, 460, 480, 495, 2)]
    plan = plan_drive(make_drive([track], events, n_frames=470), replace(CFG, ttes=(0,)))
    reasons = {s.last: s.reason for s in plan[0].skipped if s.label != NLC}
    assert reasons == {30: "before-video-start", 480: "past-video-end"}
    # last + offset must stay < n_frames: with offset 5 a window ending at 465 leaves a 470-frame video.
    drive = make_drive([make_track(1, range(0, 500))], [ev(1, 3, 440, 465, 480)], n_frames=470, frame_offset=5)
    assert [s.reason for s in plan_drive(drive, replace(CFG, ttes=(0,)))[0].skipped if s.label] == ["past-video-end"]
    drive = make_drive([make_track(1, range(0, 500))], [ev(1, 3, 440, 465, 480)], n_frames=470, frame_offset=4)
    assert positives(plan_drive(drive, replace(CFG, ttes=(0,))), 0)[0].last == 465


def test_event_track_missing_short_track_and_outside_track():
    tracks = [make_track(1, range(100, 130)), make_track(2, range(100, 300))]
    events = [ev(1, 3, 100, 120, 129), ev(2, 3, 100, 120, 140, 2), ev(3, 4, 200, 220, 240, 3)]
    plan = plan_drive(make_drive(tracks, events), replace(CFG, ttes=(0,)))
    got = {s.track_id: s.reason for s in plan[0].skipped if s.label != NLC}
    assert got == {1: "track-too-short", 2: "outside-track", 3: "event-track-missing"}
    assert all(s.detail for s in plan[0].skipped)


def test_category_filter():
    tracks = [make_track(1, range(0, 300), category=1), make_track(2, range(0, 300), category=8)]
    plan = plan_drive(make_drive(tracks, [ev(1, 3, 200, 220, 240)]), replace(CFG, ttes=(0,)))
    assert {w.track_id for w in plan[0].windows} == {2}
    assert [s.reason for s in plan[0].skipped] == ["category-excluded"]


def test_nlc_skips_recorded_only_when_they_cost_a_window():
    frames = [f for f in range(0, 400) if not 150 <= f <= 160]  # a long gap in the middle
    drive = make_drive([make_track(4, frames)], [])
    uncapped = plan_drive(drive, replace(CFG, ttes=(0,), nlc_per_track=0))[0]
    # windows ending 159, 179, 199 touch the gap (199 starts at 160, inside it); 16 others are fine
    assert [(s.last, s.reason) for s in uncapped.skipped] == [(159, "gap"), (179, "gap"), (199, "gap")]
    assert len(uncapped.windows) == 16
    capped = plan_drive(drive, replace(CFG, ttes=(0,), nlc_per_track=3))[0]
    assert len(capped.windows) == 3 and capped.skipped == []
    starved = plan_drive(drive, replace(CFG, ttes=(0,), nlc_per_track=50))[0]
    assert len(starved.windows) == 16 and len(starved.skipped) == 3


def test_keys_unique_sorted_and_plan_deterministic():
    tracks = [make_track(t, range(t * 10, t * 10 + 500)) for t in (12, 3, 40)]
    events = [ev(3, 3, 200, 230, 250), ev(12, 4, 300, 330, 350, 2), ev(40, 3, 600, 640, 660, 3)]
    cfg = replace(CFG, jitter=3, nlc_per_track=5)
    a = plan_drive(make_drive(tracks, events), cfg)
    b = plan_drive(make_drive(list(reversed(tracks)), list(reversed(events))), cfg)
    for tte in cfg.ttes:
        keys = [w.key for w in a[tte].windows]
        assert keys == sorted(keys) and len(set(keys)) == len(keys)
        assert keys == [w.key for w in b[tte].windows]
        assert [s.key for s in a[tte].skipped] == [s.key for s in b[tte].skipped]
        assert all("." not in k for k in keys)


def test_duplicate_event_rows_are_merged_conflicting_ones_rejected():
    track = make_track(7, range(0, 400))
    dup = [ev(7, 3, 250, 280, 300, line=4), ev(7, 3, 250, 280, 300, line=9)]
    plan = plan_drive(make_drive([track], dup), replace(CFG, ttes=(0,)))
    assert len(positives(plan, 0)) == 1
    with pytest.raises(FormatError) as exc:
        plan_drive(make_drive([track], [ev(7, 3, 250, 280, 300, 4), ev(7, 4, 260, 280, 300, 9)]), CFG)
    msg = str(exc.value)
    assert "lane_changes.txt:9" in msg and "line 4" in msg and "280" in msg


def test_split_follows_the_group_and_drive_names_must_be_unique():
    tracks = [make_track(t, range(0, 300)) for t in range(60)]
    events = [ev(t, 3 + t % 2, 200, 230, 250, t + 1) for t in range(0, 60, 3)]
    plan = plan_drive(make_drive(tracks, events), replace(CFG, jitter=2, nlc_per_track=3))
    sides: dict[int, set[str]] = {}
    for tte in CFG.ttes:
        for w in plan[tte].windows:
            sides.setdefault(w.track_id, set()).add(w.split)
    assert all(len(s) == 1 for s in sides.values())
    assert {next(iter(s)) for s in sides.values()} == {"train", "val"}
    by_drive = plan_drive(make_drive(tracks, events), replace(CFG, split_by="drive"))
    assert len({w.split for tte in CFG.ttes for w in by_drive[tte].windows}) == 1
    with pytest.raises(ConfigError, match="given twice"):
        plan_drives([make_drive(tracks), make_drive(tracks)], CFG)


def test_summary_counts_and_dry_run_table():
    tracks = [make_track(t, range(0, 300)) for t in range(20)]
    events = [ev(t, 3 if t < 6 else 4, 200, 230, 250, t + 1) for t in range(10)] + [ev(99, 3, 5, 50, 60, 30)]
    cfg = replace(CFG, scales=(1, 3), ttes=(0, 20), nlc_per_track=2)
    plans, plan = plan_drives([make_drive(tracks, events), make_drive(tracks, name="r2d1")], cfg)
    assert plan == summarise(plans, cfg)
    for tte in (0, 20):
        n = {c: sum(plan.windows[tte][s][c] for s in ("train", "val")) for c in ("NLC", "LLC", "RLC")}
        assert n["LLC"] == 6 and n["RLC"] == 4
        assert n["NLC"] == sum(1 for p in plans.values() for w in p[tte].windows if w.label == NLC)
        assert plan.skipped[tte] == {"event-track-missing": 1}
    text = format_plan(plan)
    assert "2 drive(s)" in text and "skip event-track-missing" in text
    rows = {line.split()[0]: line.split() for line in text.splitlines()[2:]}
    assert set(rows) == {"roi-x1/tte-0", "roi-x1/tte-20", "roi-x3/tte-0", "roi-x3/tte-20"}
    assert rows["roi-x3/tte-20"][1:] == rows["roi-x1/tte-20"][1:]


def test_nlc_cap_and_stride_steer_the_class_balance():
    # 100 long tracks, 10 with a lane change: NLC count follows min(cap, candidates) per track.
    tracks = [make_track(t, range(0, 1000)) for t in range(100)]
    events = [ev(t, 3, 500, 520, 540, t + 1) for t in range(10)]
    drive = make_drive(tracks, events)

    def nlc(**kw) -> int:
        return sum(w.label == NLC for w in plan_drive(drive, replace(CFG, ttes=(20,), **kw))[20].windows)

    assert nlc(nlc_per_track=4) == 400
    assert nlc(nlc_per_track=1) == 100
    assert nlc(nlc_per_track=0, nlc_stride=100) == 100 * 10 - 10 * 1  # the window over 500..540 is gone


def test_bad_config_is_rejected_with_the_option_named():
    drive = make_drive([make_track(1, range(100))])
    for bad, word in [({"horizon": 1}, "--horizon"), ({"event_types": (1, 3)}, "--event-types"),
                      ({"nlc_stride": 0}, "--nlc-stride"), ({"ttes": (-5,)}, "--tte"),
                      ({"split_by": "frame"}, "--split-by"), ({"max_gap": -1}, "--max-gap")]:
        with pytest.raises(ConfigError, match=word):
            plan_drive(drive, replace(CFG, **bad))


def test_key_collisions_are_reported_with_the_keys():
    check_unique_keys(["r1d1-v000001-en-f000039", "r1d1-v000001-en-f000059"], "r1d1 TTE 0")
    with pytest.raises(LcprepError, match="r1d1 TTE 0: sample keys collide: r1d1-v000001-en-f000039"):
        check_unique_keys(["r1d1-v000001-en-f000039", "x", "r1d1-v000001-en-f000039"], "r1d1 TTE 0")


def test_other_events_in_a_positive_window_are_listed_and_skip_is_a_policy():
    # Vehicle 7: LLC with fe 280, then RLC starting at 270 (inside the LLC's window at TTE 0).
    events = [ev(7, 3, 250, 280, 300, 1), ev(7, 4, 270, 310, 330, 2)]
    drive = make_drive([make_track(7, range(0, 400))], events)
    plan = plan_drive(drive, replace(CFG, ttes=(0, 20)))
    by_fe = {w.event_fe: w for w in positives(plan, 0)}
    assert by_fe[280].other_events == ((4, 270, 310, 330, 1, 2),)  # the RLC overlaps 241..280
    assert by_fe[310].other_events == ((3, 250, 280, 300, 1, 1),)
    (early,) = [w for w in positives(plan, 20) if w.event_fe == 280]  # 221..260: RLC not yet
    assert early.other_events == ()
    assert all(w.other_events == () for w in plan[0].windows if w.label == NLC)
    skip = plan_drive(drive, replace(CFG, ttes=(0, 20), positives_with_other_events="skip"))
    assert {w.event_fe for w in positives(skip, 0)} == set()
    reasons = {s.key: (s.reason, s.detail) for s in skip[0].skipped if s.reason == "other-event-in-window"}
    assert len(reasons) == 2
    assert any("type 4 fe 310 (line 2)" in d for _, d in reasons.values())
    assert [w.event_fe for w in positives(skip, 20)] == [280]  # TTE 20's LLC window is clean
    with pytest.raises(ConfigError, match="positives-with-other-events"):
        plan_drive(drive, replace(CFG, positives_with_other_events="drop"))


def test_odd_event_rows_never_make_positives_and_are_named_in_the_skips():
    odd_type = LaneChange(-1, 7, 9, 250, 280, 300, 1, line=1)
    odd_blinker = LaneChange(-1, 7, 3, 350, 370, 380, 2, line=2)
    drive = make_drive([make_track(7, range(0, 500))], [odd_type, odd_blinker])
    plan = plan_drive(drive, CFG)
    for tte in (0, 10, 20):
        assert positives(plan, tte) == []
        odd = [s for s in plan[tte].skipped if s.reason == "odd-event-row"]
        assert sorted((s.key, s.label) for s in odd) == [
            (sample_key(1, 1, 7, 280, 280 - tte), NLC), (sample_key(1, 1, 7, 370, 370 - tte), LLC)]
        assert {s.detail for s in odd} == {"lane_changes.txt line 1: event type 9 outside 1..6",
                                           "lane_changes.txt line 2: blinker 2 outside {0, 1}"}
        # and NLC windows still keep clear of them
        for w in plan[tte].windows:
            assert w.last + tte < 250 or w.first > 300
            assert w.last + tte < 350 or w.first > 380
