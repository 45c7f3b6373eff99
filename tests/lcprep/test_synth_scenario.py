"""lcprep.synth planning and simulated detection: pure, no files, no pixels."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from lcprep.errors import ConfigError
from lcprep.prevention.model import LLC_TYPE, RLC_TYPE
from lcprep.synth.detect import detect
from lcprep.synth.scenario import (
    SAFE_GAP,
    SynthConfig,
    lane_change_profile,
    plan_drive,
)


@pytest.fixture(scope="module")
def demo_plans():
    """The demo default: one record, two drives of 400 frames, seed 0."""
    return [plan_drive(0, 1, d, SynthConfig()) for d in (1, 2)]


def test_demo_default_has_enough_lane_changes_of_both_directions(demo_plans):
    types = Counter(m.type for s in demo_plans for _, m in s.maneuvers())
    assert 12 <= types[LLC_TYPE] <= 40
    assert 12 <= types[RLC_TYPE] <= 40
    kinds = Counter(v.kind for s in demo_plans for v, _ in s.maneuvers())
    assert kinds["truck"] > 0 and kinds["car"] > 0


def test_plan_is_deterministic_and_seed_dependent():
    a = plan_drive(3, 1, 1, SynthConfig(frames=200))
    b = plan_drive(3, 1, 1, SynthConfig(frames=200))
    c = plan_drive(4, 1, 1, SynthConfig(frames=200))
    assert [(v.z_first, v.lane, v.maneuvers, v.blinks) for v in a.vehicles] == [
        (v.z_first, v.lane, v.maneuvers, v.blinks) for v in b.vehicles
    ]
    assert [m for _, m in a.maneuvers()] != [m for _, m in c.maneuvers()]


def test_event_frame_puts_rear_bumper_middle_over_the_marking(demo_plans):
    for scn in demo_plans:
        cam, road = scn.camera, scn.road
        for v, m in scn.maneuvers():
            marking = road.marking_between(m.from_lane, m.to_lane)
            t = np.array([m.f0, m.fe, m.ff])
            x, z = v.x(t, road), v.z(t, scn.fps)
            # In the picture: the bumper middle and the marking at the bumper's distance.
            u_bumper, v_bumper = cam.project(x, 0.0, z)
            u_mark, v_mark = cam.project(marking, 0.0, z)
            assert abs(u_bumper[1] - u_mark[1]) < 1e-6
            assert v_bumper[1] == pytest.approx(v_mark[1])
            side = -1 if m.type == LLC_TYPE else 1  # LLC moves left in the picture
            assert np.sign(u_bumper[0] - u_mark[0]) == -side
            assert np.sign(u_bumper[2] - u_mark[2]) == side
            # The lateral move is monotone from f0 to ff.
            span = np.arange(m.f0, m.ff + 1)
            dx = np.diff(v.x(span, road)) * side
            assert (dx >= -1e-9).all()


def test_lane_change_durations_follow_the_real_file(demo_plans):
    for scn in demo_plans:
        for _, m in scn.maneuvers():
            assert 15 <= m.fe - m.f0 <= 48
            assert 10 <= m.ff - m.fe <= 61
            assert m.f0 >= 0 and m.ff < scn.n_frames


def test_profile_is_smooth_and_half_way_at_fe():
    from lcprep.synth.scenario import Maneuver

    m = Maneuver(f0=10, fe=30, ff=70, from_lane=1, to_lane=0, blinker=1)
    t = np.arange(0, 90, 0.25)
    s = lane_change_profile(m, t)
    assert s[t <= 10].max() == 0 and s[t >= 70].min() == 1
    assert lane_change_profile(m, np.array([30.0]))[0] == pytest.approx(0.5)
    slope = np.diff(s) / 0.25
    assert (slope >= 0).all()
    assert np.abs(np.diff(slope)).max() < 0.01  # no jump in lateral speed


def test_vehicles_sharing_a_lane_keep_their_gap(demo_plans):
    for scn in demo_plans:
        road, fps = scn.road, scn.fps
        vs = scn.vehicles
        for i, a in enumerate(vs):
            for b in vs[i + 1:]:
                lo, hi = max(a.first, b.first, 0), min(a.last, b.last)
                if lo > hi:
                    continue
                t = np.arange(lo, hi + 1)
                shared = (a.lane_mask(t, road) & b.lane_mask(t, road)) != 0
                za, zb = a.z(t, fps), b.z(t, fps)
                gap = np.maximum(za, zb) - np.minimum(za + a.shape.length, zb + b.shape.length)
                assert not (shared & (gap < SAFE_GAP - 1e-9)).any(), (a.index, b.index)


def test_blinkers_on_the_change_side_and_distractors_exist(demo_plans):
    distractors = 0
    for scn in demo_plans:
        for v in scn.vehicles:
            for b in v.blinks:
                owner = [m for m in v.maneuvers if m.f0 - 13 <= b.start <= m.f0 and m.blinker]
                if owner:
                    assert b.side == owner[0].side
                    assert b.stop > owner[0].fe
                else:
                    distractors += 1
                    # A distractor blinks well away from any lane change of that vehicle.
                    assert all(b.stop < m.f0 - 5 or b.start > m.ff + 20 for m in v.maneuvers)
            for m in v.maneuvers:
                lit = v.indicators(np.arange(m.f0, m.fe), scn.fps)
                on_side, off_side = (lit[0], lit[1]) if m.type == LLC_TYPE else (lit[1], lit[0])
                if m.blinker:
                    assert on_side.any() and not on_side.all()  # it blinks, not a steady light
                else:
                    assert not on_side.any()
                assert not off_side.any()
    assert distractors > 0


def test_detections_are_tracks_with_growing_ids_and_jittered_contours(demo_plans):
    scn = demo_plans[0]
    truth = detect(scn)
    firsts = [(t.first, tid) for tid, t in truth.tracks.items()]
    assert [tid for _, tid in sorted(firsts)] == sorted(truth.tracks)  # ids grow with time
    missed = jitter = 0
    for tid, t in truth.tracks.items():
        assert t.category in (3, 8)
        gaps = np.diff(t.frames)
        assert gaps.min() >= 1 and gaps.max() <= 3  # at most two missed frames in a row
        missed += int((gaps > 1).sum())
        for k, c in enumerate(t.contours):
            assert 16 <= len(c) <= 60
            assert c[:, 0].min() >= 1 and c[:, 0].max() <= 1919
            assert c[:, 1].min() >= 1 and c[:, 1].max() <= 599
            assert list(t.box[k]) == [c[:, 0].min(), c[:, 1].min(), c[:, 0].max(), c[:, 1].max()]
        clean = truth.clean_boxes[tid]
        err = np.abs(t.box - clean)
        assert err.max() <= 3.0  # a pixel or two of jitter plus rounding
        jitter += int((err > 0.5).sum())
    assert missed > 0 and jitter > 0
    # Each event names the track of its vehicle covering the whole manoeuvre.
    for e in truth.events:
        t = truth.tracks[e.id_d]
        assert t.first <= e.f0 and e.ff <= t.last
    assert [e.f0 for e in truth.events] == sorted(e.f0 for e in truth.events)
    assert {e.id_l for e in truth.events} & {-1} and any(e.id_l > 0 for e in truth.events)


def test_invalid_config_is_a_config_error():
    with pytest.raises(ConfigError, match="lanes"):
        plan_drive(0, 1, 1, SynthConfig(lanes=1))
    with pytest.raises(ConfigError, match="frames"):
        plan_drive(0, 1, 1, SynthConfig(frames=0))
