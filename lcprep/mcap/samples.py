"""Export dataset samples to MCAP: each sample on its own stretch of the timeline.

Sample i's frame j is logged at ``start_i + j * 100 ms``; samples follow each other in the order
chosen (shard by shard, key order within), each starting on a whole second at least one second
after the previous one ends, so Foxglove's timeline shows them as separate clips.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from lcprep._version import __version__
from lcprep.errors import FormatError
from lcprep.format import png
from lcprep.format.sample import (
    Sample,
    event_of,
    frames_to_event_of,
    interpolated_frames_of,
)
from lcprep.mcap import schemas
from lcprep.mcap.dataset import Dataset, Entry, decode_entry, iter_raw
from lcprep.mcap.flowviz import DEFAULT_MAX_MAGNITUDE, flow_to_rgb
from lcprep.mcap.overlay import LANE_CHANGE, VEHICLE, sample_overlay
from lcprep.mcap.timeline import DEFAULT_FPS
from lcprep.mcap.writer import McapFile
from lcprep.prevention.model import CLASS_NAMES

RGB_TOPIC = "/sample/rgb"
ANNOTATIONS_TOPIC = "/sample/annotations"
FLOW_TOPIC = "/sample/flow"
LABEL_TOPIC = "/sample/label"
EVENTS_TOPIC = "/events"
SECOND = 1_000_000_000
# Level 1: the zstd chunk recompresses anyway; on 112 px flow images levels 0-3 end within
# ~10 % of each other in bytes, level 3 encoding slowest (docs/performance.md, MCAP section).
FLOW_PNG_COMPRESSION = 1


@dataclass
class SamplesExport:
    path: Path
    dataset: str
    keys: list[str] = field(default_factory=list)
    starts: list[int] = field(default_factory=list)  # ns, one per sample
    counts: dict[str, int] = field(default_factory=dict)


SAMPLE_METADATA_PREFIX = "lcprep.sample/"


def class_name(label: int) -> str:
    return CLASS_NAMES[label] if 0 <= label < len(CLASS_NAMES) else str(label)


def caption(sample: Sample) -> str:
    m = sample.meta
    fte = frames_to_event_of(m)
    return f"{class_name(sample.label)} tte={m.get('tte')}" + ("" if fte is None else f" fte={fte}")


def _label_record(sample: Sample, index: int, step: int, period_ns: int) -> dict[str, Any]:
    m = sample.meta
    frame = int(m["first_frame"]) + step
    event = event_of(m)
    here = None if event is None else int(event["fe"]) - frame
    pad = m.get("padding_fraction") or []
    return schemas.drop_none({
        "key": sample.key, "sample_index": index, "label": sample.label,
        "class_name": class_name(sample.label), "tte": m.get("tte"),
        "frames_to_event": frames_to_event_of(m), "frame": frame, "step": step,
        "frames_to_event_here": here,
        "time_to_event_s": None if here is None else here * period_ns / SECOND,
        "drive": (m.get("source") or {}).get("drive"), "track_id": m.get("track_id"),
        "split": m.get("split"), "roi_scale": m.get("roi_scale"),
        "padding_fraction": float(pad[step]) if step < len(pad) else None,
        "interpolated": frame in set(interpolated_frames_of(m)),
        "event_type": None if event is None else event.get("type_name"),
        "source_time": schemas.time_dict(frame * period_ns),
    })


def _check(sample: Sample, where: Path) -> None:
    """The fields the export draws from must agree with the arrays, or the error names the shard."""
    m = sample.meta
    n = int(m.get("n_frames", 0))
    for name in ("boxes", "roi_boxes"):
        if len(m.get(name) or ()) != n:
            raise FormatError(where, None, f"{sample.key}: {len(m.get(name) or ())} {name}",
                              f"{n} {name} (one per frame, n_frames={n})")
    if sample.rgb.shape[0] != n or sample.flow.shape[0] != n - 1:
        raise FormatError(where, None, f"{sample.key}: rgb {sample.rgb.shape} flow "
                          f"{sample.flow.shape}", f"{n} frames and {n - 1} flow fields")


def write_sample(out: McapFile, sample: Sample, index: int, start_ns: int, shard: str,
                 flow_scale: float, period_ns: int, jpeg_quality: int) -> int:
    """Writes one sample from ``start_ns``; returns the log time of its last frame."""
    m = sample.meta
    n = int(m["n_frames"])
    colour = VEHICLE if sample.label == 0 else LANE_CHANGE.get(class_name(sample.label), VEHICLE)
    text = caption(sample)
    size = int(m.get("size", sample.rgb.shape[1]))
    frame_id = f"roi_{sample.key}"
    fte = frames_to_event_of(m)
    out.proto(EVENTS_TOPIC, schemas.log(
        start_ns, f"sample {sample.key}: {text} drive {(m.get('source') or {}).get('drive')} track "
        f"{m.get('track_id')} frames {m['first_frame']}..{m['last_frame']} split {m.get('split')}",
        "lcprep.sample", shard, index + 1), start_ns)
    for j in range(n):
        ns = start_ns + j * period_ns
        out.proto(RGB_TOPIC, schemas.compressed_image(
            schemas.encode_jpeg(sample.rgb[j], jpeg_quality), "jpeg", ns, frame_id), ns)
        out.proto(ANNOTATIONS_TOPIC, schemas.image_annotations(
            sample_overlay(m["boxes"][j], m["roi_boxes"][j], size, text, colour), ns), ns)
        if j > 0:  # field j-1 is the motion from frame j-1 to frame j: shown at frame j
            out.proto(FLOW_TOPIC, schemas.compressed_image(
                png.encode_image(flow_to_rgb(sample.flow[j - 1], flow_scale), FLOW_PNG_COMPRESSION), "png", ns,
                frame_id), ns)
        out.json(LABEL_TOPIC, schemas.LABEL_SCHEMA, _label_record(sample, index, j, period_ns), ns)
    end_ns = start_ns + (n - 1) * period_ns
    # One metadata record per sample, named by its key (unique in the file, so tools that index
    # metadata by name keep every sample); the prefix keeps them apart from lcprep.dataset.
    out.metadata(f"{SAMPLE_METADATA_PREFIX}{sample.key}", schemas.drop_none({
        "key": sample.key, "index": str(index), "shard": shard,
        "start_time": schemas.time_dict(start_ns), "end_time": schemas.time_dict(end_ns),
        "class_name": class_name(sample.label), "label": str(sample.label), "tte": m.get("tte"),
        "frames_to_event": fte, "drive": (m.get("source") or {}).get("drive"),
        "track_id": m.get("track_id"), "first_frame": m.get("first_frame"),
        "last_frame": m.get("last_frame"), "split": m.get("split"), "roi_scale": m.get("roi_scale"),
        "size": m.get("size"), "event": event_of(m), "source": m.get("source"),
    }))
    return end_ns


def export_samples(
    ds: Dataset,
    entries: Sequence[Entry],
    out_path: str | Path,
    flow_scale: float = DEFAULT_MAX_MAGNITUDE,
    fps: float = DEFAULT_FPS,
    jpeg_quality: int = 90,
    progress: bool = False,
) -> SamplesExport:
    """Write the chosen samples of ``ds`` to ``out_path`` (atomically)."""
    period = round(SECOND / fps)
    result = SamplesExport(Path(out_path), ds.name)
    with McapFile(out_path) as out:
        man = ds.manifest
        out.metadata("lcprep.dataset", schemas.drop_none({
            "dataset": ds.name, "lcprep_version": __version__,
            "dataset_lcprep_version": man.versions.get("lcprep"),
            "config_fingerprint": man.config_fingerprint, "roi_scale": man.roi_scale,
            "tte": man.tte, "size": man.size, "inputs": man.inputs,
            "flow_bound": man.flow_bound, "flow_colour_scale_px": flow_scale,
            "flow_colours": "hue = direction (OpenCV angle, y down), brightness = magnitude, "
                            f"full at {flow_scale:g} px/frame",
            "timeline": f"sample frames every {period} ns; each sample starts on a whole second",
        }))
        cursor = 0
        bar = tqdm(total=len(entries), desc=f"export {ds.name}", unit="sample", file=sys.stderr,
                   disable=None if progress else True)
        for index, (entry, raw) in enumerate(iter_raw(ds, entries)):
            sample = decode_entry(ds, raw)  # a bad sample is one SampleError line (shard, key)
            _check(sample, ds.root / entry.shard)
            end = write_sample(out, sample, index, cursor, entry.shard, flow_scale, period,
                               jpeg_quality)
            result.keys.append(sample.key)
            result.starts.append(cursor)
            cursor = (end // SECOND + 2) * SECOND  # >= 1 s gap, on a whole second
            bar.update(1)
        bar.close()
        result.counts = out.message_counts
    return result
