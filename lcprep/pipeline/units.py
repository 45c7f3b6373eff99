"""Work units (drive, frame chunk): the unit contract, cutting, running and resuming.

A unit owns the planned windows of one drive whose *last* frame falls in its chunk of frames; it
decodes, with one seek, from the first frame any of them needs (the horizon of overlap before the
chunk) to the last, runs the one-pass extractor for all scales and TTEs, encodes the samples and
appends them to a blob file under the units folder. Its index (``UNIT.json``) is written last and
is the unit's commit marker: a resumed build loads it instead of redoing the unit.

``run_unit`` is a top-level function of a picklable spec with no global state, so any engine
(lcprep.pipeline.units, lcprep.engine.local) can run it.
"""

from __future__ import annotations

import importlib
import json
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from lcprep.config import BuildConfig
from lcprep.format.names import dataset_name
from lcprep.format.sample import encode_sample, flow_block
from lcprep.io.store import open_store
from lcprep.pipeline.blobs import BlobWriter, Entry
from lcprep.pipeline.extract import ExtractStats, Failed, extract, max_roi_side
from lcprep.pipeline.flow import flow_function
from lcprep.pipeline.meta import sample_meta
from lcprep.pipeline.windows import Skipped, Window
from lcprep.prevention.model import Drive

# Frames per unit: long enough that the horizon of overlap decoded twice is a few percent.
DEFAULT_CHUNK_FRAMES = 2000


@dataclass(frozen=True)
class UnitSpec:
    """Everything a unit needs; picklable, no open files."""

    unit_id: str  # "r1d1-000003": drive and chunk index
    drive: Drive  # files and geometry only (tracks and events stripped)
    start: int  # first label frame to decode
    stop: int  # one past the last
    windows: tuple[Window, ...]  # all TTEs
    config: BuildConfig
    event_ids: tuple[tuple[int, int, int, int], ...]  # (track, fe, type, id_l) for the sample json
    units_dir: str
    video_fetch: Any = None  # lcprep.io.inputs.RemoteFile when the drive was read from a URL
    undistort: bool = False  # frames undistorted before cropping (the build's per-drive decision)


@dataclass
class UnitResult:
    unit_id: str
    drive: str
    frames: int  # frames this unit decoded
    entries: list[Entry]
    failed: list[tuple[str, Skipped]]  # (dataset, skipped window)
    stats: dict[str, int] = field(default_factory=dict)
    resumed: bool = False  # loaded from a previous run's commit marker
    blob_bytes: int = 0
    blob_sha256: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "unit_id": self.unit_id,
            "drive": self.drive,
            "frames": self.frames,
            "entries": [e.to_dict() for e in self.entries],
            "failed": [[d, asdict(s)] for d, s in self.failed],
            "stats": self.stats,
            "blob": {"bytes": self.blob_bytes, "sha256": self.blob_sha256},
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> UnitResult:
        return cls(
            unit_id=d["unit_id"],
            drive=d["drive"],
            frames=int(d["frames"]),
            entries=[Entry.from_dict(e) for e in d["entries"]],
            failed=[(ds, Skipped(**s)) for ds, s in d["failed"]],
            stats=dict(d["stats"]),
            blob_bytes=int(d["blob"]["bytes"]),
            blob_sha256=str(d["blob"]["sha256"]),
        )


def slim_drive(drive: Drive) -> Drive:
    """The drive without tracks and events: what decoding needs, cheap to send to a worker."""
    heavy = {"tracks": {}, "events": [], "problems": [], "camera_log": None, "labels": None}
    names = {f.name for f in fields(drive)}
    return replace(drive, **{k: v for k, v in heavy.items() if k in names})


def make_units(
    drive: Drive,
    windows: Sequence[Window],
    config: BuildConfig,
    units_dir: str | Path,
    chunk_frames: int = DEFAULT_CHUNK_FRAMES,
    *,
    undistort: bool = False,
) -> list[UnitSpec]:
    """Cut one drive's windows (all TTEs) into units by the chunk their last frame falls in."""
    if chunk_frames < 1:
        raise ValueError("chunk_frames must be >= 1")
    chunks: dict[int, list[Window]] = {}
    for w in windows:
        chunks.setdefault(w.last // chunk_frames, []).append(w)
    events = tuple(sorted({(e.id_d, e.fe, e.type, e.id_l) for e in drive.events}))
    slim = slim_drive(drive)
    units = []
    for c in sorted(chunks):
        ws = tuple(sorted(chunks[c], key=lambda w: (w.first, w.last, w.tte, w.key)))
        units.append(
            UnitSpec(
                unit_id=f"{drive.name}-{c:06d}",
                drive=slim,
                start=min(w.first for w in ws),
                stop=max(w.last for w in ws) + 1,
                windows=ws,
                config=config,
                event_ids=events,
                units_dir=str(units_dir),
                undistort=undistort,
            )
        )
    return units


def _frames(spec: UnitSpec, avlog: Any = None) -> Iterator[tuple[int, Any]]:
    # Imported here so that a unit spec names no reader state; the reader seeks once to start.
    prevention = importlib.import_module("lcprep.prevention")
    # Frames as decoded: the extractor undistorts only the pixels its crops read (_undistort).
    return prevention.iter_frames(spec.drive, spec.start, spec.stop, avlog=avlog)


def _undistort(spec: UnitSpec) -> Any:
    """The region undistorter of the unit's drive when its frames are undistorted, else None (maps
    built once per drive and process, cached)."""
    if not spec.undistort:
        return None
    return importlib.import_module("lcprep.prevention").drive_region_undistorter(spec.drive,
                                                                                 spec.config.undistort_interp)


def unit_paths(units_dir: str | Path, unit_id: str) -> tuple[Path, Path]:
    """(blob, commit marker) of a unit in a local units folder (their names also at a URL)."""
    d = Path(units_dir)
    return d / f"{unit_id}.bin", d / f"{unit_id}.json"


def run_unit(spec: UnitSpec) -> UnitResult:
    """Decode the unit's frames once, extract every (window, scale), write blob then marker."""
    cfg = spec.config
    if spec.video_fetch is not None:
        # On a node that does not share the driver's input cache, the video is fetched here; where
        # it is shared this is a stat and a small read (never a second download).
        importlib.import_module("lcprep.io.inputs").fetch_file(spec.video_fetch)
    blob_path, marker = unit_paths(spec.units_dir, spec.unit_id)
    store = open_store(spec.units_dir)  # a local folder, or OUT/.work/units at a URL
    stats = ExtractStats()
    avlog = importlib.import_module("lcprep.prevention.avlog").AvLog(str(spec.drive.files.video))
    entries: list[Entry] = []
    failed: list[tuple[str, Skipped]] = []
    flow_fn = flow_function(cfg.flow)
    n_fields_px = 2 * cfg.size * cfg.size

    writer: BlobWriter | None = None

    def write(f) -> None:
        nonlocal writer
        writer = BlobWriter(f, blob_path.name)
        # png flow: each field's row block is compressed once, however many windows share it.
        encoder = flow_block if cfg.flow_codec == "png" else None
        results = extract(_frames(spec, avlog), spec.windows, cfg.scales, cfg.size, flow_fn, cfg.flow.bound,
                          stats, encoder, max_roi_side(spec.drive.width, spec.drive.height), roi_anchor=cfg.roi_anchor,
                          mark=cfg.mark_target, undistort=_undistort(spec))
        # The same clip is often planned for several TTEs (NLC windows): the extractor hands them the
        # same pixels under the same clip number, so its image members are encoded once. Such windows
        # finish at the same frame, so a small cache holds them.
        pixels: OrderedDict[int, dict[str, bytes | str]] = OrderedDict()
        for item in results:
            w = item.window
            ds = dataset_name(item.scale, w.tte)
            if isinstance(item, Failed):
                failed.append((ds,
                               Skipped(w.key, w.drive, w.track_id, w.label, w.tte, w.last, item.reason, item.detail)))
                continue
            n_values = (len(w.frames) - 1) * n_fields_px
            meta = sample_meta(item, cfg, spec.drive.files, spec.event_ids,
                               item.clipped / n_values if n_values else 0.0)
            first = pixels.get(item.clip)
            if first is None:
                sample = encode_sample(
                    w.key, item.rgb, item.flow_codes, w.label, meta, cfg.rgb_codec, cfg.flow_codec, cfg.jpeg_quality,
                    item.flow_encoded, jpeg_sampling=cfg.jpeg_sampling,
                )
                pixels[item.clip] = sample
                if len(pixels) > 64:
                    pixels.popitem(last=False)
            else:
                sample = reuse_pixels(first, w.key, w.label, meta)
            entries.append(writer.add(ds, w.split, w.label, sample))

    # Not fsynced: the marker below records the blob's size and sha256, and a resume keeps the
    # unit only if the blob still matches them (load_unit). The marker itself is durable.
    try:
        store.write(blob_path.name, write, durable=False)
    finally:
        avlog.close()
    stats.decoder_errors = avlog.errors
    assert writer is not None
    result = UnitResult(
        unit_id=spec.unit_id,
        drive=spec.drive.name,
        frames=stats.frames,
        entries=entries,
        failed=failed,
        stats=asdict(stats),
        blob_bytes=writer.offset,
        blob_sha256=writer.sha256.hexdigest(),
    )
    data = json.dumps(result.to_dict(), sort_keys=True).encode()
    store.write_bytes(marker.name, data)  # the commit marker, after the blob it vouches for
    store.sync()
    return result


def reuse_pixels(sample: dict[str, bytes | str], key: str, label: int, meta: dict[str, Any]) -> dict[str, bytes | str]:
    """``encode_sample``'s output for another window with the very same pixels: the rgb and flow
    members are taken as they are; key, cls and json are encoded anew, exactly as encode_sample
    does (a test pins the equality)."""
    out = {k: v for k, v in sample.items() if k.startswith(("rgb.", "flow."))}
    fresh = encode_sample(key, _EMPTY_RGB, _EMPTY_FLOW, label, meta, "npy", "npy")
    return {"__key__": key, **out, "cls": fresh["cls"], "json": fresh["json"]}


_EMPTY_RGB = np.zeros((1, 1, 1, 3), np.uint8)
_EMPTY_FLOW = np.zeros((0, 1, 1, 2), np.uint8)


def load_unit(units_dir: str | Path, unit_id: str) -> UnitResult | None:
    """A finished unit's result from its commit marker, or None if it has to be (re)done: no
    marker, an unreadable one, or a blob that no longer holds the bytes the marker records (a local
    blob is hashed again; an object store's upload is whole, so its size is checked)."""
    store = open_store(units_dir)
    data = store.read_bytes(f"{unit_id}.json")
    if data is None:
        return None
    try:
        result = UnitResult.from_dict(json.loads(data))
    except (ValueError, KeyError, TypeError):
        return None
    if not store.matches(f"{unit_id}.bin", result.blob_bytes, result.blob_sha256):
        return None
    result.resumed = True
    return result
