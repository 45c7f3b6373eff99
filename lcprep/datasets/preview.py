"""Contact sheets: one sample (RGB frames over their flow images) or one annotated drive frame.

Pictures for a person to check a dataset by eye and for docs/. The drive frame uses the same
``Overlay`` as the MCAP export, so what the PNG shows is what Foxglove shows.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from lcprep.format import png
from lcprep.format.sample import Sample, event_of, frames_to_event_of
from lcprep.io.atomic import atomic_write_bytes
from lcprep.mcap.flowviz import DEFAULT_MAX_MAGNITUDE, colour_wheel, flow_to_rgb
from lcprep.mcap.overlay import (
    LANE_CHANGE,
    ROI,
    VEHICLE,
    DriveOverlays,
    Label,
    Overlay,
    sample_overlay,
)
from lcprep.prevention.model import CLASS_NAMES, Drive

FONT = cv2.FONT_HERSHEY_SIMPLEX
BACKGROUND = (24, 24, 24)
TEXT = (235, 235, 235)
_SHIFT = 4  # sub-pixel bits for cv2 drawing


def _rgb255(rgba: Sequence[float]) -> tuple[int, int, int]:
    return tuple(int(round(c * 255)) for c in rgba[:3])  # type: ignore[return-value]


def draw_overlay(img: np.ndarray, overlay: Overlay, scale: float = 1.0) -> np.ndarray:
    """Draws in place on an RGB image; overlay coordinates are Foxglove's (pixel corners)."""
    for poly in overlay.polygons:
        # Corner coordinates -> OpenCV's pixel-centre coordinates: shift by half a pixel.
        pts = np.array([[(x * scale - 0.5) * (1 << _SHIFT), (y * scale - 0.5) * (1 << _SHIFT)]
                        for x, y in poly.points], dtype=np.float64)
        cv2.polylines(img, [np.rint(pts).astype(np.int32)], True, _rgb255(poly.colour),
                      max(1, int(round(poly.thickness))), cv2.LINE_AA, _SHIFT)
    for label in overlay.labels:
        x, y = label.position
        put_text(img, label.text, (int(round(x * scale)), int(round(y * scale))),
                 label.font_size * max(scale, 0.5), _rgb255(label.colour), box=True)
    return img


def _font(size_px: float) -> tuple[float, int]:
    fs = size_px / 22.0
    return fs, max(1, int(round(fs * 1.6)))


def text_width(text: str, size_px: float) -> int:
    fs, th = _font(size_px)
    return cv2.getTextSize(text, FONT, fs, th)[0][0]


def put_text(img: np.ndarray, text: str, org: tuple[int, int], size_px: float,
             colour: tuple[int, int, int] = TEXT, box: bool = False) -> None:
    """Text whose capital letters are about ``size_px`` high, bottom-left at ``org``."""
    fs, th = _font(size_px)
    if box:
        (w, h), base = cv2.getTextSize(text, FONT, fs, th)
        x, y = org
        cv2.rectangle(img, (x - 1, y - h - 2), (x + w + 1, y + base), (0, 0, 0), -1)
    cv2.putText(img, text, org, FONT, fs, colour, th, cv2.LINE_AA)


def _grid(tiles: Sequence[np.ndarray | None], columns: int, tile: int, gap: int) -> np.ndarray:
    rows = max(1, -(-len(tiles) // columns))
    out = np.full((rows * (tile + gap) - gap, columns * (tile + gap) - gap, 3), BACKGROUND,
                  dtype=np.uint8)
    for i, t in enumerate(tiles):
        if t is None:
            continue
        r, c = divmod(i, columns)
        if t.shape[0] != tile:
            t = cv2.resize(t, (tile, tile), interpolation=cv2.INTER_AREA)
        out[r * (tile + gap): r * (tile + gap) + tile, c * (tile + gap): c * (tile + gap) + tile] = t
    return out


def sample_sheet(
    sample: Sample,
    columns: int = 10,
    tile: int | None = None,
    flow_scale: float = DEFAULT_MAX_MAGNITUDE,
    boxes: bool = True,
) -> np.ndarray:
    """RGB contact sheet: header, the N frames in a grid, then the N-1 flow images in the same grid.

    Flow field j (frame j -> j+1) sits in the slot of frame j+1, so each flow image is under the
    same grid position as the frame it ends on; the first flow slot is empty.
    """
    m = sample.meta
    n, size = sample.rgb.shape[0], sample.rgb.shape[1]
    tile = tile or size
    gap = max(2, tile // 28)
    first = int(m.get("first_frame", 0))
    label_name = CLASS_NAMES[sample.label] if 0 <= sample.label < len(CLASS_NAMES) else str(sample.label)
    colour = VEHICLE if sample.label == 0 else LANE_CHANGE.get(label_name, VEHICLE)
    small = max(8.0, tile / 8.0)
    rgb_tiles = []
    for j in range(n):
        t = cv2.resize(sample.rgb[j], (tile, tile), interpolation=cv2.INTER_AREA) \
            if tile != size else sample.rgb[j].copy()
        if boxes and m.get("boxes") and m.get("roi_boxes"):
            draw_overlay(t, Overlay(sample_overlay(m["boxes"][j], m["roi_boxes"][j], size, "",
                                                   colour).polygons), tile / size)
        put_text(t, str(first + j), (2, tile - 3), small, box=True)
        rgb_tiles.append(t)
    flow_tiles: list[np.ndarray | None] = [None]
    flow_tiles += [flow_to_rgb(sample.flow[j], flow_scale) for j in range(n - 1)]
    columns = max(1, min(columns, n))
    rgb_grid = _grid(rgb_tiles, columns, tile, gap)
    flow_grid = _grid(flow_tiles, columns, tile, gap)
    width = rgb_grid.shape[1]

    fte = frames_to_event_of(m)
    ev = event_of(m) or {}
    lines = [
        f"{sample.key}",
        f"class {label_name}   TTE {m.get('tte')}   frames to event "
        f"{'-' if fte is None else fte}   frames {first}..{first + n - 1}",
        f"drive {(m.get('source') or {}).get('drive')}  track {m.get('track_id')}  "
        f"split {m.get('split')}  ROI x{m.get('roi_scale')}"
        + (f"  event {ev.get('type_name')} f0 {ev.get('f0')} fe {ev.get('fe')} ff {ev.get('ff')}"
           if ev else ""),
        f"top: frames; bottom: flow into each frame, hue = direction, full at {flow_scale:g} px",
    ]
    # Largest font (up to 15 px) at which every line fits beside the colour-wheel legend.
    fs = 15.0
    while fs > 6.0:
        line_h = int(fs * 1.7)
        room = width - (line_h * len(lines) - 4) - 12
        if max(text_width(t, fs * (1.15 if i == 0 else 1.0)) for i, t in enumerate(lines)) <= room:
            break
        fs -= 0.5
    line_h = int(fs * 1.7)
    wheel = colour_wheel(max(8, line_h * len(lines) - 4), flow_scale)
    header_h = line_h * len(lines) + 8
    header = np.full((header_h, width, 3), BACKGROUND, dtype=np.uint8)
    for i, text in enumerate(lines):
        put_text(header, text, (4, (i + 1) * line_h), fs if i else fs * 1.15)
    if wheel.shape[1] + 4 < width:
        header[4:4 + wheel.shape[0], width - wheel.shape[1] - 4: width - 4] = wheel
    sep = np.full((gap * 3, width, 3), BACKGROUND, dtype=np.uint8)
    return np.concatenate([header, rgb_grid, sep, flow_grid], axis=0)


HEADER_PX = 16.0  # the title's text size; the legend's line sits under it


def _label_rect(label: Label) -> tuple[int, int, int, int]:
    """The pixels put_text(box=True) covers for a label: (x0, y0, x1, y1), inclusive-exclusive."""
    fs, th = _font(label.font_size)
    (w, h), base = cv2.getTextSize(label.text, FONT, fs, th)
    x, y = (int(round(v)) for v in label.position)
    return x - 1, y - h - 2, x + w + 2, y + base + 1


def _overlaps(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def place_labels(labels: Sequence[Label], width: int, height: int, top: int = 0) -> list[tuple[Label, bool]]:
    """The labels moved up or down, a text line at a time, until none covers another or the
    title strip above ``top``; (label, moved). Labels lower in the image (nearer vehicles) keep
    their place first. A label that finds no free place within 10 lines stays where it was."""
    placed: list[tuple[int, int, int, int]] = []
    out: dict[int, tuple[Label, bool]] = {}
    order = sorted(range(len(labels)), key=lambda i: (-labels[i].position[1], labels[i].position[0], i))
    for i in order:
        lab = labels[i]
        rect = _label_rect(lab)
        step = rect[3] - rect[1] + 1
        x, y = lab.position
        x = min(max(x, 1.0), max(1.0, width - (rect[2] - rect[0]) - 1.0))  # inside the image
        best = None
        for k in (0, -1, 1, -2, 2, -3, 3, -4, 4, -5, 5, -6, -7, -8, -9, -10):
            cand = Label((x, y + k * step), lab.text, lab.colour, lab.font_size, lab.track_id)
            r = _label_rect(cand)
            if r[1] < top or r[3] > height:
                continue
            if not any(_overlaps(r, q) for q in placed):
                best = cand
                break
        best = best or lab
        placed.append(_label_rect(best))
        out[i] = (best, best.position != lab.position)
    return [out[i] for i in range(len(labels))]


def _legend(img: np.ndarray, items: Sequence[tuple[str, tuple[int, int, int]]], org: tuple[int, int],
            size_px: float) -> None:
    """One line of coloured words on a black strip: what each colour of the overlay means."""
    x, y = org
    for text, colour in items:
        put_text(img, text, (x, y), size_px, colour, box=True)
        x += text_width(text, size_px) + int(size_px)


def drive_frame_image(drive: Drive, frame: int, image_bgr: np.ndarray, roi_scale: int = 3) -> np.ndarray:
    """The camera frame (RGB) with every vehicle's contour, box, ROI square and id drawn, the
    labels placed so that none covers another, and a legend of the colours under the title."""
    img = np.ascontiguousarray(image_bgr[..., ::-1])
    overlays = DriveOverlays(drive, roi_scale)
    overlay = overlays.at(frame)
    legend = [("box: vehicle", _rgb255(VEHICLE)), ("left lane change (LLC)", _rgb255(LANE_CHANGE["LLC"])),
              ("right (RLC)", _rgb255(LANE_CHANGE["RLC"])), ("other event", _rgb255(LANE_CHANGE["other"])),
              (f"square: ROI x{roi_scale}", _rgb255(ROI)),
              ("label: #id type, then class, event and frames to fe", TEXT)]
    legend_px = 0.8 * HEADER_PX
    # The legend only where it fits on one line (a camera frame, not a thumbnail).
    fits = sum(text_width(t, legend_px) + int(legend_px) for t, _ in legend) < img.shape[1] - 12
    top = int((2.2 if fits else 1.0) * HEADER_PX) + 14  # the title (and legend) lines
    placed = place_labels(overlay.labels, img.shape[1], img.shape[0], top)
    draw_overlay(img, Overlay(overlay.polygons, ()))
    boxes = overlay.boxes()
    for label, moved in placed:
        box = boxes.get(label.track_id)
        if moved and box is not None:  # a thin leader from a moved label to its vehicle's box
            x, y = int(round(label.position[0])), int(round(label.position[1]))
            cv2.line(img, (x + 2, y + 2), (int(box[0]) + 2, int(box[1])), _rgb255(label.colour), 1, cv2.LINE_AA)
    draw_overlay(img, Overlay((), tuple(label for label, _ in placed)))
    n = len(overlays.vehicles_at(frame))
    put_text(img, f"{drive.name} frame {frame}  {n} vehicles  ROI x{roi_scale}", (6, 22), HEADER_PX, box=True)
    if fits:
        _legend(img, legend, (6, 22 + int(1.6 * HEADER_PX)), legend_px)
    return img


def write_png(path: str | Path, rgb: np.ndarray) -> Path:
    """Atomic PNG write (temp name, then rename; the folder made if needed)."""
    return atomic_write_bytes(path, png.encode_image(rgb, 6), durable=False)
