"""MCAP export of drives and dataset samples for Foxglove.

``drive.export_drive`` and ``samples.export_samples`` are the entry points; ``overlay`` holds the
pure geometry shared with ``lcprep.datasets.preview``; ``schemas`` the Foxglove messages. The face
holds what an export of its own builds on (``lctrain predict`` adds its predictions to a drive's
export): the drive export with its frame range, the overlay shapes and colours, and the messages.
"""

from lcprep.mcap.drive import export_drive, resolve_range
from lcprep.mcap.overlay import LANE_CHANGE, VEHICLE, Label, Overlay, Polygon, box_edges, rect
from lcprep.mcap.samples import export_samples
from lcprep.mcap.schemas import TIME_SCHEMA, image_annotations, log, time_dict

__all__ = [
    "LANE_CHANGE",
    "TIME_SCHEMA",
    "VEHICLE",
    "Label",
    "Overlay",
    "Polygon",
    "box_edges",
    "export_drive",
    "export_samples",
    "image_annotations",
    "log",
    "rect",
    "resolve_range",
    "time_dict",
]
