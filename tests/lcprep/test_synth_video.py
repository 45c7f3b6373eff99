"""lcprep synth pixels: the decoded mp4 shows each planned vehicle and its blinking indicator."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lcprep.prevention.model import LLC_TYPE
from lcprep.synth import generate
from lcprep.synth.detect import vehicle_outlines
from lcprep.synth.render import Renderer, lamp_boxes

FRAMES = 150


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    (d,) = generate(tmp_path_factory.mktemp("synthvid"), drives=1, frames=FRAMES, seed=2)
    cap = cv2.VideoCapture(str(d.path / "video_camera1.mp4"))
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    return d, frames


def _unoccluded(d, f, tid):
    """True when no nearer vehicle's box overlaps track ``tid``'s box at frame ``f``."""
    scn = d.scenario
    by_index = {v.index: v for v in scn.vehicles}
    t = d.tracks[tid]
    x0, y0, x1, y1 = t.box[np.searchsorted(t.frames, f)]
    z = by_index[d.track_vehicle[tid]].z(np.array([f]), scn.fps)[0]
    for v in scn.vehicles:
        if v.index == d.track_vehicle[tid] or not v.first <= f <= v.last:
            continue
        if v.z(np.array([f]), scn.fps)[0] >= z:
            continue  # behind: drawn first, cannot hide the tested vehicle
        (o,) = vehicle_outlines(scn, v, np.array([f]))
        if o[:, 0].min() < x1 + 2 and o[:, 0].max() > x0 - 2 and o[:, 1].min() < y1 + 2 \
                and o[:, 1].max() > y0 - 2:
            return False
    return True


def test_video_is_the_planned_size_and_length(drive):
    d, frames = drive
    assert len(frames) == FRAMES
    assert frames[0].shape == (600, 1920, 3)


def test_vehicle_visible_at_its_planned_box(drive):
    d, frames = drive
    renderer = Renderer(d.scenario)
    inside, ring, seen = [], [], set()
    for tid, t in d.tracks.items():
        for k in range(0, len(t), 5):
            f = int(t.frames[k])
            x0, y0, x1, y1 = (int(v) for v in t.box[k])
            if x1 - x0 < 16 or y1 - y0 < 16 or not _unoccluded(d, f, tid):
                continue
            # The same frame drawn without this vehicle: the difference is the vehicle itself.
            without = renderer.frame(f, exclude=frozenset({d.track_vehicle[tid]}))
            diff = np.abs(frames[f].astype(np.int16) - without.astype(np.int16)).mean(axis=2)
            w, h = x1 - x0, y1 - y0
            core = diff[y0 + h // 5 : y1 - h // 5, x0 + w // 5 : x1 - w // 5]
            m = 6 + w // 8  # beyond the shadow, which is a little wider than the body
            sides = np.concatenate([
                diff[y0 : y1 - h // 3, max(x0 - m - 8, 0) : max(x0 - m, 0)].ravel(),
                diff[y0 : y1 - h // 3, x1 + m : x1 + m + 8].ravel(),
            ])
            seen.add(tid)
            inside.append(core.mean())
            ring.append(sides.mean() if sides.size else 0.0)
    assert len(inside) >= 30 and len(seen) >= 5
    inside, ring = np.array(inside), np.array(ring)
    # Inside the planned box the picture is the vehicle; around it, the scene is unchanged.
    assert np.median(inside) > 30 and (inside > 10).mean() > 0.95
    # (the ring is not exactly 0: mp4 compression noise of a few grey levels)
    assert np.median(ring) < 8 and (inside > 3 * ring + 5).mean() > 0.9


def test_indicator_blinks_on_the_side_of_the_change(drive):
    d, frames = drive
    scn = d.scenario
    by_index = {v.index: v for v in scn.vehicles}
    candidates = []
    for e in d.events:
        if not e.blinker:
            continue
        v = by_index[d.track_vehicle[e.id_d]]
        side = "ind_l" if e.type == LLC_TYPE else "ind_r"
        u0, v0, u1, v1 = lamp_boxes(scn, v, e.f0)[side]
        candidates.append((min(u1 - u0, v1 - v0), e, v))
    assert candidates, "no blinker=1 event in the test drive"
    size, e, v = max(candidates, key=lambda c: c[0])
    assert size >= 3, "the biggest indicator is too small to measure"
    on_name, off_name = ("ind_l", "ind_r") if e.type == LLC_TYPE else ("ind_r", "ind_l")
    span = np.arange(max(e.f0 - 12, 0), e.fe)
    lit_left, lit_right = v.indicators(span, scn.fps)
    lit = lit_left if e.type == LLC_TYPE else lit_right
    assert lit.any() and (~lit).any()

    def brightness(f, name):
        u0, v0, u1, v1 = lamp_boxes(scn, v, int(f))[name]
        cu, cv = (u0 + u1) / 2, (v0 + v1) / 2
        ru, rv = max((u1 - u0) / 4, 1), max((v1 - v0) / 4, 1)
        patch = frames[f][int(cv - rv) : int(cv + rv) + 1, int(cu - ru) : int(cu + ru) + 1]
        return float(patch[..., 1:].astype(float).mean())  # amber: green + red

    on_lit = [brightness(f, on_name) for f in span[lit]]
    on_dark = [brightness(f, on_name) for f in span[~lit]]
    off_lit = [brightness(f, off_name) for f in span[lit]]
    off_dark = [brightness(f, off_name) for f in span[~lit]]
    assert np.mean(on_lit) - np.mean(on_dark) > 40  # the change side blinks ...
    assert abs(np.mean(off_lit) - np.mean(off_dark)) < 10  # ... the other side does not
