"""The sample json member (schemas/sample.schema.json) a build writes: what one stored clip says about itself.

Beside the sample codec (lcprep.format.sample), which encodes this dict as the ``json`` member.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lcprep._version import __version__
from lcprep.config import BuildConfig
from lcprep.format.records import codecs_record
from lcprep.format.sample import NO_EVENT, NO_FRAMES_TO_EVENT
from lcprep.pipeline.mark import mark_record
from lcprep.prevention.model import CLASS_NAMES, EVENT_TYPES, DriveFiles

if TYPE_CHECKING:  # the extractor's output type, for the signature only
    from lcprep.pipeline.extract import Extracted


def sample_meta(
    ex: Extracted,
    cfg: BuildConfig,
    files: DriveFiles,
    event_ids: Sequence[tuple[int, int, int, int]],
    clipped_fraction: float,
) -> dict[str, Any]:
    """The sample json (schemas/sample.schema.json) of one extracted clip. ``event_ids``:
    (track, fe, type, id_l) of the drive's events, for the event's lane id."""
    w = ex.window
    event = dict(NO_EVENT)  # typed json: an NLC sample carries "no event", never null
    if w.event_fe is not None:
        id_l = next(
            (e[3] for e in event_ids if e[0] == w.track_id and e[1] == w.event_fe and e[2] == w.event_type),
            -1,
        )
        event = {
            "type": int(w.event_type or 0),
            "type_name": EVENT_TYPES.get(int(w.event_type or 0), "unknown"),
            "f0": int(w.event_f0 if w.event_f0 is not None else w.event_fe),
            "fe": int(w.event_fe),
            "ff": int(w.event_ff if w.event_ff is not None else w.event_fe),
            "blinker": int(w.blinker or 0),
            "id_l": int(id_l),
        }
    n = len(w.frames)
    interpolated = {int(f) for f in w.interpolated}
    others = [(0, 0)] * len(w.frames)
    for t, f0, fe, ff, _blk, line in sorted(w.other_events, key=lambda o: o[5]):
        lo, hi = min(f0, fe, ff), max(f0, fe, ff)
        others = [cur if cur[0] or not lo <= f <= hi else (int(line), int(t))
                  for f, cur in zip(w.frames, others, strict=True)]
    meta = {
        "key": w.key,
        "lcprep_version": __version__,
        "source": {
            "drive": files.name,
            "record": int(files.record),
            "drive_index": int(files.drive),
            "video": Path(files.video).name if files.video else "",
        },
        "track_id": int(w.track_id),
        "category": int(w.category),
        "label": int(w.label),
        "class_name": CLASS_NAMES[w.label],
        "tte": int(w.tte),
        "horizon": n,
        "first_frame": int(w.first),
        "last_frame": int(w.last),
        "frames_to_event": NO_FRAMES_TO_EVENT if w.frames_to_event is None else int(w.frames_to_event),
        "event": event,
        "split": w.split,
        "roi_scale": int(ex.scale),
        "size": int(cfg.size),
        "boxes": [[float(v) for v in b] for b in w.boxes],
        "roi_boxes": [list(r.box) for r in ex.rois],
        "padding_fraction": [float(p) for p in ex.padding],
        "interpolated": [int(f) in interpolated for f in w.frames],
        "n_frames": n,
        "flow": {
            "algorithm": cfg.flow.algorithm,
            "params": dict(cfg.flow.params),
            "bound": float(cfg.flow.bound),
            "clipped_fraction": float(clipped_fraction),
        },
        "codecs": codecs_record(cfg),
        "jitter": int(w.jitter),
        # Per frame (one JSON type, never empty, as every field: Hugging Face datasets infers one
        # schema): the line in lane_changes.txt of another event of this vehicle whose [f0, ff]
        # covers the frame, and its type; 0 where none (the lowest line where several do).
        "other_events": [o[0] for o in others],
        "other_event_types": [o[1] for o in others],
    }
    # Recorded only when used: a build without these options writes the json it always wrote.
    if cfg.roi_anchor != "vehicle":
        meta["roi_anchor"] = cfg.roi_anchor
    if ex.marks is not None:
        meta["mark"] = mark_record(ex.marks, cfg.size)
    return meta
