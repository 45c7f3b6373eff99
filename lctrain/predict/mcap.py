"""PRED/<drive>.mcap: the drive as ``lcprep export-mcap`` writes it, plus the model's predictions.

Topics added to the export's (/camera/image, /camera/annotations, /events, /events/lane_change):

- ``/predictions/annotations`` (foxglove.ImageAnnotations, stamped like the image): each predicted
  vehicle's box coloured by its predicted class (argmax, or the threshold rule), with
  ``#id CLASS p_NLC p_LLC p_RLC`` as text. Shown on the image beside the labelled annotations.
- ``/predictions`` (JSON schema ``lctrain.Predictions``): one message per frame with every
  vehicle's probabilities; Foxglove's Plot panel draws a vehicle's p_LLC with the message path
  ``/predictions.vehicles[:]{track_id==3}.p_LLC``.
- ``/events/predicted`` (foxglove.Log, like /events): each predicted episode where it starts and
  where it ends, saying which event it anticipates (and by how long) or that it is a false alarm.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from lcprep.mcap import (
    LANE_CHANGE,
    TIME_SCHEMA,
    VEHICLE,
    Label,
    Overlay,
    Polygon,
    box_edges,
    export_drive,
    image_annotations,
    log,
    rect,
    resolve_range,
    time_dict,
)
from lctrain.anticipation.score import (
    CLASSES,
    PROB_COLUMNS,
    Predictions,
    evaluate,
    events_of,
    row_classes,
)

PRED_ANNOTATIONS_TOPIC = "/predictions/annotations"
PREDICTIONS_TOPIC = "/predictions"
PREDICTED_EVENTS_TOPIC = "/events/predicted"
CLASS_COLOURS = {0: VEHICLE, 1: LANE_CHANGE["LLC"], 2: LANE_CHANGE["RLC"]}

_VEHICLE = {
    "type": "object",
    "properties": {
        "track_id": {"type": "number"},
        "class_name": {"type": "string", "description": "predicted class: NLC, LLC or RLC"},
        **{c: {"type": "number"} for c in PROB_COLUMNS},
    },
}
PREDICTIONS_SCHEMA: dict = {
    "title": "lctrain.Predictions",
    "description": "Class probabilities of every predicted vehicle at one frame (window ending here).",
    "type": "object",
    "properties": {
        "drive": {"type": "string"},
        "frame": {"type": "integer"},
        "time": TIME_SCHEMA,
        "vehicles": {"type": "array", "items": _VEHICLE},
    },
}


def _overlay(rows: list[tuple[int, np.ndarray, int, np.ndarray]]) -> Overlay:
    polygons, labels = [], []
    for tid, p, cls, box in rows:
        colour = CLASS_COLOURS[cls]
        bx = box_edges(box)
        polygons.append(Polygon(rect(*bx), colour, 3.0, "predicted", tid))
        text = f"#{tid} {CLASSES[cls]} N{p[0]:.2f} L{p[1]:.2f} R{p[2]:.2f}"
        # Below the box: the labelled annotation's text sits above it.
        labels.append(Label((bx[0], bx[3] + 16.0), text, colour, 14.0, tid))
    return Overlay(tuple(polygons), tuple(labels))


def write_prediction_mcap(drive, res, path: str | Path, roi_scale: int, lookahead_s: float = 4.0,
                          threshold: float | None = None) -> None:
    """Write ``path`` (atomically): the drive's export plus its predictions ``res`` (DriveResult)."""
    cls = row_classes(res.probs, threshold)
    at: dict[int, list[tuple[int, np.ndarray, int, np.ndarray]]] = defaultdict(list)
    for i in np.lexsort((res.track_id, res.frame)).tolist():
        at[int(res.frame[i])].append((int(res.track_id[i]), res.probs[i], int(cls[i]), res.boxes[i]))
    table = Predictions.from_columns([res.drive] * res.rows, res.track_id, res.frame, res.probs, str(path))
    ev = evaluate(table, events_of(drive.name, drive.events), lookahead_s, threshold)
    # What each episode anticipates: (drive, track, start) -> text
    anticipates = {(o.drive, o.track_id, o.episode_start): o for o in ev.outcomes if o.episode_start is not None}
    marks: dict[int, list[str]] = defaultdict(list)
    for ep in ev.episodes:
        o = anticipates.get((ep.drive, ep.track_id, ep.start))
        what = (f"anticipates the {o.class_name} at fe={o.fe} by {o.anticipation_s:.1f} s"
                if o is not None and o.class_name == ep.class_name else "false alarm")
        span = f"frames {ep.start}..{ep.end} ({(ep.end - ep.start) / 10 + 0.1:.1f} s)"
        marks[ep.start].append(f"track {ep.track_id}: predicted {ep.class_name} starts, {span}, {what}")
        marks[ep.end].append(f"track {ep.track_id}: predicted {ep.class_name} ends, {span}")
    rule = "argmax" if threshold is None else f"p >= {threshold:g}"

    def extra(out, frame: int, ns: int) -> None:
        if frame == first_frame:
            out.metadata("lctrain.predict", {"drive": drive.name, "rows": str(res.rows), "rule": rule,
                                             "lookahead_s": str(lookahead_s), "episodes": str(len(ev.episodes))})
        rows = at.get(frame, [])
        if rows:
            out.proto(PRED_ANNOTATIONS_TOPIC, image_annotations(_overlay(rows), ns), ns)
        out.json(PREDICTIONS_TOPIC, PREDICTIONS_SCHEMA, {
            "drive": drive.name, "frame": frame, "time": time_dict(ns),
            "vehicles": [{"track_id": tid, "class_name": CLASSES[c],
                          **{name: round(float(v), 6) for name, v in zip(PROB_COLUMNS, p, strict=True)}}
                         for tid, p, c, _ in rows],
        }, ns)
        for text in marks.get(frame, ()):
            out.proto(PREDICTED_EVENTS_TOPIC, log(ns, text, f"lctrain.predict.{drive.name}"), ns)

    first_frame = resolve_range(drive, None, None).start
    export_drive(drive, path, roi_scale=roi_scale, extra=extra)
