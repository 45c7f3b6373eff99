"""Write synthetic PREVENTION records/drives to disk and return their ground truth."""

from __future__ import annotations

import shutil
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from lcprep._version import __version__
from lcprep.errors import ConfigError
from lcprep.io.jsonio import json_bytes
from lcprep.prevention.model import LaneChange, ManualLabel, Track
from lcprep.synth import writers
from lcprep.synth.detect import Truth, detect
from lcprep.synth.render import Renderer
from lcprep.synth.scenario import Scenario, SynthConfig, plan_drive, seeded_rng

STAGING = ".synth-partial"


@dataclass
class SynthDrive:
    """One written drive and what the reader must give back for it."""

    name: str  # e.g. "r1d2", as DriveFiles.name
    record: int
    drive: int
    path: Path  # the DRIVE folder
    n_frames: int
    fps: float
    width: int
    height: int
    tracks: dict[int, Track]
    events: list[LaneChange]
    labels: list[ManualLabel]
    scenario: Scenario
    track_vehicle: dict[int, int]  # track id -> index into scenario.vehicles
    clean_boxes: dict[int, np.ndarray]  # track id -> un-jittered silhouette boxes per frame


# LiDAR (x forward, y left, z up) to camera (x right, y down, z forward); LiDAR 0.4 m above and
# 0.3 m behind the camera. Radars on the front bumper and the rear corners.
_LIDAR_TO_CAMERA_R = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
_LIDAR_TO_CAMERA_T = np.array([0.0, -0.4, -0.3])


def _transform(tx: float, ty: float, tz: float, yaw_deg: float = 0.0) -> np.ndarray:
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    return np.array([[c, -s, 0, tx], [s, c, 0, ty], [0, 0, 1, tz], [0, 0, 0, 1]], dtype=np.float64)


def _write_record_files(record_dir: Path, scn: Scenario) -> None:
    w = writers
    w.write_text(record_dir / "camera1_intrinsic_calibration.dat",
                 w.intrinsics_text(scn.camera.intrinsics()))
    w.write_text(record_dir / "camera1_extrinsic_calibration.dat",
                 w.extrinsics_text(_LIDAR_TO_CAMERA_R, _LIDAR_TO_CAMERA_T))
    w.write_text(record_dir / "velodyne_extrinsic_calibration.dat",
                 w.transform_text(_transform(1.2, 0.0, 2.05)))
    for k, tf in enumerate((_transform(3.7, 0.0, 0.45), _transform(-0.9, 0.8, 0.5, 135.0),
                            _transform(-0.9, -0.8, 0.5, -135.0)), start=1):
        w.write_text(record_dir / f"radar{k}_extrinsic_calibration.dat", w.transform_text(tf))


def _provenance(scn: Scenario, raw: bool) -> str:
    doc = {
        "generator": "lcprep synth",
        "lcprep_version": __version__,
        "seed": scn.seed,
        "record": scn.record,
        "drive": scn.drive,
        "raw": raw,
        "config": asdict(scn.config),
    }
    return json_bytes(doc, ensure_ascii=True, allow_nan=True).decode()


def odd_rows(scn: Scenario, truth: Truth) -> tuple[list[LaneChange], list[tuple[int, int, int, int]]]:
    """Label rows outside the documented values, as real files may hold them (``odd_rows``).

    Events (on a long track without a lane change, inside its frames): one of type 7 and one
    right lane change with blinker 2. Detections: a repeat of a detection under id 0 and one under
    the negated id, written after the original (whose line then wins). None of them changes a
    track; the reader counts each.
    """
    busy = {e.id_d for e in truth.events}
    calm = [t for tid, t in truth.tracks.items() if tid not in busy and len(t) >= 12]
    if not calm:
        return [], []
    t = max(calm, key=lambda t: (len(t), -t.track_id))
    f = t.frames.tolist()
    n = len(f)
    events = [
        LaneChange(-1, t.track_id, 7, f[1], f[n // 4], f[n // 2], 1),
        LaneChange(-1, t.track_id, 4, f[n // 2], f[(2 * n) // 3], f[n - 2], 2),
    ]
    dets = [(f[2], 0, t.track_id, 2), (f[3], -t.track_id, t.track_id, 3)]
    return events, dets


def file_events(events: list[LaneChange]) -> list[LaneChange]:
    """Events in file order (by f0, stable), each with its 1-based line."""
    order = sorted(events, key=lambda e: e.f0)
    return [replace(e, line=k) for k, e in enumerate(order, start=1)]


def _write_drive(stage: Path, scn: Scenario, truth: Truth, raw: bool, progress: bool) -> None:
    w = writers
    layouts = [stage / "processed_data"] + ([stage] if raw else [])
    odd_dets = odd_rows(scn, truth)[1] if scn.config.odd_rows else []
    for base in layouts:
        det = base / "detection_camera1"
        w.write_lines(det / "detections_tracked.txt", w.detection_lines(truth.tracks, odd_dets))
        w.write_text(det / "lane_changes.txt", w.lane_changes_text(truth.events))
        w.write_text(det / "labels.txt", w.labels_text(truth.labels))
        jitter = seeded_rng(scn.seed, scn.record, scn.drive, 5).integers(0, 800, scn.n_frames)
        start_us = 1_546_300_800_000_000 + scn.record * 10**10 + scn.drive * 10**9
        w.write_text(base / "logs" / "log_camera1.txt",
                     w.camera_log_text(scn.n_frames, scn.fps, start_us, jitter,
                                       scn.config.cloud_lead + scn.drive))
    w.write_text(stage / "synth.json", _provenance(scn, raw))

    cam = scn.camera
    sink = w.VideoSink(stage / "video_camera1.mp4", stage / "video_camera1.raw" if raw else None,
                       cam.width, cam.height, scn.fps, mp4_distorted=scn.config.mp4_distorted)
    renderer = Renderer(scn)
    lens = raw or scn.config.mp4_distorted  # someone needs the camera's (distorted) image
    try:
        for i in tqdm(range(scn.n_frames), desc=f"r{scn.record}d{scn.drive}", unit="frame",
                      disable=None if progress else True, leave=False):
            if lens:
                sink.write(*renderer.views(i))
            else:
                sink.write(renderer.frame(i))
    except BaseException:
        sink.abort()
        raise
    sink.close()


def generate(
    out: str | Path,
    *,
    records: int = 1,
    drives: int = 2,
    frames: int = 400,
    seed: int = 0,
    raw: bool = False,
    config: SynthConfig | None = None,
    overwrite: bool = False,
    progress: bool = False,
) -> list[SynthDrive]:
    """Write ``records`` x ``drives`` synthetic drives under ``out`` (web layout; with ``raw``
    also the toolkit layout and raw Bayer video) and return their ground truth.

    ``frames`` overrides ``config.frames``. A drive folder appears only once complete; existing
    drives are an error unless ``overwrite``.
    """
    if records < 1 or drives < 1:
        raise ConfigError(f"records and drives must be >= 1, got {records} and {drives}")
    cfg = replace(config or SynthConfig(), frames=frames)
    cfg.validate()
    root = Path(out)
    targets = [(r, d, root / f"RECORD{r}" / f"DRIVE{d}") for r in range(1, records + 1)
               for d in range(1, drives + 1)]
    existing = [str(p) for _, _, p in targets if p.exists()]
    if existing and not overwrite:
        raise ConfigError(f"{existing[0]} already exists (use --overwrite to replace it)")

    # Plan every drive before writing any, so a bad option leaves nothing half-written.
    plans = []
    for r, d, final in targets:
        scn = plan_drive(seed, r, d, cfg)
        truth = detect(scn)
        if cfg.odd_rows:
            truth = replace(truth, events=file_events(truth.events + odd_rows(scn, truth)[0]))
        if not truth.tracks:
            raise ConfigError(
                f"drive RECORD{r}/DRIVE{d} would hold no detected vehicle (an empty "
                f"detections_tracked.txt is not a valid drive): raise --frames ({cfg.frames}) "
                f"or --vehicles ({cfg.vehicles})")
        plans.append((r, d, final, scn, truth))

    result: list[SynthDrive] = []
    staging = root / STAGING
    for r, d, final, scn, truth in plans:
        stage = staging / f"RECORD{r}-DRIVE{d}"
        if stage.exists():
            shutil.rmtree(stage)  # left over from an interrupted run
        stage.mkdir(parents=True)
        _write_drive(stage, scn, truth, raw, progress)
        _write_record_files(final.parent, scn)
        if final.exists():
            old = staging / f"RECORD{r}-DRIVE{d}.old"
            final.rename(old)
            stage.rename(final)
            shutil.rmtree(old)
        else:
            stage.rename(final)
        result.append(SynthDrive(
            name=f"r{r}d{d}", record=r, drive=d, path=final, n_frames=cfg.frames, fps=cfg.fps,
            width=scn.camera.width, height=scn.camera.height, tracks=truth.tracks,
            events=truth.events, labels=truth.labels, scenario=scn,
            track_vehicle=truth.track_vehicle, clean_boxes=truth.clean_boxes,
        ))
    if staging.exists() and not any(staging.iterdir()):
        staging.rmdir()
    return result
