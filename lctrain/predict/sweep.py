"""`lctrain predict`: a trained model over whole drives, every vehicle, every frame.

For each drive: the reader parses it; the planner's sweep (``lcprep.pipeline.plan.sweep_drive``) lists, for
every track of a kept category, the window of the model's horizon ending at each frame on the
stride where the vehicle can be cut as a build cuts it; the windows are cut into units by the
chunk of ``CHUNK_FRAMES`` frames their last frame falls in. Per unit, the one-pass extractor (with
the build's ROI size limit and its lens correction of only the pixels the crops read) decodes the
unit's frames once and computes each crop and flow field once per track, sharing them across the
overlapping windows (so a stride-1 sweep costs per vehicle-frame, not per window x horizon);
``InputMaker`` applies the dataset's codec round trip and the eval transform, and the unit's
windows are stacked into batches. Inputs are made with the build config of the dataset the
checkpoint was trained on (lctrain.data.recipe).

With ``workers`` > 1 the units run in that many DataLoader worker processes (one core each) that
feed the model in this process, so a GPU does not wait on one core; units and batches are the same
for any ``workers``, and so are the predictions. Output: PRED/predictions.parquet (drive,
track_id, frame, p_NLC, p_LLC, p_RLC; sorted), PRED/predict.json (provenance and counts), and
PRED/<drive>.mcap (lctrain.predict.mcap).
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import IterableDataset, get_worker_info

from lcprep.errors import ConfigError, shown
from lcprep.io import atomic_write_bytes, atomic_write_json
from lcprep.pipeline import Extracted, ExtractStats, Failed, extract_windows, sweep_drive
from lcprep.prevention import DriveFiles
from lctrain.anticipation.score import CLASSES, COLUMNS, PROB_COLUMNS
from lctrain.data.recipe import Recipe
from lctrain.data.transforms import reads_flow
from lctrain.fit.config import FitConfig
from lctrain.fit.state import TrainingState
from lctrain.models.bundle import fused_probs, part_logits, scored_logits

from .inputs import InputMaker, sweep_horizon

log = logging.getLogger(__name__)


@dataclass
class Model:
    cfg: FitConfig
    parts: dict[str, torch.nn.Module]
    recipe: Recipe
    device: torch.device
    checkpoint: str
    epoch: int
    amp: bool = True  # the training run's AMP option (used on CUDA only)


def load_model(checkpoint: str | Path, device: str = "auto", manifest: str | None = None) -> Model:
    """The checkpoint's parts in eval mode on the device, and the recipe of its training dataset."""
    from lctrain.fit.train import resolve_device

    dev = resolve_device(device)
    state = TrainingState.load(checkpoint)
    classes = state.classes
    if classes != CLASSES:
        raise ConfigError(f"{checkpoint}: predicts {len(classes)} classes {shown(classes)}; predict writes p_NLC, "
                          f"p_LLC, p_RLC and needs a model of exactly {list(CLASSES)}")
    recipe = state.recipe(manifest)
    cfg, parts = state.config(), state.parts(dev)
    for m in parts.values():
        m.eval()
    if cfg.horizon > recipe.stored_horizon:
        raise ConfigError(f"{checkpoint}: trained on --horizon {cfg.horizon} but its dataset stores "
                          f"{recipe.stored_horizon} frames")
    return Model(cfg, parts, recipe, dev, str(checkpoint), state.epoch, state.options().amp)


def batch_probs(model: Model, items: Sequence[dict]) -> np.ndarray:
    """Fused class probabilities (n, 3) of a list of transform outputs, as eval computes them."""
    return forward(model, {k: torch.stack([it[k] for it in items]) for k in ("spatial", "temporal", "trajectory")
                           if k in items[0]})


@torch.no_grad()
def forward(model: Model, batch: dict[str, Any]) -> np.ndarray:
    """Fused class probabilities (n, 3) of a batch of stacked ``spatial`` / ``temporal`` / ``trajectory`` inputs."""
    from lctrain.fit.evaluate import autocast

    batch = {k: batch[k].to(model.device) for k in INPUT_KEYS if k in batch}
    logits: list[torch.Tensor] = []
    with autocast(model.device, model.amp):
        for name, m in model.parts.items():
            logits += scored_logits(name, part_logits(name, m, batch))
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
    unused: dict[str, int] = field(default_factory=dict)  # what the drive holds that no window can use
    round_trips: int = 0  # JPEG strips encoded + decoded
    seconds: float = 0.0
    mcap: str | None = None

    @property
    def rows(self) -> int:
        return len(self.frame)


@dataclass
class Sweep:
    """A drive's sweep in progress: its windows, and counters filled while it is consumed."""

    windows: list
    stats: ExtractStats = field(default_factory=ExtractStats)
    failed: int = 0
    maker: InputMaker | None = None


def sweep_inputs(recipe: Recipe, spec, drive, stride: int = 1,
                 undistort: bool | None = None) -> tuple[Sweep, Iterator[tuple[Extracted, dict]]]:
    """The sweep windows of a parsed drive and an iterator of (extracted window, model inputs),
    in the order windows finish (by last frame). Windows over unreadable frames are counted in
    ``Sweep.failed`` and left out. ``undistort``: the drive's decision when the caller has made it
    (``undistort_decisions``, pooled by record); None: the build's rule for this drive alone."""
    h = sweep_horizon(recipe, spec)
    sw = Sweep(sweep_drive(drive, recipe.build, h, stride))
    sw.maker = InputMaker(recipe, spec)
    # Cut exactly as the training dataset's build cut (its ROI size limit, anchor, box mark and
    # undistortion): a window it skips as roi-too-large is skipped here.
    # No Farneback for a model that reads no flow (its inputs do not depend on the fields).
    out = extract_windows(drive, sw.windows, recipe.build, recipe.scale, sw.stats, undistort=undistort,
                          flow=reads_flow(spec.model))

    def run() -> Iterator[tuple[Extracted, dict]]:
        for item in out:
            if isinstance(item, Failed):
                sw.failed += 1
                continue
            yield item, sw.maker(item)

    return sw, run()


# Problems of the parsed drive (lcprep.prevention's checks, which count them exactly) that mean
# labels no prediction covers: named in predict.json and on stderr rather than dropped in silence.
_UNUSED_PROBLEMS = {"detection-outside-video": "detections_outside_video",
                    "event-outside-video": "events_outside_video"}
UNUSED_TEXT = {
    "detections_outside_video": "detection rows on frames outside the video",
    "events_outside_video": "lane changes with frames outside the video",
    "tracks_shorter_than_horizon": "tracks shorter than the horizon",
}


def unused_counts(drive, categories, horizon: int) -> dict[str, int]:
    """What of ``drive`` no prediction can cover, counted exactly: detection rows and lane changes
    outside the video's frames, and tracks of the kept categories shorter than the horizon."""
    counts = dict.fromkeys(UNUSED_TEXT, 0)
    for p in drive.problems:
        if p.code in _UNUSED_PROBLEMS:
            counts[_UNUSED_PROBLEMS[p.code]] += int(p.count)
    counts["tracks_shorter_than_horizon"] = sum(
        1 for t in drive.tracks.values() if t.category in categories and len(t) and t.last - t.first + 1 < horizon
    )
    return counts


def unused_line(drive: str, counts: dict[str, int], horizon: int) -> str | None:
    """The one stderr line naming what a drive holds that predict cannot use (None: nothing)."""
    parts = [f"{n} {UNUSED_TEXT[k]}" + (f" ({horizon} frames)" if k == "tracks_shorter_than_horizon" else "")
             for k, n in counts.items() if n]
    return f"predict {drive}: not predicted: {', '.join(parts)} (counted in predict.json)" if parts else None


# Label frames per work unit: a unit predicts the windows whose last frame falls in its chunk and
# decodes from the first frame they need, so the horizon's frames before the chunk are decoded, cut
# and flowed twice (19 of 400 frames at horizon 20: ~5 % more extractor work for any --workers).
# Units and their batches do not depend on --workers, so neither do the predictions.
CHUNK_FRAMES = 400


@dataclass(frozen=True)
class DriveSweep:
    """A drive's sweep cut into units: what a worker needs to make the inputs of any unit."""

    index: int  # the drive's place in the run
    drive: Any  # lcprep Drive (parsed)
    undistort: bool  # the build's per-drive rule, decided once
    units: tuple[tuple[int, tuple], ...]  # (chunk, windows of that chunk in sweep order)
    windows: int


def drive_sweep(recipe: Recipe, spec, drive, stride: int = 1, index: int = 0,
                undistort: bool | None = None) -> DriveSweep:
    """The drive's sweep windows, by the chunk of frames their last frame falls in. ``undistort``:
    the drive's decision when the caller has made it (``undistort_decisions``); None: decided here."""
    from lcprep.prevention import decide_undistort

    # The build's own per-drive rule (its config's --undistort mode): a raw drive is cut from
    # undistorted frames, as its training samples were.
    if undistort is None:
        undistort = decide_undistort(drive, recipe.build.undistort).apply
    windows = sweep_drive(drive, recipe.build, sweep_horizon(recipe, spec), stride)
    chunks: dict[int, list] = {}
    for w in windows:
        chunks.setdefault(w.last // CHUNK_FRAMES, []).append(w)
    return DriveSweep(index, drive, undistort, tuple((c, tuple(chunks[c])) for c in sorted(chunks)), len(windows))


def unit_batches(recipe: Recipe, spec, ds: DriveSweep, unit: int, batch_size: int,
                 slots: BatchSlots | None = None) -> Iterator[dict[str, Any]]:
    """The model's input batches of one unit, then a last item with its counts (``"end"``).

    Each batch: ``drive``, ``unit``, ``seq`` (its place in the unit), ``track_id``, ``frame`` and
    ``boxes`` of its rows (numpy), and the stacked ``spatial`` / ``temporal`` / ``trajectory`` tensors;
    in a worker with ``slots``, stacked into one of its reused shared buffers, named by ``slot``.
    Batches are cut from the unit's windows in the order they finish, so a unit's batches are always
    the same."""
    _, windows = ds.units[unit]
    maker = InputMaker(recipe, spec)
    stats = ExtractStats()
    # Cut exactly as the training dataset's build cut (its ROI size limit, anchor, box mark and
    # undistortion, decided once per drive): a window it skips as roi-too-large is skipped here.
    # No Farneback for a model that reads no flow (its inputs do not depend on the fields).
    out = extract_windows(ds.drive, windows, recipe.build, recipe.scale, stats, undistort=ds.undistort,
                          flow=reads_flow(spec.model))
    failed, seq, rows, inputs = 0, 0, [], []

    def batch() -> dict[str, Any]:
        # The row columns are small numpy arrays: pickled by value, where a tensor would cost a new
        # shared-memory segment each on its way to the parent.
        item: dict[str, Any] = {
            "drive": ds.index, "unit": unit, "seq": seq,
            "track_id": np.asarray([w.track_id for w in rows], dtype=np.int64),
            "frame": np.asarray([w.last for w in rows], dtype=np.int64),
            "boxes": np.asarray([w.boxes[-1] for w in rows], dtype=np.float32).reshape(-1, 4),
        }
        keys = [k for k in INPUT_KEYS if k in inputs[0]]
        if slots is not None and get_worker_info() is not None:
            item["slot"] = slot = slots.take()
            for k in keys:
                item[k] = slots.stack(slot, k, [it[k] for it in inputs], batch_size)
        else:
            for k in keys:
                item[k] = torch.stack([it[k] for it in inputs])
        return item

    for ex in out:
        if isinstance(ex, Failed):
            failed += 1
            continue
        rows.append(ex.window)
        inputs.append(maker(ex))
        if len(rows) == batch_size:
            yield batch()
            seq, rows, inputs = seq + 1, [], []
    if rows:
        yield batch()
    yield {"drive": ds.index, "unit": unit, "end": True, "failed": failed, "round_trips": maker.round_trips,
           "stats": {k: int(v) for k, v in vars(stats).items()}}


INPUT_KEYS = ("spatial", "temporal", "trajectory")
# Batches of one worker in flight at once: the loader's prefetch (2), the one the model reads, and
# one spare, so a worker rarely waits for a buffer.
SLOTS_PER_WORKER = 4


class BatchSlots:
    """Shared-memory batch buffers that each worker reuses once the model here has read them.

    A batch stacked into fresh shared memory costs a new segment, its page faults in the worker and
    again in this process (~11 ms for an 18 MB disjoint batch, about as much as cutting it); a
    reused one costs neither: torch maps a shared storage this process still holds from its cache.
    Each worker stacks into its ``SLOTS_PER_WORKER`` buffers in turn, after taking one from its
    semaphore; this process gives it back (``release``) after the forward pass, keeping a reference
    so the next batch in that buffer arrives mapped. A worker's batches are read in the order it
    sent them, so the buffer given back is always the oldest: the next in turn."""

    def __init__(self, workers: int, slots: int = SLOTS_PER_WORKER):
        import multiprocessing as mp

        ctx = mp.get_context("fork")
        self.slots = slots
        self.free = [ctx.Semaphore(slots) for _ in range(workers)]
        self._turn = 0  # per worker process (each has its own copy after the fork)
        self._bufs: dict[tuple[int, str], torch.UntypedStorage] = {}
        self._held: dict[tuple[int, int], list[torch.Tensor]] = {}

    def take(self) -> tuple[int, int]:
        """(worker, buffer) for the next batch, in a worker; waits while all its buffers are read."""
        wid = get_worker_info().id
        self.free[wid].acquire()
        slot, self._turn = self._turn, (self._turn + 1) % self.slots
        return wid, slot

    def stack(self, slot: tuple[int, int], key: str, tensors: list[torch.Tensor], batch_size: int) -> torch.Tensor:
        """torch.stack of ``tensors`` into the buffer ``slot`` holds for ``key`` (a view of its first rows)."""
        first = tensors[0]
        need = batch_size * first.numel() * first.element_size()
        buf = self._bufs.get((slot[1], key))
        if buf is None or buf.nbytes() < need:
            buf = self._bufs[(slot[1], key)] = first.untyped_storage()._new_shared(need)
        out = first.new_empty(0).set_(buf, 0, (len(tensors), *first.shape))
        return torch.stack(tensors, out=out)

    def release(self, item: dict[str, Any]) -> None:
        """After the model has read a worker's batch: its buffer may be written again."""
        wid, slot = item["slot"]
        self._held[(wid, slot)] = [item[k] for k in INPUT_KEYS if k in item]
        self.free[wid].release()


class UnitStream(IterableDataset):
    """Every unit of some drives' sweeps, as ``unit_batches`` items. In DataLoader worker processes
    each worker takes the next unit not yet taken (a counter shared through fork), so units spread
    by their cost; the parent sorts what comes back by (drive, unit, seq)."""

    def __init__(self, recipe: Recipe, spec, sweeps: Sequence[DriveSweep], batch_size: int,
                 slots: BatchSlots | None = None):
        import multiprocessing as mp

        self.recipe, self.spec, self.batch_size, self.slots = recipe, spec, batch_size, slots
        self.sweeps = list(sweeps)
        self.todo = [(i, u) for i, ds in enumerate(self.sweeps) for u in range(len(ds.units))]
        self.next = mp.get_context("fork").Value("l", 0)

    def __iter__(self) -> Iterator[dict[str, Any]]:
        while True:
            with self.next.get_lock():
                k = self.next.value
                self.next.value = k + 1
            if k >= len(self.todo):
                return
            i, u = self.todo[k]
            yield from unit_batches(self.recipe, self.spec, self.sweeps[i], u, self.batch_size, self.slots)


@contextlib.contextmanager
def opencv_pool_stopped() -> Iterator[None]:
    """OpenCV's thread pool stopped while workers are forked (and restored after). A forked child
    inherits the pool's state but not its threads, and ``cv2.setNumThreads`` there then waits on
    them forever: predict's workers hung so once the parent had used cv2 (undistortion decisions)."""
    import cv2

    n = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setNumThreads(n)


def _collect(model: Model, items: Any, n_drives: int, on_batch: Any,
             slots: BatchSlots | None = None) -> tuple[dict, dict]:
    """Every batch of ``items`` through the model: the rows per drive as (unit, seq, part), and
    the units' end records per drive. A batch in a worker's buffer gives it back once read."""
    got: dict[int, list[tuple[int, int, dict]]] = {i: [] for i in range(n_drives)}
    ends: dict[int, list[dict]] = {i: [] for i in range(n_drives)}
    for it in items:
        d = int(it["drive"])
        if it.get("end"):
            ends[d].append(it)
            continue
        probs = forward(model, it)
        if slots is not None and "slot" in it:
            slots.release(it)
        got[d].append((int(it["unit"]), int(it["seq"]), {"track_id": np.asarray(it["track_id"]),
                                                          "frame": np.asarray(it["frame"]),
                                                          "boxes": np.asarray(it["boxes"]), "probs": probs}))
        if on_batch is not None:
            on_batch(len(probs))
    return got, ends


def _init_extractor(_: int) -> None:
    # One core per worker: parallelism comes from the processes.
    import cv2

    cv2.setNumThreads(1)
    torch.set_num_threads(1)


def run_sweeps(model: Model, sweeps: Sequence[DriveSweep], batch_size: int, workers: int = 1,
               on_batch: Any = None) -> list[DriveResult]:
    """Predict every unit of ``sweeps``: the extractor and input making in ``workers`` processes
    (1: in this one) feeding the model here. One DriveResult per sweep, rows in unit order."""
    from lctrain.data.stream import _Loader

    spec = model.cfg.input_spec(train=False)
    slots = BatchSlots(workers) if workers > 1 else None
    stream = UnitStream(model.recipe, spec, sweeps, batch_size, slots)
    if workers > 1:
        items: Any = _Loader(stream, batch_size=None, num_workers=workers, worker_init_fn=_init_extractor,
                             multiprocessing_context="fork", prefetch_factor=2, in_order=False)
    else:
        items = iter(stream)
    t0 = time.perf_counter()
    with opencv_pool_stopped() if workers > 1 else contextlib.nullcontext():
        got, ends = _collect(model, items, len(sweeps), on_batch, slots)
    results = []
    for i, ds in enumerate(sweeps):
        parts = [p for _, _, p in sorted(got[i], key=lambda x: (x[0], x[1]))]

        def cat(k: str, shape: tuple, dtype, parts=parts) -> np.ndarray:
            return np.concatenate([p[k] for p in parts]).astype(dtype) if parts else np.zeros(shape, dtype)

        stats: dict[str, int] = {}
        for e in ends[i]:
            for k, v in e["stats"].items():
                v = int(v)
                stats[k] = max(stats.get(k, 0), v) if k.startswith("peak_") else stats.get(k, 0) + v
        results.append(DriveResult(
            drive=ds.drive.name, track_id=cat("track_id", (0,), np.int64), frame=cat("frame", (0,), np.int64),
            probs=cat("probs", (0, 3), np.float32), boxes=cat("boxes", (0, 4), np.float32), windows=ds.windows,
            failed=sum(int(e["failed"]) for e in ends[i]), stats=stats,
            unused=unused_counts(ds.drive, model.recipe.build.categories, sweep_horizon(model.recipe, spec)),
            round_trips=sum(int(e["round_trips"]) for e in ends[i]), seconds=time.perf_counter() - t0))
    return results


def predict_drive(model: Model, drive, stride: int = 1, batch_size: int = 32, workers: int = 1) -> DriveResult:
    """Probabilities of every sweep window of one parsed drive."""
    t0 = time.perf_counter()
    ds = drive_sweep(model.recipe, model.cfg.input_spec(train=False), drive, stride)
    res = run_sweeps(model, [ds], batch_size, workers)[0]
    res.seconds = time.perf_counter() - t0
    return res


# ------------------------------------------------------------------------------------- outputs


def predictions_table(results: Sequence[DriveResult]):
    """One pyarrow table, rows sorted by (drive, track_id, frame)."""
    import pyarrow as pa

    drive = (np.concatenate([np.full(r.rows, r.drive, dtype=object) for r in results]) if results
             else np.zeros(0, object))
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


def undistort_decisions(files: Sequence[DriveFiles], recipe: Recipe) -> dict[str, bool]:
    """Drive name -> frames undistorted, as the build decides: each drive alone, then the
    undecided ``auto`` mp4 drives by the pooled evidence of their record
    (lcprep.prevention.decide_undistort_drives: the drives given, and their record's others on
    disk). Each drive is parsed here and let go (only its decision is kept)."""
    from lcprep.prevention import UndistortEvidence, decide_by_record, decide_undistort, open_drive

    b = recipe.build
    given = []
    for f in files:
        drive = open_drive(f, frame_offset=b.frame_offset)
        given.append(UndistortEvidence.of(drive, decide_undistort(drive, b.undistort)))
    return {e.name: d.apply for e, d in zip(given, decide_by_record(given, b.undistort), strict=True)}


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
    from lctrain.data.recipe import refuse_differences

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
    # Torch's intra-op threads for the model in this process: the cores the extractor workers leave
    # (0 = torch's default when the extractor runs here too). Workers run one thread each.
    threads = threads if threads > 0 else (0 if workers == 1 else max(1, cores - workers))
    if threads > 0:
        torch.set_num_threads(threads)
    from lcprep.prevention import open_drive

    spec = model.cfg.input_spec(train=False)
    results: list[DriveResult] = []

    def finish(group: list[DriveSweep]) -> None:
        from tqdm import tqdm

        # A bar over the group's windows on a terminal (none in a log), as fit and build show.
        bar = tqdm(total=sum(ds.windows for ds in group), desc="predict " + ", ".join(ds.drive.name for ds in group),
                   unit=" windows", leave=False, file=sys.stderr, disable=None if progress else True)
        try:
            done = run_sweeps(model, group, bs, workers, on_batch=bar.update)
        finally:
            bar.close()
        for ds, res in zip(group, done, strict=True):
            if mcap:
                from .mcap import write_prediction_mcap

                path = out / f"{ds.drive.name}.mcap"
                write_prediction_mcap(ds.drive, res, path, model.recipe.scale, lookahead_s, threshold)
                res.mcap = path.name
            results.append(res)
            line = unused_line(res.drive, res.unused, sweep_horizon(model.recipe, spec))
            if line:
                log.warning("%s", line)
            if res.stats.get("decoder_errors"):
                log.warning("predict %s: %d mp4 decoder error(s) (damaged video, concealed by the decoder; "
                            "lctrain -v shows libav's lines; counted in predict.json)", res.drive,
                            res.stats["decoder_errors"])
            if progress:
                rate = res.rows / res.seconds if res.seconds > 0 else 0.0
                log.info("predict %s: %d vehicle-frames of %d tracks in %.1f s (%.1f/s)", res.drive, res.rows,
                         len(set(res.track_id.tolist())), res.seconds, rate)

    # auto decides per record as the build does: a drive the frames alone cannot decide takes its
    # record's pooled evidence, so every drive is decided before any is predicted.
    pooled = undistort_decisions(files, model.recipe) if model.recipe.build.undistort == "auto" else {}
    # Drives go to the workers in groups of enough units to keep them all busy; only a group's
    # drives are held parsed at a time.
    group: list[DriveSweep] = []
    for i, f in enumerate(files):
        drive = open_drive(f, frame_offset=model.recipe.build.frame_offset)
        group.append(drive_sweep(model.recipe, spec, drive, stride, index=len(group), undistort=pooled.get(drive.name)))
        if sum(len(g.units) for g in group) >= 4 * workers or i == len(files) - 1:
            finish(group)
            group = []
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
             "jpeg_round_trips": r.round_trips, "mcap": r.mcap, "not_predicted": r.unused,
             "decoder_errors": r.stats.get("decoder_errors", 0)}
            for r in results
        ],
        "not_predicted": {k: sum(r.unused.get(k, 0) for r in results) for k in UNUSED_TEXT},
        "lcprep_version": __version__,
        "versions": versions(),
    }
    atomic_write_json(out / "predict.json", record, indent=1, ensure_ascii=True, allow_nan=True)
    report = PredictReport(out, results, table.num_rows, time.perf_counter() - t0, record)
    if evaluate:
        from lctrain.anticipation.report import run

        report.anticipation = run(out / "predictions.parquet", sources, out / "anticipation", lookahead_s, threshold)
    return report
