"""Message builders: Foxglove protobuf types from plain values, and lcprep's own JSON schemas.

JSON schemas stay inside what Foxglove's JSON-schema parser accepts: every object has
``type: object`` and ``properties``; no ``null``, no unions, no ``$ref``; no int64 nanoseconds
(JavaScript doubles), so times are ``{sec, nsec}``. Optional values are left out rather than null.
Foxglove reads ``integer`` as uint32, so fields that can be negative (``id_l`` is -1 when absent,
track ids under the "keep" policy, frames past the event) are declared ``number``.
"""

from __future__ import annotations

import cv2
import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Point2_pb2 import Point2
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from foxglove_schemas_protobuf.TextAnnotation_pb2 import TextAnnotation
from google.protobuf.timestamp_pb2 import Timestamp

from lcprep.mcap.overlay import Overlay

TIME_SCHEMA = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}

EVENT_SCHEMA: dict = {
    "title": "lcprep.LaneChangeEvent",
    "description": "A lane-change event of lane_changes.txt at one of its frames (f0, fe or ff).",
    "type": "object",
    "properties": {
        "drive": {"type": "string"},
        "track_id": {"type": "number"},
        "type": {"type": "integer"},
        "type_name": {"type": "string"},
        "class_name": {"type": "string", "description": "LLC / RLC, or the type name"},
        "phase": {"type": "string", "description": "f0 (start), fe (event) or ff (end)"},
        "frame": {"type": "integer"},
        "f0": {"type": "integer"},
        "fe": {"type": "integer"},
        "ff": {"type": "integer"},
        "blinker": {"type": "integer"},
        "id_l": {"type": "number", "description": "id in labels.txt, -1 when none"},
        "source_line": {"type": "integer"},
        "time": TIME_SCHEMA,
    },
}

LABEL_SCHEMA: dict = {
    "title": "lcprep.SampleLabel",
    "description": "Label of one dataset sample, repeated at each of its frames.",
    "type": "object",
    "properties": {
        "key": {"type": "string"},
        "sample_index": {"type": "integer"},
        "label": {"type": "integer", "description": "0 NLC, 1 LLC, 2 RLC"},
        "class_name": {"type": "string"},
        "tte": {"type": "integer", "description": "frames between the window's last frame and fe"},
        "frames_to_event": {"type": "integer",
                            "description": "fe minus the window's last frame; absent for NLC"},
        "frame": {"type": "integer", "description": "label frame of this step"},
        "step": {"type": "integer", "description": "0-based position in the window"},
        "frames_to_event_here": {"type": "number",
                                 "description": "fe minus this step's frame; absent for NLC"},
        "time_to_event_s": {"type": "number", "description": "frames_to_event_here / fps"},
        "drive": {"type": "string"},
        "track_id": {"type": "number"},
        "split": {"type": "string"},
        "roi_scale": {"type": "integer"},
        "padding_fraction": {"type": "number"},
        "interpolated": {"type": "boolean"},
        "event_type": {"type": "string"},
        "source_time": dict(TIME_SCHEMA, description="the frame's time in its drive at 10 Hz "
                            "(frame index x 100 ms), not this file's timeline"),
    },
}


def stamp(ns: int) -> Timestamp:
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def time_dict(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _color(rgba: tuple[float, float, float, float]) -> Color:
    r, g, b, a = rgba
    return Color(r=r, g=g, b=b, a=a)


def encode_jpeg(rgb: np.ndarray, quality: int) -> bytes:
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]),
                           [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError(f"cannot JPEG-encode an image of shape {rgb.shape}")
    return buf.tobytes()


def compressed_image(data: bytes, fmt: str, ns: int, frame_id: str) -> CompressedImage:
    return CompressedImage(timestamp=stamp(ns), frame_id=frame_id, data=data, format=fmt)


def image_annotations(overlay: Overlay, ns: int) -> ImageAnnotations:
    """Every annotation carries the image's exact stamp: Foxglove only syncs on equality."""
    ts = stamp(ns)
    points = [
        PointsAnnotation(
            timestamp=ts,
            type=PointsAnnotation.LINE_LOOP,
            points=[Point2(x=x, y=y) for x, y in poly.points],
            outline_color=_color(poly.colour),
            fill_color=Color(r=0, g=0, b=0, a=0),
            thickness=poly.thickness,
            metadata=[KeyValuePair(key="track_id", value=str(poly.track_id)),
                      KeyValuePair(key="role", value=poly.role)],
        )
        for poly in overlay.polygons
    ]
    texts = [
        TextAnnotation(
            timestamp=ts,
            position=Point2(x=label.position[0], y=label.position[1]),
            text=label.text,
            font_size=label.font_size,
            text_color=_color(label.colour),
            background_color=Color(r=0, g=0, b=0, a=0.6),
            metadata=[KeyValuePair(key="track_id", value=str(label.track_id))],
        )
        for label in overlay.labels
    ]
    return ImageAnnotations(timestamp=ts, points=points, texts=texts)


def log(ns: int, message: str, name: str, file: str = "", line: int = 0) -> Log:
    return Log(timestamp=stamp(ns), level=Log.INFO, message=message, name=name, file=file, line=line)


def drop_none(d: dict) -> dict:
    """Optional fields are omitted, never null (Foxglove's JSON-schema parser has no null)."""
    return {k: v for k, v in d.items() if v is not None}
