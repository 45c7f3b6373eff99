"""Synthetic drives as real ones are: a lens with distortion (raw as the camera sees it, labels in
undistorted pixels, mp4 either way), a camera log whose cloud index is not the frame, odd label rows,
and a textured world that moves with the ego; ``auto`` undistortion picks right on each kind."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from lcprep.pipeline.roi import crop, square_roi
from lcprep.prevention import decide_undistort, iter_frames, open_drive, read_intrinsics
from lcprep.synth import SynthConfig, generate
from lcprep.synth.render import Renderer
from lcprep.synth.scenario import plan_drive

FRAMES = 40


@pytest.fixture(scope="module")
def drives(tmp_path_factory):
    """One scene written twice: raw + undistorted mp4 (with odd rows), and a distorted mp4."""
    base = tmp_path_factory.mktemp("fidelity")
    cfg = SynthConfig(odd_rows=True)
    (plain,) = generate(base / "plain", drives=1, frames=FRAMES, seed=4, raw=True, config=cfg)
    (dist,) = generate(base / "dist", drives=1, frames=FRAMES, seed=4,
                       config=replace(cfg, mp4_distorted=True))
    return plain, dist


def _mad(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16)).mean())


def _smooth(img: np.ndarray) -> np.ndarray:
    return cv2.GaussianBlur(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), (0, 0), 2.0)


def _lens_shift(cam, box) -> float:
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    du, dv = cam.distort(cx, cy)
    return float(np.hypot(du - cx, dv - cy))


def test_intrinsics_carry_distortion_that_the_toolkit_maps_invert(drives):
    plain, _ = drives
    intr = read_intrinsics(plain.path.parent / "camera1_intrinsic_calibration.dat")
    assert (intr.k1, intr.k2, intr.k3, intr.p1, intr.p2) == (-0.14, 0.035, 0.0, 0.0006, -0.0004)
    cam = plain.scenario.camera
    # initUndistortRectifyMap(K, d, I, K) gives, per undistorted pixel, the camera pixel it
    # samples: the synthetic lens's forward model, to float32 precision.
    k = intr.camera_matrix
    m1, m2 = cv2.initUndistortRectifyMap(k, intr.dist_coeffs, None, k, (1920, 600), cv2.CV_32FC1)
    v, u = np.mgrid[0:600:37, 0:1920:53]
    du, dv = cam.distort(u, v)
    assert np.abs(m1[v, u] - du).max() < 1e-2 and np.abs(m2[v, u] - dv).max() < 1e-2
    assert np.hypot(du - u, dv - v).max() > 40  # tens of pixels toward the borders
    # and the renderer's inverse grid is the inverse of that model
    uu, vv = cam.undistort_grid()
    fu, fv = cam.distort(uu[v, u], vv[v, u])
    assert np.abs(fu - u).max() < 1e-6 and np.abs(fv - v).max() < 1e-6


def test_raw_is_distorted_and_undistorts_onto_the_labels(drives):
    plain, _ = drives
    raw = open_drive(plain.path, video=plain.path / "video_camera1.raw")
    mp4 = open_drive(plain.path)
    renderer = Renderer(plain.scenario)
    cam = plain.scenario.camera
    # the three frames with the vehicle that the lens moves most (near a border)
    shift = {}
    for t in plain.tracks.values():
        for f, b in zip(t.frames.tolist(), t.box, strict=True):
            shift[f] = max(shift.get(f, 0.0), _lens_shift(cam, b))
    frames = sorted(sorted(shift, key=lambda f: (-shift[f], f))[:3])
    assert min(shift[f] for f in frames) >= 5.0
    got = {i: f for i, f in iter_frames(raw, 0, FRAMES, undistort=True) if i in frames}
    as_is = {i: f for i, f in iter_frames(raw, 0, FRAMES) if i in frames}
    from_mp4 = {i: f for i, f in iter_frames(mp4, 0, FRAMES) if i in frames}
    for i in frames:
        ideal = renderer.frame(i)
        inner = np.s_[40:560, 120:1800]  # the toolkit's remap is 0 past the lens's view
        assert _mad(got[i][inner], ideal[inner]) < 4.0  # Bayer + two interpolations
        assert _mad(as_is[i][inner], ideal[inner]) > 2.5 * _mad(got[i][inner], ideal[inner])
        # ROIs of one scene agree between the raw (undistorted) and the mp4 versions...
        # (compared smoothed: Bayer demosaicing and mp4 differ in the fine texture, not in where
        # things are; only ROIs that the lens moves by 3 px or more can tell)
        boxes = [t.box[list(t.frames).index(i)] for t in plain.tracks.values() if i in t.frames]
        moved = [b for b in boxes if _lens_shift(cam, b) >= 3.0]
        assert moved
        for box in moved:
            roi = square_roi(box, 3)
            a, b, c = (_smooth(crop(f, roi, 112)) for f in (got[i], from_mp4[i], as_is[i]))
            assert _mad(a, b) < 3.0 and _mad(c, b) > 1.5 * _mad(a, b), (i, box)


def test_auto_undistort_picks_right_on_both_mp4_kinds_and_raw(drives):
    plain, dist = drives
    cases = [
        (open_drive(plain.path), False),  # mp4 written undistorted
        (open_drive(dist.path), True),  # mp4 written as the camera sees it
        (open_drive(plain.path, video=plain.path / "video_camera1.raw"), True),
    ]
    for drive, want in cases:
        d = decide_undistort(drive, "auto")
        assert d.decided and d.apply is want, (drive.files.video, d)
        assert d.points >= 60 and d.score_decoded != d.score_undistorted
        assert (d.score_undistorted > d.score_decoded) is want
    assert decide_undistort(cases[0][0], "on").apply and not decide_undistort(cases[1][0], "off").apply


def test_auto_without_distortion_says_it_cannot_tell(tmp_path):
    cfg = SynthConfig(distortion=(0.0,) * 5, texture=False)
    (d,) = generate(tmp_path, drives=1, frames=12, seed=1, config=cfg)
    dec = decide_undistort(open_drive(d.path), "auto")
    assert not dec.apply and not dec.decided and "all 0" in dec.reason
    assert dec.score_decoded is None


def test_camera_log_cloud_index_is_not_the_frame(drives):
    plain, dist = drives
    log = open_drive(plain.path).camera_log
    assert [e.frame for e in log] == list(range(FRAMES))
    assert [e.cloud - e.frame for e in log] == [3 + plain.drive] * FRAMES


def test_odd_rows_are_written_and_counted_without_changing_the_truth(drives):
    plain, _ = drives
    drive = open_drive(plain.path)
    assert drive.events == plain.events  # odd events included, in file order
    odd = [e for e in drive.events if e.odd]
    assert sorted((e.type, e.blinker) for e in odd) == [(4, 2), (7, 1)]
    assert all(e.label is None for e in odd)
    assert list(drive.tracks) == list(plain.tracks) and 0 not in drive.tracks
    for tid, want in plain.tracks.items():
        assert drive.tracks[tid].frames.tolist() == want.frames.tolist()
        assert np.array_equal(drive.tracks[tid].box, want.box)
    codes = {p.code: p.count for p in drive.problems}
    assert codes["event-unknown-type"] == 1 and codes["event-odd-blinker"] == 1
    assert codes["zero-ids"] == 1 and codes["negative-ids"] == 1
    assert (drive.negative_id_rows, drive.zero_id_rows) == (1, 1)


def test_texture_moves_with_the_ego(tmp_path):
    # Farneback on the empty road: with the texture the ground streams toward the camera
    # (downward below the horizon), without it almost nothing moves between the dashes.
    def ground_flow(texture: bool) -> tuple[float, float]:
        scn = plan_drive(0, 1, 1, SynthConfig(frames=8, texture=texture, distortion=(0.0,) * 5))
        r = Renderer(scn)
        a, b = (cv2.cvtColor(r.road_frame(i), cv2.COLOR_BGR2GRAY) for i in (3, 4))
        band = np.s_[330:520, 0:1920]
        flow = cv2.calcOpticalFlowFarneback(a[band], b[band], None, 0.5, 3, 15, 3, 5, 1.2, 0)
        return float(np.hypot(flow[..., 0], flow[..., 1]).mean()), float(flow[..., 1].mean())

    flat, _ = ground_flow(False)
    textured, down = ground_flow(True)
    assert textured > 4 * flat and textured > 1.0
    assert down > 0.3  # toward the camera: rows move down


def test_auto_skips_unreadable_sample_frames(drives):
    from lcprep.errors import VideoError
    from lcprep.prevention.undistort import sample_frames, score_drive
    from lcprep.prevention.video import read_frame

    _, dist = drives
    drive = open_drive(dist.path)
    frames = sample_frames(drive)
    bad = set(frames[::2])

    def flaky(d, f):
        if f in bad:
            raise VideoError(f"frame {f} unreadable")
        return read_frame(d, f)

    sd, su, n = score_drive(drive, frames, flaky)
    _, _, n_all = score_drive(drive, frames, read_frame)
    assert 0 < n < n_all and su > sd
