"""The one-pass extractor: frames in order -> finished (window, scale) clips of crops and flow.

The drive is read once, sequentially, by whoever supplies ``frames``. For every frame the extractor
cuts each ROI that a pending window needs there, once per (track, scale, frame, ROI), for all
scales and TTEs together; it computes each flow field once per (track, scale, consecutive frame
pair) and hands the same arrays to every window that overlaps it. A crop or flow field is freed as
soon as the last window that needs it is finished, so memory follows the windows in flight, never
the drive length. Windows are activated at their first frame, so not even the bookkeeping grows
with the drive.

With ``roi_anchor="last"`` every frame of a window is cut with the last frame's ROI: a crop is
still keyed by its ROI, so such a window shares crops (and flow) only with windows whose ROI
rounds to the very same square; memory still follows the windows in flight (each holds at most
its own horizon of crops). ``mark=True`` draws the target's box (lcprep.pipeline.mark) into the
window's assembled RGB frames; crops and flow stay unmarked, so they are shared as before.
"""

from __future__ import annotations

import itertools
from collections import Counter, defaultdict
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from lcprep.pipeline.flow import FlowFn, quantise
from lcprep.pipeline.mark import draw_marks, mark_rects
from lcprep.pipeline.roi import Roi, crop, window_rois
from lcprep.pipeline.windows import Window

# (track_id, scale, frame, roi x, roi y, roi side): a crop depends on nothing else, so windows
# whose boxes round to the same ROI share it.
CropKey = tuple[int, int, int, int, int, int]
FlowKey = tuple[CropKey, CropKey]
FLOW_BATCH = 64  # flow fields computed in one run at most, when no window forces them earlier
# A window whose ROI side exceeds this multiple of the image's longer side is skipped
# (``roi-too-large``) instead of cut. A box inside the image gives at most 4x (scale x4); only a
# box made from hostile coordinates goes beyond, and its square could take any memory.
MAX_ROI_FACTOR = 4


def max_roi_side(width: int, height: int) -> int:
    """The largest ROI side the extractor cuts for a ``width x height`` video."""
    return MAX_ROI_FACTOR * max(int(width), int(height), 1)


@dataclass
class Extracted:
    """A finished clip of one window at one scale."""

    window: Window
    scale: int
    rgb: np.ndarray  # (N, S, S, 3) uint8, RGB order; read-only from extract (shared across TTEs)
    flow_codes: np.ndarray  # (N-1, S, S, 2) uint8, lcprep.format.sample.quantise_flow codes
    clipped: int  # flow values with |v| > bound
    rois: list[Roi]
    padding: list[float]
    # field_encoder(field) of each flow field when extract was given one, made once per field
    # and shared by every window over it (lcprep.format.sample.flow_block: the flow.png row blocks).
    flow_encoded: tuple[Any, ...] | None = None
    # Which clip of this extract run the pixels are: windows planned for several TTEs with the very
    # same clip get the same arrays and the same number (the one place that decides "same pixels";
    # the unit encodes each clip's image members once by it).
    clip: int = -1
    # extract(mark=True): the rectangle drawn into each frame, lcprep.pipeline.mark.mark_rect.
    marks: list[tuple[int, int, int, int]] | None = None


@dataclass
class Failed:
    """A window that could not be cut: ``reason`` as in samples.jsonl, ``detail`` for people."""

    window: Window
    scale: int
    reason: str
    detail: str


@dataclass
class ExtractStats:
    frames: int = 0  # frames taken from the iterator
    unreadable: int = 0
    crops: int = 0  # unique crops cut
    flows: int = 0  # unique flow fields computed
    emitted: int = 0
    peak_crops: int = 0  # most crops held at once (memory follows this)
    peak_flows: int = 0
    decoder_errors: int = 0  # libav's error lines while the frames were decoded (damaged mp4)


@dataclass
class _Crop:
    bgr: np.ndarray
    grey: np.ndarray
    roi: Roi
    padding: float


@dataclass
class _Job:
    window: Window
    scale: int
    crops: list[CropKey]
    flows: list[FlowKey]
    bad_frame: int | None = None
    marks: list[tuple[int, int, int, int]] | None = None


@dataclass
class _State:
    refs: Counter = field(default_factory=Counter)
    crop_need: dict[int, dict[CropKey, Roi]] = field(default_factory=lambda: defaultdict(dict))
    flow_need: dict[int, dict[FlowKey, None]] = field(default_factory=lambda: defaultdict(dict))
    ending: dict[int, list[_Job]] = field(default_factory=lambda: defaultdict(list))
    active: list[_Job] = field(default_factory=list)
    crops: dict[CropKey, _Crop] = field(default_factory=dict)
    encoder: Callable[[np.ndarray], Any] | None = None
    flows: dict[FlowKey, tuple[np.ndarray, int, Any]] = field(default_factory=dict)
    anchor: str = "vehicle"
    mark: bool = False
    size: int = 0
    zero: tuple[np.ndarray, int, Any] | None = None  # the zero field's codes (flow_fn None)


def _zero_field(st: _State, bound: float, encoder: Callable[[np.ndarray], Any] | None) -> tuple[np.ndarray, int, Any]:
    """The zero field's codes, encoded, made once per extraction: what a window holds without flow."""
    if st.zero is None:
        codes, _ = quantise(np.zeros((st.size, st.size, 2), np.float32), bound)
        codes.flags.writeable = False
        st.zero = (codes, 0, encoder(codes) if encoder is not None else None)
    return st.zero


def _too_large(window: Window, scale: int, limit: int | None, anchor: str) -> Failed | None:
    """A ``roi-too-large`` failure when an ROI of the window is over ``limit`` pixels a side."""
    if limit is None:
        return None
    rois = window_rois(window.boxes, scale, anchor)
    worst = max(range(len(rois)), key=lambda i: rois[i].side)
    if rois[worst].side <= limit:
        return None
    frame = window.first + worst
    return Failed(window, scale, "roi-too-large",
                  f"ROI of {rois[worst].side} px at frame {frame} (box {[float(v) for v in window.boxes[worst]]}) "
                  f"is over the {limit} px bound ({MAX_ROI_FACTOR}x the image's longer side)")


def _activate(st: _State, window: Window, scale: int) -> None:
    cks: list[CropKey] = []
    rois = window_rois(window.boxes, scale, st.anchor)
    for f, roi in zip(window.frames, rois, strict=True):
        ck = (window.track_id, scale, f, roi.x, roi.y, roi.side)
        cks.append(ck)
        st.crop_need[f].setdefault(ck, roi)
        st.refs[ck] += 1
    fks: list[FlowKey] = list(zip(cks[:-1], cks[1:], strict=True))
    for fk in fks:
        st.flow_need[fk[1][2]][fk] = None
        st.refs[fk] += 1
    job = _Job(window, scale, cks, fks, marks=mark_rects(window.boxes, rois, st.size) if st.mark else None)
    st.ending[window.last].append(job)
    st.active.append(job)


def _release(st: _State, job: _Job) -> None:
    for k in (*job.crops, *job.flows):
        st.refs[k] -= 1
        if st.refs[k] == 0:
            del st.refs[k]
            st.crops.pop(k, None)  # type: ignore[arg-type]
            st.flows.pop(k, None)  # type: ignore[arg-type]


def _assemble(st: _State, job: _Job) -> Extracted:
    parts = [st.crops[ck] for ck in job.crops]
    bgr = np.stack([c.bgr for c in parts])
    n, s = bgr.shape[:2]
    # cvtColor on the (N*S, S, 3) strip is several times faster than a strided numpy channel flip.
    rgb = cv2.cvtColor(bgr.reshape(n * s, s, 3), cv2.COLOR_BGR2RGB).reshape(bgr.shape)
    if job.marks is not None:
        rgb = draw_marks(rgb, job.marks)
    fields = [st.flows[fk] for fk in job.flows]
    codes = np.stack([q for q, _, _ in fields])
    rgb.flags.writeable = codes.flags.writeable = False  # may be shared by several windows
    encoded = tuple(e for _, _, e in fields) if st.encoder is not None else None
    return Extracted(
        window=job.window,
        scale=job.scale,
        rgb=rgb,
        flow_codes=codes,
        clipped=sum(c for _, c, _ in fields),
        rois=[c.roi for c in parts],
        padding=[c.padding for c in parts],
        flow_encoded=encoded,
        marks=job.marks,
    )


def _image_parts(rois: Iterable[Roi], width: int, height: int) -> list[tuple[int, int, int, int]]:
    """The part of each ROI inside the image, (x0, y0, x1, y1) half-open: all a crop reads."""
    parts = set()
    for r in rois:
        x0, y0 = max(r.x, 0), max(r.y, 0)
        x1, y1 = min(r.x + r.side, width), min(r.y + r.side, height)
        if x1 > x0 and y1 > y0:
            parts.add((x0, y0, x1, y1))
    return sorted(parts)


def _contiguous(frames: Iterable[tuple[int, np.ndarray | None]]) -> Iterator[tuple[int, np.ndarray | None]]:
    """Frames in order with no index missing: a frame the source skipped counts as unreadable."""
    expect = None
    for f, frame in frames:
        if expect is not None:
            if f < expect:
                raise ValueError(f"frames out of order: {f} after {expect - 1}")
            for g in range(expect, f):
                yield g, None
        yield f, frame
        expect = f + 1


def extract(
    frames: Iterable[tuple[int, np.ndarray | None]],
    windows: Sequence[Window],
    scales: Sequence[int],
    size: int,
    flow_fn: FlowFn | None,
    bound: float,
    stats: ExtractStats | None = None,
    field_encoder: Callable[[np.ndarray], Any] | None = None,
    max_side: int | None = None,
    *,
    roi_anchor: str = "vehicle",
    mark: bool = False,
    undistort: Callable[[np.ndarray, list[tuple[int, int, int, int]]], np.ndarray] | None = None,
) -> Iterator[Extracted | Failed]:
    """Yield every (window, scale) as soon as its last frame has been read.

    ``frames`` yields ``(frame index, BGR image or None when unreadable)`` in ascending order,
    starting no later than the first window's first frame. A window over an unreadable frame
    fails with ``unreadable-frame``; one the frames end before, with ``past-video-end``.
    ``field_encoder``, if given, is applied once to each unique flow field's codes; its results
    come with each clip as ``flow_encoded``. ``max_side`` (see :func:`max_roi_side`): a window
    with a larger ROI fails with ``roi-too-large`` before any pixel of it is cut. ``roi_anchor``
    (lcprep.pipeline.roi.window_rois) and ``mark`` (lcprep.pipeline.mark): see the module doc;
    a build and ``lctrain predict`` pass their BuildConfig's ``roi_anchor`` and ``mark_target``. ``undistort``
    (``lcprep.prevention.drive_region_undistorter``), if given, is applied to each frame with the
    image parts of the ROIs cut from it: only those pixels need the lens correction, and a frame
    no ROI needs is not corrected at all. ``flow_fn`` None: no flow is computed, for a reader that
    reads none (``lctrain predict`` of an RGB or a box model): every field holds the codes of the
    zero field, and ``stats.flows`` stays 0.
    """
    clips = itertools.count()
    st = _State(encoder=field_encoder, anchor=roi_anchor, mark=mark, size=size)
    stats = stats if stats is not None else ExtractStats()
    todo = sorted(windows, key=lambda w: (w.first, w.last, w.key))
    nxt = 0
    pending: list[FlowKey] = []  # pairs whose crops are cut, flow not yet computed
    for f, frame in _contiguous(frames):
        if nxt < len(todo) and todo[nxt].first < f:
            w = todo[nxt]
            raise ValueError(f"frames start at {f}, after the first frame {w.first} of window {w.key}")
        while nxt < len(todo) and todo[nxt].first == f:
            for s in scales:
                refused = _too_large(todo[nxt], s, max_side, roi_anchor)
                if refused is not None:
                    yield refused
                else:
                    _activate(st, todo[nxt], s)
            nxt += 1
        stats.frames += 1
        need = st.crop_need.pop(f, {})
        pairs = st.flow_need.pop(f, {})
        if frame is None:
            stats.unreadable += 1
            for job in st.active:
                if job.bad_frame is None:
                    job.bad_frame = f
        else:
            h, w = frame.shape[:2]
            if undistort is not None and need:
                frame = undistort(frame, _image_parts(need.values(), w, h))
            for ck, roi in need.items():
                bgr = crop(frame, roi, size)
                grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY) if flow_fn is not None else None
                st.crops[ck] = _Crop(bgr, grey, roi, roi.padding_fraction(w, h))
                stats.crops += 1
            pending.extend(pairs)
        done = st.ending.pop(f, [])
        if done or len(pending) >= FLOW_BATCH:
            # Flow fields are computed in runs, only when a window needs them (it ends here) or
            # enough are waiting: back-to-back Farneback calls keep their data in the caches that
            # decoding and cropping in between would otherwise evict (about 5 % of its time).
            ready = [(fk, st.crops.get(fk[0]), st.crops.get(fk[1])) for fk in pending]
            if flow_fn is None:
                for fk, a, b in ready:
                    if a is not None and b is not None:
                        st.flows[fk] = _zero_field(st, bound, field_encoder)
            else:
                fields = [(fk, flow_fn(a.grey, b.grey)) for fk, a, b in ready if a is not None and b is not None]
                for fk, flow in fields:  # quantised and encoded after the run, for the same reason
                    codes, clipped = quantise(flow, bound)
                    st.flows[fk] = (codes, clipped, field_encoder(codes) if field_encoder is not None else None)
                stats.flows += len(fields)
            pending.clear()
        stats.peak_crops = max(stats.peak_crops, len(st.crops))
        stats.peak_flows = max(stats.peak_flows, len(st.flows))
        if done:
            finished = {id(j) for j in done}
            st.active = [j for j in st.active if id(j) not in finished]
        # Windows planned for several TTEs with the very same clip (NLC windows) end at the same
        # frame: their pixels are stacked once and the read-only arrays shared.
        same: dict[tuple, Extracted] = {}  # (scale, crops, marks) -> its clip
        for job in done:
            if job.bad_frame is not None:
                yield Failed(job.window, job.scale, "unreadable-frame", f"frame {job.bad_frame} could not be decoded")
            else:
                stats.emitted += 1
                ident = (job.scale, tuple(job.crops), None if job.marks is None else tuple(job.marks))
                first = same.get(ident)
                if first is None:
                    first = same[ident] = replace(_assemble(st, job), clip=next(clips))
                    yield first
                else:
                    yield replace(first, window=job.window)
            _release(st, job)
        if nxt >= len(todo) and not st.active:
            return
    for job in st.active:
        yield Failed(job.window, job.scale, "past-video-end", "the video ended before the window's last frame")
    for w in todo[nxt:]:
        for s in scales:
            yield Failed(w, s, "past-video-end", "the video ended before the window's first frame")
