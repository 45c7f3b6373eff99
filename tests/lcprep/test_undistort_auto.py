"""``--undistort auto``'s rules (issue 22, item 4): a raw video is always undistorted (a score that
disagrees warns in one line naming the calibration and the scores); an mp4 gathers more frames
before "cannot tell"; a drive still undecided takes its record's pooled evidence, and the build
summary says so."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lcprep.cli import main as lcprep_main
from lcprep.format.schemas_io import MANIFEST_SCHEMA, schema_errors
from lcprep.prevention import (
    UndistortDecision,
    calibration_warning,
    decide_undistort,
    decide_undistort_drives,
    find_drives,
    open_drive,
    pool_by_record,
    read_frame,
)
from lcprep.prevention import undistort as und
from lcprep.synth import SynthConfig, generate


def _cli(argv: list[str], capsys) -> tuple[str, str]:
    try:
        lcprep_main(argv)
    except SystemExit as exc:
        assert not exc.code, f"lcprep {' '.join(argv)} exited {exc.code}"
    out = capsys.readouterr()
    return out.out, out.err


# ------------------------------------------------------------------------------------------ raw


@pytest.fixture(scope="module")
def raw_wrong_calibration(tmp_path_factory) -> Path:
    """A raw drive whose intrinsics file has the lens's coefficients negated: undistorting with
    it doubles the distortion, so the edge scores say "as decoded"."""
    root = tmp_path_factory.mktemp("rawcal") / "drives"
    (d,) = generate(root, drives=1, frames=20, seed=4, raw=True)
    (d.path / "video_camera1.mp4").unlink()  # the toolkit layout: frames come from the raw
    calib = d.path.parent / "camera1_intrinsic_calibration.dat"
    lines = calib.read_text().splitlines()
    lines[2] = "DistortionCoefficients " + " ".join(f"{-float(v):.6f}" for v in lines[2].split()[1:])
    calib.write_text("\n".join(lines) + "\n")
    return root


@pytest.mark.slow
def test_raw_video_is_undistorted_even_when_the_scores_disagree(raw_wrong_calibration, capsys) -> None:
    drive = open_drive(find_drives(raw_wrong_calibration)[0])
    assert drive.files.video_kind == "raw"
    d = decide_undistort(drive, "auto")
    assert d.apply and d.decided and d.points >= und.MIN_POINTS
    assert d.score_decoded > d.score_undistorted * (1 + und.MARGIN)  # the scores say "as decoded"
    assert "calibration may be wrong" in d.reason
    line = calibration_warning(drive, d)
    assert line is not None and "\n" not in line
    assert str(drive.files.intrinsics) in line
    assert f"{d.score_decoded:.3f}" in line and f"{d.score_undistorted:.3f}" in line
    # the build undistorts it and prints the warning once, on one line
    out = raw_wrong_calibration.parent / "shards"
    _, err = _cli(["build", str(raw_wrong_calibration), "--out", str(out), "--roi", "x3", "--tte", "0",
                   "--horizon", "8", "--workers", "1", "-q", "--allow-empty"], capsys)
    warned = [ln for ln in err.splitlines() if "check the calibration" in ln]
    assert len(warned) == 1 and "camera1_intrinsic_calibration.dat" in warned[0]
    build = json.loads((out / "build.json").read_text())
    assert build["inputs"][0]["undistort"]["apply"] is True


@pytest.mark.slow
def test_a_raw_video_whose_scores_agree_gives_no_warning(tmp_path) -> None:
    (d,) = generate(tmp_path / "raw", drives=1, frames=20, seed=4, raw=True)
    drive = open_drive(d.path, video=d.path / "video_camera1.raw")
    dec = decide_undistort(drive, "auto")
    assert dec.apply and dec.decided and dec.reason.startswith("raw video: undistorted")
    assert dec.score_undistorted > dec.score_decoded  # the right calibration: no doubt raised
    assert calibration_warning(drive, dec) is None


# ---------------------------------------------------------------------------------- more frames


@pytest.mark.slow
def test_more_frames_are_scored_until_the_scores_tell_or_the_drive_runs_out(tmp_path, monkeypatch) -> None:
    (d,) = generate(tmp_path / "dist", drives=1, frames=60, seed=4, config=replace(SynthConfig(), mp4_distorted=True))
    drive = open_drive(d.path)
    reads: list[int] = []

    def counting(dr, f):
        reads.append(f)
        return read_frame(dr, f)

    first = und.decide(drive, "auto", counting)
    assert first.decided and first.apply and len(first.frames) <= und.SAMPLE_FRAMES  # enough at once
    telling = [f for f, cs in und._frame_points(drive).items()
               if len(und.telling_points(drive.intrinsics, np.concatenate(cs)))]
    assert len(telling) > und.SAMPLE_FRAMES
    # Demand more points than the drive has: every frame with telling points is scored, once each
    # (and then no other evidence: the plumb-line step reads frames of its own).
    monkeypatch.setattr(und, "PLUMB_LINES", False)
    monkeypatch.setattr(und, "MIN_POINTS", 10**6)
    monkeypatch.setattr(und, "ENOUGH_POINTS", 10**6)
    reads.clear()
    all_of = und.decide(drive, "auto", counting)
    assert not all_of.decided and not all_of.apply and "cannot tell" in all_of.reason
    assert list(all_of.frames) == sorted(telling) and sorted(reads) == sorted(telling)
    assert all_of.points > first.points
    monkeypatch.setattr(und, "MAX_SCORED_FRAMES", 20)  # the cost bound holds
    assert len(und.decide(drive, "auto", counting).frames) == 20


# -------------------------------------------------------------------------------------- pooling


def _dec(apply: bool, decided: bool, sd: float, su: float, n: int) -> UndistortDecision:
    return UndistortDecision("auto", apply, decided, "contours fit" if decided else "cannot tell: few points",
                             round(sd, 6), round(su, 6), (1, 2), n)


KEY = (1, "camera of record 1")


def test_an_undecided_drive_takes_its_records_pooled_evidence() -> None:
    d1 = _dec(True, True, 5.0, 8.0, 300)  # decided alone: undistort
    d2 = _dec(False, False, 5.0, 5.2, 20)  # too few points alone
    d3 = _dec(False, False, 5.0, 6.0, 0)  # nothing at all
    other = _dec(False, False, 5.0, 5.2, 20)  # another record (another camera)
    raw = replace(_dec(True, True, 5.0, 8.0, 300), reason="raw video")
    got = pool_by_record([("r1d1", KEY, d1), ("r1d2", KEY, d2), ("r1d3", KEY, d3), ("r2d1", (2, "cam"), other),
                          ("r1d4", None, raw)])
    assert got[0] == d1 and got[3] == other and got[4] == raw
    for d in got[1:3]:
        assert d.apply and d.decided and d.by_record and d.record_drives == ("r1d1", "r1d2", "r1d3")
        assert d.reason.startswith("decided by its record") and "320 contour points" in d.reason
        assert d.to_dict()["record_drives"] == ["r1d1", "r1d2", "r1d3"]
        assert "frames undistorted (auto: decided by its record" in und.format_decision(d.to_dict())
    assert got[1].points == 20 and got[1].score_undistorted == d2.score_undistorted  # its own evidence kept
    assert "record_drives" not in d1.to_dict()  # recorded only when used


def test_pooling_is_refused_when_the_record_disagrees_or_cannot_tell() -> None:
    yes, no = _dec(True, True, 5.0, 8.0, 300), _dec(False, True, 8.0, 5.0, 300)
    weak = _dec(False, False, 5.0, 5.2, 20)
    got = pool_by_record([("r1d1", KEY, yes), ("r1d2", KEY, weak), ("r1d3", KEY, no)])
    assert not got[1].decided and not got[1].apply and "disagree" in got[1].reason
    # pooled evidence still too thin, or too close: undecided, as decoded
    got = pool_by_record([("r1d1", KEY, weak), ("r1d2", KEY, weak)])
    assert got == [weak, weak]
    close = _dec(False, False, 5.0, 5.3, 400)  # 6 % apart
    assert pool_by_record([("r1d1", KEY, close), ("r1d2", KEY, weak)]) == [close, weak]
    # a pooled verdict against the record's own decided drive is not used
    heavy = _dec(False, False, 8.0, 7.5, 3000)  # as decoded, within the margin alone
    got = pool_by_record([("r1d1", KEY, _dec(True, True, 5.0, 6.0, 100)), ("r1d2", KEY, heavy)])
    assert not got[1].decided


def test_undecided_drives_pool_their_straight_edges_by_record() -> None:
    from lcprep.prevention.plumb import PlumbEvidence

    # each alone: 0.3 from 0 but only 2.5 standard errors; pooled over 3 drives: se 0.069, 4.3
    thin = replace(_dec(False, False, 5.0, 5.1, 10), plumb=PlumbEvidence(0.3, 0.12, 40, 16))
    got = pool_by_record([(f"r1d{k}", KEY, thin) for k in (1, 2, 3)])
    assert all(g.decided and g.apply and g.record_drives == ("r1d1", "r1d2", "r1d3") for g in got)
    assert "the scene's edges of r1d1, r1d2, r1d3 are straighter in the undistorted frames" in got[0].reason
    assert und.pooled_plumb([thin.plumb] * 3) == PlumbEvidence(0.3, pytest.approx(0.12 / 3**0.5), 120, 48)
    # two of them: 3.5 standard errors, still undecided
    assert pool_by_record([("r1d1", KEY, thin), ("r1d2", KEY, thin)]) == [thin, thin]
    # the record's pooled contours come first: here they say "as decoded", and the lines are not asked
    against = _dec(False, True, 8.0, 5.0, 300)
    got = pool_by_record([("r1d1", KEY, against)] + [(f"r1d{k}", KEY, thin) for k in (2, 3, 4)])
    assert all(g.decided and not g.apply and "contour points" in g.reason for g in got[1:])
    # a drive decided alone against the lines' pooled verdict vetoes it
    decided_no = _dec(False, True, 5.0, 5.0, 0)  # (by evidence the pool does not hold)
    got = pool_by_record([("r1d1", KEY, decided_no)] + [(f"r1d{k}", KEY, thin) for k in (2, 3, 4)])
    assert not any(g.decided for g in got[1:])
    # evidence of fewer than 3 frames (no standard error) is not pooled
    short = replace(thin, plumb=PlumbEvidence(0.9, float("inf"), 40, 2))
    assert und.pooled_plumb([short.plumb, short.plumb]) is None


# ------------------------------------------------------------------------------ build and predict


@pytest.fixture
def no_plumb(monkeypatch) -> None:
    """The contours' evidence alone, as before the plumb-line test: pooling by record is what these
    tests hold, on a blind drive whose own straight edges would otherwise decide it."""
    monkeypatch.setattr(und, "PLUMB_LINES", False)


def _blind(root: Path, through_lens: bool, seed: int) -> Path:
    """One drive cut down to its track nearest the image centre, where the lens moves nothing."""
    generate(root, drives=1, frames=20, seed=seed, config=replace(SynthConfig(), mp4_distorted=through_lens))
    drive = open_drive(find_drives(root)[0])
    centre = min(drive.tracks, key=lambda t: float(np.median(np.hypot(*(
        und.distort_points(drive.intrinsics, np.concatenate(drive.tracks[t].contours).astype(float))
        - np.concatenate(drive.tracks[t].contours)).T))))
    det = drive.files.detections_tracked
    det.write_text("".join(ln + "\n" for ln in det.read_text().splitlines() if int(ln.split()[1]) == centre))
    drive.files.lane_changes.write_text("")
    return root


@pytest.mark.slow
@pytest.mark.parametrize("through_lens", [True, False])
def test_a_drive_the_contours_cannot_tell_is_decided_by_its_straight_edges(tmp_path, through_lens) -> None:
    root = _blind(tmp_path / "drives", through_lens, seed=6)
    (drive,) = [open_drive(f) for f in find_drives(root)]
    d = decide_undistort(drive, "auto")
    assert d.decided and d.apply == through_lens, d.reason
    assert d.points < und.MIN_POINTS and "the contours alone could not tell" in d.reason
    assert d.plumb is not None and (d.plumb.score > 0) == through_lens and "plumb-line score" in d.reason
    rec = d.to_dict()["plumb"]
    assert rec["segments"] == d.plumb.segments >= und.PLUMB_SEGMENTS
    assert abs(rec["score"]) >= und.PLUMB_MARGIN and abs(rec["score"]) >= und.PLUMB_Z * rec["se"]


@pytest.fixture(scope="module")
def record_with_a_blind_drive(tmp_path_factory) -> Path:
    """Two drives through the lens; the second cut down to one track at the image centre, where
    the lens moves nothing: undecided alone, decided by its record."""
    root = tmp_path_factory.mktemp("pool") / "drives"
    generate(root, drives=2, frames=20, seed=6, config=replace(SynthConfig(), mp4_distorted=True))
    drive = open_drive(find_drives(root)[1])
    centre = min(drive.tracks, key=lambda t: float(np.median(np.hypot(*(
        und.distort_points(drive.intrinsics, np.concatenate(drive.tracks[t].contours).astype(float))
        - np.concatenate(drive.tracks[t].contours)).T))))
    det = drive.files.detections_tracked
    det.write_text("".join(ln + "\n" for ln in det.read_text().splitlines() if int(ln.split()[1]) == centre))
    drive.files.lane_changes.write_text("")
    return root


@pytest.mark.slow
@pytest.mark.usefixtures("no_plumb")
def test_an_undecided_drive_says_how_far_the_lens_moves_its_contours(record_with_a_blind_drive) -> None:
    """"cannot tell" gives the most the lens moves any contour point: a few tenths of a pixel, far
    under the labels' own jitter, and no number of frames helps (bench_undistort_weak.py)."""
    seen, blind = (open_drive(f) for f in find_drives(record_with_a_blind_drive))
    pts = np.concatenate([c for t in blind.tracks.values() for c in t.contours]).astype(float)
    most = float(np.hypot(*(und.distort_points(blind.intrinsics, pts) - pts).T).max())
    assert und.largest_shift(blind) == pytest.approx(most) and 0 < most < und.MIN_SHIFT
    d = decide_undistort(blind, "auto")
    assert not d.decided and f"the most it moves any: {most:.2f} px" in d.reason
    assert f"the most it moves any: {most:.2f} px" in und.format_decision(d.to_dict())
    assert und.largest_shift(seen) >= und.MIN_SHIFT  # the other drive's traffic reaches the edges


@pytest.mark.slow
@pytest.mark.usefixtures("no_plumb")
def test_the_build_decides_a_blind_drive_by_its_record_and_says_so(record_with_a_blind_drive, capsys) -> None:
    drives = [open_drive(f) for f in find_drives(record_with_a_blind_drive)]
    alone = [decide_undistort(d, "auto") for d in drives]
    assert alone[0].decided and alone[0].apply and not alone[1].decided and not alone[1].apply
    out = record_with_a_blind_drive.parent / "shards"
    summary, _ = _cli(["build", str(record_with_a_blind_drive), "--out", str(out), "--roi", "x3", "--tte", "0",
                       "--horizon", "8", "--workers", "1", "-q", "--allow-empty"], capsys)
    lines = [ln for ln in summary.splitlines() if ln.startswith("undistort r1d2")]
    assert len(lines) == 1 and "frames undistorted (auto: decided by its record" in lines[0]
    assert "r1d1, r1d2" in lines[0]
    manifest = json.loads((out / "roi-x3" / "tte-0" / "manifest.json").read_text())
    assert schema_errors(manifest, MANIFEST_SCHEMA) == []
    by = {i["drive"]: i["undistort"] for i in manifest["inputs"]}
    assert by["r1d2"]["apply"] and by["r1d2"]["record_drives"] == ["r1d1", "r1d2"]
    assert "record_drives" not in by["r1d1"]


@pytest.mark.slow
@pytest.mark.torch
@pytest.mark.usefixtures("no_plumb")
def test_predict_decides_by_record_as_the_build_does(record_with_a_blind_drive) -> None:
    pytest.importorskip("torch")
    from lcprep.config import BuildConfig
    from lctrain.data.recipe import Recipe
    from lctrain.predict.sweep import undistort_decisions

    recipe = Recipe(BuildConfig(), 3, 40, "roi-x3/tte-20", "0" * 64)
    got = undistort_decisions(find_drives(record_with_a_blind_drive), recipe)
    assert got == {"r1d1": True, "r1d2": True}


@pytest.mark.slow
@pytest.mark.usefixtures("no_plumb")
def test_one_drive_given_alone_is_decided_by_its_record_on_disk(record_with_a_blind_drive, capsys) -> None:
    """preview, export-mcap and predict of the blind drive alone: its record's other drive lies
    beside it, so it is decided as the build of the whole record decides it (undistorted)."""
    blind = record_with_a_blind_drive / "RECORD1" / "DRIVE2"
    assert blind.is_dir()
    out, _ = _cli(["preview", str(blind), "--frame", "3", "--out", str(blind.parent.parent.parent / "f3.png")], capsys)
    assert "undistorted)" in out, out
    mcap = blind.parent.parent.parent / "d2.mcap"
    out, _ = _cli(["export-mcap", str(blind), "--out", str(mcap), "--quiet"], capsys)
    line = [ln for ln in out.splitlines() if ln.startswith("undistort r1d2")]
    assert line and "frames undistorted (auto: decided by its record" in line[0] and "r1d1, r1d2" in line[0]
    (d1,) = decide_undistort_drives([open_drive(find_drives(blind)[0])], "auto")
    assert d1.apply and d1.record_drives == ("r1d1", "r1d2")


@pytest.mark.slow
@pytest.mark.torch
@pytest.mark.usefixtures("no_plumb")
def test_predict_of_the_blind_drive_alone_decides_it_by_its_record(record_with_a_blind_drive) -> None:
    pytest.importorskip("torch")
    from lcprep.config import BuildConfig
    from lctrain.data.recipe import Recipe
    from lctrain.predict.sweep import undistort_decisions

    recipe = Recipe(BuildConfig(), 3, 40, "roi-x3/tte-20", "0" * 64)
    assert undistort_decisions(find_drives(record_with_a_blind_drive / "RECORD1" / "DRIVE2"), recipe) == {"r1d2": True}
