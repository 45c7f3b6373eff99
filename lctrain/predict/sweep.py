"""`lctrain predict`: a trained model over whole drives, every vehicle, every frame.

For each drive: the reader parses it; the planner's sweep (``lcprep.pipeline.plan.sweep_drive``) lists, for
every track of a kept category, the window of the model's horizon ending at each frame on the
stride where the vehicle can be cut as a build cuts it; the one-pass extractor (with the build's ROI size limit) decodes the video
once and computes each crop and flow field once per track, sharing them across the overlapping
windows (so a stride-1 sweep costs per vehicle-frame, not per window x horizon); ``InputMaker``
applies the dataset's codec round trip and the eval transform; batches go to the device. Inputs
are made with the build config of the dataset the checkpoint was trained on (lctrain.predict.recipe).

Drives are spread over ``workers`` processes (lcprep's engine); each loads the checkpoint once.
Output: PRED/predictions.parquet (drive, track_id, frame, p_NLC, p_LLC, p_RLC; sorted), PRED/
predict.json (provenance and counts), and PRED/<drive>.mcap (lctrain.predict.mcap).
"""

from __future__ import annotations

import io
import json
import os
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lcprep.errors import ConfigError
from lcprep.io import atomic_write_bytes
from lcprep.pipeline import Extracted, ExtractStats, Failed, extract_windows, sweep_drive
from lcprep.prevention import DriveFiles
from lctrain.anticipation.score import CLASSES, COLUMNS, PROB_COLUMNS
from lctrain.fit import checkpoint as ckpt
from lctrain.fit.config import FitConfig
from lctrain.models.bundle import fused_probs, part_logits

from .inputs import InputMaker, sweep_horizon
from .recipe import Recipe, recipe_from_checkpoint


@dataclass
class Model:
    cfg: FitConfig
    parts: dict[str, torch.nn.Module]
    recipe: Recipe
    device: torch.device
    checkpoint: str
    epoch: int


def load_model(checkpoint: str | Path, device: str = "auto", manifest: str | None = None) -> Model:
    """The checkpoint's parts in eval mode on the device, and the recipe of its training dataset."""
    from lctrain.fit.evaluate import parts_from_checkpoint
    from lctrain.fit.train import resolve_device

    dev = resolve_device(device)
    state = ckpt.load(checkpoint)
    classes = tuple(state.get("classes", ()))
    if classes != CLASSES:
        raise ConfigError(f"{checkpoint}: predicts classes {list(classes)}; predict writes p_NLC, p_LLC, p_RLC "
                          f"and needs a model of exactly {list(CLASSES)}")
    recipe = recipe_from_checkpoint(state, str(checkpoint), manifest)
    cfg, parts = parts_from_checkpoint(state, dev)
    for m in parts.values():
        m.eval()
    if cfg.horizon > recipe.stored_horizon:
        raise ConfigError(f"{checkpoint}: trained on --horizon {cfg.horizon} but its dataset stores {recipe.stored_horizon} frames")
    return Model(cfg, parts, recipe, dev, str(checkpoint), int(state.get("epoch", 0)))


@torch.no_grad()
def batch_probs(model: Model, items: Sequence[dict]) -> np.ndarray:
    """Fused class probabilities (n, 3) of a list of transform outputs, as eval computes them."""
    from lctrain.fit.evaluate import autocast

    batch = {k: torch.stack([it[k] for it in items]).to(model.device) for k in ("spatial", "temporal")
             if k in items[0]}
    logits: list[torch.Tensor] = []
    with autocast(model.device, model.cfg.amp):
        for name, m in model.parts.items():
            logits += part_logits(name, m, batch)
    return fused_probs(logits).float().cpu().numpy()


@dataclass
class DriveResult:
    drive: str
    track_id: np.ndarray  # (n,) int64
    frame: np.ndarray  # (n,) int64, the window's last (label) frame
    probs: np.ndarray  # (n, 3) float32
    boxes: np.ndarray  # (n, 4) float32, the vehicle box at that frame (for the MCAP)
    windows: int = 0  # planned by the sweep
    failed: int = 0  # windows over unreadable frames / past the video end
    stats: dict[str, int] = field(default_factory=dict)
    round_trips: int = 0  # JPEG strips encoded + decoded
    seconds: float = 0.0
    mcap: str | None = None

    @property
    def rows(self) -> int:
        return len(self.frame)


def _batched(items: Iterator[tuple[Extracted, dict]], size: int) -> Iterator[list[tuple[Extracted, dict]]]:
    batch: list[tuple[Extracted, dict]] = []
    for it in items:
        batch.append(it)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch


@dataclass
class Sweep:
    """A drive's sweep in progress: its windows, and counters filled while it is consumed."""

    windows: list
    stats: ExtractStats = field(default_factory=ExtractStats)
    failed: int = 0
    maker: InputMaker | None = None


def sweep_inputs(recipe: Recipe, spec, drive, stride: int = 1) -> tuple[Sweep, Iterator[tuple[Extracted, dict]]]:
    """The sweep windows of a parsed drive and an iterator of (extracted window, model inputs),
    in the order windows finish (by last frame). Windows over unreadable frames are counted in
    ``Sweep.failed`` and left out."""
    h = sweep_horizon(recipe, spec)
    sw = Sweep(sweep_drive(drive, recipe.build, h, stride))
    sw.maker = InputMaker(recipe, spec)
    # Cut exactly as the training dataset's build cut (its ROI size limit, anchor, box mark and
    # undistortion): a window it skips as roi-too-large is skipped here.
    out = extract_windows(drive, sw.windows, recipe.build, recipe.scale, sw.stats)

    def run() -> Iterator[tuple[Extracted, dict]]:
        for item in out:
            if isinstance(item, Failed):
                sw.failed += 1
                continue
            yield item, sw.maker(item)

    return sw, run()


def predict_drive(model: Model, drive, stride: int = 1, batch_size: int = 32) -> DriveResult:
    """Probabilities of every sweep window of one parsed drive."""
    t0 = time.perf_counter()
    sw, items = sweep_inputs(model.recipe, model.cfg.input_spec(train=False), drive, stride)
    tracks, frames, probs, boxes = [], [], [], []
    for batch in _batched(items, batch_size):
        probs.append(batch_probs(model, [it for _, it in batch]))
        for ex, _ in batch:
            tracks.append(ex.window.track_id)
            frames.append(ex.window.last)
            boxes.append(ex.window.boxes[-1])
    return DriveResult(
        drive=drive.name,
        track_id=np.asarray(tracks, dtype=np.int64),
        frame=np.asarray(frames, dtype=np.int64),
        probs=np.concatenate(probs).astype(np.float32) if probs else np.zeros((0, 3), np.float32),
        boxes=np.asarray(boxes, dtype=np.float32).reshape(-1, 4),
        windows=len(sw.windows),
        failed=sw.failed,
        stats={k: int(v) for k, v in vars(sw.stats).items()},
        round_trips=sw.maker.round_trips if sw.maker else 0,
        seconds=time.perf_counter() - t0,
    )


# ----------------------------------------------------------------------------- drives over workers


@dataclass(frozen=True)
class DriveJob:
    """One drive's work for a worker process: picklable, names files only."""

    files: DriveFiles
    checkpoint: str
    manifest: str | None
    device: str
    stride: int
    batch_size: int
    out: str
    mcap: bool
    threads: int  # torch threads in this worker (0: leave torch's default)
    lookahead_s: float
    threshold: float | None


_MODELS: dict[tuple, Model] = {}  # per process: a worker loads the checkpoint once


def _model_for(job: DriveJob) -> Model:
    key = (job.checkpoint, os.stat(job.checkpoint).st_mtime_ns, job.manifest, job.device)
    m = _MODELS.get(key)
    if m is None:
        _MODELS.clear()
        m = _MODELS[key] = load_model(job.checkpoint, job.device, job.manifest)
    return m


def run_drive(job: DriveJob) -> DriveResult:
    """Open, predict and (optionally) export one drive; runs in a worker process or in-process."""
    from lcprep.prevention import open_drive

    if job.threads > 0:
        torch.set_num_threads(job.threads)
    model = _model_for(job)
    drive = open_drive(job.files, frame_offset=model.recipe.build.frame_offset)
    res = predict_drive(model, drive, job.stride, job.batch_size)
    # Only the arrays travel back to the parent; the MCAP is written here, beside the drive's data.
    if job.mcap:
        from .mcap import write_prediction_mcap

        path = Path(job.out) / f"{drive.name}.mcap"
        write_prediction_mcap(drive, res, path, model.recipe.scale, job.lookahead_s, job.threshold)
        res.mcap = path.name
    return res


# ------------------------------------------------------------------------------------- outputs


def predictions_table(results: Sequence[DriveResult]):
    """One pyarrow table, rows sorted by (drive, track_id, frame)."""
    import pyarrow as pa

    drive = np.concatenate([np.full(r.rows, r.drive, dtype=object) for r in results]) if results else np.zeros(0, object)
    track = np.concatenate([r.track_id for r in results]) if results else np.zeros(0, np.int64)
    frame = np.concatenate([r.frame for r in results]) if results else np.zeros(0, np.int64)
    probs = np.concatenate([r.probs for r in results]) if results else np.zeros((0, 3), np.float32)
    order = np.lexsort((frame, track, drive.astype(str))) if len(frame) else np.zeros(0, np.int64)
    cols = {
        "drive": pa.array(drive[order].tolist(), type=pa.string()),
        "track_id": pa.array(track[order], type=pa.int64()),
        "frame": pa.array(frame[order], type=pa.int64()),
    }
    for i, name in enumerate(PROB_COLUMNS):
        cols[name] = pa.array(probs[order, i], type=pa.float32())
    table = pa.table(cols)
    assert tuple(table.column_names) == COLUMNS
    return table


def write_parquet(table, path: str | Path) -> None:
    import pyarrow.parquet as pq

    buf = io.BytesIO()
    pq.write_table(table, buf, compression="zstd")
    atomic_write_bytes(path, buf.getvalue())


@dataclass
class PredictReport:
    out: Path
    drives: list[DriveResult]
    rows: int
    seconds: float
    record: dict[str, Any]
    anticipation: dict[str, Any] | None = None


def find_drive_files(sources: Sequence[str | Path]) -> list[DriveFiles]:
    from lcprep.prevention import find_drives

    if not sources:
        raise ConfigError("no DRIVE_OR_ROOT given: name at least one drive, record or root folder")
    found: dict[str, DriveFiles] = {}
    for src in sources:
        for files in find_drives(src):
            if files.name in found:
                raise ConfigError(f"drive {files.name} is given twice ({files.drive_dir})")
            found[files.name] = files
    return [found[k] for k in sorted(found)]


def predict(
    checkpoint: str | Path,
    sources: Sequence[str | Path],
    out: str | Path,
    *,
    stride: int = 1,
    device: str = "auto",
    batch_size: int | None = None,
    workers: int = 1,
    mcap: bool = True,
    manifest: str | None = None,
    asked: dict[str, Any] | None = None,
    evaluate: bool = False,
    lookahead_s: float = 4.0,
    threshold: float | None = None,
    threads: int = 0,
    progress: bool = True,
) -> PredictReport:
    """Predict every drive under ``sources`` into ``out`` (see the module doc)."""
    from lcprep import __version__
    from lcprep.engine import InProcessEngine, ProcessEngine

    from .recipe import refuse_differences

    t0 = time.perf_counter()
    checkpoint = str(checkpoint)
    model = load_model(checkpoint, device, manifest)  # checks before any drive is touched
    refuse_differences(model.recipe, model.cfg.horizon, asked or {})
    files = find_drive_files(sources)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: not a folder")
    out.mkdir(parents=True, exist_ok=True)
    bs = batch_size or model.cfg.batch_size
    cores = max(1, len(os.sched_getaffinity(0))) if hasattr(os, "sched_getaffinity") else max(1, os.cpu_count() or 1)
    workers = max(1, min(workers, len(files) or 1))
    # Torch's intra-op threads: each worker gets its share of the cores unless told (0 = torch's
    # default in-process). On a loaded machine one thread per process is much faster than two.
    threads = threads if threads > 0 else (0 if workers == 1 else max(1, cores // workers))
    jobs = [DriveJob(f, checkpoint, manifest, device, stride, bs, str(out), mcap, threads, lookahead_s, threshold)
            for f in files]
    if workers == 1:
        if threads > 0:
            torch.set_num_threads(threads)
        _MODELS.clear()
        _MODELS[(checkpoint, os.stat(checkpoint).st_mtime_ns, manifest, device)] = model
        engine: Any = InProcessEngine()
    else:
        engine = ProcessEngine(workers)
    results: list[DriveResult] = []
    for res in engine.map(run_drive, jobs):
        results.append(res)
        if progress:
            rate = res.rows / res.seconds if res.seconds > 0 else 0.0
            print(f"predict {res.drive}: {res.rows} vehicle-frames of {len(set(res.track_id.tolist()))} tracks "
                  f"in {res.seconds:.1f} s ({rate:.1f}/s)", file=sys.stderr)
    results.sort(key=lambda r: r.drive)
    table = predictions_table(results)
    write_parquet(table, out / "predictions.parquet")
    from lctrain.fit.report import versions

    record = {
        "format": "lctrain-predictions",
        "format_version": 1,
        "checkpoint": os.path.basename(checkpoint),
        "epoch": model.epoch,
        "model": model.cfg.model,
        "horizon": model.cfg.horizon,
        "sweep_horizon": sweep_horizon(model.recipe, model.cfg.input_spec(train=False)),
        "stride": stride,
        "inputs": model.recipe.describe(),
        "columns": list(COLUMNS),
        "rows": table.num_rows,
        "drives": [
            {"drive": r.drive, "rows": r.rows, "tracks": len(set(r.track_id.tolist())), "windows": r.windows,
             "failed_windows": r.failed, "frames_decoded": r.stats.get("frames", 0),
             "crops": r.stats.get("crops", 0), "flows": r.stats.get("flows", 0),
             "jpeg_round_trips": r.round_trips, "mcap": r.mcap}
            for r in results
        ],
        "lcprep_version": __version__,
        "versions": versions(),
    }
    atomic_write_bytes(out / "predict.json", (json.dumps(record, indent=1, sort_keys=True) + "\n").encode())
    report = PredictReport(out, results, table.num_rows, time.perf_counter() - t0, record)
    if evaluate:
        from lctrain.anticipation.report import run

        report.anticipation = run(out / "predictions.parquet", sources, out / "anticipation", lookahead_s, threshold)
    return report
